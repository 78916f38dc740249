"""What a ray hits of a world's full-height structure (its walls), behind one interface,
``cast(origins, dirs, max_range) -> SurfaceHits``:

- :class:`SegmentStructure` — wall segments (the built-in and procedural worlds), exact.
- :class:`GridStructure` — occupied cells of an occupancy grid (``willow`` or any map_server
  map), by DDA; wall faces are the occupied cells' boundaries, with a texture per 2 m tile and
  a texture coordinate along the locally estimated wall direction.

Coordinates in the world (= ``map``) frame, metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from vprtool.sim import raycast

__all__ = [
    "GridStructure",
    "SegmentStructure",
    "SurfaceHits",
    "dirs_xy",
    "mark_segments",
    "point_segment_distance",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass
class SurfaceHits:
    """What each ray hit first: distance ``t`` (m, inf = nothing), texture index ``tex`` (-1),
    texture coordinate ``u`` (metres along the surface), ``cos`` = |cos| of the angle between
    the ray and the surface normal (1 = head-on), ``index`` (segment/cell/object id, -1)."""

    t: F64
    tex: I64
    u: F64
    cos: F64
    index: I64

    @staticmethod
    def empty(n: int) -> SurfaceHits:
        return SurfaceHits(
            np.full(n, np.inf),
            np.full(n, -1, dtype=np.int64),
            np.zeros(n),
            np.ones(n),
            np.full(n, -1, dtype=np.int64),
        )

    def take(self, rays: slice | I64) -> SurfaceHits:
        """The hits of the rays ``rays`` (a slice or index array)."""
        return SurfaceHits(self.t[rays], self.tex[rays], self.u[rays], self.cos[rays], self.index[rays])


def dirs_xy(dirs: np.ndarray) -> F64:
    """Ray directions as an (N, 2) float array (x, y per ray)."""
    return np.asarray(dirs, dtype=np.float64).reshape(-1, 2)


# ============================================================================ structure


@dataclass
class SegmentStructure:
    """Full-height walls as segments ``p0 → p1`` (M, 2), with a texture per segment and the
    texture coordinate ``u0`` (m) at ``p0`` (so a wall split into pieces keeps one pattern)."""

    p0: F64
    p1: F64
    tex: I64
    u0: F64

    def __post_init__(self) -> None:
        self.p0 = np.asarray(self.p0, dtype=np.float64).reshape(-1, 2)
        self.p1 = np.asarray(self.p1, dtype=np.float64).reshape(-1, 2)
        self.tex = np.asarray(self.tex, dtype=np.int64).reshape(-1)
        self.u0 = np.asarray(self.u0, dtype=np.float64).reshape(-1)
        e = self.p1 - self.p0
        self.length = np.hypot(e[:, 0], e[:, 1])
        self.normal = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.maximum(self.length, 1e-12)[:, None]

    @property
    def size(self) -> int:
        return int(self.p0.shape[0])

    def bounds(self) -> tuple[float, float, float, float]:
        pts = np.concatenate([self.p0, self.p1])
        return (
            float(pts[:, 0].min()),
            float(pts[:, 1].min()),
            float(pts[:, 0].max()),
            float(pts[:, 1].max()),
        )

    def _cull(self, origins: np.ndarray, max_range: float) -> I64:
        """Indices of segments that can be reached within ``max_range`` from any origin."""
        if not np.isfinite(max_range):
            return np.arange(self.size)
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
        lo, hi = o.min(axis=0), o.max(axis=0)
        c = 0.5 * (lo + hi)
        r = 0.5 * float(np.hypot(*(hi - lo)))
        d = point_segment_distance(c, self.p0, self.p1)
        return np.nonzero(d <= max_range + r)[0]

    def cast(self, origins: np.ndarray, dirs: np.ndarray, max_range: float = np.inf) -> SurfaceHits:
        d = dirs_xy(dirs)
        idx = self._cull(origins, max_range)
        if idx.size == 0:
            return SurfaceHits.empty(d.shape[0])
        h = raycast.cast_segments(origins, d, self.p0[idx], self.p1[idx], max_range)
        hit = h.index >= 0
        seg = np.where(hit, idx[np.maximum(h.index, 0)], -1)
        sg = np.maximum(seg, 0)
        u = self.u0[sg] + h.s * self.length[sg]
        cos = np.abs(d[:, 0] * self.normal[sg, 0] + d[:, 1] * self.normal[sg, 1])
        return SurfaceHits(h.t, np.where(hit, self.tex[sg], -1), u, np.where(hit, cos, 1.0), seg)

    def rasterize(self, occ: NDArray[np.bool_], resolution: float, origin: tuple[float, float]) -> None:
        """Mark every cell a wall passes through (in place)."""
        mark_segments(occ, resolution, origin, self.p0, self.p1)


@dataclass
class GridStructure:
    """Full-height walls = occupied cells of a grid (``occupied[row, col]``, row 0 at the bottom).

    ``tile_tex[tr, tc]``: texture of the walls in 2 m tile (tr, tc); ``tangent[row, col]``:
    angle (rad, in [0, pi)) of the local wall direction, used for the texture coordinate
    and the incidence shading.
    """

    occupied: NDArray[np.bool_]
    resolution: float
    origin: tuple[float, float, float]
    tile_tex: I64
    tile_cells: int
    tangent: F64

    @staticmethod
    def from_occupancy(
        occupied: NDArray[np.bool_],
        resolution: float,
        origin: tuple[float, float, float],
        tile_tex: I64,
        tile_m: float = 2.0,
    ) -> GridStructure:
        occ = np.asarray(occupied, dtype=bool)
        tile_cells = max(1, int(round(tile_m / resolution)))
        o = (float(origin[0]), float(origin[1]), float(origin[2]))
        return GridStructure(occ, float(resolution), o, np.asarray(tile_tex), tile_cells, _wall_tangents(occ))

    def __post_init__(self) -> None:
        self._dist: NDArray[np.float32] | None = None

    def bounds(self) -> tuple[float, float, float, float]:
        h, w = self.occupied.shape
        ox, oy, _ = self.origin
        return (ox, oy, ox + w * self.resolution, oy + h * self.resolution)

    def cast(self, origins: np.ndarray, dirs: np.ndarray, max_range: float = np.inf) -> SurfaceHits:
        d = dirs_xy(dirs)
        n = d.shape[0]
        h, w = self.occupied.shape
        rng_cap = max_range if np.isfinite(max_range) else float(np.hypot(h, w) * self.resolution)
        if self._dist is None:
            self._dist = raycast.grid_distance_cells(self.occupied)
        g = raycast.cast_grid(self.occupied, self.resolution, self.origin, origins, d, rng_cap, self._dist)
        hit = g.row >= 0
        out = SurfaceHits.empty(n)
        out.t = g.t
        if not np.any(hit):
            return out
        r, c = g.row[hit], g.col[hit]
        tr, tc = r // self.tile_cells, c // self.tile_cells
        out.tex[hit] = self.tile_tex[
            np.minimum(tr, self.tile_tex.shape[0] - 1), np.minimum(tc, self.tile_tex.shape[1] - 1)
        ]
        o = np.asarray(origins, dtype=np.float64)
        o = np.broadcast_to(o.reshape(-1, 2), (n, 2)) if o.size == 2 else o.reshape(-1, 2)
        p = o[hit] + g.t[hit, None] * d[hit]
        ang = self.tangent[r, c] + self.origin[2]
        tx, ty = np.cos(ang), np.sin(ang)
        out.u[hit] = p[:, 0] * tx + p[:, 1] * ty
        out.cos[hit] = np.abs(d[hit, 0] * (-ty) + d[hit, 1] * tx)
        out.index[hit] = r * w + c
        return out

    def rasterize(self, occ: NDArray[np.bool_], resolution: float, origin: tuple[float, float]) -> None:
        """Mark occupied cells into another grid of the same orientation (in place)."""
        rows, cols = np.nonzero(self.occupied)
        if rows.size == 0:
            return
        ox, oy, oyaw = self.origin
        u = (cols + 0.5) * self.resolution
        v = (rows + 0.5) * self.resolution
        c, s = np.cos(oyaw), np.sin(oyaw)
        x = ox + c * u - s * v
        y = oy + s * u + c * v
        cc = np.floor((x - origin[0]) / resolution).astype(np.int64)
        rr = np.floor((y - origin[1]) / resolution).astype(np.int64)
        ok = (cc >= 0) & (cc < occ.shape[1]) & (rr >= 0) & (rr < occ.shape[0])
        occ[rr[ok], cc[ok]] = True


def _wall_tangents(occ: NDArray[np.bool_]) -> F64:
    """Local wall direction per cell from the smoothed structure tensor (sign-free, [0, pi))."""
    f = ndimage.gaussian_filter(occ.astype(np.float64), 1.0)
    gy = ndimage.sobel(f, axis=0)
    gx = ndimage.sobel(f, axis=1)
    jxx = ndimage.gaussian_filter(gx * gx, 2.0)
    jyy = ndimage.gaussian_filter(gy * gy, 2.0)
    jxy = ndimage.gaussian_filter(gx * gy, 2.0)
    normal = 0.5 * np.arctan2(2.0 * jxy, jxx - jyy)
    return np.asarray(np.mod(normal + np.pi / 2.0, np.pi), dtype=np.float64)


def point_segment_distance(c: F64, p0: F64, p1: F64) -> F64:
    """Distance (m) from the point ``c`` to each segment ``p0[i] → p1[i]``."""
    e = p1 - p0
    ll = np.maximum(np.einsum("ij,ij->i", e, e), 1e-18)
    s = np.clip(np.einsum("ij,ij->i", c[None, :] - p0, e) / ll, 0.0, 1.0)
    q = p0 + s[:, None] * e
    return np.asarray(np.hypot(q[:, 0] - c[0], q[:, 1] - c[1]), dtype=np.float64)


def mark_segments(
    occ: NDArray[np.bool_], resolution: float, origin: tuple[float, float], p0: F64, p1: F64
) -> None:
    if p0.shape[0] == 0:
        return
    length = np.hypot(*(p1 - p0).T)
    n = np.maximum(2, np.ceil(length / (resolution * 0.3)).astype(np.int64) + 1)
    total = int(n.sum())
    seg = np.repeat(np.arange(p0.shape[0]), n)
    start = np.cumsum(n) - n
    f = (np.arange(total) - np.repeat(start, n)) / np.repeat(n - 1, n)
    pts = p0[seg] + f[:, None] * (p1 - p0)[seg]
    cc = np.floor((pts[:, 0] - origin[0]) / resolution).astype(np.int64)
    rr = np.floor((pts[:, 1] - origin[1]) / resolution).astype(np.int64)
    ok = (cc >= 0) & (cc < occ.shape[1]) & (rr >= 0) & (rr < occ.shape[0])
    occ[rr[ok], cc[ok]] = True


# ============================================================================ objects
