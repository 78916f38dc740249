import math

import numpy as np
import pytest

from vprtool.core.geometry import angle_diff, se2_compose
from vprtool.core.grid import OccupancyGrid
from vprtool.core.particle_filter import ParticleFilter, kld_bound, systematic_resample
from vprtool.core.raycast import raycast
from vprtool.core.sensor import LikelihoodField

ANGLES = np.linspace(-math.pi, math.pi, 180, endpoint=False)
MAX_RANGE = 10.0


def room(res: float = 0.05) -> OccupancyGrid:
    """8 m x 6 m walled room with asymmetric boxes (no pose looks like another)."""
    w, h = int(8 / res), int(6 / res)
    d = np.zeros((h, w), np.int16)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100

    def box(x0, y0, x1, y1):
        d[int(y0 / res) : int(y1 / res), int(x0 / res) : int(x1 / res)] = 100

    box(1.0, 1.0, 1.6, 1.4)
    box(5.0, 3.5, 5.4, 5.0)
    box(2.5, 4.0, 3.5, 4.3)
    box(6.5, 0.8, 7.2, 1.2)
    box(3.8, 1.8, 4.1, 2.1)
    return OccupancyGrid(d, res, (-1.0, -2.0, 0.0))


def run_spin(pf, grid, truth, rng, steps, noise=0.01, stop_when_converged=True):
    """Spin in place at 0.1 rad per scan (odometry exact), as during the thesis query."""
    odom = np.array([0.3, -0.2, 1.0])  # odom frame is not the map frame
    pose = truth.copy()
    first = None
    for k in range(steps):
        step = np.array([0.0, 0.0, 0.1])
        pose = se2_compose(pose, step)
        odom = se2_compose(odom, step)
        ranges = raycast(grid, pose, ANGLES, MAX_RANGE) + rng.normal(0.0, noise, ANGLES.size)
        pf.step(odom, ranges, ANGLES, rng)
        if first is None and pf.converged(0.85, 0.3):
            first = k
            if stop_when_converged:
                break
    return pose, first


def errors(pf, pose):
    e = pf.estimate()
    return float(np.hypot(*(e.pose[:2] - pose[:2]))), abs(float(angle_diff(e.pose[2], pose[2])))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_converges_from_a_vpr_seed_with_unknown_yaw(seed):
    g = room()
    rng = np.random.default_rng(seed)
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=60)
    truth = np.array([[2.2, 0.3, 0.4], [5.8, 2.0, -2.0], [0.6, 3.1, 2.5]][seed])
    offset = 0.5 * np.array([math.cos(seed), math.sin(seed)])
    pf = ParticleFilter(lf)
    pf.init_gaussian([(truth[0] + offset[0], truth[1] + offset[1], 0.0, 1.0)], 0.5, math.pi, 1000, rng)
    assert pf.estimate().spread > 0.4 and not pf.converged()
    pose, first = run_spin(pf, g, truth, rng, steps=63, stop_when_converged=False)
    assert first is not None and first < 30
    d, a = errors(pf, pose)
    assert d < 0.05 and a < math.radians(3)
    e = pf.estimate()
    assert e.score > 0.9 and e.spread < 0.1


def test_global_initialisation_converges_on_a_small_map():
    g = room()
    rng = np.random.default_rng(5)
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=60)
    pf = ParticleFilter(lf)
    pf.init_uniform(4000, rng)
    assert g.is_free(pf.particles[:, :2]).all()
    truth = np.array([4.6, 3.0, -0.8])
    pose, first = run_spin(pf, g, truth, rng, steps=63, stop_when_converged=False)
    assert first is not None
    d, a = errors(pf, pose)
    assert d < 0.1 and a < math.radians(5)


def test_reproducible_with_the_same_seed():
    g = room()
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=30)
    out = []
    for _ in range(2):
        rng = np.random.default_rng(42)
        pf = ParticleFilter(lf)
        pf.init_gaussian([(2.0, 0.5, 0.0, 1.0)], 0.5, math.pi, 300, rng)
        run_spin(pf, g, np.array([2.2, 0.3, 0.4]), rng, steps=8, stop_when_converged=False)
        out.append((pf.particles.copy(), pf.log_weights.copy()))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])


