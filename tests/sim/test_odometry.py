"""Odometry noise model: sample statistics match the configured alphas; integration is exact."""

from __future__ import annotations

import numpy as np
import pytest

from vprtool.core.geometry import se2_between
from vprtool.sim.odometry import (
    SlamError,
    decompose,
    integrate,
    map_to_odom,
    noise_std,
    sample_increments,
    simulate_odometry,
)

ALPHAS = [0.05, 0.02, 0.03, 0.01]


def test_decompose_and_integrate_round_trip() -> None:
    rng = np.random.default_rng(0)
    steps = np.column_stack(
        [rng.uniform(-0.05, 0.05, 200), rng.uniform(-0.05, 0.05, 200), rng.uniform(-0.2, 0.2, 200)]
    )
    poses = [np.array([1.0, -2.0, 0.3])]
    for s in steps:
        c, sn = np.cos(poses[-1][2]), np.sin(poses[-1][2])
        poses.append(poses[-1] + [c * s[0] - sn * s[1], sn * s[0] + c * s[1], s[2]])
    p = np.array(poses)
    p[:, 2] = np.angle(np.exp(1j * p[:, 2]))
    back = integrate(p[0], *decompose(p))
    np.testing.assert_allclose(back[:, :2], p[:, :2], atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (back[:, 2] - p[:, 2]))), 0.0, atol=1e-9)


def test_increment_noise_matches_alphas() -> None:
    rng = np.random.default_rng(1)
    n = 40000
    # Mixed motion: forward 2 cm with a small turn per step.
    rot1 = np.full(n, 0.02)
    trans = np.full(n, 0.02)
    rot2 = np.full(n, 0.03)
    h1, ht, h2 = sample_increments(rot1, trans, rot2, ALPHAS, rng)
    a1, a2, a3, a4 = ALPHAS
    var_r1 = a1 * 0.02**2 + a2 * 0.02**2
    var_t = a3 * 0.02**2 + a4 * (0.02**2 + 0.03**2)
    var_r2 = a1 * 0.03**2 + a2 * 0.02**2
    for err, var in ((rot1 - h1, var_r1), (trans - ht, var_t), (rot2 - h2, var_r2)):
        assert abs(err.mean()) < 4 * np.sqrt(var / n)
        assert err.var() == pytest.approx(var, rel=0.05)
    # Pure rotation: only alpha1 (rotation) and alpha4 (translation from rotation) act.
    s_r1, s_t, s_r2 = noise_std(np.zeros(3), np.zeros(3), np.full(3, 0.05), ALPHAS)
    np.testing.assert_allclose(s_r1, 0.0)
    np.testing.assert_allclose(s_t, np.sqrt(a4) * 0.05)
    np.testing.assert_allclose(s_r2, np.sqrt(a1) * 0.05)


def test_drift_over_a_run_matches_the_model() -> None:
    """Many 2 m straight runs at 20 Hz: final heading and along-track errors have the model's variance."""
    rng = np.random.default_rng(2)
    k = 101  # 100 steps of 2 cm
    t = np.arange(k, dtype=np.int64) * 50_000_000
    truth = np.column_stack([np.linspace(0, 2.0, k), np.zeros(k), np.zeros(k)])
    finals = np.array([simulate_odometry(t, truth, ALPHAS, rng).poses[-1] for _ in range(1500)])
    a1, a2, a3, a4 = ALPHAS
    step = 0.02
    # Heading: rot1 + rot2 per step, each with variance a2·trans² (rotations are zero).
    var_yaw = 100 * 2 * a2 * step**2
    assert finals[:, 2].var() == pytest.approx(var_yaw, rel=0.12)
    var_x = 100 * a3 * step**2
    assert finals[:, 0].var() == pytest.approx(var_x, rel=0.12)
    assert finals[:, 0].mean() == pytest.approx(2.0, abs=4 * np.sqrt(var_x / 1500))


def test_zero_alphas_is_exact_and_start_pose_is_honoured() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(50, dtype=np.int64) * 50_000_000
    s = np.linspace(0, 1, 50)
    truth = np.column_stack([np.cos(3 * s), np.sin(3 * s), 3 * s + np.pi / 2])
    truth[:, 2] = np.angle(np.exp(1j * truth[:, 2]))
    odo = simulate_odometry(t, truth, [0, 0, 0, 0], rng, start=(5.0, -1.0, 2.0))
    # Odometry starts anywhere; relative motion equals the truth.
    rel_odo = se2_between(odo.poses[0], odo.poses)
    rel_true = se2_between(truth[0], truth)
    np.testing.assert_allclose(rel_odo, rel_true, atol=1e-9)
    np.testing.assert_allclose(odo.poses[0], [5.0, -1.0, 2.0])
    # Velocities: arc of radius 1 traversed at 3 rad per 49 steps of 50 ms.
    w = 3.0 / 49 / 0.05
    np.testing.assert_allclose(odo.wz[1:], w, rtol=1e-6)


def test_slam_error_is_small_and_smooth_and_map_to_odom_composes() -> None:
    rng = np.random.default_rng(4)
    t = 1_000 + np.arange(0, 100_000_000_000, 50_000_000, dtype=np.int64)
    e = SlamError.draw(int(t[0]), 100.0, rng)
    err = e.at(t)
    assert np.abs(err[:, :2]).max() < 0.1 and np.abs(err[:, 2]).max() < 0.03
    assert np.abs(np.diff(err[:, 0])).max() < 0.002  # smooth at 20 Hz
    truth = np.column_stack([np.linspace(0, 5, t.size), np.zeros(t.size), np.zeros(t.size)])
    slam = e.apply(t, truth)
    odom = truth + [1.0, 2.0, 0.0]
    m2o = map_to_odom(slam, odom)
    from vprtool.core.geometry import se2_compose

    np.testing.assert_allclose(se2_compose(m2o, odom), slam, atol=1e-9)
