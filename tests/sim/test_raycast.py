"""Ray casting against segments, circles and grids: exact against closed-form ranges."""

from __future__ import annotations

import numpy as np
import pytest

from vprtool.sim import raycast

# A 4 m × 3 m box room, lower-left corner at (-1, -0.5).
X0, Y0, X1, Y1 = -1.0, -0.5, 3.0, 2.5
BOX_P0 = np.array([[X0, Y0], [X1, Y0], [X1, Y1], [X0, Y1]])
BOX_P1 = np.roll(BOX_P0, -1, axis=0)


def box_range(o: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """Closed-form distance from a point inside the box to its walls along each angle."""
    c, s = np.cos(ang), np.sin(ang)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (X1 - o[0]) / c, np.where(c < 0, (X0 - o[0]) / c, np.inf))
        ty = np.where(s > 0, (Y1 - o[1]) / s, np.where(s < 0, (Y0 - o[1]) / s, np.inf))
    return np.minimum(tx, ty)


def dirs_of(ang: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


def test_segments_equal_analytic_ranges_in_a_box() -> None:
    rng = np.random.default_rng(1)
    ang = np.radians(np.arange(360.0)) - np.pi
    for _ in range(5):
        o = np.array([rng.uniform(X0 + 0.2, X1 - 0.2), rng.uniform(Y0 + 0.2, Y1 - 0.2)])
        h = raycast.cast_segments(o, dirs_of(ang), BOX_P0, BOX_P1)
        np.testing.assert_allclose(h.t, box_range(o, ang), rtol=0, atol=1e-9)
        assert np.all(h.index >= 0)
    # max_range: walls further than it are not hit.
    o = np.array([0.0, 0.0])
    h = raycast.cast_segments(o, dirs_of(ang), BOX_P0, BOX_P1, max_range=1.5)
    expect = box_range(o, ang)
    np.testing.assert_array_equal(np.isfinite(h.t), expect <= 1.5)


def test_segments_match_a_python_loop_on_random_segments() -> None:
    rng = np.random.default_rng(2)
    p0 = rng.uniform(-5, 5, size=(40, 2))
    p1 = p0 + rng.uniform(-2, 2, size=(40, 2))
    ang = rng.uniform(-np.pi, np.pi, 200)
    o = np.array([0.3, -0.2])
    h = raycast.cast_segments(o, dirs_of(ang), p0, p1, max_range=8.0)
    ref = np.array([raycast.cast_naive(o, a, p0, p1, 8.0) for a in ang])
    np.testing.assert_allclose(h.t, ref, atol=1e-9)
    # Blocking into ray chunks gives the same answer.
    old = raycast._BLOCK_ELEMS
    try:
        raycast._BLOCK_ELEMS = 100
        h2 = raycast.cast_segments(o, dirs_of(ang), p0, p1, max_range=8.0)
    finally:
        raycast._BLOCK_ELEMS = old
    np.testing.assert_array_equal(h2.t, h.t)
    np.testing.assert_array_equal(h2.index, h.index)


def test_segment_fraction_and_per_ray_origins() -> None:
    # Rays from different origins straight up at a horizontal wall y = 2 from x = 0 to 4.
    o = np.array([[0.5, 0.0], [1.0, 1.0], [3.0, 1.5]])
    d = np.tile([0.0, 1.0], (3, 1))
    h = raycast.cast_segments(o, d, np.array([[0.0, 2.0]]), np.array([[4.0, 2.0]]))
    np.testing.assert_allclose(h.t, [2.0, 1.0, 0.5])
    np.testing.assert_allclose(h.s, [0.125, 0.25, 0.75])


def test_circles_analytic() -> None:
    c = np.array([[3.0, 0.0], [0.0, -2.0]])
    r = np.array([0.5, 0.25])
    ang = np.array([0.0, -np.pi / 2, np.pi / 2, np.arctan2(0.4, 3.0)])
    h = raycast.cast_circles(np.zeros(2), dirs_of(ang), c, r)
    assert h.t[0] == pytest.approx(2.5)
    assert h.index[0] == 0 and h.angle[0] == pytest.approx(np.pi)
    assert h.t[1] == pytest.approx(1.75) and h.index[1] == 1
    assert np.isinf(h.t[2]) and h.index[2] == -1
    # Off-centre ray: distance to the entry point by the quadratic formula.
    u = dirs_of(ang[3:])[0]
    b = -(u @ c[0])
    t_ref = -b - np.sqrt(b * b - (c[0] @ c[0] - 0.25))
    assert h.t[3] == pytest.approx(t_ref)


def _box_grid(res: float) -> tuple[np.ndarray, tuple[float, float, float]]:
    """The box's walls as one-cell-thick occupied borders of a grid."""
    w = int(round((X1 - X0) / res)) + 2
    h = int(round((Y1 - Y0) / res)) + 2
    occ = np.zeros((h, w), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return occ, (X0 - res, Y0 - res, 0.0)


def test_grid_dda_matches_analytic_box_within_a_cell() -> None:
    res = 0.05
    occ, origin = _box_grid(res)
    ang = np.radians(np.arange(0.0, 360.0, 7.0))
    o = np.array([0.73, 0.41])
    g = raycast.cast_grid(occ, res, origin, o, dirs_of(ang), 20.0)
    expect = box_range(o, ang)  # the inner faces of the border cells are the box walls
    np.testing.assert_allclose(g.t, expect, atol=1e-9)
    # Hit faces: vertical walls are entered through x faces (side 0), horizontal ones side 1.
    hx = o[0] + g.t * np.cos(ang)
    on_vertical = np.isclose(hx, X0) | np.isclose(hx, X1)
    assert np.all(g.side[on_vertical] == 0)


@pytest.mark.parametrize("yaw", [0.0, 0.37])
def test_fast_grid_cast_equals_dda_exactly(yaw: float) -> None:
    rng = np.random.default_rng(3)
    occ = np.zeros((160, 200), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for _ in range(60):  # clutter: random blobs and thin walls
        r, c = rng.integers(2, 150), rng.integers(2, 190)
        occ[r : r + rng.integers(1, 8), c : c + rng.integers(1, 8)] = True
    occ[40, 20:150] = True
    origin = (1.0, -2.0, yaw)
    dist = raycast.grid_distance_cells(occ)
    free = np.argwhere(~occ)
    for _ in range(6):
        r, c = free[rng.integers(free.shape[0])]
        u, v = (c + rng.random()) * 0.05, (r + rng.random()) * 0.05
        o = np.array(
            [origin[0] + np.cos(yaw) * u - np.sin(yaw) * v, origin[1] + np.sin(yaw) * u + np.cos(yaw) * v]
        )
        ang = rng.uniform(-np.pi, np.pi, 400)
        a = raycast.cast_grid(occ, 0.05, origin, o, dirs_of(ang), 6.0)
        b = raycast.cast_grid(occ, 0.05, origin, o, dirs_of(ang), 6.0, dist_cells=dist)
        np.testing.assert_array_equal(a.row, b.row)
        np.testing.assert_array_equal(a.col, b.col)
        np.testing.assert_array_equal(a.side, b.side)
        np.testing.assert_allclose(np.nan_to_num(a.t, posinf=-1), np.nan_to_num(b.t, posinf=-1), atol=1e-9)


def test_grid_ray_from_outside_enters_and_start_inside_obstacle() -> None:
    occ, origin = _box_grid(0.1)
    # From the left of the grid, looking +x: hits the outer face of the left border column.
    g = raycast.cast_grid(occ, 0.1, origin, np.array([X0 - 2.0, 1.0]), np.array([[1.0, 0.0]]), 10.0)
    assert g.t[0] == pytest.approx(2.0 - 0.1) and g.col[0] == 0
    # Starting inside an occupied cell reads 0.
    g = raycast.cast_grid(occ, 0.1, origin, np.array([X0 - 0.05, 1.0]), np.array([[1.0, 0.0]]), 10.0)
    assert g.t[0] == 0.0
