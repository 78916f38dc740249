"""``vprtool build-db``: image/pose database from a mapping bag (thesis 3.1.2 and 3.3.2).

Stages, all streaming (memory does not grow with the number of images):

1. **poses** — the robot pose source: TF (``map_frame`` → ``base_frame``, chained through e.g.
   ``odom`` and interpolated) or a pose topic (PoseStamped, PoseWithCovarianceStamped,
   Odometry). Only these small messages are read up front.
2. **extract** — images of the chosen topic in time order, at most ``rate_hz``; each gets the
   pose at its header stamp. An image without a pose sample within ``pose_tolerance_s`` is
   skipped and counted (never extrapolated); an undecodable image is skipped and counted.
3. **sparsify** on the fly — keep a frame when it is ``min_dist`` metres or ``min_yaw_deg``
   degrees from the last kept one. Kept image bytes go straight to the (temporary) output folder.
4. **embed** in batches of ``batch_size`` as frames are kept; finished batches go to the
   embedding cache (:class:`vprtool.io.database.EmbeddingCache`), so an interrupted build
   resumes where it stopped and gives the same database.
5. **write** — poses.csv, descriptors.npy, meta.json, config.yaml; the folder appears atomically.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from vprtool.config import Config, config_to_yaml
from vprtool.core.geometry import interpolate_pose
from vprtool.core.sparsify import Sparsifier
from vprtool.core.tf import TfBuffer
from vprtool.errors import BagError, DatabaseError, TfError
from vprtool.io.bag_types import DECODER_NOISE
from vprtool.io.bags import ODOM_TYPES, POSE_TYPES, TF_TYPES, BagReader, decode_image, open_bag
from vprtool.io.database import (
    DatabaseWriter,
    EmbeddingCache,
    cache_dir_for,
    image_bytes_and_ext,
    read_meta,
)
from vprtool.io.database import load_database as _load_database
from vprtool.io.mounts import MountTf, camera_yaw, mount_tf_from_bag
from vprtool.io.odometry import message_time
from vprtool.io.roles import auto_base_frame, resolve_topics

#: ``database.base_frame``'s default; an unchanged value means "not given" (auto-detect).
OLD_BASE_DEFAULT = "base_link"

PoseArray = NDArray[np.float64]
# Images closer in time than this fraction of the rate period are dropped; the slack keeps a
# 5 Hz camera with jitter at 5 Hz instead of aliasing it down to 2.5 Hz.
RATE_SLACK = 0.05


class ProgressFn(Protocol):
    """``progress(stage, done, total)``: ``total`` None when unknown. Stages: poses, extract, embed, write."""

    def __call__(self, stage: str, done: int, total: int | None = None) -> None: ...


@dataclass
class BuildDbResult:
    """Counts and timings of one build. ``seconds`` per stage: model, poses, extract, embed, write, total."""

    out_dir: Path
    images_seen: int = 0  # messages on the image topic
    skipped_rate: int = 0  # dropped by the rate limit
    out_of_order: int = 0  # stamp earlier than the image before it (clock jump); not dropped for that
    corrupt: int = 0  # undecodable images (skipped)
    skipped_no_pose: int = 0  # no pose within pose_tolerance_s (skipped)
    with_pose: int = 0  # decodable images with a pose
    kept: int = 0  # after sparsification = database rows
    reused: int = 0  # embeddings taken from the cache
    dim: int = 0
    backbone: str = ""
    dtype: str = "float32"
    image_topic: str = ""
    pose_source: str = ""
    base_frame: str = ""
    camera_yaw: float = 0.0  # rad, camera heading relative to the base (added to every pose's yaw)
    camera_mount: str = ""  # where camera_yaw came from
    decoder_messages: str = ""  # codec complaints caught off stderr, one line
    seconds: dict[str, float] = field(default_factory=dict)

    def summary_rows(self) -> list[tuple[str, str]]:
        """(label, value) rows for the CLI summary table."""
        s = self.seconds
        return [
            ("image topic", self.image_topic),
            ("pose source", self.pose_source),
            ("camera mount", self.camera_mount),
            ("images seen", str(self.images_seen)),
            ("out of order (clock went back)", str(self.out_of_order)),
            ("skipped (rate limit)", str(self.skipped_rate)),
            ("skipped (corrupt images)", str(self.corrupt)),
            *([("decoder messages", self.decoder_messages)] if self.decoder_messages else []),
            ("skipped (no pose)", str(self.skipped_no_pose)),
            ("with pose", str(self.with_pose)),
            ("kept after sparsification", str(self.kept)),
            ("embeddings reused", str(self.reused)),
            ("descriptor", f"{self.backbone} {self.dim}-D {self.dtype}"),
            *[
                (f"time {k} (s)", f"{s[k]:.2f}")
                for k in ("model", "poses", "extract", "embed", "write", "total")
                if k in s
            ],
        ]


def _progress_fn(progress: Any) -> Callable[[str, int, int | None], None]:
    """Accept None, a ``progress(stage, done, total)`` callable, or a rich ``Progress``."""
    if progress is None:

        def silent(stage: str, done: int, total: int | None = None) -> None:
            return None

        return silent
    if callable(progress):
        return progress  # type: ignore[no-any-return]
    if hasattr(progress, "add_task") and hasattr(progress, "update"):
        tasks: dict[str, Any] = {}

        def rich(stage: str, done: int, total: int | None = None) -> None:
            if stage not in tasks:
                tasks[stage] = progress.add_task(stage, total=total)
            progress.update(tasks[stage], completed=done, total=total)

        return rich
    raise TypeError("progress must be None, a callable progress(stage, done, total) or a rich Progress")


# --------------------------------------------------------------------------- pose sources


def _nearest_gap_ns(stamps: NDArray[np.int64], t_ns: int) -> int:
    """Time (ns) from ``t_ns`` to the nearest of the sorted ``stamps``."""
    i = int(np.searchsorted(stamps, t_ns))
    best = math.inf
    if i < stamps.size:
        best = min(best, int(stamps[i]) - t_ns)
    if i > 0:
        best = min(best, t_ns - int(stamps[i - 1]))
    return int(best) if best != math.inf else 2**62


class _TfPoses:
    """Pose of ``base`` in ``map`` from the bag's TF at an image stamp, or None."""

    def __init__(self, bag: BagReader, map_frame: str, base_frame: str, tol_ns: int) -> None:
        self.map, self.base, self.tol = map_frame.lstrip("/"), base_frame.lstrip("/"), tol_ns
        topics = bag.topics_of_type(*TF_TYPES)
        if not topics:
            raise DatabaseError(
                f"no TF topic (/tf, /tf_static) in {bag.path}: cannot get {self.map}→{self.base}; "
                "use --pose-source TOPIC with a PoseStamped/PoseWithCovarianceStamped/Odometry topic"
            )
        # One pass builds the buffer (as BagReader.read_tf does) and keeps every edge's stamps,
        # so that an image in a gap of the TF stream is skipped rather than interpolated across.
        self.buf = TfBuffer(tolerance_ns=tol_ns)
        stamps: dict[frozenset[str], list[int]] = {}
        for topic, _, tfs in bag.messages(topics):
            static = topic.rstrip("/").endswith("tf_static")
            for tf in tfs:
                try:
                    self.buf.add(tf, static=static)
                except TfError:
                    continue
                stamps.setdefault(frozenset((tf.parent.lstrip("/"), tf.child.lstrip("/"))), []).append(
                    int(tf.t_ns)
                )
        edges = {frozenset((p, c)): st for p, c, st, _ in self.buf.edges()}
        path = self._path(edges)
        self.dynamic = [
            np.unique(np.asarray(stamps[e], dtype=np.int64))
            for e in (frozenset(pair) for pair in zip(path[:-1], path[1:], strict=True))
            if not edges[e]
        ]
        self.chain = "→".join(path)

    def _path(self, edges: dict[frozenset[str], bool]) -> list[str]:
        frames = sorted(self.buf.frames)
        known = ", ".join(frames) or "none"
        for name, flag in ((self.map, "--map-frame"), (self.base, "--base-frame")):
            if name not in frames:
                raise DatabaseError(
                    f"TF frame '{name}' is not in the bag (frames: {known}); set {flag} or use "
                    "--pose-source TOPIC"
                )
        adj: dict[str, list[str]] = {}
        for e in edges:
            a, b = sorted(e)
            adj.setdefault(a, []).append(b)
            adj.setdefault(b, []).append(a)
        prev = {self.map: self.map}
        queue = deque([self.map])
        while queue:
            cur = queue.popleft()
            for nxt in sorted(adj.get(cur, [])):
                if nxt not in prev:
                    prev[nxt] = cur
                    queue.append(nxt)
        if self.base not in prev:
            raise DatabaseError(
                f"no TF path {self.map}→{self.base} in the bag: the frames are not connected (frames: "
                f"{known}); record the transform linking them (e.g. map→odom from SLAM or AMCL) or use "
                "--pose-source TOPIC"
            )
        path = [self.base]
        while path[-1] != self.map:
            path.append(prev[path[-1]])
        return path[::-1]

    def __call__(self, t_ns: int) -> PoseArray | None:
        for st in self.dynamic:
            if _nearest_gap_ns(st, t_ns) > self.tol:
                return None
        try:
            pose: PoseArray = self.buf.lookup(self.map, self.base, t_ns)
        except TfError:
            return None
        return pose

    def coverage(self) -> str:
        if not self.dynamic:
            return f"TF {self.chain} is static"
        lo = max(int(s[0]) for s in self.dynamic)
        hi = min(int(s[-1]) for s in self.dynamic)
        return f"TF {self.chain} covers {lo * 1e-9:.3f}…{hi * 1e-9:.3f} s"


