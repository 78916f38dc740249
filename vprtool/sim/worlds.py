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

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from vprtool.core.grid import OccupancyGrid
from vprtool.errors import SimError
from vprtool.sim.robot import PlanningGrid
from vprtool.sim.textures import (
    FURNITURE_KINDS,
    WALL_KINDS,
    WALL_W_M,
    TextureBuilder,
    ceiling_texture,
    floor_texture,
    furniture_texture,
    person_texture,
    wall_texture,
)
from vprtool.sim.world import (
    FloorModel,
    GridStructure,
    Place,
    Prism,
    RouteParams,
    SegmentStructure,
    World,
)

BUILTIN = ("lab", "office", "willow", "procedural")
REPO_ROOT = Path(__file__).resolve().parents[2]
WILLOW_YAML = REPO_ROOT / "data-samples" / "willow" / "willow.yaml"
N_PEOPLE_TEX = 6

KindFn = Callable[[NDArray[np.float64], NDArray[np.float64], int], str]


class _Builder:
    """Collects wall faces and furniture with textures drawn from per-kind pools.

    A pool holds a few textures of one kind; every face panel picks one member, so small
    pools make the same poster, door or window appear in several places.
    """

    def __init__(self, rng: np.random.Generator, pools: dict[str, int]) -> None:
        self.rng = rng
        self.tb = TextureBuilder()
        self.pools: dict[str, list[int]] = {}
        for kind in WALL_KINDS:
            n = pools.get(kind, 1)
            self.pools[kind] = [self.tb.add(wall_texture(rng, kind), WALL_W_M, kind) for _ in range(n)]
        self.furn: dict[str, list[int]] = {}
        for kind in FURNITURE_KINDS:
            self.furn[kind] = [self.tb.add(furniture_texture(rng, kind), 1.0, kind) for _ in range(2)]
        self.person = [self.tb.add(person_texture(rng), 1.0, "person") for _ in range(N_PEOPLE_TEX)]
        self.floors = {
            k: self.tb.add(floor_texture(rng, k), 2.0, f"floor-{k}") for k in ("lino", "tiles", "carpet")
        }
        self.carpet2 = self.tb.add(floor_texture(rng, "carpet"), 2.0, "floor-carpet")
        self.ceiling = self.tb.add(ceiling_texture(rng), 2.4, "ceiling")
        self.p0: list[NDArray[np.float64]] = []
        self.p1: list[NDArray[np.float64]] = []
        self.tex: list[int] = []
        self.u0: list[float] = []
        self.furniture: list[Prism] = []

    def face_ids(self, a: tuple[float, float], b: tuple[float, float], ids: list[int]) -> None:
        """Like :meth:`face`, with the texture of every 2 m panel given (``ids[i % len]``)."""
        pa, pb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        length = float(np.hypot(*(pb - pa)))
        if length < 1e-6:
            return
        t = (pb - pa) / length
        n = max(1, int(np.ceil(length / WALL_W_M - 1e-6)))
        for i in range(n):
            s0, s1 = i * WALL_W_M, min((i + 1) * WALL_W_M, length)
            self.p0.append(pa + t * s0)
            self.p1.append(pa + t * s1)
            self.tex.append(ids[i % len(ids)])
            self.u0.append(0.0)

    def pick(self, kind: str) -> int:
        pool = self.pools[kind]
        return pool[int(self.rng.integers(len(pool)))]

    def face(self, a: tuple[float, float], b: tuple[float, float], kinds: KindFn | list[str]) -> None:
        """A wall face from ``a`` to ``b`` seen from its right-hand side, in 2 m panels."""
        pa, pb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        e = pb - pa
        length = float(np.hypot(*e))
        if length < 1e-6:
            return
        t = e / length
        normal = np.array([t[1], -t[0]])  # right-hand side = the side the face is seen from
        n = max(1, int(np.ceil(length / WALL_W_M - 1e-6)))
        for i in range(n):
            s0, s1 = i * WALL_W_M, min((i + 1) * WALL_W_M, length)
            mid = pa + t * (0.5 * (s0 + s1))
            kind = kinds(mid, normal, i) if callable(kinds) else kinds[i % len(kinds)]
            self.p0.append(pa + t * s0)
            self.p1.append(pa + t * s1)
            self.tex.append(self.pick(kind))
            self.u0.append(0.0)

    def box(self, x0: float, y0: float, x1: float, y1: float, kinds: KindFn | list[str]) -> None:
        """An axis-aligned solid wall block; its four faces are seen from outside."""
        # Counter-clockwise: the outside of the block is on each face's right-hand side.
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        for i in range(4):
            self.face(corners[i], corners[(i + 1) % 4], kinds)

    def add_furniture(
        self,
        name: str,
        cx: float,
        cy: float,
        w: float,
        d: float,
        yaw: float,
        h: float,
        kind: str,
        movable: bool = False,
    ) -> None:
        tex = self.furn[kind][int(self.rng.integers(len(self.furn[kind])))]
        self.furniture.append(Prism.box(name, cx, cy, w, d, yaw, h, tex, movable))

    def structure(self) -> SegmentStructure:
        return SegmentStructure(np.array(self.p0), np.array(self.p1), np.array(self.tex), np.array(self.u0))


