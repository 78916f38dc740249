"""A planar TF buffer: chain frames (``map``→``odom``→``base_link``) and interpolate in time.

It mirrors what ``tf2`` does for a 2-D robot, without ROS: transforms are added one by one
(from ``/tf`` and ``/tf_static``), kept per edge as sorted numpy arrays, and looked up as the
pose ``(x, y, yaw)`` of a ``source`` frame in a ``target`` frame at a time in nanoseconds.

Semantics (chosen to match tf2 where it matters):

- An edge is the pair of frames of one ``Transform`` (``parent`` → ``child``). Adding a
  transform for the reversed pair stores its inverse on the existing edge, so a frame pair
  has one history whichever way it was published.
- Whether an edge is static is fixed by its first transform (as tf2 fixes a frame's cache
  type). A static edge keeps only its latest value and holds at every time; a dynamic edge
  keeps every stamp (the last one wins for duplicate stamps).
- Frame names lose a leading ``/`` (ROS 1 style ``/base_link`` is ``base_link``), as in tf2.
- A lookup follows the shortest path in the undirected frame graph; each edge may be walked
  either way. Dynamic edges are interpolated linearly in x, y and along the shortest arc in
  yaw (as :func:`vprtool.core.geometry.interpolate_pose`). A time outside an edge's stamps by
  more than ``tolerance_ns`` is an error; inside the tolerance the nearest end is used
  (exact end stamps always work).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.geometry import angle_diff, se2_compose, se2_inverse, wrap_angle
from vprtool.core.types import Transform
from vprtool.errors import TfError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def _frame(name: str) -> str:
    return name.lstrip("/")


def _wrap(a: float) -> float:
    """Scalar twin of ``wrap_angle``: radians to (-pi, pi]."""
    r = math.remainder(a, 2.0 * math.pi)
    return math.pi if r <= -math.pi else r


Pose = tuple[float, float, float]


def _compose(a: Pose, b: Pose) -> Pose:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], _wrap(a[2] + b[2]))


def _inverse(a: Pose) -> Pose:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], _wrap(-a[2]))


@dataclass
class _Edge:
    """History of one frame pair. Poses are of ``child`` in ``parent``."""

    parent: str
    child: str
    static: bool
    # Pending samples, appended cheaply and merged into the arrays on the next lookup.
    pending_t: list[int] = field(default_factory=list)
    pending_p: list[tuple[float, float, float]] = field(default_factory=list)
    t: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    p: FloatArray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.float64))

    def add(self, t_ns: int, pose: tuple[float, float, float]) -> None:
        if self.static:
            self.pending_t = [t_ns]
            self.pending_p = [pose]
            self.t = np.zeros(0, dtype=np.int64)
            self.p = np.zeros((0, 3), dtype=np.float64)
        else:
            self.pending_t.append(t_ns)
            self.pending_p.append(pose)

    def consolidate(self) -> None:
        """Merge pending samples into sorted arrays, last write wins on equal stamps."""
        if not self.pending_t:
            return
        t = np.concatenate([self.t, np.asarray(self.pending_t, dtype=np.int64)])
        p = np.concatenate([self.p, np.asarray(self.pending_p, dtype=np.float64).reshape(-1, 3)])
        self.pending_t = []
        self.pending_p = []
        # Stable sort keeps insertion order among equal stamps; keep the last of each run.
        order = np.argsort(t, kind="stable")
        t, p = t[order], p[order]
        keep = np.ones(t.size, dtype=bool)
        keep[:-1] = t[1:] != t[:-1]
        self.t = np.ascontiguousarray(t[keep])
        self.p = np.ascontiguousarray(p[keep])

    def _out_of_range(self, t_ns: int, bad: int, n: int, tolerance_ns: int) -> TfError:
        lo, hi = int(self.t[0]), int(self.t[-1])
        return TfError(
            f"cannot look up {self.parent}→{self.child} at t={t_ns} ns "
            f"({t_ns * 1e-9:.3f} s): this transform is known only from {lo} ns "
            f"({lo * 1e-9:.3f} s) to {hi} ns ({hi * 1e-9:.3f} s), tolerance "
            f"{tolerance_ns * 1e-6:g} ms ({bad} of {n} requested times are outside); ask for "
            "times inside the bag's TF coverage or raise the TF tolerance"
        )

    def pose_at(self, t_ns: int, tolerance_ns: int) -> Pose:
        """Pose of ``child`` in ``parent`` at one stamp: the fast path for single lookups."""
        self.consolidate()
        if self.static:
            p = self.p[-1]
            return (float(p[0]), float(p[1]), float(p[2]))
        ts = self.t
        lo, hi = int(ts[0]), int(ts[-1])
        if t_ns < lo - tolerance_ns or t_ns > hi + tolerance_ns:
            raise self._out_of_range(t_ns, 1, 1, tolerance_ns)
        tc = min(max(t_ns, lo), hi)
        if ts.size == 1:
            f = 0.0
            a = b = self.p[0]
        else:
            i = min(max(int(np.searchsorted(ts, tc, side="right")), 1), ts.size - 1)
            t0, t1 = int(ts[i - 1]), int(ts[i])
            f = (tc - t0) / (t1 - t0)
            a, b = self.p[i - 1], self.p[i]
        ax, ay, ayaw = float(a[0]), float(a[1]), float(a[2])
        bx, by, byaw = float(b[0]), float(b[1]), float(b[2])
        return (ax + f * (bx - ax), ay + f * (by - ay), _wrap(ayaw + f * _wrap(byaw - ayaw)))

    def poses_at(self, t_ns: IntArray, tolerance_ns: int) -> FloatArray:
        """Poses (N, 3) of ``child`` in ``parent`` at stamps ``t_ns`` (N,), interpolated."""
        self.consolidate()
        n = t_ns.size
        if self.static:
            return np.broadcast_to(self.p[-1], (n, 3)).copy()
        ts = self.t
        lo, hi = int(ts[0]), int(ts[-1])
        bad = (t_ns < lo - tolerance_ns) | (t_ns > hi + tolerance_ns)
        if np.any(bad):
            first = int(t_ns[np.argmax(bad)])
            raise self._out_of_range(first, int(np.count_nonzero(bad)), n, tolerance_ns)
        tc = np.clip(t_ns, lo, hi)
        if ts.size == 1:
            return np.broadcast_to(self.p[0], (n, 3)).copy()
        # Index of the right neighbour, so that ts[i-1] <= t <= ts[i].
        i = np.clip(np.searchsorted(ts, tc, side="right"), 1, ts.size - 1)
        t0, t1 = ts[i - 1], ts[i]
        p0, p1 = self.p[i - 1], self.p[i]
        # Integer differences first: epoch nanoseconds exceed float64's exact integer range.
        f = ((tc - t0).astype(np.float64) / (t1 - t0).astype(np.float64))[:, None]
        xy = p0[:, :2] + f * (p1[:, :2] - p0[:, :2])
        yaw = wrap_angle(p0[:, 2] + f[:, 0] * angle_diff(p1[:, 2], p0[:, 2]))
        return np.column_stack([xy, yaw])


class TfBuffer:
    """Planar transform buffer filled from ``tf2_msgs/msg/TFMessage`` streams.

    ``tolerance_ns`` (nanoseconds, >= 0) is how far outside a dynamic edge's first/last stamp
    a lookup may be and still succeed (using the nearest end value).
    """

    def __init__(self, tolerance_ns: int = 0) -> None:
        if tolerance_ns < 0:
            raise TfError(f"tolerance_ns must be >= 0, got {tolerance_ns}")
        self.tolerance_ns = int(tolerance_ns)
        self._edges: dict[tuple[str, str], _Edge] = {}
        self._adj: dict[str, set[str]] = {}
        self._paths: dict[tuple[str, str], list[str]] = {}

    # ------------------------------------------------------------------ filling

    def add(self, tf: Transform, static: bool = False) -> None:
        """Add one transform: pose of ``tf.child`` in ``tf.parent`` at ``tf.t_ns``.

        ``static`` marks a ``/tf_static`` transform (valid at every time).
        """
        parent, child = _frame(tf.parent), _frame(tf.child)
        if not parent or not child:
            raise TfError(
                f"transform with an empty frame name (parent={tf.parent!r}, child={tf.child!r}); "
                "fix the TF publisher"
            )
        if parent == child:
            raise TfError(f"transform from frame {parent!r} to itself; fix the TF publisher")
        pose = (float(tf.x), float(tf.y), _wrap(float(tf.yaw)))
        key = (parent, child)
        edge = self._edges.get(key)
        if edge is None:
            rev = self._edges.get((child, parent))
            if rev is not None:
                rev.add(int(tf.t_ns), _inverse(pose))
                return
            edge = _Edge(parent, child, static)
            self._edges[key] = edge
            self._adj.setdefault(parent, set()).add(child)
            self._adj.setdefault(child, set()).add(parent)
            self._paths.clear()
        edge.add(int(tf.t_ns), pose)

    # ----------------------------------------------------------------- queries

    @property
    def frames(self) -> list[str]:
        """Names of all frames seen so far, sorted."""
        return sorted(self._adj)

    def edges(self) -> list[tuple[str, str, bool, int]]:
        """``(parent, child, static, n_samples)`` for every edge, sorted by frame names."""
        out: list[tuple[str, str, bool, int]] = []
        for (parent, child), e in sorted(self._edges.items()):
            e.consolidate()
            out.append((parent, child, e.static, int(e.t.size if not e.static else 1)))
        return out

    def time_range(self, parent: str, child: str) -> tuple[int, int] | None:
        """First and last stamp (ns) of a dynamic edge; None for a static edge.

        Raises TfError when the two frames are not directly connected.
        """
        parent, child = _frame(parent), _frame(child)
        e = self._edges.get((parent, child)) or self._edges.get((child, parent))
        if e is None:
            raise TfError(f"no transform between {parent!r} and {child!r} was added")
        if e.static:
            return None
        e.consolidate()
        return int(e.t[0]), int(e.t[-1])

    def _path(self, target: str, source: str) -> list[str]:
        target, source = _frame(target), _frame(source)
        key = (target, source)
        cached = self._paths.get(key)
        if cached is not None:
            return cached
        known = ", ".join(self.frames) or "none"
        for name in (target, source):
            if name not in self._adj:
                raise TfError(
                    f"unknown TF frame {name!r} (known frames: {known}); check the frame name "
                    "or that the bag publishes /tf and /tf_static for it"
                )
        prev: dict[str, str] = {target: target}
        queue = deque([target])
        while queue:
            cur = queue.popleft()
            if cur == source:
                break
            for nxt in sorted(self._adj[cur]):
                if nxt not in prev:
                    prev[nxt] = cur
                    queue.append(nxt)
        if source not in prev:
            raise TfError(
                f"no TF path from {target!r} to {source!r}: they are in unconnected trees "
                f"(known frames: {known}); the bag lacks a transform linking them"
            )
        path = [source]
        while path[-1] != target:
            path.append(prev[path[-1]])
        path.reverse()
        self._paths[key] = path
        return path

    def _hops(self, target: str, source: str) -> Iterator[tuple[_Edge, bool]]:
        """The stored edges along the path from ``target`` to ``source``, each with whether it
        is walked backwards (stored the other way round, so its pose is to be inverted)."""
        path = self._path(target, source)
        for a, b in zip(path[:-1], path[1:], strict=True):
            fwd = self._edges.get((a, b))
            yield (fwd, False) if fwd is not None else (self._edges[(b, a)], True)

    def lookup_many(self, target: str, source: str, t_ns: ArrayLike) -> FloatArray:
        """Poses (N, 3) ``[x, y, yaw]`` of frame ``source`` in frame ``target`` at ``t_ns`` (N,).

        Metres and radians, yaw wrapped to (-pi, pi]; ``t_ns`` integer nanoseconds.
        Raises TfError for unknown frames, no path, or a time outside the coverage of any
        dynamic edge on the path (beyond ``tolerance_ns``).
        """
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        out = np.zeros((t.size, 3), dtype=np.float64)
        if _frame(target) == _frame(source):
            return out
        for edge, backwards in self._hops(target, source):
            step = edge.poses_at(t, self.tolerance_ns)
            out = se2_compose(out, se2_inverse(step) if backwards else step)
        return out

    def lookup(self, target: str, source: str, t_ns: int) -> FloatArray:
        """Pose ``[x, y, yaw]`` of frame ``source`` in frame ``target`` at ``t_ns`` nanoseconds.

        E.g. ``lookup("map", "base_link", t)`` is the robot pose in the map. Metres, radians.
        Raises TfError (unknown frame, no path, time outside the buffer).
        """
        t = int(t_ns)
        out: Pose = (0.0, 0.0, 0.0)
        if _frame(target) != _frame(source):
            for edge, backwards in self._hops(target, source):
                step = edge.pose_at(t, self.tolerance_ns)
                out = _compose(out, _inverse(step) if backwards else step)
        return np.array(out, dtype=np.float64)

    def can_transform(self, target: str, source: str, t_ns: int) -> bool:
        """Whether :meth:`lookup` would succeed for these frames and time."""
        try:
            self.lookup(target, source, t_ns)
        except TfError:
            return False
        return True