class _TopicPoses:
    """Pose from a PoseStamped / PoseWithCovarianceStamped / Odometry topic, interpolated."""

    def __init__(self, bag: BagReader, topic: str, map_frame: str, tol_ns: int) -> None:
        ok_types = POSE_TYPES + ODOM_TYPES
        cands = ", ".join(bag.topics_of_type(*ok_types)) or "none"
        info = bag.topics.get(topic)
        if info is None:
            raise BagError(
                f"pose topic {topic} is not in {bag.path}; --pose-source takes 'tf' or a pose topic "
                f"(PoseStamped, PoseWithCovarianceStamped, Odometry); pose topics in this bag: {cands}"
            )
        if info.msgtype not in ok_types:
            raise BagError(
                f"pose topic {topic} has type {info.msgtype}, not PoseStamped, PoseWithCovarianceStamped "
                f"or Odometry; pose topics in this bag: {cands} (or use --pose-source tf)"
            )
        t: list[int] = []
        p: list[tuple[float, float, float]] = []
        frames: set[str] = set()
        for _, t_rec, msg in bag.messages(topic):
            t.append(int(msg.t_ns) or int(t_rec))
            p.append((float(msg.x), float(msg.y), float(msg.yaw)))
            frames.add(str(msg.frame_id).lstrip("/"))
        want = map_frame.lstrip("/")
        other = sorted(f for f in frames if f and f != want)
        if other:
            raise DatabaseError(
                f"pose topic {topic} gives poses in frame '{other[0]}', not '{want}'; use --pose-source tf "
                f"to chain {want}→base through TF, or --map-frame {other[0]} to build the database in that frame"
            )
        if not t:
            raise DatabaseError(f"pose topic {topic} has no messages; use another --pose-source")
        order = np.argsort(np.asarray(t, dtype=np.int64), kind="stable")
        self.t = np.asarray(t, dtype=np.int64)[order]
        self.p = np.asarray(p, dtype=np.float64)[order]
        self.tol = tol_ns
        self.topic = topic

    def __call__(self, t_ns: int) -> PoseArray | None:
        ts = self.t
        if _nearest_gap_ns(ts, t_ns) > self.tol:
            return None
        i = int(np.searchsorted(ts, t_ns, side="right"))
        if i == 0:
            return np.array(self.p[0], dtype=np.float64)  # within tolerance before the first sample
        if i == ts.size:
            return np.array(self.p[-1], dtype=np.float64)  # within tolerance after the last sample
        t0, t1 = int(ts[i - 1]), int(ts[i])
        f = (t_ns - t0) / (t1 - t0) if t1 > t0 else 0.0
        return interpolate_pose(self.p[i - 1], self.p[i], f)

    def coverage(self) -> str:
        return f"pose topic {self.topic} covers {self.t[0] * 1e-9:.3f}…{self.t[-1] * 1e-9:.3f} s"


