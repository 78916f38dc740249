"""Branch-and-bound global matching: exact against brute force, finds a unique room, and
reports both places of a symmetric one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core import globalmatch as gm
from vprtool.core.geometry import angle_diff
from vprtool.core.grid import OccupancyGrid
from vprtool.core.outcome import Candidate, decide
from vprtool.core.raycast import raycast
from vprtool.core.sensor import LikelihoodField

RES = 0.05


def room(w_m: float, h_m: float, features: bool) -> OccupancyGrid:
    """A walled room (1 m margin of unknown around it); ``features``: a box and a pillar that
    break its symmetry."""
    W, H = int(round((w_m + 2) / RES)), int(round((h_m + 2) / RES))
    d = np.full((H, W), -1, dtype=np.int16)
    m = int(round(1 / RES))
    d[m : H - m, m : W - m] = 0
    d[m, m : W - m] = d[H - m - 1, m : W - m] = 100
    d[m : H - m, m] = d[m : H - m, W - m - 1] = 100
    if features:
        d[m : m + 30, m : m + 20] = 100  # a 1.0 x 1.5 m cupboard in one corner
        d[m + 70 : m + 76, m + 100 : m + 106] = 100  # a pillar
    return OccupancyGrid(d, RES)


def scan_points(grid: OccupancyGrid, pose: np.ndarray, n: int = 360) -> np.ndarray:
    ang = np.linspace(-math.pi, math.pi, n, endpoint=False)
    r = raycast(grid, pose, ang, 10.0)
    ok = np.isfinite(r)
    return np.column_stack([r[ok] * np.cos(ang[ok]), r[ok] * np.sin(ang[ok])])


def test_bound_kernels_agree_bit_for_bit() -> None:
    rng = np.random.default_rng(1)
    table = rng.random(5000)
    off = rng.integers(0, 100, size=(7, 40))
    base = rng.integers(0, 4000, size=300)
    yi = rng.integers(0, 7, size=300)
    out = np.empty(300)
    gm._bounds_py(table, base, yi, off, out)
    assert np.array_equal(out, gm._bounds(table, base, yi, off))
    ref = np.array([table[base[i] + off[yi[i]]].sum() for i in range(300)])
    assert np.allclose(out, ref, rtol=1e-12)


@pytest.mark.parametrize("depth", [0, 2, 4])
def test_branch_and_bound_is_exact_against_brute_force(depth: int) -> None:
    grid = room(6.0, 4.0, features=True)
    pts = scan_points(grid, np.array([3.1, 2.4, 0.4]), 120)
    pyr = gm.build_pyramid(grid, 0.1, reach=10.0, depth=depth)
    yaw_step = math.radians(6.0)
    bf = gm.brute_force(pyr, pts, yaw_step)
    res = gm.match(pyr, pts, yaw_step, keep=3, window=0.3, exhaustive=True)
    assert math.isclose(res.lattice_scores[0], float(bf.max()), rel_tol=0, abs_tol=1e-12)
    j, v, u = np.unravel_index(int(np.argmax(bf)), bf.shape)
    yaws = gm.yaw_grid(yaw_step)
    want = np.array([(u + 0.5) * 0.1, (v + 0.5) * 0.1, yaws[j]])
    assert np.allclose(res.lattice_poses[0], want)
    # every pose within the window is a leaf: the leaf count equals brute force's
    assert res.stats["leaves"] == int(np.count_nonzero(bf >= bf.max() - 0.3 - 1e-12))


@pytest.mark.parametrize("keep", [1, 3, 12])
def test_stopping_once_the_picks_settle_gives_the_exhaustive_picks(keep: int) -> None:
    # A settling search stops lowering its threshold once the best `keep` distinct poses are
    # known; it must pick exactly what collecting every pose within the window picks, with
    # fewer leaves when it stops early (keep 1, 3) and the same picks when the window runs
    # out of distinct places first (keep 12).
    grid = room(9.0, 6.0, features=True)
    lf = _field(grid)
    rng = np.random.default_rng(keep)
    stopped_early = 0
    for _ in range(4):
        true = np.array([rng.uniform(1.5, 8.0), rng.uniform(1.5, 5.5), rng.uniform(-math.pi, math.pi)])
        if not grid.is_free(true[None, :2])[0]:
            continue
        pts = scan_points(grid, true, 90)
        pyr = gm.build_pyramid(grid, 0.1, reach=10.0, depth=4)
        kw = dict(
            keep=keep, window=0.5, refine_score=lambda p, pts=pts: lf.score(p, pts), refine_free=grid.is_free
        )
        full = gm.match(pyr, pts, math.radians(3.0), exhaustive=True, **kw)
        fast = gm.match(pyr, pts, math.radians(3.0), **kw)
        assert np.array_equal(full.lattice_poses, fast.lattice_poses)
        assert np.array_equal(full.lattice_scores, fast.lattice_scores)
        assert np.array_equal(full.poses, fast.poses) and np.array_equal(full.scores, fast.scores)
        assert fast.stats["leaves"] <= full.stats["leaves"]
        stopped_early += fast.stats["leaves"] < full.stats["leaves"]
    if keep < 12:
        assert stopped_early > 0


def test_pick_breaks_exact_ties_by_lattice_index_not_by_search_order() -> None:
    grid = room(4.0, 3.0, features=False)
    pyr = gm.build_pyramid(grid, 0.1, reach=2.0, depth=2)
    yaws = gm.yaw_grid(math.radians(90.0))
    yi = np.array([2, 0, 1], dtype=np.int64)
    u = np.array([5, 30, 5], dtype=np.int64)
    v = np.array([5, 20, 5], dtype=np.int64)
    sc = np.array([0.5, 0.5, 0.5])
    sep = (3, 1.0, math.radians(30.0))
    first = gm.pick_leaves(pyr, yaws, gm.Leaves(yi, u, v, sc), sep)
    o = np.array([2, 0, 1])
    second = gm.pick_leaves(pyr, yaws, gm.Leaves(yi[o], u[o], v[o], sc[o]), sep)
    # the same leaves in another order give the same picks (by yaw index: 0, 1, 2)
    assert [int(yi[i]) for i in first] == [int(yi[o][i]) for i in second] == [0, 1, 2]


def test_pyramid_levels_bound_their_blocks() -> None:
    grid = room(4.0, 3.0, features=True)
    pyr = gm.build_pyramid(grid, 0.1, reach=2.0, depth=3)
    t0 = pyr.tables[0].reshape(-1, pyr.stride)
    t3 = pyr.tables[3].reshape(-1, pyr.stride)
    for v, u in [(pyr.pad + 3, pyr.pad + 5), (pyr.pad + 20, pyr.pad + 11), (0, 0)]:
        assert t3[v, u] == pytest.approx(t0[v : v + 8, u : u + 8].max())


def _field(grid: OccupancyGrid) -> LikelihoodField:
    return LikelihoodField(grid, sigma_hit=0.2, max_range=10.0, max_dist=2.0)


def _candidates(res: gm.MatchResult) -> list[Candidate]:
    return [
        Candidate(float(p[0]), float(p[1]), float(p[2]), float(s), None, float(s), "scan")
        for p, s in zip(res.poses, res.scores, strict=True)
    ]


def test_a_unique_room_is_found_within_a_tenth_of_a_metre_and_two_degrees() -> None:
    grid = room(8.0, 6.0, features=True)
    true = np.array([3.37, 4.21, 2.5])
    pts = scan_points(grid, true)
    pyr = gm.build_pyramid(grid, 0.1, reach=10.0, depth=4)
    lf = _field(grid)
    res = gm.match(
        pyr, pts, math.radians(2.0), keep=5, refine_score=lambda p: lf.score(p, pts), refine_free=grid.is_free
    )
    best = res.poses[0]
    assert math.hypot(*(best[:2] - true[:2])) <= 0.1
    assert abs(float(angle_diff(best[2], true[2]))) <= math.radians(2.0)
    out = decide(_candidates(res), min_fit=0.5, margin=0.05)
    assert out.status == "converged", out.reason


def test_a_symmetric_room_gives_two_equal_places_and_is_ambiguous() -> None:
    grid = room(8.0, 5.0, features=False)
    true = np.array([2.6, 2.2, 0.3])
    pts = scan_points(grid, true)
    pyr = gm.build_pyramid(grid, 0.1, reach=10.0, depth=4)
    lf = _field(grid)
    res = gm.match(
        pyr, pts, math.radians(2.0), keep=5, refine_score=lambda p: lf.score(p, pts), refine_free=grid.is_free
    )
    # the true pose and its image under the room's half turn about its centre (5, 3.5)
    mirror = np.array([10.0 - true[0], 7.0 - true[1], float(angle_diff(true[2] + math.pi, 0.0))])
    near = [min(math.hypot(*(p[:2] - q[:2])) for p in res.poses[:2]) for q in (true, mirror)]
    assert max(near) <= 0.1
    assert abs(res.scores[0] - res.scores[1]) < 0.01
    out = decide(_candidates(res), min_fit=0.5, margin=0.05)
    assert out.status == "ambiguous" and len(out.candidates) >= 2


def test_bad_inputs_raise() -> None:
    grid = room(4.0, 3.0, features=False)
    pyr = gm.build_pyramid(grid, 0.1, reach=2.0, depth=2)
    with pytest.raises(ValueError, match="reach"):
        gm.match(pyr, np.array([[5.0, 0.0]]))
    with pytest.raises(ValueError):
        gm.match(pyr, np.zeros((0, 2)))
    with pytest.raises(ValueError):
        gm.yaw_grid(0.0)
    with pytest.raises(ValueError):
        gm.build_pyramid(OccupancyGrid(grid.data, RES, (0.0, 0.0, 0.1)))


def test_tracking_keeps_the_true_candidate_and_drops_the_look_alike() -> None:
    grid = room(8.0, 6.0, features=True)
    lf = LikelihoodField(grid, sigma_hit=0.2, max_range=10.0, max_dist=2.0, beams=60)
    ang = np.linspace(-math.pi / 2, math.pi / 2, 181)
    true = [np.array([2.0 + 0.3 * j, 3.5, 0.0]) for j in range(8)]
    scorers = []
    for p in true[1:]:
        r = raycast(grid, p, ang, 10.0)
        b = lf.select_beams(r, ang, 0.05, 10.0)
        scorers.append(lambda q, b=b: lf.score(q, b))
    motions = np.array([[0.3, 0.0, 0.0]] * 7) + np.array([0.02, -0.01, 0.01])  # drifting odometry
    start = np.array([true[0], [6.0, 2.0, math.pi]])
    poses, scores = gm.track_candidates(start, motions, scorers)
    assert scores[0] > 0.9 and scores[0] - scores[1] > 0.2
    assert math.hypot(*(poses[0, :2] - true[-1][:2])) < 0.05  # re-fitting undoes the drift
