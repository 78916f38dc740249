"""Fusing a window of scans into one point set in the reference scan's frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core.submap import build_submap, voxel_downsample


def test_scans_placed_by_odometry_land_on_the_same_wall() -> None:
    # A wall at x = 3 in the odom frame, seen from three poses along y, the laser 0.2 m ahead.
    wall_y = np.linspace(-1.0, 3.0, 81)
    odom = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.3], [0.0, 2.0, -0.2]])
    laser = np.array([0.2, 0.0, 0.0])
    ranges, angles = [], []
    for p in odom:
        c, s = math.cos(p[2]), math.sin(p[2])
        lx, ly = p[0] + c * laser[0], p[1] + s * laser[0]
        d = np.column_stack([3.0 - lx + 0 * wall_y, wall_y - ly])
        angles.append(np.arctan2(d[:, 1], d[:, 0]) - p[2])
        ranges.append(np.hypot(d[:, 0], d[:, 1]))
    sm = build_submap(ranges, angles, odom, laser, ref=1, voxel=0.0, range_max=20.0)
    assert sm.used == (0, 1, 2) and sm.ref == 1
    # back in the odom frame every point lies on x = 3
    c, s = math.cos(odom[1, 2]), math.sin(odom[1, 2])
    x = odom[1, 0] + c * sm.points[:, 0] - s * sm.points[:, 1]
    assert np.max(np.abs(x - 3.0)) < 1e-9
    assert sm.raw_points == 3 * 81
    assert math.isclose(sm.travel_m, 2.0) and math.isclose(sm.rotation_rad, 0.8)


def test_the_drift_cap_keeps_only_scans_near_the_reference() -> None:
    odom = np.column_stack([np.arange(10.0), np.zeros(10), np.zeros(10)])  # 1 m apart
    ranges = [np.array([1.0, np.inf, 0.01])] * 10
    angles = [np.array([0.0, 1.0, 2.0])] * 10
    sm = build_submap(ranges, angles, odom, ref=5, max_travel_m=2.5, voxel=0.0, range_min=0.05)
    assert sm.used == (3, 4, 5, 6, 7)
    assert sm.points.shape == (5, 2)  # inf and too-short beams dropped
    last = build_submap(ranges, angles, odom, max_travel_m=1.0, voxel=0.0, range_min=0.05)
    assert last.used == (8, 9) and last.ref == 9
    with pytest.raises(ValueError):
        build_submap(ranges, angles, odom, ref=10)


def test_voxel_downsample_and_point_cap() -> None:
    p = np.array([[0.01, 0.01], [0.03, 0.03], [0.51, 0.0]])
    v = voxel_downsample(p, 0.1)
    assert v.shape == (2, 2) and np.allclose(v[0], [0.02, 0.02])
    ang = np.linspace(-math.pi, math.pi, 400, endpoint=False)
    sm = build_submap([np.full(400, 2.0)], [ang], np.zeros((1, 3)), voxel=0.0, max_points=100)
    assert sm.points.shape == (100, 2)
    b = np.arctan2(sm.points[:, 1], sm.points[:, 0])
    assert np.max(np.diff(np.sort(b))) < 3 * (2 * math.pi / 100)  # evenly spread, not one side


def test_split_window_takes_the_first_metres_for_the_submap_and_tracks_the_rest() -> None:
    from vprtool.core.submap import split_window

    od = np.column_stack([0.125 * np.arange(81), np.zeros(81), np.zeros(81)])  # 10 m, 0.125 m steps
    ref, track = split_window(od, 5.0, 0.25, 100)
    assert ref == 40 and track == list(range(42, 81, 2))
    ref2, track2 = split_window(od, 5.0, 0.25, 4)
    assert ref2 == 40 and len(track2) == 4 and track2[0] == 42 and track2[-1] == 80
    spin = np.column_stack([np.zeros(20), np.zeros(20), np.linspace(0, 6, 20)])
    assert split_window(spin, 5.0, 0.25, 40) == (19, [])
    assert split_window(od, 5.0, 0.25, 0) == (80, [])