# ================================================================================ lab


def lab_world(rng: np.random.Generator) -> World:
    """The 12 m × 9 m lab; the mapping run starts at the map origin facing +x."""
    b = _Builder(
        rng,
        {
            "plain": 2,
            "poster": 4,
            "door": 2,
            "shelf": 2,
            "whiteboard": 2,
            "window": 1,
            "pinboard": 2,
            "colour": 2,
            "cabinets": 2,
            "stripes": 2,
            "brick": 1,
        },
    )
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
    return World(
        "lab",
        b.structure(),
        b.furniture,
        b.tb.build(),
        floor,
        b.ceiling,
        b.person,
        b.furn,
        (0.0, 0.0, 0.0),
        # A 2 m lattice covers the whole 12 x 9 m lab (3 m left its right third unvisited, so
        # kidnap positions there had no database image within 1.8 m): the thesis' lab was mapped
        # everywhere the robot could be kidnapped to.
        route=RouteParams(spacing=2.0, spin_every=2),
    )


# ============================================================================= office


def office_world(rng: np.random.Generator) -> World:
    """40 m × 15 m: corridor (y 6.5–8.5) with rooms both sides; start in the corridor."""
    b = _Builder(
        rng,
        {
            "plain": 2,
            "poster": 3,
            "door": 2,
            "shelf": 2,
            "whiteboard": 2,
            "window": 1,
            "pinboard": 2,
            "colour": 2,
            "cabinets": 2,
            "stripes": 1,
            "brick": 1,
        },
    )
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
    return World(
        "office",
        b.structure(),
        b.furniture,
        b.tb.build(),
        floor,
        b.ceiling,
        b.person,
        b.furn,
        (2.0, 7.5, 0.0),
        route=RouteParams(spacing=3.0, spin_every=2),
    )


# ========================================================================= procedural

PROC_T = 0.15  # wall thickness (m)
PROC_DOOR_W = 1.0  # door width (m)
PROC_GRID = 0.05  # every length of the plan is a multiple of this (m): twins rasterise alike
# Wall kinds of room walls, drawn per panel (plain dominates, as in real offices).
_ROOM_WALL_KINDS = (
    "plain",
    "plain",
    "plain",
    "poster",
    "shelf",
    "whiteboard",
    "cabinets",
    "pinboard",
    "stripes",
    "colour",
)
_CORRIDOR_PATTERN = ("plain", "poster", "plain", "pinboard", "plain", "colour")


def _q(v: float) -> float:
    """Round to the plan lattice (PROC_GRID)."""
    return round(round(v / PROC_GRID) * PROC_GRID, 6)


