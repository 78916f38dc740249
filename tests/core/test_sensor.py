import math

import numpy as np
import pytest

from vprtool.core.geometry import se2_compose
from vprtool.core.grid import OccupancyGrid
from vprtool.core.raycast import raycast
from vprtool.core.sensor import LikelihoodField

ANGLES = np.linspace(-math.pi, math.pi, 360, endpoint=False)


def room(res: float = 0.05) -> OccupancyGrid:
    """8 m x 6 m walled room with a few asymmetric boxes; origin off zero on purpose."""
    w, h = int(8 / res), int(6 / res)
    d = np.zeros((h, w), np.int16)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100

    def box(x0, y0, x1, y1):
        d[int(y0 / res) : int(y1 / res), int(x0 / res) : int(x1 / res)] = 100

    box(1.0, 1.0, 1.6, 1.4)
    box(5.0, 3.5, 5.4, 5.0)
    box(2.5, 4.0, 3.5, 4.3)
    box(6.5, 0.8, 7.2, 1.2)
    return OccupancyGrid(d, res, (-1.0, -2.0, 0.0))


def brute_force(grid, poses, ranges, angles, laser, z_hit, z_rand, sigma, max_range, max_dist):
    """Per-particle, per-beam loop straight from the model's definition (float64).

    Returns log-likelihoods and a mask of particles none of whose endpoints lies within
    1e-3 cells of a cell boundary (where float32 and float64 could pick different cells).
    """
    field = grid.distance_field(max_dist)
    out = np.zeros(len(poses))
    clear = np.ones(len(poses), dtype=bool)
    for i, p in enumerate(poses):
        c = grid.world_to_cell_float(p[:2])
        if not (0 <= c[0] < grid.width and 0 <= c[1] < grid.height):
            out[i] = len(ranges) * math.log(
                z_hit * math.exp(-(max_dist**2) / (2 * sigma**2)) + z_rand / max_range
            )
            continue
        lp = se2_compose(p, laser)
        total = 0.0
        for r, a in zip(ranges, angles, strict=True):
            ex = lp[0] + r * math.cos(lp[2] + a)
            ey = lp[1] + r * math.sin(lp[2] + a)
            uv = grid.world_to_cell_float([ex, ey])
            frac = uv - np.floor(uv)
            if np.any(np.minimum(frac, 1 - frac) < 1e-3):
                clear[i] = False
            col, row = int(math.floor(uv[0])), int(math.floor(uv[1]))
            if 0 <= col < grid.width and 0 <= row < grid.height:
                d = float(field[row, col])
            else:
                d = max_dist
            total += math.log(z_hit * math.exp(-d * d / (2 * sigma**2)) + z_rand / max_range)
        out[i] = total
    return out, clear


def test_log_likelihood_equals_brute_force_loop():
    g = room()
    rng = np.random.default_rng(0)
    laser = np.array([0.12, -0.05, 0.3])
    lf = LikelihoodField(
        g, z_hit=0.6, z_rand=0.4, sigma_hit=0.15, max_range=8.0, max_dist=1.5, beams=40, laser_pose=laser
    )
    poses = np.column_stack(
        [rng.uniform(-2.0, 8.0, 150), rng.uniform(-3.0, 5.0, 150), rng.uniform(-4, 4, 150)]
    )
    ranges = rng.uniform(0.1, 9.0, 360)
    ranges[::17] = np.inf
    ranges[5::23] = np.nan
    beams = lf.select_beams(ranges, ANGLES)
    assert len(beams) == 40
    ours = lf.log_likelihood(poses, beams)
    ref, clear = brute_force(
        g, poses, ranges[beams.index], ANGLES[beams.index], laser, 0.6, 0.4, 0.15, 8.0, 1.5
    )
    assert clear.mean() > 0.9
    np.testing.assert_allclose(ours[clear], ref[clear], rtol=1e-5)
    # Some poses are off the map and some in it: both branches are exercised.
    on = g.in_bounds(g.world_to_cell(poses[:, :2]))
    assert 10 < on.sum() < 150


