"""Timestamped planar trajectories (ground truth, estimates) and their interpolation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.geometry import angle_diff, wrap_angle


class TrajectoryRangeError(ValueError):
    """A time lies outside the trajectory by more than the allowed tolerance."""


class StampedPoses:
    """Poses ``(x, y, yaw)`` (metres, radians) at sorted times ``t_ns`` (int64 ns): what a
    ground-truth trajectory and an odometry track share (length, time span, interpolation).
    Subclasses (dataclasses) hold the two arrays."""

    t_ns: NDArray[np.int64]
    poses: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.t_ns.size)

    @property
    def start_ns(self) -> int:
        return int(self.t_ns[0])

    @property
    def end_ns(self) -> int:
        return int(self.t_ns[-1])

    def _interp(self, t: NDArray[np.int64]) -> NDArray[np.float64]:
        """Poses at ``t`` (clamped to the span): linear in x, y, shortest arc in yaw."""
        if self.t_ns.size == 1:
            return np.repeat(self.poses, t.size, axis=0)
        tc = np.clip(t, self.t_ns[0], self.t_ns[-1])
        i = np.clip(np.searchsorted(self.t_ns, tc, side="right") - 1, 0, self.t_ns.size - 2)
        t0, t1 = self.t_ns[i], self.t_ns[i + 1]
        # integer differences first: epoch nanoseconds exceed float64's exact integer range
        f = (tc - t0).astype(np.float64) / (t1 - t0).astype(np.float64)
        p0, p1 = self.poses[i], self.poses[i + 1]
        xy = p0[:, :2] + f[:, None] * (p1[:, :2] - p0[:, :2])
        yaw = wrap_angle(p0[:, 2] + f * angle_diff(p1[:, 2], p0[:, 2]))
        return np.column_stack([xy, yaw])


@dataclass
class Trajectory(StampedPoses):
    """Poses ``(x, y, yaw)`` (metres, radians) at strictly increasing times ``t_ns`` (int64 ns)."""

    t_ns: NDArray[np.int64]
    poses: NDArray[np.float64]
    frame_id: str = "map"

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64).ravel()
        self.poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, 3)
        if self.t_ns.size != self.poses.shape[0]:
            raise ValueError("t_ns and poses must have the same length")
        if self.t_ns.size > 1 and np.any(np.diff(self.t_ns) <= 0):
            raise ValueError("trajectory times must be strictly increasing")

    def interpolate(self, t_ns: ArrayLike, tolerance_ns: int = 0) -> NDArray[np.float64]:
        """Poses at the given times: linear in x, y, shortest arc in yaw.

        Times up to ``tolerance_ns`` outside the covered range are clamped to the end pose;
        anything further raises TrajectoryRangeError (never extrapolate).
        """
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        if len(self) == 0:
            raise TrajectoryRangeError("empty trajectory")
        lo, hi = self.start_ns - tolerance_ns, self.end_ns + tolerance_ns
        bad = (t < lo) | (t > hi)
        if np.any(bad):
            tb = int(t[bad][0])
            raise TrajectoryRangeError(
                f"time {tb * 1e-9:.3f} s is outside the trajectory "
                f"[{self.start_ns * 1e-9:.3f}, {self.end_ns * 1e-9:.3f}] s"
            )
        return self._interp(t)