@dataclass
class _Piece:
    """A piece of furniture in a room's local frame (door wall at y = 0, room at y > 0)."""

    name: str
    cx: float
    cy: float
    w: float
    d: float
    yaw: float
    h: float
    kind: str
    tex: int
    movable: bool


@dataclass
class _RoomSlot:
    """A room's place in the plan: interior box in map and whether its frame is turned 180°.

    Local frame: x along the door wall from the room's left corner, y into the room; the door
    spans x in [door_x, door_x + PROC_DOOR_W] at y = 0. ``flip``: the corridor is above the
    room (map +y), so local axes point along map -x / -y.
    """

    id: str
    kind: str
    x0: float
    y0: float
    w: float
    d: float
    flip: bool

    def to_map(self, lx: float, ly: float) -> tuple[float, float]:
        if self.flip:
            return (self.x0 + self.w - lx, self.y0 + self.d - ly)
        return (self.x0 + lx, self.y0 + ly)

    @property
    def yaw(self) -> float:
        return float(np.pi) if self.flip else 0.0

    @property
    def box(self) -> tuple[float, float, float, float]:
        return (self.x0, self.y0, self.x0 + self.w, self.y0 + self.d)


def _room_faces(w: float, d: float, door_x: float) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """A room's wall faces in its local frame, each seen from inside (interior on its right):
    left, back, right, the door wall either side of the door, and the two door jambs."""
    t, dw = PROC_T, PROC_DOOR_W
    return [
        ((0.0, 0.0), (0.0, d)),
        ((0.0, d), (w, d)),
        ((w, d), (w, 0.0)),
        ((w, 0.0), (door_x + dw, 0.0)),
        ((door_x, 0.0), (0.0, 0.0)),
        ((door_x, -t), (door_x, 0.0)),
        ((door_x + dw, 0.0), (door_x + dw, -t)),
    ]


def _panels(a: tuple[float, float], b: tuple[float, float]) -> int:
    return max(1, int(np.ceil(float(np.hypot(b[0] - a[0], b[1] - a[1])) / WALL_W_M - 1e-6)))


def _appearance(
    b: _Builder, faces: list[tuple[tuple[float, float], tuple[float, float]]], floor: int
) -> dict[str, Any]:
    """Wall textures per face panel (jambs plain) and a floor texture: one room's look."""
    rng = b.rng
    walls: list[list[int]] = []
    for k, (fa, fb) in enumerate(faces):
        if k >= 5:
            walls.append([b.pick("plain")])
            continue
        walls.append(
            [
                b.pick(_ROOM_WALL_KINDS[int(rng.integers(len(_ROOM_WALL_KINDS)))])
                for _ in range(_panels(fa, fb))
            ]
        )
    return {"walls": walls, "floor": floor}


