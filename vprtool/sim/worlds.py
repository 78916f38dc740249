"""The built-in worlds (``lab``, ``office``, ``willow``) and worlds made from any map_server map.

- ``lab``: a 12 m × 9 m robotics lab like the thesis' (Fig. 5.2): windows on one side, doors,
  whiteboards, shelves, a partition and a pillar, desks, cabinets, boxes and a sofa.
- ``office``: 40 m × 15 m — a long corridor with offices on both sides, a lab and a thesis
  room; the corridor walls repeat the same few textures every few metres and the offices are
  furnished alike, so several places look alike (the thesis' "similar environments").
- ``procedural``: a new floor plan per seed (:func:`procedural_world`): one or two corridors
  with rows of equal rooms off them (doors at the same place), a lobby and a kitchen; some rooms
  are exact twins (geometry and appearance), some share only their furniture layout, some only
  their wall textures. ``World.places`` names every room, so a trial can say where it was.
- ``willow``: the Willow Garage office map (``data-samples/willow``), or any map_server map:
  occupied cells are walls; small occupied blobs become furniture of a random height.

Geometry is fixed per world; textures, their assignment and (for map worlds) furniture
heights are drawn from the generator, so one seed gives one world.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from vprtool.core.grid import OccupancyGrid
from vprtool.errors import SimError
from vprtool.sim.builder import POOLS, KindFn, WorldBuilder
from vprtool.sim.procedural import procedural_world
from vprtool.sim.robot import PlanningGrid
from vprtool.sim.world import (
    FloorModel,
    GridStructure,
    Place,
    Prism,
    RouteParams,
    World,
)

BUILTIN = ("lab", "office", "willow", "procedural")
REPO_ROOT = Path(__file__).resolve().parents[2]
WILLOW_YAML = REPO_ROOT / "data-samples" / "willow" / "willow.yaml"

# ================================================================================ lab


def lab_world(rng: np.random.Generator) -> World:
    """The 12 m × 9 m lab; the mapping run starts at the map origin facing +x."""
    b = WorldBuilder(rng, {**POOLS, "poster": 4, "stripes": 2})
    X0, Y0, X1, Y1, T = -1.5, -1.5, 10.5, 7.5, 0.15
    hidden = ["plain"]

    def inner(kinds: list[str], which: str) -> KindFn:
        def fn(mid: NDArray[np.float64], normal: NDArray[np.float64], i: int) -> str:
            inside = X0 < mid[0] + 0.3 * normal[0] < X1 and Y0 < mid[1] + 0.3 * normal[1] < Y1
            return kinds[i % len(kinds)] if inside else hidden[0]

        return fn

    b.box(
        X0 - T,
        Y0 - T,
        X1 + T,
        Y0,
        inner(["plain", "shelf", "poster", "plain", "whiteboard", "door", "cabinets"], "south"),
    )
    b.box(X0 - T, Y0 - T, X0, Y1 + T, inner(["plain", "plain", "pinboard", "door", "poster"], "west"))
    b.box(
        X0 - T,
        Y1,
        X1 + T,
        Y1 + T,
        inner(["stripes", "window", "window", "window", "plain", "window", "window"], "north"),
    )
    b.box(X1, Y0 - T, X1 + T, Y1 + T, inner(["plain", "colour", "plain", "poster", "brick"], "east"))
    # Partition wall and a pillar.
    b.box(3.94, 4.5, 4.06, Y1, ["poster", "whiteboard", "shelf", "plain"])
    b.box(6.75, 2.25, 7.25, 2.75, ["colour", "plain", "poster", "plain"])

    f = b.add_furniture
    f("desk-1", 0.9, 5.9, 1.6, 0.8, 0.0, 0.75, "desk")
    f("desk-2", 2.5, 5.9, 1.6, 0.8, 0.0, 0.75, "desk")
    f("desk-3", 6.1, 6.0, 1.6, 0.8, 0.0, 0.75, "desk", movable=True)
    f("desk-4", 8.6, 6.0, 1.6, 0.8, 0.0, 0.75, "desk")
    f("bookcase", 1.5, -1.25, 1.8, 0.4, 0.0, 1.9, "bookcase")
    f("workbench", 8.0, -0.95, 2.0, 0.9, 0.0, 0.9, "desk")
    f("cabinet", 10.2, 0.8, 0.5, 1.2, 0.0, 1.1, "cabinet")
    f("rack", 10.15, 4.6, 0.6, 0.6, 0.0, 1.8, "rack")
    f("locker", -1.2, 3.2, 0.5, 1.2, 0.0, 1.8, "locker")
    f("trolley", 1.6, 2.2, 0.8, 0.5, 0.0, 1.0, "cabinet", movable=True)
    f("box-1", 4.6, 1.0, 0.6, 0.45, 0.3, 0.55, "box", movable=True)
    f("box-2", 4.3, 3.3, 0.5, 0.5, 0.0, 0.6, "box", movable=True)
    f("sofa", 7.7, 4.0, 1.8, 0.8, 0.0, 0.8, "sofa", movable=True)
    f("shelf-unit", 5.2, -1.2, 1.2, 0.45, 0.0, 1.4, "bookcase", movable=True)

    floor = FloorModel(np.full((1, 1), b.floors["lino"], dtype=np.int64), 100.0, (X0, Y0))
    return b.finish(
        "lab",
        floor,
        (0.0, 0.0, 0.0),
        # A 2 m lattice covers the whole 12 x 9 m lab (3 m left its right third unvisited, so
        # kidnap positions there had no database image within 1.8 m): the thesis' lab was mapped
        # everywhere the robot could be kidnapped to.
        route=RouteParams(spacing=2.0, spin_every=2),
    )


# ============================================================================= office


def office_world(rng: np.random.Generator) -> World:
    """40 m × 15 m: corridor (y 6.5–8.5) with rooms both sides; start in the corridor."""
    b = WorldBuilder(rng, POOLS)
    W, H, T = 40.0, 15.0, 0.12
    cy0, cy1 = 6.5, 8.5
    corridor_pattern = ["plain", "poster", "plain", "pinboard", "plain", "poster", "colour", "plain"]
    room_kinds = ["plain", "plain", "poster", "shelf", "whiteboard", "cabinets", "pinboard", "stripes"]
    room_rng = np.random.default_rng(int(rng.integers(2**31)))
    room_cache: dict[tuple[int, int, int], str] = {}

    def kinds(mid: NDArray[np.float64], normal: NDArray[np.float64], i: int) -> str:
        p = mid + 0.3 * normal
        if not (0 < p[0] < W and 0 < p[1] < H):
            return "plain"  # outside the building: never seen
        if cy0 < p[1] < cy1:
            if p[0] < 0.5 or p[0] > W - 0.5:
                return "window"
            return corridor_pattern[int(p[0] // 2.5) % len(corridor_pattern)]
        outer = p[1] < 0.5 or p[1] > H - 0.5
        if outer:
            return "window"
        key = (
            int(p[0] // 1.0),
            int(p[1] // 1.0),
            int(np.round(np.arctan2(normal[1], normal[0]) * 2 / np.pi)),
        )
        if key not in room_cache:
            room_cache[key] = room_kinds[int(room_rng.integers(len(room_kinds)))]
        return room_cache[key]

    # Outer walls.
    b.box(-T, -T, W + T, 0.0, kinds)
    b.box(-T, H, W + T, H + T, kinds)
    b.box(-T, 0.0, 0.0, H, kinds)
    b.box(W, 0.0, W + T, H, kinds)
    # Corridor walls with door openings (x ranges).
    south_doors = [
        (3.0, 4.0),
        (9.0, 10.0),
        (13.0, 14.0),
        (18.0, 19.0),
        (23.0, 24.0),
        (28.0, 29.0),
        (34.0, 35.2),
    ]
    north_doors = [(x0 + 1.5, x0 + 2.5) for x0 in np.arange(0.0, 40.0, 5.0)]

    def wall_with_doors(y: float, doors: list[tuple[float, float]]) -> None:
        x = 0.0
        for d0, d1 in sorted(doors) + [(W, W)]:
            if d0 > x:
                b.box(x, y - T / 2, d0, y + T / 2, kinds)
            x = d1

    wall_with_doors(cy0, south_doors)
    wall_with_doors(cy1, north_doors)
    # Room dividers.
    for x in (12.0, 17.0, 22.0, 27.0, 32.0):
        b.box(x - T / 2, 0.0, x + T / 2, cy0 - T / 2, kinds)
    for x in np.arange(5.0, 40.0, 5.0):
        b.box(float(x) - T / 2, cy1 + T / 2, float(x) + T / 2, H, kinds)

    f = b.add_furniture

    def j(s: float) -> float:  # small layout jitter, so alike rooms are not identical
        return float(rng.uniform(-s, s))

    # Lab (x 0–12, south side).
    for k, x in enumerate((2.0, 4.0, 7.5, 9.5)):
        f(f"lab-desk-{k}", x + j(0.1), 1.0, 1.6, 0.8, 0.0, 0.75, "desk", movable=k == 2)
    f("lab-rack", 11.5, 3.0, 0.6, 0.6, 0.0, 1.8, "rack")
    f("lab-cabinet", 0.35, 4.5, 0.5, 1.4, 0.0, 1.2, "cabinet")
    f("lab-box", 6.0, 4.0, 0.6, 0.5, 0.2, 0.6, "box", movable=True)
    # Offices on the south side (x 12–32) and the north side (every 5 m).
    south_rooms = [(12.0, 17.0), (17.0, 22.0), (22.0, 27.0), (27.0, 32.0)]
    north_rooms = [(float(x), float(x) + 5.0) for x in np.arange(0.0, 40.0, 5.0)]
    for k, (x0, x1) in enumerate(south_rooms):
        f(f"s{k}-desk", x0 + 2.5 + j(0.2), 0.55, 1.6, 0.8, 0.0, 0.75, "desk")
        f(f"s{k}-cabinet", x1 - 0.4, 3.0 + j(0.3), 0.5, 1.0, 0.0, 1.2, "cabinet", movable=k % 2 == 0)
        f(f"s{k}-bookcase", x0 + 0.3, 3.2 + j(0.3), 0.4, 1.6, 0.0, 1.9, "bookcase")
    for k, (x0, x1) in enumerate(north_rooms):
        f(f"n{k}-desk", x0 + 2.5 + j(0.2), H - 0.55, 1.6, 0.8, 0.0, 0.75, "desk")
        f(f"n{k}-cabinet", x1 - 0.4, 12.0 + j(0.3), 0.5, 1.0, 0.0, 1.2, "cabinet", movable=k % 3 == 0)
        if k % 2 == 0:
            f(f"n{k}-locker", x0 + 0.35, 11.5 + j(0.3), 0.5, 1.2, 0.0, 1.8, "locker")
    # Thesis room (x 32–40, south).
    f("thesis-table", 36.0, 3.0, 2.4, 1.2, 0.0, 0.75, "desk", movable=True)
    f("thesis-sofa", 38.8, 1.2, 0.8, 1.8, 0.0, 0.8, "sofa")
    f("thesis-shelf", 33.0, 0.35, 1.6, 0.4, 0.0, 1.9, "bookcase")
    f("thesis-box", 34.5, 5.2, 0.5, 0.5, 0.4, 0.6, "box", movable=True)

    # Floor: tiles in the corridor, lino in the lab, carpets in rooms.
    cell = 0.5
    nx, ny = int(W / cell) + 2, int(H / cell) + 2
    fl = np.full((ny, nx), b.floors["carpet"], dtype=np.int64)
    ys = (np.arange(ny) - 1 + 0.5) * cell
    xs = (np.arange(nx) - 1 + 0.5) * cell
    fl[(ys > cy0) & (ys < cy1), :] = b.floors["tiles"]
    fl[np.ix_(ys < cy0, xs < 12.0)] = b.floors["lino"]
    fl[np.ix_(ys > cy1, (xs // 5.0) % 2 == 1)] = b.carpet2
    floor = FloorModel(fl, cell, (-cell, -cell))
    return b.finish(
        "office",
        floor,
        (2.0, 7.5, 0.0),
        route=RouteParams(spacing=3.0, spin_every=2),
    )


def place_positions(
    pg: PlanningGrid, places: list[Place], n: int, rng: np.random.Generator, clearance: float = 0.5
) -> NDArray[np.float64]:
    """``n`` kidnap positions (x, y, map) spread over a world's places, each ≥ ``clearance`` m
    from obstacles: one per room (lobby and kitchen count as rooms) in random order, alternating
    between rooms that have a twin and rooms that do not (so both cases get measured), corridors
    last; then round the places again, farthest from the positions already in that place.
    Raises ValueError when no place has such free space."""
    rr, cc = np.nonzero(pg.clearance >= clearance)
    pts = pg.center(rr, cc)

    def shuffled(ps: list[Place]) -> list[Place]:
        return [ps[int(i)] for i in rng.permutation(len(ps))]

    twins = shuffled([p for p in places if p.kind != "corridor" and p.twin_of])
    others = shuffled([p for p in places if p.kind != "corridor" and not p.twin_of])
    order: list[Place] = []
    for k in range(max(len(twins), len(others))):
        order += [*twins[k : k + 1], *others[k : k + 1]]
    order += shuffled([p for p in places if p.kind == "corridor"])
    inside = [pts[p.contains(pts)] for p in order]
    usable = [k for k in range(len(order)) if inside[k].shape[0] > 0]
    if not usable or pts.shape[0] == 0:
        raise ValueError("no place has free space far enough from obstacles")
    chosen: list[NDArray[np.float64]] = []
    taken: dict[int, list[NDArray[np.float64]]] = {}
    for i in range(n):
        k = usable[i % len(usable)]
        cand = inside[k]
        prev = taken.setdefault(k, [])
        if not prev:
            j = int(rng.integers(cand.shape[0]))
        else:
            d = np.min(np.hypot(*(cand[:, None, :] - np.array(prev)[None, :, :]).transpose(2, 0, 1)), axis=1)
            j = int(np.argmax(d))
        prev.append(cand[j])
        chosen.append(cand[j])
    return np.asarray(chosen, dtype=np.float64)


# ========================================================================= map worlds


def map_world(grid: OccupancyGrid, rng: np.random.Generator, name: str = "map") -> World:
    """A world from an occupancy grid: occupied cells are walls, small blobs furniture.

    Free cells of the grid's largest free region are where the robot may go; the mapping
    run starts at the free cell farthest from any obstacle.
    """
    occ = grid.occupied_mask().copy()
    free = grid.free_mask()
    if not free.any():
        raise SimError("the map has no free cells; give a map_server map with free space (white)")
    res = grid.resolution
    lab, n = ndimage.label(occ, structure=np.ones((3, 3)))
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    b = WorldBuilder(
        rng,
        {
            "plain": 3,
            "poster": 5,
            "door": 3,
            "shelf": 2,
            "whiteboard": 2,
            "window": 2,
            "pinboard": 2,
            "colour": 3,
            "cabinets": 2,
            "stripes": 2,
            "brick": 1,
        },
    )
    # Furniture: blobs of 0.04–1.5 m² whose extent is under 2 m; tiny specks are dropped.
    objs = ndimage.find_objects(lab)
    kinds = ("desk", "cabinet", "box", "bookcase", "sofa", "locker")
    oyaw = grid.origin[2]
    for i, sl in enumerate(objs, start=1):
        if sl is None:
            continue
        area = sizes[i] * res * res
        ext = max(sl[0].stop - sl[0].start, sl[1].stop - sl[1].start) * res
        # Work inside the blob's bounding box: a full-map mask per blob would be slow.
        blob = lab[sl] == i
        if sizes[i] <= 2:
            occ[sl][blob] = False
            continue
        if 0.04 <= area <= 1.5 and ext <= 2.0:
            rows, cols = np.nonzero(blob)
            pts = np.stack([cols + sl[1].start, rows + sl[0].start], axis=1).astype(np.float32)
            corners = np.concatenate(
                [pts + np.array([dx, dy], dtype=np.float32) for dx in (0.0, 1.0) for dy in (0.0, 1.0)]
            ).astype(np.float32)
            rect = cv2.minAreaRect(corners)
            box = cv2.boxPoints(rect).astype(np.float64)
            world = grid.cell_to_world(box - 0.5)
            cx, cy = world.mean(axis=0)
            (w, d), ang = rect[1], np.radians(rect[2]) + oyaw
            kind = kinds[int(rng.integers(len(kinds)))]
            h = float(rng.uniform(0.7, 1.6))
            tex = b.furn[kind][int(rng.integers(2))]
            b.furniture.append(
                Prism.box(
                    f"blob-{i}",
                    float(cx),
                    float(cy),
                    max(w * res, 0.1),
                    max(d * res, 0.1),
                    float(ang),
                    h,
                    tex,
                    movable=True,
                )
            )
            occ[sl][blob] = False
    th, tw = -(-occ.shape[0] // 40), -(-occ.shape[1] // 40)
    weights = {
        "plain": 0.34,
        "poster": 0.16,
        "door": 0.16,
        "shelf": 0.06,
        "whiteboard": 0.06,
        "window": 0.05,
        "pinboard": 0.05,
        "colour": 0.05,
        "cabinets": 0.04,
        "stripes": 0.02,
        "brick": 0.01,
    }
    kind_names = list(weights)
    pw = np.array([weights[k] for k in kind_names])
    picks = rng.choice(len(kind_names), size=(th, tw), p=pw / pw.sum())
    tile_tex = np.array([[b.pick(kind_names[k]) for k in row] for row in picks], dtype=np.int64)
    structure = GridStructure.from_occupancy(occ, res, grid.origin, tile_tex, tile_m=40 * res)
    # Floor: one material per 4 m tile, mostly carpet.
    fx0, fy0, fx1, fy1 = structure.bounds()
    cell = 4.0
    fnx, fny = int(np.ceil((fx1 - fx0) / cell)) + 1, int(np.ceil((fy1 - fy0) / cell)) + 1
    mats = np.array([b.floors["carpet"], b.carpet2, b.floors["tiles"], b.floors["lino"]])
    floor_tex = mats[rng.choice(4, size=(fny, fnx), p=[0.45, 0.2, 0.25, 0.1])]
    floor = FloorModel(floor_tex.astype(np.int64), cell, (fx0, fy0))
    # Start: the free cell with the largest clearance in the largest free region.
    flab, fn = ndimage.label(free & ~occ)
    fsz = np.bincount(flab.ravel(), minlength=fn + 1)
    fsz[0] = 0
    big = flab == int(np.argmax(fsz))
    clr = ndimage.distance_transform_edt(big)
    r, c = np.unravel_index(int(np.argmax(clr)), clr.shape)
    sx, sy = grid.cell_to_world(np.array([c, r]))
    out = b.finish(
        name,
        floor,
        (float(sx), float(sy), 0.0),
        # Big maps get a sparser tour so that a mapping run stays around 20-30 minutes.
        route=RouteParams(
            spacing=float(np.clip(np.sqrt(big.sum() * res * res / 100.0), 2.0, 4.0)), spin_every=2
        ),
        structure=structure,
        known_free=big,
    )
    return out


def willow_world(rng: np.random.Generator) -> World:
    """The Willow Garage office map bundled in ``data-samples/willow``."""
    from vprtool.io.maps import load_map

    if not WILLOW_YAML.exists():
        raise SimError(
            f"the willow map is missing ({WILLOW_YAML}); restore data-samples/willow from the repository"
        )
    return map_world(load_map(WILLOW_YAML), rng, name="willow")


def make_world(name: str, rng: np.random.Generator) -> World:
    """``lab`` | ``office`` | ``willow`` | ``procedural`` | path of a map_server ``.yaml``."""
    if name == "procedural":
        return procedural_world(rng)
    if name == "lab":
        return lab_world(rng)
    if name == "office":
        return office_world(rng)
    if name == "willow":
        return willow_world(rng)
    p = Path(name)
    if p.suffix.lower() in (".yaml", ".yml") or p.exists():
        from vprtool.io.maps import load_map

        try:
            grid = load_map(p)
        except Exception as e:  # MapError carries the fix-it message
            raise SimError(f"world {name!r}: {e}") from e
        return map_world(grid, rng, name=p.stem)
    raise SimError(
        f"unknown world {name!r}; use lab, office, willow, procedural or the path of a map_server map .yaml"
    )