# --------------------------------------------------------------------------- output checks


def _recipe(bag_path: Path, cfg: Config) -> dict[str, Any]:
    """What makes two databases 'the same': source bag, extraction settings, model and dtype."""
    weights = cfg.model.weights
    return {
        "source_bag": str(Path(bag_path).resolve()),
        "database": dataclasses.asdict(cfg.database),
        "topics": dataclasses.asdict(cfg.topics),
        "frames": dataclasses.asdict(cfg.frames),
        "model": {
            "backbone": cfg.model.backbone,
            "weights": str(Path(weights).expanduser().resolve()) if weights else None,
            "dtype": cfg.model.dtype,
            # Only when not the default, so databases built before GeM keep their recipe.
            **({"pooling": f"gem p={cfg.model.gem_p:g}"} if cfg.model.pooling == "gem" else {}),
        },
    }


def _check_output(out_dir: Path, recipe: dict[str, Any], force: bool) -> bool:
    """Whether ``out_dir`` may be replaced; DatabaseError when it holds something else (no force)."""
    if not out_dir.exists() and not out_dir.is_symlink():
        return False
    if out_dir.is_dir() and not any(out_dir.iterdir()):
        return True
    if force:
        return True
    try:
        meta = read_meta(out_dir)
    except DatabaseError:
        raise DatabaseError(
            f"{out_dir} exists and is not a vprtool database; choose another --out or pass --force to replace it"
        ) from None
    if meta.get("recipe") != recipe:
        old = meta.get("recipe", {}) or {}
        what = [
            k for k in ("source_bag", "database", "topics", "frames", "model") if old.get(k) != recipe.get(k)
        ]
        raise DatabaseError(
            f"{out_dir} already holds a different database (differs in: {', '.join(what) or 'format'}); "
            "choose another --out or pass --force to replace it"
        )
    return True