def _furniture_layout(b: _Builder, w: float, d: float, door_x: float) -> list[_Piece]:
    """A furniture layout for a ``w`` × ``d`` m room (local frame), from one of four templates.

    The strip within 1.3 m of the door wall stays free (the robot must get in and turn);
    pieces are axis-aligned and on the PROC_GRID lattice so that twins are exact.
    """
    rng = b.rng

    def tex(kind: str) -> int:
        return b.furn[kind][int(rng.integers(len(b.furn[kind])))]

    def u(lo: float, hi: float) -> float:
        return _q(float(rng.uniform(lo, hi)))

    out: list[_Piece] = []

    def add(
        name: str,
        cx: float,
        cy: float,
        pw: float,
        pd: float,
        h: float,
        kind: str,
        movable: bool = False,
        turn: bool = False,
    ) -> None:
        out.append(
            _Piece(
                name,
                _q(cx),
                _q(cy),
                _q(pw),
                _q(pd),
                float(np.pi / 2) if turn else 0.0,
                h,
                kind,
                tex(kind),
                movable,
            )
        )

    template = int(rng.integers(4))
    if template == 0:  # office: desk at the back wall, cabinet, bookcase along a side wall
        add("desk", u(1.0, w - 1.0), d - 0.45, 1.6, 0.8, 0.75, "desk")
        side = 0.25 if rng.random() < 0.5 else w - 0.25
        add("bookcase", side, u(1.9, d - 1.0), 1.4, 0.4, 1.9, "bookcase", turn=True)
        add("cabinet", w - 0.35 if side < w / 2 else 0.35, d - 0.5, 0.5, 0.8, 1.2, "cabinet", movable=True)
        add("box", u(1.0, w - 1.0), u(1.9, d - 1.4), 0.5, 0.5, 0.6, "box", movable=True)
    elif template == 1:  # meeting room: a central table, two chairs as boxes, a sideboard
        tx, ty = u(w / 2 - 0.4, w / 2 + 0.4), u(max(2.0, d * 0.55), max(2.05, d - 1.1))
        add("table", tx, ty, 1.8, 0.9, 0.75, "desk", movable=True)
        add("chair-1", tx - 0.5, ty + 0.75, 0.45, 0.45, 0.5, "box", movable=True)
        add("chair-2", tx + 0.5, ty - 0.75, 0.45, 0.45, 0.5, "box", movable=True)
        add("sideboard", u(1.0, w - 1.0), d - 0.25, 1.2, 0.45, 1.0, "cabinet")
    elif template == 2:  # store room: racks and lockers along the back wall, a box
        n = 2 if w < 4.5 else 3
        for k in range(n):
            kind = "rack" if (k + int(rng.integers(2))) % 2 else "locker"
            add(
                f"{kind}-{k}",
                0.5 + k * (w - 1.0) / max(n - 1, 1),
                d - 0.35,
                0.6 if kind == "rack" else 0.9,
                0.5,
                1.8,
                kind,
            )
        add("box", u(0.6, w - 0.6), u(1.9, d - 1.3), 0.6, 0.5, 0.55, "box", movable=True)
    else:  # lab: desks along both side walls, a rack in a back corner
        add("desk-l", 0.45, u(2.0, d - 1.0), 1.6, 0.8, 0.75, "desk", turn=True)
        add("desk-r", w - 0.45, u(2.0, d - 1.0), 1.6, 0.8, 0.75, "desk", turn=True, movable=True)
        add("rack", u(1.3, w - 1.3), d - 0.35, 0.6, 0.6, 1.8, "rack")
    return out


