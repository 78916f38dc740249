"""Planar world model: full-height structure (walls), furniture prisms and people.

The structure is wall segments or grid cells behind one ray-casting interface
(:mod:`vprtool.sim.structure`; its classes are importable from here too).

Furniture are vertical prisms (closed polygons with a height); people are vertical cylinders.
The lidar sees everything taller than its mounting height; the camera sees walls full-height
(floor to ceiling) and furniture/people up to their own height. Frames: all coordinates are in
the world frame, which *is* the ``map`` frame of the simulated runs (metres, radians).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from vprtool.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from vprtool.sim import raycast
from vprtool.sim.structure import (
    GridStructure,
    SegmentStructure,
    SurfaceHits,
    dirs_xy,
    mark_segments,
    point_segment_distance,
)
from vprtool.sim.textures import TextureAtlas

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

# Hit kinds returned by Scene.cast_all.
NONE, STRUCTURE, FURNITURE, PERSON = 0, 1, 2, 3

__all__ = [
    "FURNITURE", "NONE", "PERSON", "STRUCTURE", "FloorModel", "GridStructure", "Person", "Place", "Prism",
    "RouteParams", "Scene", "SegmentStructure", "SurfaceHits", "World", "interior_mask", "merge_hits",
]  # fmt: skip


@dataclass
class Prism:
    """A piece of furniture: closed footprint polygon (K, 2), CCW, world frame; height (m)."""

    name: str
    polygon: F64
    height: float
    tex: int
    movable: bool = False

    def __post_init__(self) -> None:
        self.polygon = np.asarray(self.polygon, dtype=np.float64).reshape(-1, 2)

    @staticmethod
    def box(
        name: str,
        cx: float,
        cy: float,
        w: float,
        d: float,
        yaw: float,
        height: float,
        tex: int,
        movable: bool = False,
    ) -> Prism:
        """A ``w`` × ``d`` m box centred at (cx, cy), rotated by ``yaw`` (rad)."""
        hx, hy = w / 2.0, d / 2.0
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = np.cos(yaw), np.sin(yaw)
        pts = np.stack(
            [cx + c * local[:, 0] - s * local[:, 1], cy + s * local[:, 0] + c * local[:, 1]], axis=1
        )
        return Prism(name, pts, height, tex, movable)

    @property
    def centroid(self) -> F64:
        return np.asarray(self.polygon.mean(axis=0), dtype=np.float64)

    @property
    def radius(self) -> float:
        return float(np.max(np.hypot(*(self.polygon - self.centroid).T)))

    def segments(self) -> tuple[F64, F64, F64]:
        """Edges ``p0 → p1`` and the texture coordinate at each ``p0`` (perimeter metres)."""
        p0 = self.polygon
        p1 = np.roll(self.polygon, -1, axis=0)
        length = np.hypot(*(p1 - p0).T)
        u0 = np.concatenate([[0.0], np.cumsum(length)[:-1]])
        return p0, p1, u0

    def moved(self, dx: float, dy: float, dyaw: float) -> Prism:
        """A copy rotated by ``dyaw`` about its centroid and shifted by (dx, dy)."""
        c0 = self.centroid
        q = self.polygon - c0
        c, s = np.cos(dyaw), np.sin(dyaw)
        rot = np.stack([c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1]], axis=1)
        return replace(self, polygon=rot + c0 + np.array([dx, dy]))

    def contains(self, pts: np.ndarray) -> NDArray[np.bool_]:
        """Points (…, 2) inside the (convex or simple) footprint (even-odd rule)."""
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        x, y = p[:, 0:1], p[:, 1:2]
        a = self.polygon
        b = np.roll(a, -1, axis=0)
        cond = (a[None, :, 1] > y) != (b[None, :, 1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = a[None, :, 0] + (y - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (
                b[None, :, 1] - a[None, :, 1]
            )
        return np.asarray((np.sum(cond & (x < xint), axis=1) % 2) == 1)


@dataclass
class Person:
    """A person as a vertical cylinder at (x, y), world frame."""

    x: float
    y: float
    radius: float = 0.22
    height: float = 1.75
    tex: int = 0


@dataclass
class FloorModel:
    """Floor material (a texture index) per ``cell`` metres square, from ``origin`` (x, y)."""

    tex: I64
    cell: float
    origin: tuple[float, float]
    period_m: float = 2.0

    def lookup(self, x: F64, y: F64) -> I64:
        c = np.clip(np.floor((x - self.origin[0]) / self.cell).astype(np.int64), 0, self.tex.shape[1] - 1)
        r = np.clip(np.floor((y - self.origin[1]) / self.cell).astype(np.int64), 0, self.tex.shape[0] - 1)
        return np.asarray(self.tex[r, c], dtype=np.int64)


# ============================================================================ scene


@dataclass
class Scene:
    """What the sensors see at one instant: structure + furniture + people."""

    structure: SegmentStructure | GridStructure
    furniture: list[Prism]
    people: list[Person] = field(default_factory=list)
    wall_height: float = 2.5

    def __post_init__(self) -> None:
        self._compile()

    def _compile(self) -> None:
        p0s, p1s, u0s, own = [], [], [], []
        for k, pr in enumerate(self.furniture):
            a, b, u0 = pr.segments()
            p0s.append(a)
            p1s.append(b)
            u0s.append(u0)
            own.append(np.full(a.shape[0], k))
        if p0s:
            self._fp0 = np.concatenate(p0s)
            self._fp1 = np.concatenate(p1s)
            self._fu0 = np.concatenate(u0s)
            self._fown = np.concatenate(own).astype(np.int64)
        else:
            self._fp0 = self._fp1 = np.zeros((0, 2))
            self._fu0 = np.zeros(0)
            self._fown = np.zeros(0, dtype=np.int64)
        e = self._fp1 - self._fp0
        ln = np.maximum(np.hypot(e[:, 0], e[:, 1]), 1e-12)
        self._flen = ln
        self._fnorm = np.stack([-e[:, 1], e[:, 0]], axis=1) / ln[:, None]
        self._fstart = np.concatenate([[0], np.cumsum([p.polygon.shape[0] for p in self.furniture])]).astype(
            np.int64
        )
        self._fheight = np.array([p.height for p in self.furniture], dtype=np.float64)
        self._ftex = np.array([p.tex for p in self.furniture], dtype=np.int64)

    def cast_furniture(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        max_range: float = np.inf,
        min_height: float = 0.0,
        only: int | None = None,
    ) -> SurfaceHits:
        """Nearest furniture hit (``index`` = furniture number); ``only`` restricts to one piece."""
        d = dirs_xy(dirs)
        if self._fp0.shape[0] == 0:
            return SurfaceHits.empty(d.shape[0])
        sel = np.ones(self._fp0.shape[0], dtype=bool)
        if np.isfinite(max_range) and only is None:
            o = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
            lo, hi = o.min(axis=0), o.max(axis=0)
            c = 0.5 * (lo + hi)
            r = 0.5 * float(np.hypot(*(hi - lo)))
            sel &= point_segment_distance(c, self._fp0, self._fp1) <= max_range + r
        if only is not None:
            sel &= self._fown == only
        if min_height > 0.0:
            sel &= self._fheight[self._fown] > min_height
        idx = np.nonzero(sel)[0]
        if idx.size == 0:
            return SurfaceHits.empty(d.shape[0])
        h = raycast.cast_segments(origins, d, self._fp0[idx], self._fp1[idx], max_range)
        hit = h.index >= 0
        seg = idx[np.maximum(h.index, 0)]
        u = self._fu0[seg] + h.s * self._flen[seg]
        cos = np.abs(d[:, 0] * self._fnorm[seg, 0] + d[:, 1] * self._fnorm[seg, 1])
        own = self._fown[seg]
        return SurfaceHits(
            h.t, np.where(hit, self._ftex[own], -1), u, np.where(hit, cos, 1.0), np.where(hit, own, -1)
        )

    def cast_people(
        self, origins: np.ndarray, dirs: np.ndarray, max_range: float = np.inf, only: int | None = None
    ) -> SurfaceHits:
        """Nearest person hit (``index`` = person number); ``u`` = arc length around the body."""
        d = dirs_xy(dirs)
        people = self.people if only is None else [self.people[only]]
        if not people:
            return SurfaceHits.empty(d.shape[0])
        c = np.array([[p.x, p.y] for p in people])
        r = np.array([p.radius for p in people])
        h = raycast.cast_circles(origins, d, c, r, max_range)
        hit = h.index >= 0
        k = np.maximum(h.index, 0)
        tex = np.array([p.tex for p in people], dtype=np.int64)[k]
        u = (h.angle + np.pi) * r[k]
        # Normal of a cylinder points from the centre to the hit point.
        cos = np.abs(np.cos(h.angle) * d[:, 0] + np.sin(h.angle) * d[:, 1])
        idx = h.index if only is None else np.where(hit, only, -1)
        return SurfaceHits(h.t, np.where(hit, tex, -1), u, np.where(hit, cos, 1.0), idx)

    def cast_static(
        self, origins: np.ndarray, dirs: np.ndarray, max_range: float = np.inf, min_height: float = 0.0
    ) -> tuple[SurfaceHits, NDArray[np.int8]]:
        """Nearest hit over the structure and the furniture taller than ``min_height`` (no people)."""
        best = self.structure.cast(origins, dirs, max_range)
        kind = np.where(np.isfinite(best.t), STRUCTURE, NONE).astype(np.int8)
        return merge_hits(best, kind, self.cast_furniture(origins, dirs, max_range, min_height), FURNITURE)

    def cast_all(
        self, origins: np.ndarray, dirs: np.ndarray, max_range: float = np.inf, min_height: float = 0.0
    ) -> tuple[SurfaceHits, NDArray[np.int8]]:
        """Nearest hit over structure, furniture taller than ``min_height`` and people.

        Returns the hits and the kind per ray (NONE, STRUCTURE, FURNITURE, PERSON). This is what
        a planar lidar at height ``min_height`` sees.
        """
        best, kind = self.cast_static(origins, dirs, max_range, min_height)
        if not self.people:
            return best, kind
        return merge_hits(best, kind, self.cast_people(origins, dirs, max_range), PERSON)


def merge_hits(
    best: SurfaceHits, kind: NDArray[np.int8], other: SurfaceHits, other_kind: int
) -> tuple[SurfaceHits, NDArray[np.int8]]:
    """Per ray, keep whichever of two hit sets is nearer (``kind`` records which)."""
    closer = other.t < best.t
    if not np.any(closer):
        return best, kind
    out = SurfaceHits(
        np.where(closer, other.t, best.t),
        np.where(closer, other.tex, best.tex),
        np.where(closer, other.u, best.u),
        np.where(closer, other.cos, best.cos),
        np.where(closer, other.index, best.index),
    )
    return out, np.where(closer, other_kind, kind).astype(np.int8)


# ============================================================================ world


@dataclass
class RouteParams:
    """How the mapping run covers a world: waypoint spacing (m), spin at every k-th waypoint."""

    spacing: float = 2.0
    spin_every: int = 1  # 0: never spin
    clearance: float = 0.45
    max_waypoints: int | None = None  # keep only the first k waypoints of the tour (short test runs)


@dataclass(frozen=True)
class Place:
    """A named region of a world: an axis-aligned box ``(x0, y0, x1, y1)`` in ``map`` (m).

    ``kind``: "room" | "corridor" | "lobby" | "kitchen". ``twin_of``: ids of the places identical
    to this one in geometry *and* appearance (up to a rigid motion): from inside, truly
    indistinguishable. ``same_geometry_as``: same walls and furniture, other textures;
    ``same_appearance_as``: same textures, other furniture layout.
    """

    id: str
    kind: str
    box: tuple[float, float, float, float]
    twin_of: tuple[str, ...] = ()
    same_geometry_as: tuple[str, ...] = ()
    same_appearance_as: tuple[str, ...] = ()

    def contains(self, xy: F64) -> NDArray[np.bool_]:
        """Which points (…, 2) lie inside the box."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        x0, y0, x1, y1 = self.box
        return np.asarray((p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1))

    def to_dict(self) -> dict[str, object]:
        return {
            "room_id": self.id,
            "kind": self.kind,
            "box": [round(float(v), 6) for v in self.box],
            "twin_of": list(self.twin_of),
            "same_geometry_as": list(self.same_geometry_as),
            "same_appearance_as": list(self.same_appearance_as),
        }


