"""The built-in worlds and worlds from map_server maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vprtool.core.grid import OccupancyGrid
from vprtool.errors import SimError
from vprtool.io.maps import save_map
from vprtool.sim.world import GridStructure, Prism, World
from vprtool.sim.worlds import WILLOW_YAML, make_world, office_world


def test_lab_is_a_12_by_9_room_with_furniture(lab: World) -> None:
    g = lab.truth_grid()
    free = g.free_cells_world()
    assert np.ptp(free[:, 0]) == pytest.approx(12.0, abs=0.25)
    assert np.ptp(free[:, 1]) == pytest.approx(9.0, abs=0.25)
    assert g.is_free(np.array(lab.start_pose[:2]))
    assert len(lab.furniture) >= 10 and sum(p.movable for p in lab.furniture) >= 4
    # Textures repeat: some texture is used by two or more wall panels.
    _, counts = np.unique(lab.structure.tex, return_counts=True)
    assert counts.max() >= 3


def test_same_seed_same_world_other_seed_other_textures() -> None:
    a = make_world("lab", np.random.default_rng(1))
    b = make_world("lab", np.random.default_rng(1))
    c = make_world("lab", np.random.default_rng(2))
    np.testing.assert_array_equal(a.atlas.levels, b.atlas.levels)
    assert not np.array_equal(a.atlas.levels, c.atlas.levels)


def test_office_has_a_long_corridor_with_repeated_stretches() -> None:
    w = office_world(np.random.default_rng(3))
    g = w.truth_grid()
    assert g.size_m[0] > 40.0 and g.size_m[1] > 15.0
    # Corridor row: free along almost the whole building.
    xs = np.arange(0.3, 39.7, 0.1)
    assert np.all(g.is_free(np.column_stack([xs, np.full(xs.size, 7.5)])))
    # The corridor walls reuse few textures.
    mid = 0.5 * (w.structure.p0 + w.structure.p1)
    corr = (np.abs(mid[:, 1] - 6.56) < 0.01) | (np.abs(mid[:, 1] - 8.44) < 0.01)
    assert corr.sum() > 20
    kinds, counts = np.unique(w.structure.tex[corr], return_counts=True)
    assert kinds.size <= 9 and counts.max() >= 5


def test_map_world_from_a_map_server_map(tmp_path: Path) -> None:
    data = np.zeros((120, 160), dtype=np.int16)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[60, 20:100] = 100  # a wall
    data[30:36, 120:130] = 100  # a blob: becomes furniture
    data[100:, 140:] = -1  # an unknown corner
    save_map(OccupancyGrid(data, 0.05, (2.0, 1.0, 0.0)), tmp_path / "m.yaml")
    w = make_world(str(tmp_path / "m.yaml"), np.random.default_rng(0))
    assert isinstance(w.structure, GridStructure)
    assert len(w.furniture) == 1
    f = w.furniture[0]
    np.testing.assert_allclose(f.centroid, [2.0 + 125 * 0.05, 1.0 + 33 * 0.05], atol=0.03)
    assert 0.7 <= f.height <= 1.6
    g = w.truth_grid()
    assert g.value_at(np.array([2.0 + 145 * 0.05, 1.0 + 110 * 0.05])) == -1  # unknown stays unknown
    assert g.is_free(np.array(w.start_pose[:2]))
    # The blob is still an obstacle (as furniture) in the truth grid.
    assert g.value_at(f.centroid) == 100
    hits, kind = w.scene().cast_static(np.array([4.525, 1.5]), np.array([[0.0, 1.0]]))
    assert hits.t[0] == pytest.approx(60 * 0.05 - 0.5, abs=1e-9)


def test_bad_world_names() -> None:
    with pytest.raises(SimError, match="unknown world"):
        make_world("moon", np.random.default_rng(0))
    with pytest.raises(SimError, match="world"):
        make_world("/nonexistent/map.yaml", np.random.default_rng(0))


@pytest.mark.skipif(not WILLOW_YAML.exists(), reason="data-samples/willow is missing")
def test_willow_map_world() -> None:
    w = make_world("willow", np.random.default_rng(0))
    g = w.truth_grid()
    assert g.width == 1165 and g.height == 945
    assert 0.2 < g.fractions()["free"] < 0.6
    assert len(w.furniture) > 20
    assert isinstance(w.furniture[0], Prism)
