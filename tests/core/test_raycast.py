import math

import numpy as np
import pytest

from vprtool.core.grid import OccupancyGrid
from vprtool.core.raycast import raycast


def grid_with_walls() -> OccupancyGrid:
    d = np.zeros((60, 80), np.int16)
    d[:, 70] = 100  # a wall at column 70
    d[10:20, 30:35] = 100
    d[45:50, 5:60] = 100
    return OccupancyGrid(d, 0.1, (-2.0, 1.0, 0.0))


def marched(grid: OccupancyGrid, pose, angles, max_range, step=1e-4):
    """Reference: march in tiny steps and report the first occupied point."""
    out = []
    occ = grid.occupied_mask()
    for a in angles:
        t = np.arange(0.0, max_range, step)
        pts = np.stack([pose[0] + t * math.cos(pose[2] + a), pose[1] + t * math.sin(pose[2] + a)], axis=-1)
        cr = grid.world_to_cell(pts)
        ok = grid.in_bounds(cr)
        hit = np.zeros(t.size, dtype=bool)
        hit[ok] = occ[cr[ok, 1], cr[ok, 0]]
        # Leaving the grid ends the ray.
        gone = np.nonzero(~ok)[0]
        if gone.size:
            hit[gone[0] :] = False
        out.append(t[np.argmax(hit)] if hit.any() else np.inf)
    return np.asarray(out)


def test_straight_ray_hits_the_wall_face():
    g = grid_with_walls()
    # Wall column 70 starts at x = -2 + 7.0 = 5.0.
    r = raycast(g, [1.23, 1.55, 0.0], [0.0, math.pi], 10.0)
    assert r[0] == pytest.approx(5.0 - 1.23, abs=1e-9)
    assert np.isinf(r[1])  # leaves the grid on the left
    assert np.isinf(raycast(g, [1.23, 1.55, 0.0], [0.0], 3.0)[0])  # beyond max range
    assert raycast(g, [5.05, 1.55, 0.0], [0.3], 10.0)[0] == 0.0  # starting inside a wall


def test_matches_a_fine_marcher():
    g = grid_with_walls()
    rng = np.random.default_rng(0)
    angles = rng.uniform(-math.pi, math.pi, 60)
    for pose in ([0.5, 3.0, 0.2], [3.3, 4.4, -1.0], [-1.5, 1.2, 2.0]):
        ours = raycast(g, pose, angles, 8.0)
        ref = marched(g, pose, angles, 8.0)
        assert np.array_equal(np.isinf(ours), np.isinf(ref))
        fin = np.isfinite(ours)
        assert fin.sum() > 10
        np.testing.assert_allclose(ours[fin], ref[fin], atol=2e-4)


def test_rotated_map_origin():
    g = grid_with_walls()
    gr = OccupancyGrid(g.data, g.resolution, (1.0, 2.0, math.pi / 2))
    # The cell at (col, row) is now at origin + R(90°)(col, row)*res: the ray along +y
    # in map hits column 70 after 7.0 m from the origin's column 0 line.
    r = raycast(gr, [1.0 - 0.25, 2.03, math.pi / 2], [0.0], 10.0)
    assert r[0] == pytest.approx(7.0 - 0.03, abs=1e-9)
    # A laser outside the grid still sees what its ray meets once inside.
    assert raycast(gr, [0.75, 1.0, math.pi / 2], [0.0], 10.0)[0] == pytest.approx(8.0, abs=1e-9)
