"""Heading coverage: where a spin finds the database views the judge compares."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core.coverage import Coverage, coverage_points, database_coverage, heading_coverage
from vprtool.core.evidence import in_sight
from vprtool.core.geometry import angle_diff
from vprtool.core.grid import OccupancyGrid

RES = 0.05


def _two_rooms() -> OccupancyGrid:
    """8 m x 4 m, outer walls, a wall at x = 4 m splitting two rooms (no door)."""
    d = np.zeros((80, 160), np.int16)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = d[:, 80] = 100
    return OccupancyGrid(d, RES, (0.0, 0.0, 0.0))


def _spin(x: float, y: float, n: int = 36) -> np.ndarray:
    return np.column_stack([np.full(n, x), np.full(n, y), np.arange(n) * 2 * math.pi / n - math.pi])


def test_one_view_covers_the_headings_within_tolerance_and_reach():
    grid = _two_rooms()
    db = np.array([[2.0, 2.0, 0.0]])  # one image looking east (+x)
    share = heading_coverage(grid, db, [[2.5, 2.0], [2.0, 3.4], [3.8, 2.0]], 1.5, math.radians(35))
    # 0, ±10, ±20, ±30 deg of the 36 headings; 1.4 m away still in reach; 1.8 m away not
    np.testing.assert_allclose(share, [7 / 36, 7 / 36, 0.0])
    np.testing.assert_allclose(
        heading_coverage(grid, db, [[2.5, 2.0]], 1.5, math.radians(35), headings=72), [13 / 72]
    )


def test_a_wall_hides_the_next_rooms_views_unless_sight_is_off():
    grid = _two_rooms()
    db = _spin(3.5, 2.0)  # a full turn in the left room, 0.5 m from the wall
    pts = [[3.0, 2.0], [4.5, 2.0]]  # 1 m apart from it: the same room, and behind the wall
    np.testing.assert_allclose(heading_coverage(grid, db, pts, 1.5, math.radians(30)), [1.0, 0.0])
    np.testing.assert_allclose(
        heading_coverage(grid, db, pts, 1.5, math.radians(30), sight=False), [1.0, 1.0]
    )


def test_it_is_the_judges_predicate_for_a_spin():
    """Per point and heading: is there a database image the judge would predict as a view
    (evidence.in_sight within the radius, heading within the tolerance)? Sight is sampled
    here and walked cell by cell there, so a ray that grazes a wall's corner may differ."""
    rng = np.random.default_rng(3)
    grid = _two_rooms()
    lattice = np.array([(x, y) for x in np.arange(0.4, 7.7, 0.6) for y in np.arange(0.4, 3.7, 0.6)])
    db = np.column_stack(
        [lattice + rng.uniform(-0.1, 0.1, lattice.shape), rng.uniform(-np.pi, np.pi, len(lattice))]
    )
    db = db[rng.random(len(db)) < 0.5]
    db = np.vstack([db, _spin(1.3, 1.1), _spin(6.1, 2.9)])
    pts = rng.uniform([0.3, 0.3], [7.7, 3.7], size=(150, 2))
    yaw_tol = math.radians(30)
    got = heading_coverage(grid, db, pts, 1.5, yaw_tol)
    vis = in_sight(grid, pts, db, 1.5)
    h = np.arange(36) * 2 * math.pi / 36
    looks = np.abs(angle_diff(db[None, :, 2], h[:, None])) <= yaw_tol  # (headings, views)
    want = np.array([(looks & v[None, :]).any(axis=1).mean() for v in vis])
    assert np.mean(np.isclose(got, want)) >= 0.98
    assert 0.1 < float(np.mean(want)) < 0.9  # neither all nor nothing: the test can tell


def test_coverage_points_stand_in_free_space_away_from_walls():
    grid = _two_rooms()
    pts = coverage_points(grid, 0.25, 0.3)
    assert pts.shape[1] == 2 and len(pts) > 300
    assert grid.is_free(pts).all()
    assert float(grid.distance_at(pts, 1.0).min()) >= 0.3
    assert not np.any(np.abs(pts[:, 0] - 4.0) < 0.3)  # none against the middle wall
    with pytest.raises(ValueError, match="step"):
        coverage_points(grid, 0.0, 0.3)


def test_database_coverage_summary_and_lookup():
    grid = _two_rooms()
    cov = database_coverage(
        grid, _spin(2.0, 2.0), radius=1.5, yaw_tol=math.radians(30), sight=True, need=0.4, step=0.25
    )
    assert isinstance(cov, Coverage)
    # the turn covers its room's points within 1.5 m, nothing of the other room
    left = cov.points[:, 0] < 4.0
    near = np.hypot(cov.points[:, 0] - 2.0, cov.points[:, 1] - 2.0) <= 1.5
    np.testing.assert_array_equal(cov.share > 0, near & left)
    assert cov.ready == pytest.approx(float(np.mean(near & left)))
    assert cov.any_view == cov.ready and cov.mean == pytest.approx(cov.ready)
    np.testing.assert_allclose(
        cov.at([[2.1, 2.0], [6.0, 2.0], [4.0, 2.0], [40.0, 2.0]]), [1.0, 0.0, 0.0, 0.0]
    )
    empty = database_coverage(grid, np.zeros((0, 3)), radius=1.5, yaw_tol=0.5, sight=True, need=0.4)
    assert empty.ready == 0.0 and empty.any_view == 0.0 and len(empty.points) == len(cov.points)


def test_a_rotated_map_origin_gives_the_same_shares():
    """The map's origin may be yawed (a map_server origin with yaw): poses and points in the
    map frame move with it, and every share stays the same."""
    grid = _two_rooms()
    yaw, ox, oy = 0.5, 3.0, -2.0
    turned = OccupancyGrid(grid.data, RES, (ox, oy, yaw))
    c, s = math.cos(yaw), math.sin(yaw)

    def move(p: np.ndarray) -> np.ndarray:
        q = np.array(p, dtype=np.float64, copy=True)
        q[:, 0], q[:, 1] = ox + c * p[:, 0] - s * p[:, 1], oy + s * p[:, 0] + c * p[:, 1]
        if q.shape[1] > 2:
            q[:, 2] = p[:, 2] + yaw
        return q

    db = np.vstack([_spin(3.5, 2.0), [[6.0, 1.0, 0.3], [1.0, 3.0, -2.0]]])
    pts = np.array([[3.0, 2.0], [4.5, 2.0], [5.5, 1.2], [1.4, 2.6], [2.2, 0.9]])
    want = heading_coverage(grid, db, pts, 1.5, math.radians(30))
    np.testing.assert_allclose(heading_coverage(turned, move(db), move(pts), 1.5, math.radians(30)), want)
    assert want[0] == 1.0 and want[1] == 0.0  # the wall still hides the left room's turn
