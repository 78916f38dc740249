"""The occlusion-aware convergence score: people excused, walls not, look-alikes not lifted."""

from __future__ import annotations

import numpy as np
import pytest

from tests.core.test_sensor_trim import _room
from vprtool.core.particle_filter import ParticleFilter
from vprtool.core.raycast import raycast
from vprtool.core.sensor import LikelihoodField

ANGLES = np.linspace(-np.pi, np.pi, 360, endpoint=False)


def test_short_beams_are_excused_and_long_ones_are_not() -> None:
    grid = _room()
    lf = LikelihoodField(grid, beams=90)
    pose = np.array([4.0, 2.5, 0.3])
    ranges = raycast(grid, pose, ANGLES, 12.0)
    clean = lf.select_beams(ranges, ANGLES, 0.15, 12.0)
    # nothing short: the plain score (up to endpoints on cell edges, which ray casting makes common)
    assert lf.score_occluded(pose, clean) == pytest.approx(float(lf.score(pose, clean)[0]), abs=5e-3)
    assert lf.score_occluded(pose, clean) > 0.97
    people = ranges.copy()
    people[:40] = 0.6  # a person close by stops a ninth of the scan short
    beams = lf.select_beams(people, ANGLES, 0.15, 12.0)
    assert float(lf.score(pose, beams)[0]) < 0.9
    assert lf.score_occluded(pose, beams) > 0.97
    # beams that pass *through* the map's walls (longer than the map allows) still count against
    through = ranges.copy()
    through[:40] += 1.5
    beams = lf.select_beams(through, ANGLES, 0.15, 12.0)
    assert lf.score_occluded(pose, beams) == pytest.approx(float(lf.score(pose, beams)[0]), abs=5e-3)
    assert lf.score_occluded(pose, beams) < 0.92


def test_at_most_max_occluded_is_excused_and_wrong_poses_stay_low() -> None:
    grid = _room()
    lf = LikelihoodField(grid, beams=90)
    pose = np.array([4.0, 2.5, 0.3])
    ranges = raycast(grid, pose, ANGLES, 12.0)
    crowd = ranges.copy()
    crowd[:180] = 0.5  # half the scan hidden by a crowd
    beams = lf.select_beams(crowd, ANGLES, 0.15, 12.0)
    s = lf.score_occluded(pose, beams, max_occluded=0.25)
    # half the beams are short but only a quarter can be excused: at most (1/2) / (3/4)
    assert s <= 0.5 / 0.75 + 1e-9
    assert lf.score_occluded(pose, beams, max_occluded=0.5) > 0.95
    clean = lf.select_beams(ranges, ANGLES, 0.15, 12.0)
    rng = np.random.default_rng(2)
    free = grid.free_cells_world()
    for _ in range(10):
        wrong = np.r_[free[rng.integers(len(free))], rng.uniform(-np.pi, np.pi)]
        if np.hypot(*(wrong[:2] - pose[:2])) < 2.0:
            continue
        assert lf.score_occluded(wrong, clean) < 0.7


def test_the_filter_uses_the_configured_score_model() -> None:
    grid = _room()
    lf = LikelihoodField(grid, beams=90)
    pose = np.array([4.0, 2.5, 0.3])
    people = raycast(grid, pose, ANGLES, 12.0)
    people[:40] = 0.6
    rng = np.random.default_rng(0)
    out = {}
    for model in ("field", "occlusion"):
        pf = ParticleFilter(lf, score_model=model)
        pf.set_particles(np.repeat(pose[None, :], 10, axis=0))
        pf.update(people, ANGLES, rng, 0.15, 12.0, force=True)
        out[model] = pf.estimate().score
    assert out["field"] < 0.9 < 0.97 < out["occlusion"]
    with pytest.raises(ValueError, match="score_model"):
        ParticleFilter(lf, score_model="magic")


