"""Lidar: RPLidar-like limits, 1 % range noise, dropouts, per-beam timing (scan skew)."""

from __future__ import annotations

import numpy as np
import pytest

from vprtool.sim.lidar import LidarModel
from vprtool.sim.world import FURNITURE, PERSON, STRUCTURE, Person, Prism, Scene, SegmentStructure

X0, Y0, X1, Y1 = -2.0, -1.5, 4.0, 3.0


def box_scene(people: list[Person] | None = None, furniture: list[Prism] | None = None) -> Scene:
    p0 = np.array([[X0, Y0], [X1, Y0], [X1, Y1], [X0, Y1]])
    return Scene(
        SegmentStructure(p0, np.roll(p0, -1, axis=0), np.zeros(4), np.zeros(4)), furniture or [], people or []
    )


def test_static_ranges_are_the_box_and_kinds_are_right() -> None:
    lid = LidarModel()
    pose = np.tile([0.0, 0.0, 0.0], (lid.beams, 1))
    box = Prism.box("b", 1.0, 0.0, 0.2, 0.2, 0.0, 0.8, 0)
    low = Prism.box("low", -1.0, 0.0, 0.2, 0.2, 0.0, 0.2, 0)  # below the lidar: invisible
    sc = box_scene([Person(0.0, 1.0, 0.2)], [box, low])
    t, cos, kind = lid.static_ranges(sc, pose[None])
    ang = lid.beam_angles()
    i0 = int(np.argmin(np.abs(ang - 0.0)))
    i180 = int(np.argmin(np.abs(np.abs(ang) - np.pi)))
    assert t[0, i0] == pytest.approx(0.9) and kind[0, i0] == FURNITURE
    assert t[0, i180] == pytest.approx(2.0) and kind[0, i180] == STRUCTURE  # the low box is ignored
    t2, _, k2 = lid.add_people(sc, pose, t[0], cos[0], kind[0])
    i90 = int(np.argmin(np.abs(ang - np.pi / 2)))
    assert t2[i90] == pytest.approx(0.8) and k2[i90] == PERSON


def test_noise_dropouts_and_limits() -> None:
    lid = LidarModel()
    rng = np.random.default_rng(0)
    true = np.full(200_000, 5.0)
    r = lid.measure(true, np.ones_like(true), rng).astype(float)
    ok = np.isfinite(r)
    assert (1 - ok.mean()) == pytest.approx(0.01, abs=0.002)  # random dropouts
    assert r[ok].std() == pytest.approx(0.05, rel=0.03)  # 1 % of 5 m
    assert abs(r[ok].mean() - 5.0) < 0.001
    # Out of [0.15, 12] m and grazing returns.
    edge = lid.measure(
        np.array([0.05, 12.5, np.inf, 3.0]), np.array([1.0, 1.0, 1.0, 0.05]), np.random.default_rng(1)
    )
    assert np.all(np.isinf(edge[:3]))
    graze = lid.measure(np.full(20000, 3.0), np.full(20000, 0.05), np.random.default_rng(2))
    assert np.isinf(graze).mean() == pytest.approx(0.31, abs=0.02)
    # Same generator state, same number of draws regardless of the geometry.
    a = lid.measure(np.full(360, 2.0), np.ones(360), np.random.default_rng(3))
    b = lid.measure(np.full(360, 4.0), np.ones(360), np.random.default_rng(3))
    fin = np.isfinite(a)
    np.testing.assert_array_equal(fin, np.isfinite(b))
    np.testing.assert_allclose((b[fin] - 4.0) / 4.0, (a[fin] - 2.0) / 2.0, atol=1e-6)


def test_rpLidar_parameters() -> None:
    lid = LidarModel()
    assert lid.beams == 360 and lid.angle_increment == pytest.approx(np.radians(1.0))
    assert lid.rate_hz == 5.5 and lid.range_min == 0.15 and lid.range_max == 12.0
    assert lid.time_increment * lid.beams == pytest.approx(1 / 5.5)
