"""Pose-based database sparsification (thesis 3.1.2: 15 cm / 10 degrees).

A frame is kept when its distance from the **last kept** pose is at least ``min_dist`` metres
**or** the wrapped yaw difference to it is at least ``min_yaw`` radians; the first frame is
always kept. (The thesis code compared quaternion ``w`` components instead of angles; this is the
intended rule.) Poses are ``(x, y, yaw)`` in the ``map`` frame, in time order.

A tiny slack (:data:`EPS`) makes thresholds robust to rounding: frames exactly 10 degrees apart
(as ``np.deg2rad(10) * k`` after wrapping) are kept, not dropped by one ulp.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

EPS = 1e-9  # metres / radians


def _check(min_dist: float, min_yaw: float) -> None:
    if not (min_dist >= 0.0 and min_yaw >= 0.0):
        raise ValueError(f"min_dist and min_yaw must be >= 0, got {min_dist} m and {min_yaw} rad")


class Sparsifier:
    """Online sparsifier: feed poses in time order, get keep/drop decisions one by one."""

    def __init__(self, min_dist: float, min_yaw: float) -> None:
        """``min_dist`` in metres, ``min_yaw`` in radians (both >= 0)."""
        _check(min_dist, min_yaw)
        self.min_dist = float(min_dist)
        self.min_yaw = float(min_yaw)
        self.last: tuple[float, float, float] | None = None
        self.kept = 0

    def would_keep(self, x: float, y: float, yaw: float) -> bool:
        """Whether pose ``(x, y, yaw)`` would be kept, without recording it."""
        if self.last is None:
            return True
        lx, ly, lyaw = self.last
        d = math.hypot(x - lx, y - ly)
        dyaw = abs(math.remainder(yaw - lyaw, 2.0 * math.pi))
        return d >= self.min_dist - EPS or dyaw >= self.min_yaw - EPS

    def accept(self, x: float, y: float, yaw: float) -> None:
        """Record ``(x, y, yaw)`` as the last kept pose."""
        self.last = (float(x), float(y), float(yaw))
        self.kept += 1

    def offer(self, x: float, y: float, yaw: float) -> bool:
        """Decide on the next pose and record it when kept. Returns True when kept."""
        keep = self.would_keep(x, y, yaw)
        if keep:
            self.accept(x, y, yaw)
        return keep


def sparsify_poses(poses: ArrayLike, min_dist: float, min_yaw: float) -> NDArray[np.intp]:
    """Indices (ascending) of the poses ``(n, 3)`` kept by the 15 cm / 10 deg rule.

    ``min_dist`` in metres, ``min_yaw`` in radians. An empty input gives an empty array.
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.size == 0:
        return np.zeros(0, dtype=np.intp)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"poses must have shape (n, 3), got {p.shape}")
    s = Sparsifier(min_dist, min_yaw)
    keep = [i for i, (x, y, yaw) in enumerate(p.tolist()) if s.offer(x, y, yaw)]
    return np.asarray(keep, dtype=np.intp)
