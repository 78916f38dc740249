"""Closed-form SE(2) calibration: exact without noise, accurate with noise, clear errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core.calibration import apply_se2, fit_se2, fit_se2_poses
from vprtool.core.geometry import angle_diff, se2_compose, se2_inverse
from vprtool.errors import GroundTruthError

TRUE = np.array([1.7, -0.8, 2.4])  # pose of the src (Vicon) frame in dst (map); yaw > pi/2


def _poses(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-4, 4, n), rng.uniform(-3, 3, n), rng.uniform(-math.pi, math.pi, n)])


def test_exact_on_noise_free_correspondences() -> None:
    rng = np.random.default_rng(1)
    src = _poses(rng, 50)
    dst = se2_compose(np.broadcast_to(TRUE, src.shape), src)
    fit = fit_se2_poses(src, dst)
    np.testing.assert_allclose(fit.pose, TRUE, atol=1e-12)
    assert fit.rms_m < 1e-12 and fit.max_m < 1e-12
    assert fit.yaw_rms_rad is not None and fit.yaw_rms_rad < 1e-12
    assert fit.n == 50
    np.testing.assert_allclose(fit.apply(src), dst, atol=1e-12)


def test_three_points_are_enough_and_exact() -> None:
    src = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    yaw = -1.1
    r = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    dst = src @ r.T + np.array([3.0, 4.0])
    fit = fit_se2(src, dst)
    np.testing.assert_allclose(fit.pose, [3.0, 4.0, yaw], atol=1e-12)


def test_recovers_known_transform_from_noisy_correspondences() -> None:
    rng = np.random.default_rng(7)
    n, sigma = 200, 0.02
    src = _poses(rng, n)
    dst = se2_compose(np.broadcast_to(TRUE, src.shape), src)
    noisy = dst + np.column_stack([rng.normal(0, sigma, (n, 2)), rng.normal(0, 0.01, n)])
    fit = fit_se2_poses(src, noisy)
    # Standard errors: ~sigma/sqrt(n) for the translation, ~sigma/(sqrt(n)*spread) for yaw.
    assert abs(fit.pose[0] - TRUE[0]) < 0.01
    assert abs(fit.pose[1] - TRUE[1]) < 0.01
    assert abs(float(angle_diff(fit.pose[2], TRUE[2]))) < 0.005
    # The residual RMS of a 2-D isotropic Gaussian is sigma*sqrt(2) (minus 3 dof).
    assert fit.rms_m == pytest.approx(sigma * math.sqrt(2), rel=0.15)
    assert fit.yaw_rms_rad == pytest.approx(0.01, rel=0.2)


def test_matches_brute_force_least_squares() -> None:
    rng = np.random.default_rng(3)
    src = rng.uniform(-2, 2, (30, 2))
    dst = apply_se2(TRUE, np.column_stack([src, np.zeros(30)]))[:, :2] + rng.normal(0, 0.1, (30, 2))
    fit = fit_se2(src, dst)

    def cost(yaw: float) -> float:
        r = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        t = dst.mean(0) - r @ src.mean(0)
        return float(np.sum((src @ r.T + t - dst) ** 2))

    yaws = np.linspace(-math.pi, math.pi, 20001)
    best = yaws[int(np.argmin([cost(y) for y in yaws]))]
    assert abs(float(angle_diff(fit.pose[2], best))) < 2 * (yaws[1] - yaws[0])
    assert cost(fit.pose[2]) <= cost(best) + 1e-9


def test_inverse_direction_gives_inverse_transform() -> None:
    rng = np.random.default_rng(4)
    src = _poses(rng, 20)
    dst = se2_compose(np.broadcast_to(TRUE, src.shape), src)
    back = fit_se2_poses(dst, src)
    np.testing.assert_allclose(back.pose, se2_inverse(TRUE), atol=1e-12)


def test_weights_and_nonfinite_pairs() -> None:
    rng = np.random.default_rng(5)
    src = _poses(rng, 10)
    dst = se2_compose(np.broadcast_to(TRUE, src.shape), src)
    dst[0, :2] += 5.0  # an outlier with zero weight must not matter
    dst[1, 0] = np.nan  # a NaN pair is dropped
    w = np.ones(10)
    w[0] = 0.0
    fit = fit_se2(src[:, :2], dst[:, :2], weights=w)
    np.testing.assert_allclose(fit.pose, TRUE, atol=1e-12)
    assert fit.n == 8


def test_fewer_than_three_usable_pairs_is_an_error() -> None:
    src = np.array([[0.0, 0.0], [1.0, 0.0], [np.nan, 1.0]])
    with pytest.raises(GroundTruthError, match="at least 3 usable pose pairs, got 2"):
        fit_se2(src, src)


def test_coincident_points_are_degenerate_unless_headings_help() -> None:
    src = np.zeros((5, 3))
    src[:, 2] = np.linspace(0, 1, 5)
    dst = se2_compose(np.broadcast_to(TRUE, src.shape), src)
    with pytest.raises(GroundTruthError, match="rotation between the frames is undetermined"):
        fit_se2_poses(src, dst)
    fit = fit_se2_poses(src, dst, heading_weight=1.0)
    np.testing.assert_allclose(fit.pose, TRUE, atol=1e-12)


def test_shape_errors() -> None:
    with pytest.raises(GroundTruthError, match="different lengths"):
        fit_se2(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(GroundTruthError, match=r"\(N, 3\)"):
        fit_se2_poses(np.zeros((3, 2)), np.zeros((3, 2)))