def test_beam_selection_skips_invalid_and_spreads_evenly():
    g = room()
    lf = LikelihoodField(g, max_range=5.0, beams=10)
    r = np.full(100, 2.0)
    r[:50] = np.inf  # no return
    r[50:55] = 5.0  # at max range: no return either (AMCL)
    r[55] = 0.01  # below range_min
    b = lf.select_beams(r, np.linspace(0, 1, 100), range_min=0.05)
    assert len(b) == 10
    assert b.index[0] == 56 and b.index[-1] == 99
    assert np.all(np.diff(b.index) >= 4)
    np.testing.assert_allclose(np.hypot(b.points[:, 0], b.points[:, 1]), 2.0)
    assert len(lf.select_beams(np.full(5, np.nan), np.zeros(5))) == 0
    assert lf.log_likelihood(np.zeros((3, 3)), lf.select_beams(np.full(5, np.nan), np.zeros(5))).tolist() == [
        0,
        0,
        0,
    ]


def test_perfect_and_worst_endpoints():
    g = room()
    lf = LikelihoodField(g, max_range=10.0, beams=60)
    pose = np.array([2.0, 1.0, 0.0])
    # Endpoints exactly on the wall cells' centres vs far off the map.
    wall = g.cell_to_world(np.array([[40, 0], [60, 0], [80, 0]]))
    local = wall - pose[:2]
    ll = lf.log_likelihood(pose, local)
    assert ll[0] == pytest.approx(3 * math.log(lf.p_max), rel=1e-6)
    assert lf.score(pose, local)[0] == pytest.approx(1.0)
    off = np.array([[0.0, -9.5], [0.0, -9.9]])
    assert lf.log_likelihood(pose, off)[0] == pytest.approx(2 * math.log(lf.p_min), rel=1e-6)
    assert lf.score(pose, off)[0] == pytest.approx(math.exp(-(2.0**2) / (2 * 0.2**2)), abs=1e-9)


def test_convergence_score_separates_localised_from_kidnapped():
    g = room()
    rng = np.random.default_rng(1)
    free = g.free_cells_world()
    lf60 = LikelihoodField(g, max_range=10.0, beams=60)
    lf180 = LikelihoodField(g, max_range=10.0, beams=180)
    for _ in range(5):
        truth = np.r_[free[rng.integers(len(free))], rng.uniform(-3, 3)]
        ranges = raycast(g, truth, ANGLES, 10.0) + rng.normal(0.0, 0.01, ANGLES.size)
        b60, b180 = lf60.select_beams(ranges, ANGLES), lf180.select_beams(ranges, ANGLES)
        # Localised: a tight cloud around the truth, scored at its best particle.
        for n in (50, 2000):
            cloud = truth + rng.normal(0.0, [0.02, 0.02, 0.01], (n, 3))
            best = cloud[np.argmax(lf60.log_likelihood(cloud, b60))]
            assert lf60.score(best, b60)[0] > 0.85
        # The score does not depend on the beam count.
        assert abs(lf60.score(truth, b60)[0] - lf180.score(truth, b180)[0]) < 0.05
        # Kidnapped: the robot is far from where the cloud is.
        old = np.r_[free[rng.integers(len(free))], rng.uniform(-3, 3)]
        while np.hypot(*(old[:2] - truth[:2])) < 2.5:
            old = np.r_[free[rng.integers(len(free))], rng.uniform(-3, 3)]
        cloud = old + rng.normal(0.0, [0.05, 0.05, 0.03], (1000, 3))
        best = cloud[np.argmax(lf60.log_likelihood(cloud, b60))]
        assert lf60.score(best, b60)[0] < 0.4


def test_map_origin_rotation_is_honoured():
    g = room()
    rotated = OccupancyGrid(g.data, g.resolution, (3.0, 1.0, 0.7))
    lf = LikelihoodField(g, max_range=10.0)
    lfr = LikelihoodField(rotated, max_range=10.0)
    rng = np.random.default_rng(2)
    truth = np.array([2.0, 0.5, 1.0])
    ranges = raycast(g, truth, ANGLES, 10.0)
    # The same pose expressed through the rotated origin.
    c, s = math.cos(0.7), math.sin(0.7)
    local = truth - np.array([-1.0, -2.0, 0.0])
    moved = np.array([3.0 + c * local[0] - s * local[1], 1.0 + s * local[0] + c * local[1], truth[2] + 0.7])
    rr = raycast(rotated, moved, ANGLES, 10.0)
    np.testing.assert_allclose(rr, ranges, atol=1e-9)
    b = lf.select_beams(ranges, ANGLES)
    poses = truth + rng.normal(0, 0.1, (20, 3))
    moved_poses = np.column_stack(
        [
            3.0 + c * (poses[:, 0] + 1.0) - s * (poses[:, 1] + 2.0),
            1.0 + s * (poses[:, 0] + 1.0) + c * (poses[:, 1] + 2.0),
            poses[:, 2] + 0.7,
        ]
    )
    np.testing.assert_allclose(lfr.log_likelihood(moved_poses, b), lf.log_likelihood(poses, b), rtol=1e-4)


