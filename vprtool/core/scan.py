"""Laser scans as the filter and the scan matcher weigh them: deskewing with odometry.

A spinning lidar takes its beams over ``scan_time`` (0.18 s for an RPLidar at 5.5 Hz): at
1 rad/s the last beam is 10 degrees late. :func:`deskew` moves each endpoint with the
odometry between its own time (stamp + i * time_increment) and the stamp, so the scan reads
as if every beam had been taken at the stamp.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.geometry import se2_between
from vprtool.core.types import LaserScan

#: ``odom_at(t_ns) -> (n, 3)`` odometry poses (``odom`` frame) at int64 ns times; raises
#: ValueError for times it does not cover.
OdomAt = Callable[[NDArray[np.int64]], NDArray[np.float64]]


def deskew(
    scan: LaserScan, odom_at: OdomAt, laser_pose: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Ranges (m) and angles (rad, laser frame) of ``scan`` as if all beams were taken at its
    stamp. ``laser_pose``: (x, y, yaw) of the laser in the base frame. Scans without a
    positive ``time_increment``, or outside the odometry, come back as they are."""
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    angles = scan.angles()
    if not scan.time_increment or scan.time_increment <= 0 or ranges.size == 0:
        return ranges, angles
    t_beam = scan.t_ns + np.rint(np.arange(ranges.size) * scan.time_increment * 1e9).astype(np.int64)
    try:
        poses = odom_at(np.concatenate([np.array([scan.t_ns], dtype=np.int64), t_beam]))
    except ValueError:
        return ranges, angles
    rel = se2_between(poses[0], poses[1:])  # base at beam time, seen from base at the stamp
    ok = np.isfinite(ranges)
    r = np.where(ok, ranges, 0.0)
    local = np.column_stack([r * np.cos(angles), r * np.sin(angles)])
    lp = np.asarray(laser_pose, dtype=np.float64)
    c, s_ = np.cos(lp[2]), np.sin(lp[2])
    base = np.column_stack(
        [lp[0] + c * local[:, 0] - s_ * local[:, 1], lp[1] + s_ * local[:, 0] + c * local[:, 1]]
    )
    cr, sr = np.cos(rel[:, 2]), np.sin(rel[:, 2])
    moved = np.column_stack(
        [rel[:, 0] + cr * base[:, 0] - sr * base[:, 1], rel[:, 1] + sr * base[:, 0] + cr * base[:, 1]]
    )
    back = moved - lp[:2]
    lx = c * back[:, 0] + s_ * back[:, 1]
    ly = -s_ * back[:, 0] + c * back[:, 1]
    new_r = np.where(ok, np.hypot(lx, ly), ranges)
    new_a = np.where(ok, np.arctan2(ly, lx), angles)
    return np.asarray(new_r, dtype=np.float64), np.asarray(new_a, dtype=np.float64)


def scan_beams(
    scan: LaserScan, odom_at: OdomAt, laser_pose: ArrayLike, deskew_on: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A scan's ranges and angles as the filter weighs them: deskewed when ``deskew_on``."""
    if deskew_on:
        return deskew(scan, odom_at, laser_pose)
    return np.asarray(scan.ranges, dtype=np.float64), scan.angles()
