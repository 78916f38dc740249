"""Synthesised odometry, retimed stamps and body twists (vprtool.core.odom_synth)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core.odom_synth import body_twist, retime, synthesize_odometry
from vprtool.errors import RunError


def test_synthesize_odometry_refuses_a_path_of_a_billion_substeps() -> None:
    p = np.array([[0.0, 0.0, 0.0], [1.0e7, 0.0, 0.0]])
    with pytest.raises(ValueError, match="sub-steps"):
        synthesize_odometry(p, (0.02, 0.02, 0.02, 0.02), np.random.default_rng(0))


def test_noise_free_odometry_replays_the_path_from_the_origin() -> None:
    # a square driven forward and one step driven backwards: with zero alphas the odometry
    # is the true path moved to start at (0, 0, 0)
    p = np.array([[2.0, 1.0, 0.0], [3.0, 1.0, 0.0], [3.0, 2.0, math.pi / 2], [3.0, 1.5, math.pi / 2]])
    odo = synthesize_odometry(p, (0.0, 0.0, 0.0, 0.0), np.random.default_rng(0))
    want = p - p[0]
    np.testing.assert_allclose(odo, want, atol=1e-9)


def test_drift_is_seeded_and_grows_with_the_noise() -> None:
    p = np.column_stack([np.linspace(0, 20, 41), np.zeros(41), np.zeros(41)])
    a = synthesize_odometry(p, (0.05, 0.05, 0.05, 0.05), np.random.default_rng(3))
    b = synthesize_odometry(p, (0.05, 0.05, 0.05, 0.05), np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert np.hypot(*(a[-1, :2] - [20.0, 0.0])) > 1e-3


def test_retime_repairs_backward_stamps_and_retimes_degenerate_ones() -> None:
    t_ns, repaired, nominal = retime(np.array([1.0, 1.2, 1.1, 1.4]))
    assert not nominal and repaired == 1
    assert t_ns.tolist() == [1_000_000_000, 1_200_000_000, 1_201_000_000, 1_400_000_000]
    t_ns, repaired, nominal = retime(np.array([5.0, 5.0, 5.0, 5.0, 6.0]), rate_hz=4.0)
    assert nominal and repaired == 3
    assert np.diff(t_ns).tolist() == [250_000_000] * 4
    with pytest.raises(RunError, match="--scan-rate"):
        retime(np.array([0.0, 1.0]), rate_hz=0.0)


def test_body_twist_is_in_the_body_frame() -> None:
    # facing +y and moving +y by 1 m in 2 s: forward 0.5 m/s in the body frame
    vx, vy, wz = body_twist(np.array([0.0, 0.0, math.pi / 2]), np.array([0.0, 1.0, math.pi / 2 + 0.2]), 2.0)
    assert vx == pytest.approx(0.5) and vy == pytest.approx(0.0, abs=1e-12) and wz == pytest.approx(0.1)
    assert body_twist(np.zeros(3), np.ones(3), 0.0) == (0.0, 0.0, 0.0)
