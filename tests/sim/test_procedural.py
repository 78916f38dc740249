"""The procedural world (vprtool.sim.procedural): plans per seed, rooms, twins, and kidnap
positions spread over its places."""

from __future__ import annotations

import numpy as np
import pytest

from vprtool.sim.robot import PlanningGrid, lattice_waypoints
from vprtool.sim.world import Place, Prism, SegmentStructure, World
from vprtool.sim.worlds import make_world, place_positions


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