def test_few_pose_path_and_far_endpoints_agree_with_the_batch_path():
    g = room()
    rng = np.random.default_rng(3)
    lf = LikelihoodField(g, max_range=1.0, beams=50)  # padding of ~1 m only
    poses = np.column_stack([rng.uniform(-1.0, 7.0, 40), rng.uniform(-2.0, 4.0, 40), rng.uniform(-3, 3, 40)])
    # Hand-made endpoints up to 6 m away: beyond the padding, so the batch path clamps.
    pts = rng.uniform(-6.0, 6.0, (50, 2))
    batch = lf.log_likelihood(poses, pts)
    few = np.concatenate([lf.log_likelihood(poses[i : i + 2], pts) for i in range(0, 40, 2)])
    ref, clear = brute_force(
        g,
        poses,
        np.hypot(pts[:, 0], pts[:, 1]),
        np.arctan2(pts[:, 1], pts[:, 0]),
        np.zeros(3),
        0.5,
        0.5,
        0.2,
        1.0,
        2.0,
    )
    np.testing.assert_allclose(batch[clear], ref[clear], rtol=1e-5)
    np.testing.assert_allclose(few[clear], ref[clear], rtol=1e-5)


def test_sensor_models_on_one_map_build_its_tables_once() -> None:
    d = np.zeros((40, 60), dtype=np.int16)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    grid = OccupancyGrid(d, 0.05)
    a = LikelihoodField(grid, sigma_hit=0.2)
    b = LikelihoodField(grid, sigma_hit=0.2, laser_pose=(0.0, 0.0, 1.0))  # same padding: shared
    c = LikelihoodField(grid, sigma_hit=0.1)
    assert a._logp is b._logp and a._hit is b._hit
    assert c._logp is not a._logp and not np.array_equal(c._hit, a._hit)
    fresh = LikelihoodField(OccupancyGrid(d.copy(), 0.05), sigma_hit=0.2)  # another map: its own
    assert fresh._logp is not a._logp
    np.testing.assert_array_equal(fresh._logp, a._logp)
    assert grid.memo(("x",), lambda: [1]) is grid.memo(("x",), lambda: [2])


def test_score_mapped_leaves_out_endpoints_on_unknown_cells() -> None:
    grid = room()
    lf = LikelihoodField(grid, sigma_hit=0.2, max_range=12.0, max_dist=2.0)
    pose = np.array([3.0, 1.0, 0.4])
    r = raycast(grid, pose, ANGLES, 12.0)
    beams = lf.select_beams(r, ANGLES, count=360)
    full = lf.score(pose, beams)[0]
    # A fully mapped room: about the plain score (a few endpoints on the walls along the grid's
    # edge fall just off it: not on a mapped cell, so not counted).
    whole = lf.score_mapped(pose, beams)[0]
    assert full <= whole <= full + 0.01
    # Unmap the north wall and the floor before it: the plain score drops for the points that
    # land there, the mapped score does not count them.
    d = grid.data.copy()
    d[-8:, :] = -1
    part = OccupancyGrid(d, grid.resolution, grid.origin)
    lp = LikelihoodField(part, sigma_hit=0.2, max_range=12.0, max_dist=2.0)
    assert lp.score(pose, beams)[0] < full - 0.1
    assert lp.score_mapped(pose, beams)[0] == pytest.approx(whole, abs=0.02)
    # Several poses at once; a pose whose endpoints all fall off the map has none: NaN.
    two = lp.score_mapped(np.array([pose, [100.0, 100.0, 0.0]]), beams)
    assert two[0] == pytest.approx(lp.score_mapped(pose, beams)[0]) and math.isnan(two[1])
    assert lp.score_mapped(pose, np.zeros((0, 2))).shape == (1,)