def test_update_gating_like_amcl():
    g = room()
    rng = np.random.default_rng(3)
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=30)
    pf = ParticleFilter(lf, update_min_d=0.2, update_min_a=0.5)
    pf.init_gaussian([(2.0, 0.5, 0.4, 1.0)], 0.1, 0.1, 200, rng)
    r = raycast(g, np.array([2.0, 0.5, 0.4]), ANGLES, MAX_RANGE)
    assert pf.update(r, ANGLES, rng)  # the first update always runs
    assert not pf.update(r, ANGLES, rng)  # no motion since
    pf.predict([0, 0, 0], [0.1, 0, 0], rng)
    assert not pf.update(r, ANGLES, rng)
    pf.predict([0.1, 0, 0], [0.25, 0, 0], rng)  # 0.25 m in total
    assert pf.update(r, ANGLES, rng)
    assert pf.update(r, ANGLES, rng, force=True)
    assert pf.updates == 3
    # step(): small odometry changes are accumulated, not applied one by one.
    pf2 = ParticleFilter(lf, update_min_d=0.2, update_min_a=0.5)
    pf2.init_gaussian([(2.0, 0.5, 0.4, 1.0)], 0.1, 0.1, 200, rng)
    assert pf2.step([0, 0, 0], r, ANGLES, rng)
    before = pf2.particles.copy()
    assert not pf2.step([0.1, 0, 0.1], r, ANGLES, rng)
    assert np.array_equal(before, pf2.particles)
    assert pf2.step([0.3, 0, 0.1], r, ANGLES, rng)
    assert pf2.updates == 2


def test_resampling_happens_when_ess_is_low_and_keeps_weights_uniform():
    g = room()
    rng = np.random.default_rng(4)
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=60)
    pf = ParticleFilter(lf, resample_ess=0.5)
    pf.init_gaussian([(2.2, 0.3, 0.4, 1.0)], 0.5, math.pi, 500, rng)
    r = raycast(g, np.array([2.2, 0.3, 0.4]), ANGLES, MAX_RANGE)
    pf.update(r, ANGLES, rng)
    st = pf.last_stats
    assert st is not None and st.resampled and st.ess < 250
    assert 0.0 <= st.entropy < 1.0 and 0.0 < st.max_weight <= 1.0
    np.testing.assert_allclose(pf.weights, 1.0 / 500)
    # A scan the particles all explain equally well: ESS stays high, no resampling.
    pf2 = ParticleFilter(lf, resample_ess=0.5)
    pf2.set_particles(np.tile([2.2, 0.3, 0.4], (100, 1)))
    pf2.update(r, ANGLES, rng)
    assert pf2.last_stats is not None and not pf2.last_stats.resampled
    assert pf2.ess() == pytest.approx(100.0)


def test_systematic_resample_is_proportional():
    rng = np.random.default_rng(6)
    w = np.array([0.5, 0.25, 0.125, 0.125, 0.0])
    idx = systematic_resample(w, 1000, rng)
    counts = np.bincount(idx, minlength=5)
    assert np.all(np.abs(counts - 1000 * w) <= 1)
    assert counts[4] == 0


def test_kld_bound_and_adaptive_count():
    # Fox's bound, with Nav2's z = pf_z as given.
    k = 10
    b = 2.0 / (9.0 * (k - 1))
    expected = math.ceil((k - 1) / (2 * 0.05) * (1 - b + math.sqrt(b) * 0.99) ** 3)
    assert kld_bound([k], 0.05, 0.99)[0] == expected
    assert kld_bound([1], 0.05, 0.99)[0] == 0
    g = room()
    rng = np.random.default_rng(7)
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=60)
    pf = ParticleFilter(lf, kld=True, min_particles=500, max_particles=2000)
    pf.init_uniform(2000, rng)
    pf.resample(rng)
    assert pf.n == 2000  # spread over the whole room: many bins, the bound exceeds max
    pf.set_particles(np.array([2.0, 0.5, 0.3]) + rng.normal(0, 0.02, (2000, 3)))
    pf.resample(rng)
    assert pf.n == 500  # a tight cloud needs only min_particles


