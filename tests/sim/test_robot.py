"""Robot motion and mapping-route planning."""

from __future__ import annotations

import numpy as np
import pytest

from vprtool.sim.robot import (
    MAX_V,
    MAX_W,
    Motion,
    MotionLimits,
    PlanningGrid,
    lattice_waypoints,
    mapping_motion,
    plan_tour,
    trial_motion,
)
from vprtool.sim.world import World


def test_motion_primitives_are_exact_and_within_limits() -> None:
    lim = MotionLimits()
    m = Motion(0, (1.0, 2.0, 0.0))
    m.wait(1.0)
    m.go_to(3.0, 2.0, lim)
    m.turn_to(np.pi / 2, lim)
    m.drive(1.5, lim)
    end = m.poses(m.end_ns)[0]
    np.testing.assert_allclose(end, [3.0, 3.5, np.pi / 2], atol=1e-9)
    t = np.arange(0, m.end_ns, 10_000_000)
    p, v, w = m.state(t)
    assert np.all(np.abs(v) <= lim.v + 1e-9) and np.all(np.abs(w) <= lim.w + 1e-9)
    # The closed-form speeds are the derivative of the poses.
    dist = np.hypot(*np.diff(p[:, :2], axis=0).T) / 0.01
    np.testing.assert_allclose(dist, np.abs(v[:-1] + v[1:]) / 2, atol=0.01)
    # Before the start and after the end the robot stands still.
    np.testing.assert_allclose(m.poses(-5_000_000_000)[0], [1.0, 2.0, 0.0])
    np.testing.assert_allclose(m.poses(m.end_ns + 10**10)[0], end, atol=1e-9)


def test_trial_spins_a_full_turn_plus_ten_seconds() -> None:
    m = trial_motion(10**9, (0.5, 0.5, 1.0))
    s0, s1 = m.spins[0]
    assert s0 == pytest.approx(1.0)
    t = np.arange(m.t0_ns, m.end_ns, 5_000_000)
    p, v, w = m.state(t)
    assert np.all(v == 0) and np.allclose(p[:, :2], 0.5)
    total = np.sum(w[:-1] * 0.005)
    assert total == pytest.approx(2 * np.pi + 10.0, abs=0.02)
    assert np.max(w) == pytest.approx(1.0)
    assert MotionLimits().spin_w <= MAX_W and MotionLimits().v <= MAX_V


def test_tour_covers_the_lab_and_keeps_clear_of_obstacles(lab: World) -> None:
    pg = PlanningGrid.from_grid(lab.truth_grid(), 0.1)
    wp = lattice_waypoints(pg, 2.5, 0.45, np.random.default_rng(0))
    assert len(wp) >= 10
    assert np.all(pg.clearance_at(wp) >= 0.45)
    paths = plan_tour(pg, np.array(lab.start_pose[:2]), wp, 0.3)
    assert len(paths) >= 0.8 * len(wp)
    pts = np.concatenate(paths)
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        assert pg.line_clear(a, b, 0.3 - 1e-9)
    m = mapping_motion(0, lab.start_pose, paths, MotionLimits(), spin_every=2)
    assert len(m.spins) == (len(paths) + 1) // 2
    # The route reaches every part of the lab: its bounding box spans most of the room.
    xy = m.poses(np.arange(0, m.end_ns, 10**9))[:, :2]
    assert np.ptp(xy[:, 0]) > 8.0 and np.ptp(xy[:, 1]) > 6.0