def test_short_means_shorter_than_the_ray_cast_range_by_the_margin() -> None:
    """The half-cell ray walk agrees with the exact ray caster's definition of 'short'."""
    grid = _room()
    lf = LikelihoodField(grid, beams=360, laser_pose=(0.1, -0.05, 0.2))
    rng = np.random.default_rng(5)
    free = grid.free_cells_world()
    agree = total = 0
    for _ in range(20):
        pose = np.r_[free[rng.integers(len(free))], rng.uniform(-np.pi, np.pi)]
        lw = np.array(
            [
                pose[0] + np.cos(pose[2]) * 0.1 + np.sin(pose[2]) * 0.05,
                pose[1] + np.sin(pose[2]) * 0.1 - np.cos(pose[2]) * 0.05,
                pose[2] + 0.2,
            ]
        )
        expected = raycast(grid, lw, ANGLES, 12.0)
        measured = np.where(np.isfinite(expected), expected, 11.0) * rng.uniform(0.2, 1.3, ANGLES.size)
        measured = np.minimum(measured, 11.9)
        beams = lf.select_beams(measured, ANGLES, 0.0, 12.0)
        ref = measured[beams.index] < expected[beams.index] - 0.5
        got = lf._free_beyond(pose, beams.points, 0.5)
        agree += int(np.sum(ref == got))
        total += ref.size
    assert agree / total > 0.99


def test_beam_skipping_leaves_out_what_the_cloud_cannot_explain() -> None:
    grid = _room()
    lf = LikelihoodField(grid, beams=90)
    pose = np.array([4.0, 2.5, 0.3])
    ranges = raycast(grid, pose, ANGLES, 12.0)
    people = ranges.copy()
    people[100:140] = 0.7  # a person stands in front of the robot
    beams = lf.select_beams(people, ANGLES, 0.15, 12.0)
    rng = np.random.default_rng(3)
    cloud = pose + rng.normal(0.0, [0.03, 0.03, 0.01], (400, 3))
    ll, skipped = lf.log_likelihood_beamskip(cloud, beams)
    hidden = (beams.index >= 100) & (beams.index < 140)
    assert skipped[hidden].all() and not skipped[~hidden].any()
    # the same as the plain model on the beams that were kept
    kept_pts = beams.points[~skipped]
    assert np.allclose(ll, lf.log_likelihood(cloud, kept_pts), rtol=1e-5, atol=1e-4)
    # more skipped than error_threshold allows: nothing is skipped (AMCL's error threshold)
    ll_all, none = lf.log_likelihood_beamskip(cloud, beams, error_threshold=0.0)
    assert not none.any()
    assert np.allclose(ll_all, lf.log_likelihood(cloud, beams), rtol=1e-5, atol=1e-4)
    # in the filter: the update reports the beams it used
    pf = ParticleFilter(lf, beam_skip=True)
    pf.set_particles(cloud)
    pf.update(people, ANGLES, rng, 0.15, 12.0, force=True)
    assert pf.last_stats is not None and pf.last_stats.n_beams == int((~skipped).sum())


def test_beam_skipping_waits_until_the_cloud_is_one_hypothesis() -> None:
    grid = _room()
    lf = LikelihoodField(grid, beams=90)
    pose = np.array([4.0, 2.5, 0.3])
    people = raycast(grid, pose, ANGLES, 12.0)
    people[100:140] = 0.7
    rng = np.random.default_rng(4)
    free = grid.free_cells_world()
    wide = np.column_stack([free[rng.integers(len(free), size=500)], rng.uniform(-np.pi, np.pi, 500)])
    for max_spread, expect_all in ((1.0, True), (0.0, False)):
        pf = ParticleFilter(
            lf, beam_skip=True, beam_skip_max_spread=max_spread, beam_skip_error_threshold=1.0
        )
        pf.set_particles(wide)
        pf.update(people, ANGLES, rng, 0.15, 12.0, force=True)
        assert pf.last_stats is not None
        used_all = pf.last_stats.n_beams == 90
        assert used_all == expect_all, (max_spread, pf.last_stats.n_beams)