@dataclass
class World:
    """A simulated environment: static structure and furniture, textures, where runs start.

    ``start_pose`` (x, y, yaw) is where the mapping run begins (map frame). ``places``: named
    regions (rooms, corridors) where a world defines them (the procedural world), else empty.
    """

    name: str
    structure: SegmentStructure | GridStructure
    furniture: list[Prism]
    atlas: TextureAtlas
    floor: FloorModel
    ceiling_tex: int
    person_tex: list[int]
    furniture_tex: dict[str, list[int]]
    start_pose: tuple[float, float, float]
    wall_height: float = 2.5
    route: RouteParams = field(default_factory=RouteParams)
    # Map worlds: the source map's known-free cells (same lattice as the structure grid).
    known_free: NDArray[np.bool_] | None = None
    places: list[Place] = field(default_factory=list)

    def place_at(self, xy: F64) -> Place | None:
        """The first place whose box contains the point (x, y), or None."""
        for p in self.places:
            if bool(p.contains(xy)[0]):
                return p
        return None

    def scene(self, furniture: list[Prism] | None = None, people: list[Person] | None = None) -> Scene:
        return Scene(
            self.structure,
            list(self.furniture if furniture is None else furniture),
            list(people or []),
            self.wall_height,
        )

    def bounds(self) -> tuple[float, float, float, float]:
        xs = [self.structure.bounds()]
        for p in self.furniture:
            xs.append(
                (
                    float(p.polygon[:, 0].min()),
                    float(p.polygon[:, 1].min()),
                    float(p.polygon[:, 0].max()),
                    float(p.polygon[:, 1].max()),
                )
            )
        a = np.array(xs)
        return (float(a[:, 0].min()), float(a[:, 1].min()), float(a[:, 2].max()), float(a[:, 3].max()))

    def truth_grid(
        self, resolution: float = 0.05, furniture: list[Prism] | None = None, margin: float = 0.5
    ) -> OccupancyGrid:
        """The true occupancy: walls and furniture occupied, the space reachable from
        ``start_pose`` free, everything else unknown.

        Segment worlds: axis-aligned at ``resolution``. Map worlds: the source map's lattice
        (its resolution and origin), free only where the source map is known free.
        """
        if isinstance(self.structure, GridStructure):
            return self._grid_truth(furniture)
        x0, y0, x1, y1 = self.bounds()
        ox = np.floor((x0 - margin) / resolution) * resolution
        oy = np.floor((y0 - margin) / resolution) * resolution
        w = int(np.ceil((x1 + margin - ox) / resolution))
        h = int(np.ceil((y1 + margin - oy) / resolution))
        occ = np.zeros((h, w), dtype=bool)
        self.structure.rasterize(occ, resolution, (ox, oy))
        for p in self.furniture if furniture is None else furniture:
            _fill_polygon(occ, resolution, (ox, oy), p.polygon)
        free = interior_mask(occ, resolution, (ox, oy), self.start_pose[:2])
        data = np.full((h, w), UNKNOWN, dtype=np.int16)
        data[free] = FREE
        data[occ] = OCCUPIED
        return OccupancyGrid(data, resolution, (float(ox), float(oy), 0.0))

    def _grid_truth(self, furniture: list[Prism] | None) -> OccupancyGrid:
        st = self.structure
        assert isinstance(st, GridStructure)
        occ = st.occupied.copy()
        g = OccupancyGrid(np.zeros(occ.shape, dtype=np.int16), st.resolution, st.origin)
        for p in self.furniture if furniture is None else furniture:
            cells = g.world_to_cell_float(p.polygon)
            _fill_polygon(occ, 1.0, (0.0, 0.0), cells)
        free0 = ~occ if self.known_free is None else (self.known_free & ~occ)
        sc = g.world_to_cell(np.asarray(self.start_pose[:2]))
        lab, _ = ndimage.label(free0)
        start_label = lab[int(sc[1]), int(sc[0])]
        if start_label == 0:
            raise ValueError("start pose is not in free space")
        data = np.full(occ.shape, UNKNOWN, dtype=np.int16)
        data[lab == start_label] = FREE
        data[occ] = OCCUPIED
        return OccupancyGrid(data, st.resolution, st.origin)


def interior_mask(
    occ: NDArray[np.bool_], resolution: float, origin: tuple[float, float], seed_xy: tuple[float, float] | F64
) -> NDArray[np.bool_]:
    """Free cells 4-connected to the cell containing ``seed_xy`` (the reachable interior)."""
    lab, _ = ndimage.label(~occ)
    c = int(np.floor((seed_xy[0] - origin[0]) / resolution))
    r = int(np.floor((seed_xy[1] - origin[1]) / resolution))
    if not (0 <= r < occ.shape[0] and 0 <= c < occ.shape[1]) or occ[r, c]:
        raise ValueError("seed point is outside the grid or inside an obstacle")
    return np.asarray(lab == lab[r, c])


def _fill_polygon(occ: NDArray[np.bool_], resolution: float, origin: tuple[float, float], poly: F64) -> None:
    import cv2

    shift = 4
    pts = np.round(((poly - np.asarray(origin)) / resolution - 0.5) * (1 << shift)).astype(np.int32)
    buf = occ.astype(np.uint8)
    cv2.fillPoly(buf, [pts.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=shift)
    mark_segments(occ, resolution, origin, poly, np.roll(poly, -1, axis=0))
    occ |= buf.astype(bool)
