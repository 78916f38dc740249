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

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from vprtool.config import Config, config_to_yaml
from vprtool.core.sparsify import Sparsifier
from vprtool.errors import DatabaseError
from vprtool.io.bag_types import DECODER_NOISE
from vprtool.io.bags import decode_image, open_bag
from vprtool.io.database import DatabaseWriter, EmbeddingCache, cache_dir_for, image_bytes_and_ext
from vprtool.io.db_recipe import IDENTITY_KEYS, check_output, seed_cache_from
from vprtool.io.db_recipe import recipe as make_recipe
from vprtool.io.mapping_bag import TfPoses, camera_mount, image_topic, map_base, pose_lookup
from vprtool.io.mounts import MountTf
from vprtool.io.odometry import message_time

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
        tasks: dict[str, int] = {}

        def rich(stage: str, done: int, total: int | None = None) -> None:
            if stage not in tasks:
                tasks[stage] = progress.add_task(stage, total=total)
            progress.update(tasks[stage], completed=done, total=total)

        return rich
    raise TypeError("progress must be None, a callable progress(stage, done, total) or a rich Progress")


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
    recipe = make_recipe(bag_path, cfg)
    replace = check_output(out_dir, recipe, force)

    # The --out lock and staging come first, so a second build-db on the same --out is
    # refused at once rather than after its model has loaded.
    with DatabaseWriter(out_dir, overwrite=replace) as writer, open_bag(bag_path) as bag:
        topic = image_topic(bag, cfg)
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
        map_frame, base_frame = map_base(bag, cfg)
        res.base_frame = base_frame
        mtf: MountTf | None = None
        lookup = pose_lookup(bag, d.pose_source, map_frame, base_frame, tol_ns)
        if isinstance(lookup, TfPoses):
            res.pose_source = f"tf {lookup.chain}"
            mtf = MountTf(lookup.buf, {})
        else:
            res.pose_source = f"topic {d.pose_source}"
        res.camera_yaw, res.camera_mount = camera_mount(bag, cfg, topic, base_frame, mtf)
        noise_before = DECODER_NOISE.lines
        report("poses", 1, 1)
        sec["poses"] = time.perf_counter() - t0

        cache_root = cache_dir_for(out_dir)
        described = backbone.describe()
        cache = EmbeddingCache(cache_root, {k: described[k] for k in IDENTITY_KEYS})
        if replace:
            seed_cache_from(out_dir, cache)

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
        topic = image_topic(bag, cfg)
        map_frame, base_frame = map_base(bag, cfg)
        lookup = pose_lookup(bag, d.pose_source, map_frame, base_frame, tol_ns)
        for _, t_rec, img in bag.messages(topic, decode_images=False):
            pose = lookup(int(img.t_ns) or int(t_rec))
            if pose is not None:
                out.append(np.asarray(pose, dtype=np.float64))
    return np.asarray(out, dtype=np.float64).reshape(-1, 3)