def test_init_gaussian_follows_hypothesis_weights():
    g = room()
    rng = np.random.default_rng(8)
    pf = ParticleFilter(LikelihoodField(g, max_range=MAX_RANGE))
    pf.init_gaussian([(1.0, 0.0, 0.5, 3.0), (5.0, 2.0, -1.0, 1.0)], 0.2, 0.05, 4000, rng)
    p = pf.particles
    near_first = np.hypot(p[:, 0] - 1.0, p[:, 1]) < 1.0
    assert near_first.mean() == pytest.approx(0.75, abs=0.03)
    assert np.abs(angle_diff(p[near_first, 2], 0.5)).max() < 0.3
    assert g.is_free(p[:, :2]).all()
    e = pf.estimate()
    assert e.pose[:2] == pytest.approx([1.0, 0.0], abs=0.05)  # the heavier cluster
    assert e.spread > 1.0  # but the set as a whole is not converged
    assert not pf.converged()


def test_errors():
    pf = ParticleFilter(LikelihoodField(room(), max_range=MAX_RANGE))
    with pytest.raises(ValueError, match="initialise"):
        pf.predict([0, 0, 0], [1, 0, 0], np.random.default_rng(0))
    with pytest.raises(ValueError, match="hypothesis"):
        pf.init_gaussian([], 0.5, 0.5, 10, np.random.default_rng(0))


def test_scan_points():
    g = room()
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=30)
    pf = ParticleFilter(lf)
    truth = np.array([2.2, 0.3, 0.4])
    r = raycast(g, truth, ANGLES, MAX_RANGE)
    pts = pf.scan_points(truth, r, ANGLES)
    assert pts.shape == (int(np.isfinite(r).sum()), 2)  # every valid beam, not just 30
    assert np.all(lf.endpoint_distance(np.zeros(3), pts) < 0.06)


def test_anchor_weighs_the_next_scan_with_the_motion_since_the_anchor():
    """A seeded cloud describes the robot at t0: the first step applies the whole motion since
    then, however small, and weighs (step without an anchor would only weigh)."""
    g = room()
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=60)
    truth = np.array([2.0, 1.0, 0.0])
    a, b = ParticleFilter(lf), ParticleFilter(lf)
    for pf in (a, b):
        pf.init_gaussian([(*truth, 1.0)], 0.01, 0.01, 200, np.random.default_rng(0))
    a.anchor([0.0, 0.0, 0.0])
    odom = np.array([0.01, 0.0, 0.0])  # below update_min_d: an unanchored filter would skip it
    assert a.due(odom)
    ranges = raycast(g, se2_compose(truth, odom), ANGLES, MAX_RANGE)
    assert a.step(odom, ranges, ANGLES, np.random.default_rng(1))
    assert np.hypot(*(a.estimate().pose[:2] - (truth[:2] + [0.01, 0.0]))) < 0.02
    assert not a.due(odom + [0.01, 0.0, 0.0])  # the gate is back: 1 cm is not enough
    assert a.due(odom + [0.1, 0.0, 0.0])
    # without the anchor the first step weighs in place (no motion applied)
    assert b.step(odom, ranges, ANGLES, np.random.default_rng(1)) and b._last_odom is not None


def test_respread_keeps_the_odometry_anchor():
    g = room()
    pf = ParticleFilter(LikelihoodField(g, max_range=MAX_RANGE))
    pf.init_gaussian([(2.0, 1.0, 0.0, 1.0)], 0.1, 0.1, 100, np.random.default_rng(0))
    pf.anchor([1.0, 2.0, 0.5])
    pf.respread(0.3, np.random.default_rng(2))
    assert pf.n == 100 and np.allclose(pf._last_odom, [1.0, 2.0, 0.5])
    pf.respread(0.0, np.random.default_rng(2))  # nothing to respread: nothing changes
    assert pf.n == 100


