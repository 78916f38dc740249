"""The ``procedural`` world: a new office floor plan per seed, with rooms that are exact twins
(geometry and appearance), rooms that share only their furniture layout, and rooms that share
only their wall textures (:func:`procedural_world`). ``World.places`` names every room.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vprtool.sim.builder import WorldBuilder
from vprtool.sim.textures import WALL_W_M
from vprtool.sim.world import FloorModel, Place, Prism, RouteParams, World

__all__ = ["procedural_world"]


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
    b: WorldBuilder, faces: list[tuple[tuple[float, float], tuple[float, float]]], floor: int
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


def _furniture_layout(b: WorldBuilder, w: float, d: float, door_x: float) -> list[_Piece]:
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
    b = WorldBuilder(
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
    return b.finish(
        "procedural",
        floor,
        (_q(lobby_w / 2), _q(cy_a), 0.0),
        # 2.5 m < every room's inner width and depth: the tour has a waypoint in every room.
        route=RouteParams(spacing=2.5, spin_every=2),
        places=places,
    )
