"""Occupancy mapping from known poses: log-odds updates, thresholds, crispness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from vprtool.core.mapping import (
    LogOddsMap,
    MappingParams,
    build_map,
    crispness,
    endpoint_bounds,
    logit,
    scan_endpoints,
)

# A 6 m x 4 m room; its walls run through cell centres at 0.05 m so no end point sits on a
# cell boundary.
ROOM = (0.025, 0.025, 6.025, 4.025)


def box_ranges(pose: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Exact ranges from a pose inside ROOM to its walls (brute-force reference)."""
    x, y, yaw = pose
    th = yaw + angles
    c, s = np.cos(th), np.sin(th)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (ROOM[2] - x) / c, np.where(c < 0, (ROOM[0] - x) / c, np.inf))
        ty = np.where(s > 0, (ROOM[3] - y) / s, np.where(s < 0, (ROOM[1] - y) / s, np.inf))
    return np.minimum(tx, ty)


def room_scans(n: int = 40, beams: int = 180, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    poses = np.column_stack(
        [rng.uniform(1.0, 5.0, n), rng.uniform(1.0, 3.0, n), rng.uniform(-math.pi, math.pi, n)]
    )
    angles = -math.pi / 2 + math.radians(1.0) * np.arange(beams)
    ranges = np.stack([box_ranges(p, angles) for p in poses])
    return poses, angles, ranges


def test_room_map_walls_free_and_unknown() -> None:
    poses, angles, ranges = room_scans()
    grid = build_map(poses, angles, ranges, MappingParams(resolution=0.05), margin=0.5)
    assert grid.resolution == 0.05
    # Origin snapped to the resolution, 0.5 m outside the walls.
    assert grid.origin[0] == pytest.approx(-0.5) and grid.origin[1] == pytest.approx(-0.5)
    # Interior is free, the wall lines are occupied, outside is unknown.
    assert np.all(grid.value_at([[3.0, 2.0], [1.5, 1.0], [5.0, 3.5]]) == FREE)
    walls = np.array([[0.025, 2.0], [6.025, 1.0], [3.0, 0.025], [2.0, 4.025]])
    assert np.all(grid.value_at(walls) == OCCUPIED)
    assert np.all(grid.value_at([[-0.3, 2.0], [3.0, 4.3], [6.3, -0.3]]) == UNKNOWN)
    # Walls are one cell thick: the cell just inside a wall is free.
    assert np.all(grid.value_at([[0.075, 2.0], [3.0, 3.975]]) == FREE)
    assert grid.occupied_mask().sum() == pytest.approx(2 * (121 + 81) - 4, abs=8)


def test_crispness_separates_right_and_wrong_geometry() -> None:
    poses, angles, ranges = room_scans(n=60)
    good = build_map(poses, angles, ranges)
    c_good = crispness(good, scan_endpoints(poses, angles, ranges))
    # Mirrored beam order and a 5 degree offset: what a wrong FOV assumption does.
    bad_angles = angles[::-1].copy()
    bad = build_map(poses, bad_angles, ranges)
    c_bad = crispness(bad, scan_endpoints(poses, bad_angles, ranges))
    off = angles + math.radians(5.0)
    c_off = crispness(build_map(poses, off, ranges), scan_endpoints(poses, off, ranges))
    assert c_good > 0.99
    assert c_bad < 0.5
    assert c_off < c_good - 0.1


def test_crispness_definition() -> None:
    data = np.zeros((10, 10), dtype=np.int16)
    data[5, 5] = OCCUPIED  # cell centre (0.55, 0.55) at 0.1 m cells
    g = OccupancyGrid(data, 0.1)
    pts = np.array(
        [
            [0.55, 0.55],  # on it
            [0.45, 0.65],  # diagonal neighbour: within one cell (Chebyshev)
            [0.75, 0.55],  # two cells away
            [5.0, 5.0],  # off the grid: a miss
        ]
    )
    assert crispness(g, pts) == pytest.approx(0.5)
    assert crispness(g, pts, radius_cells=0) == pytest.approx(0.25)
    assert crispness(g, pts, radius_cells=2) == pytest.approx(0.75)
    assert math.isnan(crispness(g, np.zeros((0, 2))))


def test_one_update_per_cell_per_scan_and_hit_wins() -> None:
    prm = MappingParams(resolution=0.1, l_occ=0.9, l_free=-0.3, l_min=-2.0, l_max=3.0)
    lo = LogOddsMap((-5.0, -5.0), 100, 100, prm)
    # 360 beams all leave the cell the robot stands in: it is still crossed only once.
    angles = np.radians(np.arange(360.0))
    lo.integrate((0.05, 0.05, 0.0), angles, np.full(360, 2.0))
    L = lo.log_odds.reshape(100, 100)
    assert L[50, 50] == pytest.approx(-0.3)
    # A cell on the 2 m circle is a hit (+0.9) even though neighbouring beams cross it.
    c = lo._cells(np.array([2.05]), np.array([0.05]))[0][0]
    assert lo.log_odds[c] == pytest.approx(0.9)
    for _ in range(20):
        lo.integrate((0.05, 0.05, 0.0), angles, np.full(360, 2.0))
    assert L[50, 50] == pytest.approx(-2.0)  # clamped at l_min
    assert lo.log_odds[c] == pytest.approx(3.0)  # clamped at l_max
    assert lo.scans == 21


def test_no_return_and_max_range() -> None:
    prm = MappingParams(resolution=0.1, max_range=3.0)
    lo = LogOddsMap((-5.0, -5.0), 100, 100, prm)
    lo.integrate((0.05, 0.05, 0.0), np.array([0.0, math.pi / 2]), np.array([np.inf, 4.0]))
    g = lo.to_grid()
    L = lo.log_odds.reshape(100, 100)
    # No return: nothing along +x was touched. Beyond max range: free up to 3 m, no hit at 4 m.
    assert not lo.observed.reshape(100, 100)[50, 51:].any()
    assert L[50 + 29, 50] == pytest.approx(prm.l_free)
    assert not lo.observed.reshape(100, 100)[50 + 31 :, 50].any()
    assert g.occupied_mask().sum() == 0
    prm2 = MappingParams(resolution=0.1, no_return_free=1.0)
    lo2 = LogOddsMap((-5.0, -5.0), 100, 100, prm2)
    lo2.integrate((0.05, 0.05, 0.0), np.array([0.0]), np.array([np.inf]))
    obs = lo2.observed.reshape(100, 100)[50]
    assert obs[50:60].all() and not obs[61:].any()


def test_thresholds() -> None:
    prm = MappingParams(resolution=0.1, l_free=-0.5)
    lo = LogOddsMap((0.0, 0.0), 40, 1, prm)
    # Two scans give -1.0 (p = 0.27: not yet free at free_thresh 0.196), three give -1.5 (free).
    for k in range(3):
        lo.integrate((0.05, 0.05, 0.0), np.array([0.0]), np.array([3.0]))
        free = lo.to_grid().value_at([[1.0, 0.05]])[0]
        assert (free == FREE) == (k == 2)
    assert logit(0.5) == 0.0
    assert lo.to_grid().value_at([[3.05, 0.05]])[0] == OCCUPIED
    p = lo.probabilities()
    assert p[0, 10] == pytest.approx(1.0 / (1.0 + math.exp(1.5)))
    assert p[0, 39] == 0.5  # never observed


def test_endpoints_and_bounds() -> None:
    poses = np.array([[1.0, 2.0, math.pi / 2]])
    angles = np.array([0.0, math.pi / 2])
    ranges = np.array([[2.0, np.inf]])
    ep = scan_endpoints(poses, angles, ranges)
    np.testing.assert_allclose(ep, [[1.0, 4.0]], atol=1e-12)
    assert endpoint_bounds(poses, angles, ranges) == pytest.approx((1.0, 2.0, 1.0, 4.0))
    with pytest.raises(ValueError, match="beams"):
        scan_endpoints(poses, angles[:1], ranges)