IDENTITY_KEYS = ("backbone", "dim", "weights_sha256", "preprocessing")


def _seed_cache_from(out_dir: Path, cache: EmbeddingCache) -> int:
    """Reuse the float32 descriptors of a complete database in ``out_dir`` made by the same
    backbone identity (entries are keyed by image content, so any such database is valid).
    Returns the number of rows seeded."""
    try:
        db = _load_database(out_dir, mmap=True)
    except DatabaseError:
        return 0
    if (
        any(db.meta.get(k) != cache.identity.get(k) for k in IDENTITY_KEYS)
        or db.descriptors.dtype != np.float32
    ):
        return 0
    for i in range(db.n):
        cache.seed(cache.key(db.image_path(i).read_bytes()), np.asarray(db.descriptors[i], dtype=np.float32))
    return db.n


# --------------------------------------------------------------------------- roles


def _image_topic(bag: BagReader, cfg: Config) -> str:
    """``topics.image`` (``--image-topic``), else the old ``database.image_topic``, else auto."""
    given = cfg.topics.image or cfg.database.image_topic
    chosen = resolve_topics(bag, dataclasses.replace(cfg.topics, image=given), need=("image",)).image
    assert chosen is not None
    return chosen


def _map_base(bag: BagReader, cfg: Config) -> tuple[str, str]:
    """Map and base frame: ``frames.*`` (``--base-frame``), else the old ``database.*_frame``
    when changed from its default, else auto-detected (odometry child frame, TF), else the
    old defaults."""
    d, f = cfg.database, cfg.frames
    map_frame = f.map or d.map_frame
    base = f.base or (d.base_frame if d.base_frame != OLD_BASE_DEFAULT else None)
    if base is None:
        base = auto_base_frame(bag, f.odom or "odom")
    if base is None and bag.topics_of_type(*TF_TYPES):
        base = auto_base_frame(bag, f.odom or "odom", bag.read_tf())
    return map_frame.lstrip("/"), (base or OLD_BASE_DEFAULT).lstrip("/")


