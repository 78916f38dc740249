"""A local submap from a window of scans: the scans placed by odometry and fused into one set.

One 180-degree scan sees half a room, and one scan of a moving robot sees one scan's worth of
corridor; a spin (or a stretch of driving) sees all around. The scans of the window, already
deskewed (every beam as if taken at its scan's stamp), are placed by the odometry of their
stamps relative to a *reference* scan and fused into one point set in that scan's
``base_link``. Global matching then finds where the reference scan was taken.

Odometry drifts, so a window is only as good as its odometry: scans are added outward from the
reference, in time order on either side, while the odometry path from the reference stays
within ``max_travel_m`` (metres driven) and ``max_rotation_rad`` (radians turned); the result
lists the scans used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.geometry import se2_between, transform_points, wrap_angle

__all__ = ["Submap", "build_submap", "split_window", "voxel_downsample"]


@dataclass(frozen=True)
class Submap:
    """Fused points ``(n, 2)`` in the reference scan's ``base_link`` (metres).

    ``used``: indices (into the window's scans) of the scans fused, ascending. ``ref``: the
    reference scan's index. ``travel_m``/``rotation_rad``: the odometry path covered by the
    used scans (both sides of the reference together). ``raw_points``: endpoints before
    downsampling.
    """

    points: NDArray[np.float64]
    used: tuple[int, ...]
    ref: int
    travel_m: float
    rotation_rad: float
    raw_points: int


def voxel_downsample(points: ArrayLike, voxel: float) -> NDArray[np.float64]:
    """One point per ``voxel`` x ``voxel`` m square: the mean of the points in it, ordered by
    voxel (deterministic). ``voxel <= 0`` returns the points unchanged."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if voxel <= 0 or p.shape[0] == 0:
        return p.copy()
    key = np.floor(p / voxel).astype(np.int64)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n = uniq.shape[0]
    cnt = np.bincount(inv, minlength=n).astype(np.float64)
    sx = np.bincount(inv, weights=p[:, 0], minlength=n)
    sy = np.bincount(inv, weights=p[:, 1], minlength=n)
    return np.column_stack([sx / cnt, sy / cnt])


def _step_cost(poses: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Distance (m) and absolute rotation (rad) between consecutive odometry poses."""
    d = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))
    a = np.abs(wrap_angle(np.diff(poses[:, 2])))
    return d, np.asarray(a, dtype=np.float64)


def build_submap(
    ranges: Sequence[ArrayLike],
    angles: Sequence[ArrayLike],
    odom: ArrayLike,
    laser_pose: ArrayLike = (0.0, 0.0, 0.0),
    *,
    ref: int | None = None,
    range_min: float = 0.0,
    range_max: float = 12.0,
    max_travel_m: float = 5.0,
    max_rotation_rad: float = 4.0 * math.pi,
    voxel: float = 0.05,
    max_points: int | None = None,
) -> Submap:
    """Fuse scans into one point set in the reference scan's ``base_link``.

    ``ranges[i]``/``angles[i]``: scan i's (deskewed) ranges (m) and beam angles (rad) in the
    laser frame; beams finite and in ``[range_min, range_max)`` are used. ``odom`` (n, 3):
    the ``base_link`` pose in ``odom`` at each scan's stamp. ``laser_pose``: the laser in
    ``base_link``. ``ref``: the reference scan (default the last). Scans are taken outward
    from ``ref`` while the odometry path from it stays within ``max_travel_m`` and
    ``max_rotation_rad`` (on each side separately). ``voxel``: downsampling cell (m).
    ``max_points``: when more points remain, an evenly spaced subset (by bearing from the
    reference) of that many is kept.
    """
    od = np.asarray(odom, dtype=np.float64).reshape(-1, 3)
    n = od.shape[0]
    if len(ranges) != n or len(angles) != n:
        raise ValueError("ranges, angles and odom must have one entry per scan")
    if n == 0:
        raise ValueError("a submap needs at least one scan")
    r0 = n - 1 if ref is None else int(ref)
    if not 0 <= r0 < n:
        raise ValueError(f"reference scan {r0} is not in the window of {n} scans")
    if not np.all(np.isfinite(od)):
        raise ValueError("odometry poses must be finite")
    dist, rot = _step_cost(od)
    used = [r0]
    travel = rotation = 0.0
    # Before the reference, walking back; after it, walking forward.
    for direction in (-1, 1):
        t = a = 0.0
        i = r0
        while 0 <= i + direction < n:
            j = i + direction
            k = min(i, j)
            if t + dist[k] > max_travel_m or a + rot[k] > max_rotation_rad:
                break
            t += float(dist[k])
            a += float(rot[k])
            used.append(j)
            i = j
        travel += t
        rotation += a
    used.sort()
    lp = np.asarray(laser_pose, dtype=np.float64).reshape(3)
    rel = se2_between(od[r0], od[np.asarray(used)])  # each scan's base in the reference base
    chunks = []
    for q, i in zip(rel, used, strict=True):
        r = np.asarray(ranges[i], dtype=np.float64).ravel()
        th = np.asarray(angles[i], dtype=np.float64).ravel()
        if r.shape != th.shape:
            raise ValueError(f"scan {i}: ranges and angles differ in length")
        ok = np.isfinite(r) & (r >= range_min) & (r < range_max)
        r, th = r[ok], th[ok]
        lx = lp[0] + r * np.cos(th + lp[2])
        ly = lp[1] + r * np.sin(th + lp[2])
        chunks.append(transform_points(q, np.column_stack([lx, ly])))
    raw = np.vstack(chunks) if chunks else np.zeros((0, 2))
    pts = voxel_downsample(raw, voxel)
    if max_points is not None and pts.shape[0] > max_points > 0:
        order = np.argsort(np.arctan2(pts[:, 1], pts[:, 0]), kind="stable")
        pick = np.round(np.linspace(0, order.size - 1, max_points)).astype(np.int64)
        pts = pts[order[pick]]
    return Submap(pts, tuple(used), r0, travel, rotation, int(raw.shape[0]))


def split_window(
    odom: ArrayLike, max_travel_m: float, min_step_m: float, max_track: int
) -> tuple[int, list[int]]:
    """Split a window's scans (odometry poses (n, 3)) into a submap and a track.

    The submap is made of the scans up to the first one ``max_travel_m`` (m) along the
    odometry path (the reference, returned); the rest of the window, one scan per
    ``min_step_m`` of path, at most ``max_track`` evenly spread, is the track (indices, in
    order). When the robot drove less (an in-place spin), or ``max_track`` is 0, the
    reference is the last scan and the track is empty.
    """
    od = np.asarray(odom, dtype=np.float64).reshape(-1, 3)
    if od.shape[0] == 0:
        raise ValueError("a window needs at least one scan")
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(od[:, 0]), np.diff(od[:, 1])))])
    full = np.nonzero(cum >= max_travel_m)[0]
    if max_track <= 0 or full.size == 0 or full[0] >= od.shape[0] - 1:
        return od.shape[0] - 1, []
    ref = int(full[0])
    picks: list[int] = []
    last = float(cum[ref])
    for i in range(ref + 1, od.shape[0]):
        if cum[i] - last >= min_step_m:
            picks.append(i)
            last = float(cum[i])
    if len(picks) > max_track:
        keep = np.round(np.linspace(0, len(picks) - 1, max_track)).astype(np.int64)
        picks = [picks[int(k)] for k in keep]
    return ref, picks
