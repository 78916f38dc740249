from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core import geometry as g


def test_wrap_angle_range_and_pi() -> None:
    a = np.array([0.0, np.pi, -np.pi, 3 * np.pi, -3 * np.pi / 2, 7.0])
    w = g.wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    assert w[1] == pytest.approx(np.pi) and w[2] == pytest.approx(np.pi)
    assert w[4] == pytest.approx(np.pi / 2)
    assert w[5] == pytest.approx(7.0 - 2 * np.pi)


def test_circular_mean_across_the_seam() -> None:
    a = np.deg2rad([179.0, -179.0, 178.0, -178.0])
    assert abs(g.angle_diff(g.circular_mean(a), np.pi)) < 1e-9
    # the arithmetic mean would say 0
    assert abs(float(np.mean(a))) < 1e-9
    assert g.circular_mean([0.1, 0.3], weights=[3, 1]) == pytest.approx(
        np.arctan2(3 * np.sin(0.1) + np.sin(0.3), 3 * np.cos(0.1) + np.cos(0.3))
    )


def test_se2_compose_inverse_between() -> None:
    rng = np.random.default_rng(1)
    a = np.array([1.0, -2.0, 0.7])
    b = np.array([0.5, 0.25, -2.0])
    c = g.se2_compose(a, b)
    # closed form
    assert c[0] == pytest.approx(1.0 + np.cos(0.7) * 0.5 - np.sin(0.7) * 0.25)
    assert c[1] == pytest.approx(-2.0 + np.sin(0.7) * 0.5 + np.cos(0.7) * 0.25)
    assert c[2] == pytest.approx(float(g.wrap_angle(-1.3)))
    assert np.allclose(g.se2_compose(a, g.se2_inverse(a)), 0, atol=1e-12)
    assert np.allclose(g.se2_between(a, c), b)
    many = rng.normal(size=(10, 3))
    assert np.allclose(g.se2_compose(many, g.se2_inverse(many)), 0, atol=1e-12)


def test_transform_points_matches_compose() -> None:
    pose = np.array([2.0, 1.0, np.pi / 2])
    pts = np.array([[1.0, 0.0], [0.0, 2.0]])
    assert np.allclose(g.transform_points(pose, pts), [[2.0, 2.0], [0.0, 1.0]])


def test_quaternion_round_trip() -> None:
    for yaw in np.linspace(-np.pi + 1e-6, np.pi, 13):
        q = g.quaternion_from_yaw(yaw)
        assert float(g.yaw_from_quaternion(*q)) == pytest.approx(float(g.wrap_angle(yaw)), abs=1e-12)
        assert np.linalg.norm(q) == pytest.approx(1.0)


def test_interpolate_pose_shortest_arc() -> None:
    p = g.interpolate_pose([0, 0, np.deg2rad(170)], [2, 4, np.deg2rad(-170)], 0.5)
    assert p[0] == pytest.approx(1) and p[1] == pytest.approx(2)
    assert abs(g.angle_diff(p[2], np.pi)) < 1e-9


def test_yaw_gap_is_the_wrapped_absolute_difference() -> None:
    assert g.yaw_gap(0.1, -0.1) == pytest.approx(0.2)
    assert g.yaw_gap(3.1, -3.1) == pytest.approx(2 * math.pi - 6.2)  # across the ±pi seam
    assert g.yaw_gap(0.0, math.pi) == pytest.approx(math.pi)
    assert g.yaw_gap(5 * math.pi, 0.0) == pytest.approx(math.pi)
    assert g.yaw_gap(1.0, 1.0 + 4 * math.pi) == pytest.approx(0.0, abs=1e-12)