def _camera(bag: BagReader, cfg: Config, topic: str, base: str, tf: MountTf | None) -> tuple[float, str]:
    """``(camera yaw in the base frame, description)``: ``frames.camera_pose``, else TF at the
    first image. A bag without the camera's transform keeps yaw 0 and says so (a database is
    still useful when the camera looks forward); give the mount with
    ``--set frames.camera_pose=x,y,yaw``."""
    first = next(iter(bag.messages(topic, decode_images=False)), None)
    cam = cfg.frames.camera or (str(first[2].frame_id) if first is not None else "")
    t = int(first[2].t_ns or first[1]) if first is not None else 0
    if tf is None and not cfg.frames.camera_pose and bag.topics_of_type(*TF_TYPES):
        tf = mount_tf_from_bag(bag)
    try:
        yaw = camera_yaw(tf, base, cam, t, cfg.frames.camera_pose)
    except TfError:
        return 0.0, (
            f"no TF {base}→{cam}: headings assume a forward-looking camera "
            "(give it with --set frames.camera_pose=x,y,yaw)"
        )
    src = "frames.camera_pose" if cfg.frames.camera_pose else f"TF {base}→{cam or base}"
    return yaw, f"yaw {math.degrees(yaw):+.1f}° ({src})"


def _whitening_arrays(matrix: NDArray[np.float32]) -> dict[str, NDArray[np.float64]] | None:
    """PCA-whitening fitted on the database descriptors (all axes; ``retrieval.whiten_dim`` and
    ``whiten_power`` are applied at search time), or None for fewer than two distinct rows."""
    from vprtool.core.whitening import fit_whitening

    try:
        return fit_whitening(matrix).to_arrays()
    except ValueError:
        return None


# --------------------------------------------------------------------------- main


