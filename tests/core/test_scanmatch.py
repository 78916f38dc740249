"""Region search + refinement: the scan check that turns a VPR cluster into a pose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.core.test_sensor import ANGLES, room
from vprtool.core.geometry import angle_diff
from vprtool.core.raycast import raycast
from vprtool.core.scanmatch import refine, region_search
from vprtool.core.sensor import LikelihoodField


def _bowl(centre: np.ndarray):
    """A smooth score with one maximum (value 1) at ``centre``."""

    def score(p: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(p)
        d2 = np.sum((p[:, :2] - centre[:2]) ** 2, axis=1)
        dy = np.asarray(angle_diff(p[:, 2], centre[2]))
        return np.exp(-d2 / 0.5 - dy**2 / 0.2)

    return score


def test_region_search_finds_the_maximum_and_refine_polishes_it() -> None:
    centre = np.array([1.23, -0.71, 2.9])
    cands, scores = region_search(_bowl(centre), (0.0, -2.0), (2.0, 0.0), 0.1, math.radians(5.0), keep=3)
    assert cands.shape == (3, 3) and np.all(np.diff(scores) <= 0)
    assert np.hypot(*(cands[0, :2] - centre[:2])) <= 0.075
    assert abs(angle_diff(cands[0, 2], centre[2])) <= math.radians(2.5) + 1e-9
    # the kept candidates respect the separation
    for i in range(3):
        for j in range(i):
            assert np.hypot(*(cands[i, :2] - cands[j, :2])) >= 0.3 - 1e-9
    pose, best = refine(_bowl(centre), cands[0], step=0.05, yaw_step=math.radians(2.0), min_step=0.001)
    assert np.hypot(*(pose[:2] - centre[:2])) < 0.005
    assert abs(angle_diff(pose[2], centre[2])) < math.radians(0.3)
    assert best == pytest.approx(1.0, abs=1e-4)


def test_region_search_keeps_only_free_positions_and_handles_none() -> None:
    centre = np.array([1.0, 1.0, 0.0])

    def left_half(xy: np.ndarray) -> np.ndarray:
        return xy[:, 0] < 0.5

    cands, _ = region_search(_bowl(centre), (0.0, 0.0), (2.0, 2.0), 0.1, 0.2, free=left_half, keep=4)
    assert np.all(cands[:, 0] < 0.5)
    none, s = region_search(_bowl(centre), (0.0, 0.0), (2.0, 2.0), 0.1, 0.2, free=lambda xy: xy[:, 0] > 9)
    assert none.shape == (0, 3) and s.shape == (0,)
    with pytest.raises(ValueError):
        region_search(_bowl(centre), (0, 0), (1, 1), 0.0, 0.1)


def test_a_scan_in_a_real_room_is_located_from_a_metre_off() -> None:
    g = room()
    lf = LikelihoodField(g, max_range=10.0, beams=60)
    rng = np.random.default_rng(4)
    for truth in ([2.2, 0.3, 0.4], [3.0, -0.6, -2.0], [0.5, 2.5, 1.7]):
        t = np.asarray(truth)
        ranges = raycast(g, t, ANGLES, 10.0) + rng.normal(0.0, 0.01, ANGLES.size)
        coarse = lf.select_beams(ranges, ANGLES, count=30)
        fine = lf.select_beams(ranges, ANGLES)
        guess = t[:2] + np.array([0.9, -0.7])  # a VPR cluster a metre off

        def s_coarse(p: np.ndarray, b=coarse) -> np.ndarray:
            return lf.score(p, b)

        def s_fine(p: np.ndarray, b=fine) -> np.ndarray:
            return lf.score(p, b)

        cands, _ = region_search(s_coarse, guess - 1.5, guess + 1.5, 0.1, math.radians(4.0), free=g.is_free)
        refined = [refine(s_fine, c) for c in cands]
        pose, sc = max(refined, key=lambda r: r[1])
        assert np.hypot(*(pose[:2] - t[:2])) < 0.04, (truth, pose)
        assert abs(angle_diff(pose[2], t[2])) < math.radians(1.0)
        assert sc > 0.9
