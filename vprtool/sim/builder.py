"""Collecting a simulated world: wall faces in 2 m panels and furniture boxes, each with a
texture drawn from small per-kind pools (so the same poster, door or window appears in several
places), and the :class:`vprtool.sim.world.World` they make. Used by the built-in, procedural
and map worlds. Coordinates in ``map``, metres and radians.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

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
from vprtool.sim.world import FloorModel, GridStructure, Prism, RouteParams, SegmentStructure, World

__all__ = ["N_PEOPLE_TEX", "POOLS", "KindFn", "WorldBuilder"]

N_PEOPLE_TEX = 6
#: Textures per wall kind of the built-in worlds (the lab's and office's; others adjust a few).
POOLS: dict[str, int] = {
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
}

KindFn = Callable[[NDArray[np.float64], NDArray[np.float64], int], str]


class WorldBuilder:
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

    def finish(
        self,
        name: str,
        floor: FloorModel,
        start: tuple[float, float, float],
        route: RouteParams,
        structure: SegmentStructure | GridStructure | None = None,
        **extra: Any,
    ) -> World:
        """The world of the collected walls (or ``structure``), furniture and textures, with
        its floor, mapping start pose (``map``, m/rad) and route; ``extra``: more World fields."""
        return World(
            name,
            self.structure() if structure is None else structure,
            self.furniture,
            self.tb.build(),
            floor,
            self.ceiling,
            self.person,
            self.furn,
            start,
            route=route,
            **extra,
        )
