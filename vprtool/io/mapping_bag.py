"""Reading a mapping bag for ``build-db``: its image topic, map and base frames, the camera's
mount, and the pose source — ``base`` in ``map`` at any image stamp from the bag's TF chain
(e.g. map→odom→base, interpolated) or from a pose topic (PoseStamped,
PoseWithCovarianceStamped, Odometry). A stamp in a gap of the pose stream (farther than the
tolerance from every sample) has no pose: it is never extrapolated.

Poses are (x, y, yaw) in ``map``, metres and radians; times are bag time in nanoseconds.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from vprtool.config import Config
from vprtool.core.geometry import interpolate_pose
from vprtool.core.types import Transform
from vprtool.errors import BagError, DatabaseError, TfError
from vprtool.io.bags import ODOM_TYPES, POSE_TYPES, TF_TYPES, BagReader
from vprtool.io.mounts import MountTf, camera_yaw, mount_tf_from_bag
from vprtool.io.roles import auto_base_frame, resolve_topics

__all__ = [
    "OLD_BASE_DEFAULT",
    "TfPoses",
    "TopicPoses",
    "camera_mount",
    "image_topic",
    "map_base",
    "nearest_gap_ns",
    "pose_lookup",
]

#: ``database.base_frame``'s default; an unchanged value means "not given" (auto-detect).
OLD_BASE_DEFAULT = "base_link"

PoseArray = NDArray[np.float64]


def nearest_gap_ns(stamps: NDArray[np.int64], t_ns: int) -> int:
    """Time (ns) from ``t_ns`` to the nearest of the sorted ``stamps``."""
    i = int(np.searchsorted(stamps, t_ns))
    best = math.inf
    if i < stamps.size:
        best = min(best, int(stamps[i]) - t_ns)
    if i > 0:
        best = min(best, t_ns - int(stamps[i - 1]))
    return int(best) if best != math.inf else 2**62


class TfPoses:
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
        stamps: dict[frozenset[str], list[int]] = {}

        def keep(tf: Transform) -> None:
            stamps.setdefault(frozenset((tf.parent.lstrip("/"), tf.child.lstrip("/"))), []).append(
                int(tf.t_ns)
            )

        self.buf = bag.read_tf(tol_ns, topics, on_add=keep)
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
            if nearest_gap_ns(st, t_ns) > self.tol:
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


class TopicPoses:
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
        if nearest_gap_ns(ts, t_ns) > self.tol:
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


def pose_lookup(
    bag: BagReader, pose_source: str, map_frame: str, base_frame: str, tol_ns: int
) -> TfPoses | TopicPoses:
    """The pose source ``database.pose_source`` names: ``tf`` (the TF chain ``map_frame`` →
    ``base_frame``) or a pose topic; ``tol_ns``: the largest gap (ns) to a pose sample."""
    if pose_source == "tf":
        return TfPoses(bag, map_frame, base_frame, tol_ns)
    return TopicPoses(bag, pose_source, map_frame, tol_ns)


def image_topic(bag: BagReader, cfg: Config) -> str:
    """``topics.image`` (``--image-topic``), else the old ``database.image_topic``, else auto."""
    given = cfg.topics.image or cfg.database.image_topic
    chosen = resolve_topics(bag, dataclasses.replace(cfg.topics, image=given), need=("image",)).image
    assert chosen is not None
    return chosen


def map_base(bag: BagReader, cfg: Config) -> tuple[str, str]:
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


def camera_mount(bag: BagReader, cfg: Config, topic: str, base: str, tf: MountTf | None) -> tuple[float, str]:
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
