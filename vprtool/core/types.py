"""Plain message types shared by the readers, writers, simulator and pipeline.

They mirror the ROS messages we use, reduced to the planar robot case. Time is integer
nanoseconds; poses are ``(x, y, yaw)`` in metres/radians in the frame named by ``frame_id``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

#: ``progress(stage, done, total)``: the progress callback of the long-running steps (``total``
#: None when unknown); what the CLI's progress display is given.
Progress = Callable[[str, int, "int | None"], None]


@dataclass
class LaserScan:
    """``sensor_msgs/msg/LaserScan``. Ranges in metres; NaN/inf and out-of-limit values are invalid."""

    t_ns: int
    frame_id: str
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: NDArray[np.float32]
    angle_max: float | None = None
    scan_time: float = 0.0
    time_increment: float = 0.0

    def angles(self) -> NDArray[np.float64]:
        """Beam angles (radians) in the laser frame."""
        return self.angle_min + self.angle_increment * np.arange(self.ranges.size, dtype=np.float64)

    def valid(self) -> NDArray[np.bool_]:
        """Mask of beams with a finite return inside [range_min, range_max]."""
        r = self.ranges
        with np.errstate(invalid="ignore"):
            return np.isfinite(r) & (r >= self.range_min) & (r <= self.range_max)


@dataclass
class Odometry:
    """``nav_msgs/msg/Odometry``: pose of ``child_frame_id`` in ``frame_id`` plus body twist."""

    t_ns: int
    frame_id: str
    child_frame_id: str
    x: float
    y: float
    yaw: float
    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0

    @property
    def pose(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, self.yaw])


@dataclass
class Transform:
    """One ``geometry_msgs/msg/TransformStamped``: pose of ``child`` in ``parent`` (planar)."""

    t_ns: int
    parent: str
    child: str
    x: float
    y: float
    yaw: float
    z: float = 0.0
    # The child's z axis points down (a sensor mounted upside down, roll pi): its planar
    # angles are mirrored. ``yaw`` is then the heading of the child's x axis in the parent.
    flipped: bool = False

    @property
    def pose(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, self.yaw])


@dataclass
class Image:
    """``sensor_msgs/msg/Image`` or ``CompressedImage``.

    ``rgb`` is always RGB uint8 (H, W, 3) once decoded (None when not decoded yet).
    ``encoded``/``format`` keep the original compressed bytes ("jpeg" or "png"); for raw
    images ``format`` is the ROS encoding (e.g. "rgb8") and ``encoded`` is None.
    """

    t_ns: int
    frame_id: str
    rgb: NDArray[np.uint8] | None
    format: str = "rgb8"
    encoded: bytes | None = None


@dataclass
class PoseStamped:
    """``geometry_msgs/msg/PoseStamped`` / ``PoseWithCovarianceStamped`` (planar)."""

    t_ns: int
    frame_id: str
    x: float
    y: float
    yaw: float
    covariance: NDArray[np.float64] | None = field(default=None)

    @property
    def pose(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, self.yaw])
