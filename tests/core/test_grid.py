from __future__ import annotations

import numpy as np
import pytest

from vprtool.core.grid import OccupancyGrid


def test_world_cell_round_trip_with_yawed_origin() -> None:
    g = OccupancyGrid(np.zeros((20, 30), dtype=np.int16), 0.1, (1.0, 2.0, np.pi / 2))
    # cell (col=3, row=5) centre: local (0.35, 0.55) rotated by 90 deg
    c = g.cell_to_world([3, 5])
    assert np.allclose(c, [1.0 - 0.55, 2.0 + 0.35])
    assert g.world_to_cell(c).tolist() == [3, 5]


def test_masks_and_fractions() -> None:
    d = np.array([[0, 100, -1, 50]], dtype=np.int16)
    g = OccupancyGrid(d, 0.05)
    f = g.fractions()
    assert f == {"free": 0.25, "occupied": 0.25, "unknown": 0.25}


def _brute_force_distance(occ: np.ndarray, res: float, cap: float) -> np.ndarray:
    h, w = occ.shape
    pts = np.argwhere(occ)
    out = np.full((h, w), cap)
    for r in range(h):
        for c in range(w):
            if len(pts):
                d = np.min(np.hypot(pts[:, 0] - r, pts[:, 1] - c)) * res
                out[r, c] = min(d, cap)
    return out


def test_likelihood_field_equals_brute_force() -> None:
    rng = np.random.default_rng(3)
    data = np.where(rng.random((17, 23)) < 0.05, 100, 0).astype(np.int16)
    g = OccupancyGrid(data, 0.05)
    field = g.distance_field(0.4)
    ref = _brute_force_distance(data >= 100, 0.05, 0.4)
    assert np.allclose(field, ref, atol=1e-6)
    assert field.max() <= np.float32(0.4) + 1e-7
    # lookup at world points equals the field at their cells; off-map gets the cap
    pts = g.cell_to_world(np.array([[4, 7], [22, 16]]))
    assert np.allclose(g.distance_at(pts, 0.4), [field[7, 4], field[16, 22]])
    assert g.distance_at(np.array([[-5.0, -5.0]]), 0.4)[0] == pytest.approx(0.4)


def test_empty_map_field_is_cap() -> None:
    g = OccupancyGrid(np.zeros((4, 4), dtype=np.int16), 0.1)
    assert np.all(g.distance_field(1.5) == np.float32(1.5))
