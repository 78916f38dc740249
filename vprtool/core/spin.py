"""Find the in-place spin of a kidnapped robot in its odometry.

The thesis robot turns 360 degrees on the spot at about 1 rad/s to take its query images.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass
class Spin:
    """An interval of in-place rotation. Times in ns (bag clock), ``turn_ns`` = end of the first full turn."""

    start_ns: int
    end_ns: int
    turn_ns: int | None  # when the robot had turned 2*pi since start_ns (None if it never did)
    total_rotation: float  # radians turned within [start_ns, end_ns]


def unwrap_yaw(yaw: ArrayLike) -> NDArray[np.float64]:
    """Continuous yaw (radians) from wrapped samples."""
    return np.asarray(np.unwrap(np.asarray(yaw, dtype=np.float64)), dtype=np.float64)


def find_spins(
    t_ns: ArrayLike,
    x: ArrayLike,
    y: ArrayLike,
    yaw: ArrayLike,
    min_rate: float = 0.3,
    max_speed: float = 0.1,
    min_rotation: float = np.pi,
    smooth_s: float = 1.0,
) -> list[Spin]:
    """Intervals where the robot turns at ≥ ``min_rate`` rad/s while moving ≤ ``max_speed`` m/s.

    Rates are measured over ``smooth_s`` windows so odometry jitter does not split a spin.
    Only intervals that turn at least ``min_rotation`` radians are returned, in time order.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size < 3:
        return []
    xs = np.asarray(x, dtype=np.float64)
    ys = np.asarray(y, dtype=np.float64)
    th = unwrap_yaw(yaw)
    ts = (t - t[0]).astype(np.float64) * 1e-9
    half = smooth_s / 2.0
    lo = np.searchsorted(ts, ts - half, side="left")
    hi = np.clip(np.searchsorted(ts, ts + half, side="right") - 1, 0, t.size - 1)
    dt = np.maximum(ts[hi] - ts[lo], 1e-9)
    rate = (th[hi] - th[lo]) / dt
    speed = np.hypot(xs[hi] - xs[lo], ys[hi] - ys[lo]) / dt
    spinning = (np.abs(rate) >= min_rate) & (speed <= max_speed) & (hi > lo)
    spins: list[Spin] = []
    i = 0
    n = t.size
    while i < n:
        if not spinning[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and spinning[j + 1]:
            j += 1
        total = float(abs(th[j] - th[i]))
        if total >= min_rotation:
            turned = np.abs(th[i : j + 1] - th[i])
            k = int(np.searchsorted(turned, 2.0 * np.pi)) if np.all(np.diff(turned) >= -1e-9) else -1
            if k < 0:
                idx = np.nonzero(turned >= 2.0 * np.pi)[0]
                k = int(idx[0]) if idx.size else turned.size
            turn_ns = int(t[i + k]) if k < turned.size else None
            spins.append(Spin(int(t[i]), int(t[j]), turn_ns, total))
        i = j + 1
    return spins
