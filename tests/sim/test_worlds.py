"""The built-in worlds and worlds from map_server maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vprtool.core.grid import OccupancyGrid
from vprtool.errors import SimError
from vprtool.io.maps import save_map
from vprtool.sim.robot import PlanningGrid, lattice_waypoints
from vprtool.sim.world import GridStructure, Place, Prism, SegmentStructure, World
from vprtool.sim.worlds import WILLOW_YAML, make_world, office_world, place_positions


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


# ============================================================================ procedural


def _procedural(seed: int) -> World:
    return make_world("procedural", np.random.default_rng(seed))


@pytest.fixture(scope="module")
def proc_worlds() -> dict[int, World]:
    # Seeds 0, 1 (one corridor) and 5 (two); benchmarks use 100+ (never seen by tests).
    return {s: _procedural(s) for s in (0, 1, 5)}


def _plan_signature(w: World) -> bytes:
    st = w.structure
    assert isinstance(st, SegmentStructure)
    parts = [st.p0, st.p1, st.tex.astype(np.float64), w.floor.tex.astype(np.float64), w.atlas.levels]
    parts += [p.polygon for p in w.furniture] + [np.array([p.height, p.tex]) for p in w.furniture]
    return b"".join(np.ascontiguousarray(a).tobytes() for a in parts) + repr(w.places).encode()


def test_procedural_same_seed_same_plan_other_seed_other_plan(proc_worlds: dict[int, World]) -> None:
    again = _procedural(5)
    assert _plan_signature(again) == _plan_signature(proc_worlds[5])
    sigs = {s: _plan_signature(w) for s, w in proc_worlds.items()}
    assert len(set(sigs.values())) == len(sigs)
    # Different plans, not just different textures: the wall geometry differs.
    boxes = {tuple(np.round(w.structure.bounds(), 2)) for w in proc_worlds.values()}
    assert len(boxes) >= 3


def test_procedural_sizes_rooms_and_twins(proc_worlds: dict[int, World]) -> None:
    corridors_seen = set()
    for w in proc_worlds.values():
        x0, y0, x1, y1 = w.structure.bounds()
        assert 20.0 <= x1 - x0 <= 40.0 and 10.0 <= y1 - y0 <= 22.0
        rooms = [p for p in w.places if p.kind == "room"]
        kinds = {p.kind for p in w.places}
        assert {"room", "lobby", "kitchen", "corridor"} <= kinds
        corridors_seen.add(sum(p.kind == "corridor" for p in w.places))
        # Rooms are all the same size.
        sizes = {(round(p.box[2] - p.box[0], 6), round(p.box[3] - p.box[1], 6)) for p in rooms}
        assert len(sizes) == 1
        twins = [p for p in rooms if p.twin_of]
        assert len(twins) >= 4
        assert any(p.same_geometry_as for p in rooms) and any(p.same_appearance_as for p in rooms)
        assert any(not p.twin_of for p in rooms)
        by_id = {p.id: p for p in rooms}
        for p in twins:  # twin-ness is symmetric
            for q in p.twin_of:
                assert p.id in by_id[q].twin_of
    assert corridors_seen == {1, 2}


def _room_raster(w: World, src: Place, dst: Place, rot: float, res: float = 0.05) -> np.ndarray:
    """Walls and furniture around ``src`` moved rigidly onto ``dst`` (rotated by ``rot`` about
    the box centres), rasterised on ``dst``'s box + 0.1 m (its own walls, not the neighbours'). The lattice is offset by a quarter
    cell so that edges on the 5 cm plan lattice never fall on a cell boundary or centre."""
    cs = np.array([(src.box[0] + src.box[2]) / 2, (src.box[1] + src.box[3]) / 2])
    cd = np.array([(dst.box[0] + dst.box[2]) / 2, (dst.box[1] + dst.box[3]) / 2])
    c, s = np.cos(rot), np.sin(rot)
    rm = np.array([[c, -s], [s, c]])

    def move(p: np.ndarray) -> np.ndarray:
        return np.asarray((p - cs) @ rm.T + cd)

    st = w.structure
    assert isinstance(st, SegmentStructure)
    near = Place("near", "room", (src.box[0] - 0.5, src.box[1] - 0.5, src.box[2] + 0.5, src.box[3] + 0.5))
    keep = near.contains(st.p0) | near.contains(st.p1)
    moved = SegmentStructure(move(st.p0[keep]), move(st.p1[keep]), st.tex[keep], st.u0[keep])
    m = 0.1
    ox, oy = dst.box[0] - m + res / 4, dst.box[1] - m + res / 4
    nx = int(round((dst.box[2] - dst.box[0] + 2 * m) / res))
    ny = int(round((dst.box[3] - dst.box[1] + 2 * m) / res))
    occ = np.zeros((ny, nx), dtype=bool)
    moved.rasterize(occ, res, (ox, oy))
    yy, xx = np.mgrid[0:ny, 0:nx]
    centres = np.stack([ox + (xx.ravel() + 0.5) * res, oy + (yy.ravel() + 0.5) * res], axis=1)
    for p in w.furniture:
        if not near.contains(p.centroid)[0]:
            continue
        poly = move(p.polygon)
        occ |= Prism(p.name, poly, p.height, p.tex).contains(centres).reshape(ny, nx)
    return occ


def _best_match(w: World, a: Place, b: Place) -> tuple[int, float]:
    """Fewest differing raster cells between room ``b`` moved onto room ``a`` (0° or 180°)."""
    ref = _room_raster(w, a, a, 0.0)
    diffs = {rot: int(np.sum(ref != _room_raster(w, b, a, rot))) for rot in (0.0, np.pi)}
    rot = min(diffs, key=lambda r: diffs[r])
    return diffs[rot], rot


def _panel_textures(w: World, src: Place, dst: Place, rot: float) -> list[tuple[float, float, int]]:
    """(x, y, texture) of the wall panels facing into ``src``, moved onto ``dst``, sorted."""
    st = w.structure
    assert isinstance(st, SegmentStructure)
    cs = np.array([(src.box[0] + src.box[2]) / 2, (src.box[1] + src.box[3]) / 2])
    cd = np.array([(dst.box[0] + dst.box[2]) / 2, (dst.box[1] + dst.box[3]) / 2])
    c, s = np.cos(rot), np.sin(rot)
    mid = 0.5 * (st.p0 + st.p1)
    # A face seen from inside has its right-hand side (-normal of SegmentStructure) in the room.
    probe = mid - 0.05 * st.normal
    inside = src.contains(probe)
    q = (mid[inside] - cs) @ np.array([[c, -s], [s, c]]).T + cd
    return sorted(zip(np.round(q[:, 0], 3), np.round(q[:, 1], 3), st.tex[inside].tolist(), strict=True))


def test_procedural_twins_are_identical_up_to_a_rigid_motion(proc_worlds: dict[int, World]) -> None:
    checked = 0
    for w in proc_worlds.values():
        rooms = {p.id: p for p in w.places if p.kind == "room"}
        for p in rooms.values():
            for q_id in p.twin_of:
                q = rooms[q_id]
                diff, rot = _best_match(w, p, q)
                assert diff == 0, (p.id, q.id)
                assert _panel_textures(w, q, p, rot) == _panel_textures(w, p, p, 0.0)
                checked += 1
            for q_id in p.same_geometry_as:  # same layout, other walls
                diff, rot = _best_match(w, p, rooms[q_id])
                assert diff == 0
                assert _panel_textures(w, rooms[q_id], p, rot) != _panel_textures(w, p, p, 0.0)
            for q_id in p.same_appearance_as:  # other layout
                assert _best_match(w, p, rooms[q_id])[0] > 50
        # Rooms that share nothing differ in geometry.
        plain = [r for r in rooms.values() if not (r.twin_of or r.same_geometry_as)]
        for r in plain:
            others = [o for o in rooms.values() if o.id != r.id]
            assert min(_best_match(w, r, o)[0] for o in others) > 50
    assert checked >= 10


def test_procedural_every_place_reachable_and_toured(proc_worlds: dict[int, World]) -> None:
    for seed, w in proc_worlds.items():
        g = w.truth_grid()
        pg = PlanningGrid.from_grid(g, 0.1)
        # truth_grid's free space is what is 4-connected to the start: every place must hold
        # some, with room for the robot (0.5 m clearance), and the route's waypoints reach all.
        ok = pg.clearance >= 0.5
        rr, cc = np.nonzero(ok)
        pts = pg.center(rr, cc)
        for p in w.places:
            assert p.contains(pts).sum() > 20, (seed, p.id)
        for k in range(3):
            wp = lattice_waypoints(pg, w.route.spacing, w.route.clearance, np.random.default_rng(k))
            missing = [p.id for p in w.places if not p.contains(wp).any()]
            assert missing == [], (seed, k, missing)


def test_procedural_kidnap_positions_are_free_and_spread_over_rooms(proc_worlds: dict[int, World]) -> None:
    w = proc_worlds[1]
    pg = PlanningGrid.from_grid(w.truth_grid(), 0.1)
    pos = place_positions(pg, w.places, 10, np.random.default_rng(5), clearance=0.5)
    assert pos.shape == (10, 2)
    assert np.all(pg.clearance_at(pos) >= 0.5)
    assert np.all(w.truth_grid().is_free(pos))
    places = [w.place_at(p) for p in pos]
    assert all(p is not None and p.kind != "corridor" for p in places)
    assert len({p.id for p in places if p is not None}) == 10  # ten different rooms
    # Rooms with and without a twin alternate while both last.
    has_twin = [bool(p.twin_of) for p in places if p is not None]
    n_twins = sum(bool(p.twin_of) for p in w.places)
    assert has_twin[: 2 * min(n_twins, 5)] == [True, False] * min(n_twins, 5)
    again = place_positions(pg, w.places, 10, np.random.default_rng(5), clearance=0.5)
    np.testing.assert_array_equal(pos, again)