def twin_rooms(res: float = 0.05) -> tuple[OccupancyGrid, float]:
    """Two copies of room() side by side behind a shared wall: every pose in one has a twin
    0.. ``shift`` m away in the other that sees the same scan (within the 10 m range)."""
    one = room(res).data
    d = np.hstack([one, one])
    return OccupancyGrid(d, res, (-1.0, -2.0, 0.0)), one.shape[1] * res


def test_mode_quota_keeps_twin_modes_with_their_true_weight():
    """Resampling with a quota: a light mode keeps its share of the particles, but its
    weight share (the posterior) is what it was, so the estimate still reads the truth."""
    g, _ = twin_rooms()
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=60)
    pf = ParticleFilter(lf, mode_quota=0.3)
    rng = np.random.default_rng(0)
    a = np.tile([2.0, 1.0, 0.3], (900, 1)) + rng.normal(0, 0.05, (900, 3))
    b = np.tile([10.0, 1.0, 0.3], (100, 1)) + rng.normal(0, 0.05, (100, 3))
    lw = np.log(np.r_[np.full(900, 0.95 / 900), np.full(100, 0.05 / 100)])
    pf.set_particles(np.vstack([a, b]), lw)
    pf.resample(rng)
    in_b = pf.particles[:, 0] > 6.0
    assert in_b.sum() == pytest.approx(300, abs=2)  # the quota, not 5 % of 1000
    assert pf.weights[in_b].sum() == pytest.approx(0.05, abs=1e-9)  # the posterior is unchanged
    modes = pf.modes()
    assert len(modes) == 2
    assert modes[0][0][0] == pytest.approx(2.0, abs=0.05) and modes[0][1] == pytest.approx(0.95)
    assert modes[1][0][0] == pytest.approx(10.0, abs=0.05) and modes[1][1] == pytest.approx(0.05)
    e = pf.estimate()
    assert e.pose[0] == pytest.approx(2.0, abs=0.05)
    assert e.mode_mass == pytest.approx(0.95) and e.mode_spread < 0.15 and e.spread > 1.0
    # Without the quota the same draw gives the light mode only its weight's share.
    pf0 = ParticleFilter(lf)
    pf0.set_particles(np.vstack([a, b]), lw)
    pf0.resample(rng)
    assert (pf0.particles[:, 0] > 6.0).sum() == pytest.approx(50, abs=2)
    np.testing.assert_allclose(pf0.weights, 1.0 / 1000)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_twin_modes_survive_a_long_spin_with_the_quota(seed):
    """Twin rooms see the same scans: nothing tells them apart, so both modes must live to
    the end of a 60-update spin with at least the quota of the particles. (Their weight
    shares drift far apart by chance, as in any particle filter with a sharp likelihood:
    the mass is no evidence between twins, which is why the outcome judges the modes by
    their refined scan fit.)"""
    g, shift = twin_rooms()
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=60)
    truth = np.array([2.2, 0.3, 0.4])
    twin = truth + [shift, 0.0, 0.0]
    alive = []
    for quota in (0.2,):
        pf = ParticleFilter(lf, mode_quota=quota, mode_min_mass=0.0, likelihood_scale=0.5)
        rng = np.random.default_rng(seed)
        pf.init_gaussian([(*truth, 1.0), (*twin, 1.0)], 0.3, 0.3, 1000, rng)
        run_spin(pf, g, truth, rng, 60, stop_when_converged=False)
        in_twin = pf.particles[:, 0] > truth[0] + shift / 2
        alive.append((int(in_twin.sum()), int((~in_twin).sum())))
        if quota > 0:
            assert min(alive[-1]) >= 195, alive
            modes = pf.modes(min_mass=0.0)
            xs = sorted(float(m[0][0]) for m in modes[:2])
            assert xs[0] == pytest.approx(truth[0], abs=0.3) and xs[1] == pytest.approx(twin[0], abs=0.3)


def test_mode_settings_are_checked():
    lf = LikelihoodField(room(), max_range=MAX_RANGE, beams=60)
    with pytest.raises(ValueError, match="mode_quota"):
        ParticleFilter(lf, mode_quota=1.0)