def build_db(
    bag_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    cfg: Config,
    force: bool = False,
    progress: ProgressFn | Any | None = None,
) -> BuildDbResult:
    """Build an image/pose database in ``out_dir`` from the mapping bag ``bag_path``.

    Settings come from ``cfg.database`` (image topic, pose source, frames, rate, tolerance,
    sparsification thresholds) and ``cfg.model`` (backbone, weights, device, batch size,
    descriptor dtype). Poses are of ``base_frame`` in ``map_frame`` (metres, radians) at each
    image's header stamp. ``out_dir`` holding a different database is refused unless ``force``;
    the same source + config may be rebuilt (finished embeddings are reused).

    Raises BagError (unreadable bag, no/ambiguous image topic, bad pose topic), DatabaseError
    (no TF path, no image with a pose, output folder conflict) or ModelError (backbone/weights).
    """
    from vprtool.models import load_backbone

    t_total = time.perf_counter()
    bag_path, out_dir = Path(bag_path), Path(out_dir)
    d, m = cfg.database, cfg.model
    report = _progress_fn(progress)
    res = BuildDbResult(out_dir=out_dir, dtype=m.dtype, backbone=m.backbone)
    sec = {"model": 0.0, "poses": 0.0, "extract": 0.0, "embed": 0.0, "write": 0.0}
    if m.dtype not in ("float32", "float16"):
        raise DatabaseError(f"model.dtype must be float32 or float16, got '{m.dtype}'")
    if m.batch_size < 1:
        raise DatabaseError(f"model.batch_size must be >= 1, got {m.batch_size}")
    if d.min_dist < 0 or d.min_yaw_deg < 0:
        raise DatabaseError(f"min_dist and min_yaw_deg must be >= 0, got {d.min_dist} and {d.min_yaw_deg}")
    recipe = _recipe(bag_path, cfg)
    replace = _check_output(out_dir, recipe, force)

    # The --out lock and staging come first, so a second build-db on the same --out is
    # refused at once rather than after its model has loaded.
    with DatabaseWriter(out_dir, overwrite=replace) as writer, open_bag(bag_path) as bag:
        topic = _image_topic(bag, cfg)
        res.image_topic = topic
        total = bag.topics[topic].count
        if total == 0:
            raise DatabaseError(
                f"image topic {topic} in {bag_path} has no messages; choose another --image-topic"
            )

        t0 = time.perf_counter()
        backbone = load_backbone(m.backbone, m.weights, m.device, m.runtime, pooling=m.pooling, gem_p=m.gem_p)
        sec["model"] = time.perf_counter() - t0
        res.dim = int(backbone.dim)

        t0 = time.perf_counter()
        report("poses", 0, None)
        tol_ns = int(round(d.pose_tolerance_s * 1e9))
        lookup: _TfPoses | _TopicPoses
        map_frame, base_frame = _map_base(bag, cfg)
        res.base_frame = base_frame
        mtf: MountTf | None = None
        if d.pose_source == "tf":
            lookup = _TfPoses(bag, map_frame, base_frame, tol_ns)
            res.pose_source = f"tf {lookup.chain}"
            mtf = MountTf(lookup.buf, {})
        else:
            lookup = _TopicPoses(bag, d.pose_source, map_frame, tol_ns)
            res.pose_source = f"topic {d.pose_source}"
        res.camera_yaw, res.camera_mount = _camera(bag, cfg, topic, base_frame, mtf)
        noise_before = DECODER_NOISE.lines
        report("poses", 1, 1)
        sec["poses"] = time.perf_counter() - t0

        cache_root = cache_dir_for(out_dir)
        described = backbone.describe()
        cache = EmbeddingCache(cache_root, {k: described[k] for k in IDENTITY_KEYS})
        if replace:
            _seed_cache_from(out_dir, cache)

        sparsifier = Sparsifier(d.min_dist, math.radians(d.min_yaw_deg))
        period_ns = int(1e9 / d.rate_hz) if d.rate_hz > 0 else 0
        last_t: int | None = None
        descs: list[NDArray[np.float32] | None] = []
        pending: list[tuple[int, str, NDArray[np.uint8]]] = []
        first_t: int | None = None
        last_img_t = 0

        def flush() -> None:
            if not pending:
                return
            te = time.perf_counter()
            vecs = backbone.embed([rgb for _, _, rgb in pending])
            cache.put([k for _, k, _ in pending], vecs)
            for (slot, _, _), v in zip(pending, vecs, strict=True):
                descs[slot] = v
            pending.clear()
            sec["embed"] += time.perf_counter() - te
            report("embed", sum(v is not None for v in descs), None)

        t_loop = time.perf_counter()
        for _, t_rec, img in bag.messages(topic, decode_images=False):
            res.images_seen += 1
            if res.images_seen % 16 == 0 or res.images_seen == total:
                report("extract", res.images_seen, total)
            t = message_time(t_rec, img, cfg.frames.time_source)
            first_t = t if first_t is None else min(first_t, t)
            if t < last_img_t:
                # A clock that jumped back: counted as such, and the rate limit starts
                # again from here instead of dropping everything until the clock catches up.
                res.out_of_order += 1
                last_t = None
            last_img_t = max(last_img_t, t)
            if period_ns and last_t is not None and t - last_t < period_ns * (1.0 - RATE_SLACK):
                res.skipped_rate += 1
                continue
            last_t = t
            img = decode_image(img)
            if img.rgb is None:
                res.corrupt += 1
                continue
            pose = lookup(t)
            if pose is None:
                res.skipped_no_pose += 1
                continue
            res.with_pose += 1
            x, y, yaw = (float(v) for v in pose)
            # The database heading is where the camera looked: a camera yawed on the base
            # turns every heading (relocalize takes the query camera's yaw off again).
            yaw = math.remainder(yaw + res.camera_yaw, 2.0 * math.pi)
            if not sparsifier.offer(x, y, yaw):
                continue
            data, ext = image_bytes_and_ext(img.format, img.encoded, img.rgb)
            writer.add(t, (x, y, yaw), data, ext)
            key = cache.key(data)
            hit = cache.get(key)
            descs.append(hit)
            if hit is not None:
                res.reused += 1
            else:
                pending.append((len(descs) - 1, key, img.rgb))
                # Batches hold only not-yet-cached frames, in order: a resumed build forms
                # the same batches as an uninterrupted one, so the floats come out identical.
                if len(pending) >= m.batch_size:
                    flush()
        flush()
        report("extract", res.images_seen, total)
        sec["extract"] = time.perf_counter() - t_loop - sec["embed"]
        res.kept = len(descs)
        noise = DECODER_NOISE.lines - noise_before
        if noise:
            res.decoder_messages = f"{noise} (first: {DECODER_NOISE.first})"
        tried = res.images_seen - res.skipped_rate
        if res.kept == 0 and tried > 0 and res.corrupt == tried:
            raise DatabaseError(
                f"all {res.corrupt} images considered on {topic} are corrupt images (they cannot be "
                "decoded); check the recording, or choose another --image-topic"
            )
        if res.kept == 0:
            span = f"images {(first_t or 0) * 1e-9:.3f}…{last_img_t * 1e-9:.3f} s"
            raise DatabaseError(
                f"none of the {res.images_seen} images on {topic} has a pose within "
                f"{d.pose_tolerance_s} s ({span}; {lookup.coverage()}, corrupt: {res.corrupt}); "
                "check --pose-source, the frames, or database.pose_tolerance_s"
            )
        report("embed", res.kept, res.kept)

        t0 = time.perf_counter()
        report("write", 0, 1)
        matrix = np.stack([v for v in descs if v is not None], axis=0)
        meta = {
            **backbone.describe(),
            "source_bag": {
                "path": str(bag_path.resolve()),
                "name": bag_path.name,
                "storage": bag.storage,
                "start_ns": bag.start_ns,
                "end_ns": bag.end_ns,
            },
            "image_topic": topic,
            "pose_source": d.pose_source,
            "map_frame": map_frame,
            "base_frame": base_frame,
            "heading": "camera",  # yaw = base yaw + camera_yaw
            "camera_yaw": res.camera_yaw,
            "rate_hz": d.rate_hz,
            "pose_tolerance_s": d.pose_tolerance_s,
            "thresholds": {"min_dist": d.min_dist, "min_yaw_deg": d.min_yaw_deg},
            "counts": {
                "images_seen": res.images_seen,
                "out_of_order": res.out_of_order,
                "skipped_rate": res.skipped_rate,
                "corrupt": res.corrupt,
                "skipped_no_pose": res.skipped_no_pose,
                "with_pose": res.with_pose,
                "kept": res.kept,
            },
            "recipe": recipe,
            "config": cfg.to_dict(),
        }
        assert writer.tmp is not None
        (writer.tmp / "config.yaml").write_text(config_to_yaml(cfg))
        writer.finish(matrix, meta, m.dtype, whitening=_whitening_arrays(matrix))
        sec["write"] = time.perf_counter() - t0
        report("write", 1, 1)

    cache.clear()  # only once the database is in place: a kill before keeps it resumable
    sec["total"] = time.perf_counter() - t_total
    res.seconds = sec
    return res


def dense_poses(bag_path: str | os.PathLike[str], cfg: Config) -> NDArray[np.float64]:
    """Map-frame pose (x, y, yaw) of every image of a mapping bag that has one, before
    sparsification — the dense path of thesis Fig 3.2 (for ``vprtool db plot --bag``)."""
    d = cfg.database
    tol_ns = int(round(d.pose_tolerance_s * 1e9))
    out: list[NDArray[np.float64]] = []
    with open_bag(bag_path) as bag:
        topic = _image_topic(bag, cfg)
        map_frame, base_frame = _map_base(bag, cfg)
        lookup: _TfPoses | _TopicPoses
        if d.pose_source == "tf":
            lookup = _TfPoses(bag, map_frame, base_frame, tol_ns)
        else:
            lookup = _TopicPoses(bag, d.pose_source, map_frame, tol_ns)
        for _, t_rec, img in bag.messages(topic, decode_images=False):
            pose = lookup(int(img.t_ns) or int(t_rec))
            if pose is not None:
                out.append(np.asarray(pose, dtype=np.float64))
    return np.asarray(out, dtype=np.float64).reshape(-1, 3)