def procedural_world(rng: np.random.Generator) -> World:
    """A new office floor per generator: lobby, one or two corridors, rows of equal rooms, a kitchen.

    Plan (map frame, metres): a lobby (5–6 m wide, the full building height) on the west; one
    corridor (1.8–2.2 m wide, rooms south and north of it) or two (rooms south of the first,
    north of the second, and back to back between them) run east from it. Every room has the
    same size (pitch 4–5 m along the corridor, 3.5–4.5 m deep) and its door at the same place;
    rooms south of a corridor are rotated 180° so a room looks the same from its door whatever
    side it is on. One room pair-slot is a kitchen. About 20–40 m × 10–21 m.

    Rooms get a furniture layout and an appearance (wall textures, floor): two or three groups
    of two or three rooms share both (``Place.twin_of``: truly indistinguishable from inside);
    other rooms share only the layout (``same_geometry_as``) or only the appearance
    (``same_appearance_as``) of a twin, or neither. ``World.places`` lists the rooms, lobby,
    kitchen and corridors. Same generator state, same plan, byte for byte.
    """
    b = _Builder(
        rng,
        {"plain": 2, "poster": 5, "door": 2, "shelf": 2, "whiteboard": 2, "window": 1,
         "pinboard": 2, "colour": 3, "cabinets": 2, "stripes": 2, "brick": 1},
    )  # fmt: skip
    T = PROC_T
    two = bool(rng.random() < 0.4)
    pitch = float(rng.choice([4.0, 4.5])) if two else float(rng.choice([4.0, 4.5, 5.0]))
    depth = float(rng.choice([3.5, 4.0])) if two else float(rng.choice([4.0, 4.5]))
    cw = float(rng.choice([1.8, 2.0, 2.2]))
    n_slots = int(rng.integers(4, 6)) if two else int(rng.integers(5, 8 if pitch < 5.0 else 7))
    lobby_w = float(rng.choice([5.0, 6.0]))
    rw = _q(pitch - T)
    door_x = _q(float(rng.uniform(0.4, rw - PROC_DOOR_W - 0.4)))
    x_rooms = lobby_w + T
    x_end = _q(x_rooms + n_slots * pitch - T)

    # Rows bottom to top: (interior y0, flip = corridor above the row).
    rows: list[tuple[float, bool]] = []
    corridors: list[tuple[float, float]] = []
    y = 0.0
    for _ in range(2 if two else 1):
        # A row below the corridor (its doors face up), the corridor, a row above it; a second
        # corridor's lower row stands back to back with the first corridor's upper row.
        rows.append((y, True))
        y = _q(y + depth + T)
        corridors.append((y, _q(y + cw)))
        y = _q(y + cw + T)
        rows.append((y, False))
        y = _q(y + depth + T)
    height = _q(y - T)

    # Slots: every row has n_slots rooms; one pair of neighbours becomes the kitchen.
    k_row = int(rng.integers(len(rows)))
    k_slot = int(rng.integers(n_slots - 1))
    slots: list[_RoomSlot] = []
    kitchen: _RoomSlot | None = None
    n_room = 0
    for r, (ry, flip) in enumerate(rows):
        s = 0
        while s < n_slots:
            x0 = _q(x_rooms + s * pitch)
            if r == k_row and s == k_slot:
                kitchen = _RoomSlot("kitchen", "kitchen", x0, ry, _q(2 * pitch - T), depth, flip)
                s += 2
                continue
            n_room += 1
            slots.append(_RoomSlot(f"r{n_room:02d}", "room", x0, ry, rw, depth, flip))
            s += 1
    assert kitchen is not None

    # Designs: (layout, appearance) per room. Twin groups share both.
    n = len(slots)
    order = [int(i) for i in rng.permutation(n)]
    n_groups = 2 if n < 12 else 3
    design: dict[int, tuple[int, int]] = {}
    n_layout = n_look = 0
    bases: list[tuple[int, int]] = []
    i = 0
    for _ in range(n_groups):
        size = 3 if rng.random() < 0.3 else 2
        for _ in range(size):
            design[order[i]] = (n_layout, n_look)
            i += 1
        bases.append((n_layout, n_look))
        n_layout, n_look = n_layout + 1, n_look + 1
    for k, j in enumerate(order[i:]):
        base = bases[int(rng.integers(len(bases)))]
        what = k % 3
        if what == 0:  # same furniture as a twin group, other walls
            design[j] = (base[0], n_look)
            n_look += 1
        elif what == 1:  # same walls as a twin group, other furniture
            design[j] = (n_layout, base[1])
            n_layout += 1
        else:
            design[j] = (n_layout, n_look)
            n_layout, n_look = n_layout + 1, n_look + 1
    faces = _room_faces(rw, depth, door_x)
    layouts = [_furniture_layout(b, rw, depth, door_x) for _ in range(n_layout)]
    floors = [b.floors["carpet"], b.carpet2, b.floors["lino"]]
    looks = [_appearance(b, faces, floors[int(rng.integers(len(floors)))]) for _ in range(n_look)]

    floor_cell = PROC_GRID
    fnx, fny = int(round(x_end / floor_cell)) + 2, int(round(height / floor_cell)) + 2
    fl = np.full((fny, fnx), b.floors["tiles"], dtype=np.int64)

    def floor_box(box: tuple[float, float, float, float], tex: int) -> None:
        c0, r0 = int(round(box[0] / floor_cell)) + 1, int(round(box[1] / floor_cell)) + 1
        c1, r1 = int(round(box[2] / floor_cell)) + 1, int(round(box[3] / floor_cell)) + 1
        fl[r0:r1, c0:c1] = tex

    def room_walls(slot: _RoomSlot, walls: list[list[int]]) -> None:
        for (fa, fb), ids in zip(_room_faces(slot.w, slot.d, door_x), walls, strict=True):
            b.face_ids(slot.to_map(*fa), slot.to_map(*fb), ids)

    def put(slot: _RoomSlot, pieces: list[_Piece]) -> None:
        for p in pieces:
            cx, cy = slot.to_map(p.cx, p.cy)
            b.furniture.append(
                Prism.box(f"{slot.id}-{p.name}", cx, cy, p.w, p.d, p.yaw + slot.yaw, p.h, p.tex, p.movable)
            )

    for j, slot in enumerate(slots):
        lay, look = design[j]
        room_walls(slot, looks[look]["walls"])
        put(slot, layouts[lay])
        floor_box(slot.box, int(looks[look]["floor"]))

    # Kitchen: counters along the back wall, a fridge, a table; tiles and stripes.
    kfaces = _room_faces(kitchen.w, kitchen.d, door_x)
    kwalls = [
        [b.pick("stripes"), b.pick("cabinets")] if k < 5 else [b.pick("plain")] for k in range(len(kfaces))
    ]
    room_walls(kitchen, kwalls)
    kw = kitchen.w
    kitchen_pieces = [
        _Piece("counter", _q(kw / 2), _q(depth - 0.3), _q(kw - 1.6), 0.6, 0.0, 0.9, "cabinet", b.furn["cabinet"][0], False),
        _Piece("fridge", 0.4, _q(depth - 0.4), 0.7, 0.7, 0.0, 1.8, "locker", b.furn["locker"][1], False),
        _Piece("table", _q(kw / 2 + float(rng.uniform(-0.5, 0.5))), _q(depth / 2 + 0.3), 1.2, 1.2, 0.0, 0.75, "desk", b.furn["desk"][1], True),
        _Piece("bin", _q(kw - 0.35), 1.6, 0.4, 0.4, 0.0, 0.7, "box", b.furn["box"][0], True),
    ]  # fmt: skip
    put(kitchen, kitchen_pieces)
    floor_box(kitchen.box, b.floors["tiles"])

    # Corridor walls: the row faces on the corridor side, open at the doors.
    def row_doors(ry: float, flip: bool) -> list[tuple[float, float]]:
        out = []
        for slot in [*slots, kitchen]:
            if abs(slot.y0 - ry) < 1e-6:
                a, c = slot.to_map(door_x, 0.0)[0], slot.to_map(door_x + PROC_DOOR_W, 0.0)[0]
                out.append((min(a, c), max(a, c)))
        return sorted(out)

    def corridor_kinds(mid: NDArray[np.float64], normal: NDArray[np.float64], i: int) -> str:
        return _CORRIDOR_PATTERN[int((mid[0] - lobby_w) // 2.0) % len(_CORRIDOR_PATTERN)]

    for ry, flip in rows:
        yc = _q(ry + depth + T) if flip else _q(ry - T)
        cuts = [(lobby_w, lobby_w), *row_doors(ry, flip), (x_end, x_end)]
        for (_, a), (c, _) in zip(cuts[:-1], cuts[1:], strict=True):
            if c - a < 1e-6:
                continue
            # Seen from the corridor: above a flipped row the corridor is at +y.
            b.face((c, yc), (a, yc), corridor_kinds) if flip else b.face((a, yc), (c, yc), corridor_kinds)
    for c0, c1 in corridors:
        b.face((x_end, c1), (x_end, c0), ["window"])  # the corridor's east end
        floor_box((lobby_w, c0, x_end, c1), b.floors["tiles"])

    # Lobby: windows west, brick and colour walls, a reception desk, sofas, plants, a pillar.
    b.face((0.0, 0.0), (0.0, height), ["window", "window", "brick", "window"])
    b.face((0.0, height), (lobby_w, height), ["colour", "poster", "brick"])
    b.face((lobby_w, 0.0), (0.0, 0.0), ["brick", "poster", "colour"])
    solid = [(0.0, height)]
    for c0, c1 in corridors:
        nxt = []
        for a, c in solid:
            if c0 > a:
                nxt.append((a, min(c, c0)))
            if c1 < c:
                nxt.append((max(a, c1), c))
        solid = nxt
    for a, c in solid:
        b.face((lobby_w, c), (lobby_w, a), ["whiteboard", "poster", "door"])
    cy_a = 0.5 * (corridors[0][0] + corridors[0][1])
    px, py = _q(lobby_w * 0.35), _q(cy_a + (1.8 if cy_a + 2.6 < height else -1.8))
    b.box(px - 0.25, py - 0.25, px + 0.25, py + 0.25, ["colour", "brick", "colour", "poster"])
    f = b.add_furniture
    f("lobby-reception", _q(lobby_w * 0.6), _q(height - 0.9), 2.4, 0.7, 0.0, 1.05, "desk")
    f("lobby-sofa-1", 0.55, _q(height * 0.25), 0.8, 1.8, 0.0, 0.8, "sofa", movable=True)
    f("lobby-sofa-2", _q(lobby_w * 0.5), 0.55, 1.8, 0.8, 0.0, 0.8, "sofa")
    f("lobby-plant", _q(lobby_w - 0.5), _q(height - 0.5), 0.5, 0.5, 0.0, 1.4, "box", movable=True)
    f("lobby-shelf", 0.3, _q(height * 0.7), 0.4, 1.6, 0.0, 1.9, "bookcase")
    floor_box((0.0, 0.0, lobby_w, height), b.floors["lino"])

    # Places: twins share (layout, appearance).
    places: list[Place] = []
    for j, slot in enumerate(slots):
        lay, look = design[j]
        twins = tuple(slots[k].id for k in range(n) if k != j and design[k] == (lay, look))
        geo = tuple(slots[k].id for k in range(n) if design[k][0] == lay and design[k][1] != look)
        app = tuple(slots[k].id for k in range(n) if design[k][1] == look and design[k][0] != lay)
        places.append(Place(slot.id, "room", slot.box, twins, geo, app))
    places.append(Place("kitchen", "kitchen", kitchen.box))
    places.append(Place("lobby", "lobby", (0.0, 0.0, lobby_w, height)))
    for c, (c0, c1) in enumerate(corridors):
        places.append(Place(f"corridor-{'ab'[c]}", "corridor", (lobby_w, c0, x_end, c1)))

    floor = FloorModel(fl, floor_cell, (-floor_cell, -floor_cell))
    return World(
        "procedural",
        b.structure(),
        b.furniture,
        b.tb.build(),
        floor,
        b.ceiling,
        b.person,
        b.furn,
        (_q(lobby_w / 2), _q(cy_a), 0.0),
        # 2.5 m < every room's inner width and depth: the tour has a waypoint in every room.
        route=RouteParams(spacing=2.5, spin_every=2),
        places=places,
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
    b = _Builder(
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
    out = World(
        name,
        structure,
        b.furniture,
        b.tb.build(),
        floor,
        b.ceiling,
        b.person,
        b.furn,
        (float(sx), float(sy), 0.0),
        # Big maps get a sparser tour so that a mapping run stays around 20-30 minutes.
        route=RouteParams(
            spacing=float(np.clip(np.sqrt(big.sum() * res * res / 100.0), 2.0, 4.0)), spin_every=2
        ),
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
