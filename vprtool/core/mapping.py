"""Occupancy grid mapping with known poses: ray-traced free space, log-odds, thresholds.

Each scan is integrated as one measurement per cell (a cell crossed by several beams of the
same scan is updated once), the way a standard inverse sensor model is applied: cells a beam
passes through get ``l_free``, the cell holding its end point gets ``l_occ``, and a cell both
hit and crossed within one scan counts as hit (grazing beams must not erase the wall another
beam of the same scan just saw). The log-odds are clamped to ``[l_min, l_max]`` after every
scan so that the map can follow change.

Frames: poses are the laser poses ``(x, y, yaw)`` in ``map``, metres/radians; beam angles are
in the laser frame (radians, counter-clockwise); ranges in metres, ``inf``/NaN = no return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from vprtool.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = [
    "LogOddsMap",
    "MappingParams",
    "build_map",
    "crispness",
    "endpoint_bounds",
    "logit",
    "scan_endpoints",
]


def logit(p: float) -> float:
    """Log-odds ``log(p / (1 - p))`` of a probability in (0, 1)."""
    return math.log(p / (1.0 - p))


@dataclass
class MappingParams:
    """Inverse sensor model and output thresholds.

    ``l_occ``/``l_free``: log-odds added for a hit / a pass-through (defaults: p = 0.7 / 0.4).
    ``l_min``/``l_max``: clamping bounds (p = 0.12 / 0.97, as OctoMap). ``occupied_thresh`` /
    ``free_thresh``: probabilities that make a cell occupied / free in the output grid
    (map_server's defaults); cells in between or never observed are unknown.
    ``max_range``: beams longer than this (metres) only clear space up to it, without a hit.
    ``no_return_free``: metres of free space cleared along a no-return beam (0 = none: a missing
    return may be glass or a black surface, not free space).
    ``step``: ray sampling step as a fraction of the resolution.
    """

    resolution: float = 0.05
    l_occ: float = 0.85
    l_free: float = -0.4
    l_min: float = -2.0
    l_max: float = 3.5
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    max_range: float = 30.0
    no_return_free: float = 0.0
    step: float = 0.5


def _as_scans(poses: ArrayLike, angles: ArrayLike, ranges: ArrayLike) -> tuple[F64, F64, NDArray[np.float64]]:
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(angles, dtype=np.float64).ravel()
    r = np.asarray(ranges, dtype=np.float64).reshape(P.shape[0], -1)
    if r.shape[1] != a.size:
        raise ValueError(f"ranges have {r.shape[1]} beams but {a.size} angles were given")
    return P, a, r


def scan_endpoints(
    poses: ArrayLike, angles: ArrayLike, ranges: ArrayLike, max_range: float = math.inf
) -> F64:
    """Map-frame end points ``(M, 2)`` of every beam with a finite return ``0 < r <= max_range``.

    ``poses`` (N, 3) laser poses in ``map``; ``angles`` (B,) laser-frame beam angles (rad);
    ``ranges`` (N, B) metres.
    """
    P, a, r = _as_scans(poses, angles, ranges)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(r) & (r > 0.0) & (r <= max_range)
    th = P[:, 2:3] + a[None, :]
    x = P[:, 0:1] + r * np.cos(th)
    y = P[:, 1:2] + r * np.sin(th)
    return np.stack([x[ok], y[ok]], axis=-1)


def endpoint_bounds(
    poses: ArrayLike, angles: ArrayLike, ranges: ArrayLike, max_range: float = math.inf
) -> tuple[float, float, float, float]:
    """``(xmin, ymin, xmax, ymax)`` in metres of the poses and the (range-capped) end points."""
    P, a, r = _as_scans(poses, angles, ranges)
    with np.errstate(invalid="ignore"):
        rc = np.where(np.isfinite(r) & (r > 0), np.minimum(r, max_range), 0.0)
    th = P[:, 2:3] + a[None, :]
    xs = np.concatenate([P[:, 0], (P[:, 0:1] + rc * np.cos(th)).ravel()])
    ys = np.concatenate([P[:, 1], (P[:, 1:2] + rc * np.sin(th)).ravel()])
    return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())


class LogOddsMap:
    """A log-odds occupancy grid covering a fixed rectangle of ``map``; integrate scans, then
    threshold with :meth:`to_grid`.

    ``origin``: map-frame (x, y) of cell (0, 0)'s lower-left corner; ``width``/``height`` in
    cells. Axis-aligned (origin yaw 0).
    """

    def __init__(
        self, origin: tuple[float, float], width: int, height: int, params: MappingParams | None = None
    ) -> None:
        self.params = params or MappingParams()
        if width < 1 or height < 1:
            raise ValueError("the map needs at least one cell")
        self.origin = (float(origin[0]), float(origin[1]))
        self.width = int(width)
        self.height = int(height)
        n = self.width * self.height
        self.log_odds: NDArray[np.float32] = np.zeros(n, dtype=np.float32)
        self.observed: NDArray[np.bool_] = np.zeros(n, dtype=np.bool_)
        # Per-scan scratch marks: 0 untouched, 1 crossed, 2 hit (hit wins).
        self._mark: NDArray[np.uint8] = np.zeros(n, dtype=np.uint8)
        p = self.params
        self._delta = np.array([0.0, p.l_free, p.l_occ], dtype=np.float32)
        self.scans = 0

    @classmethod
    def covering(
        cls,
        bounds: tuple[float, float, float, float],
        params: MappingParams | None = None,
        margin: float = 1.0,
    ) -> LogOddsMap:
        """A map covering ``bounds`` (xmin, ymin, xmax, ymax, metres) plus ``margin`` metres."""
        prm = params or MappingParams()
        res = prm.resolution
        xmin, ymin, xmax, ymax = bounds
        # Snap the origin to the resolution so maps of one log line up cell for cell.
        ox = math.floor((xmin - margin) / res) * res
        oy = math.floor((ymin - margin) / res) * res
        w = int(math.ceil((xmax + margin - ox) / res))
        h = int(math.ceil((ymax + margin - oy) / res))
        return cls((ox, oy), max(w, 1), max(h, 1), prm)

    def _cells(self, x: F64, y: F64) -> tuple[I64, NDArray[np.bool_]]:
        res = self.params.resolution
        c = np.floor((x - self.origin[0]) / res).astype(np.int64)
        r = np.floor((y - self.origin[1]) / res).astype(np.int64)
        ok = (c >= 0) & (c < self.width) & (r >= 0) & (r < self.height)
        return r * self.width + c, ok

    def integrate(self, pose: ArrayLike, angles: ArrayLike, ranges: ArrayLike) -> None:
        """Integrate one scan: laser ``pose`` (x, y, yaw) in ``map``, beam ``angles`` (rad),
        ``ranges`` (m; inf/NaN = no return). Cells outside the map are ignored."""
        p = self.params
        P = np.asarray(pose, dtype=np.float64).ravel()
        a = np.asarray(angles, dtype=np.float64).ravel()
        r = np.asarray(ranges, dtype=np.float64).ravel()
        if r.size != a.size:
            raise ValueError(f"scan has {r.size} ranges but {a.size} angles")
        with np.errstate(invalid="ignore"):
            finite = np.isfinite(r) & (r > 0.0)
            hit = finite & (r <= p.max_range)
        # How far each beam clears space: to its end point, to max_range, or no_return_free.
        clear = np.where(finite, np.minimum(np.where(finite, r, 0.0), p.max_range), p.no_return_free)
        th = P[2] + a
        cos, sin = np.cos(th), np.sin(th)
        step = p.step * p.resolution
        k = np.ceil(clear / step).astype(np.int64)
        k = np.maximum(k, 0)
        total = int(k.sum())
        if total:
            beam = np.repeat(np.arange(a.size), k)
            # Sample index within each beam: a global arange minus each beam's start offset.
            starts = np.cumsum(k) - k
            idx = np.arange(total, dtype=np.int64) - np.repeat(starts, k)
            d = idx * step
            fc, fok = self._cells(P[0] + d * cos[beam], P[1] + d * sin[beam])
            free_cells = fc[fok]
        else:
            free_cells = np.zeros(0, dtype=np.int64)
        hc, hok = self._cells(P[0] + r[hit] * cos[hit], P[1] + r[hit] * sin[hit])
        hit_cells = hc[hok]
        mark = self._mark
        mark[free_cells] = 1
        mark[hit_cells] = 2
        touched = np.concatenate([free_cells, hit_cells])
        # Fancy-index += applies once per distinct cell: exactly one update per cell per scan.
        self.log_odds[touched] += self._delta[mark[touched]]
        self.log_odds[touched] = np.clip(self.log_odds[touched], p.l_min, p.l_max)
        self.observed[touched] = True
        mark[touched] = 0
        self.scans += 1

    def integrate_many(self, poses: ArrayLike, angles: ArrayLike, ranges: ArrayLike) -> None:
        """Integrate scans in order: ``poses`` (N, 3), shared ``angles`` (B,), ``ranges`` (N, B)."""
        P, a, r = _as_scans(poses, angles, ranges)
        for i in range(P.shape[0]):
            self.integrate(P[i], a, r[i])

    def probabilities(self) -> NDArray[np.float64]:
        """Occupancy probability per cell (rows bottom-up), 0.5 where never observed."""
        L = self.log_odds.astype(np.float64).reshape(self.height, self.width)
        return 1.0 - 1.0 / (1.0 + np.exp(L))

    def to_grid(self) -> OccupancyGrid:
        """Trinary :class:`OccupancyGrid`: occupied (p >= occupied_thresh), free
        (p <= free_thresh, observed), unknown otherwise."""
        p = self.params
        L = self.log_odds.reshape(self.height, self.width)
        seen = self.observed.reshape(self.height, self.width)
        data = np.full((self.height, self.width), UNKNOWN, dtype=np.int16)
        data[seen & (L <= logit(p.free_thresh))] = FREE
        data[seen & (L >= logit(p.occupied_thresh))] = OCCUPIED
        return OccupancyGrid(data=data, resolution=p.resolution, origin=(self.origin[0], self.origin[1], 0.0))


def build_map(
    poses: ArrayLike,
    angles: ArrayLike,
    ranges: ArrayLike,
    params: MappingParams | None = None,
    margin: float = 1.0,
) -> OccupancyGrid:
    """Occupancy grid from laser ``poses`` (N, 3, ``map``), beam ``angles`` (B,, laser frame,
    rad) and ``ranges`` (N, B, m), sized to cover every pose and end point plus ``margin`` m."""
    prm = params or MappingParams()
    P, a, r = _as_scans(poses, angles, ranges)
    lo = LogOddsMap.covering(endpoint_bounds(P, a, r, prm.max_range), prm, margin)
    lo.integrate_many(P, a, r)
    return lo.to_grid()


def crispness(grid: OccupancyGrid, endpoints: ArrayLike, radius_cells: int = 1) -> float:
    """Fraction of scan end points (map frame, (M, 2) metres) lying within ``radius_cells``
    cells (Chebyshev distance, so 3 × 3 cells for 1) of an occupied cell.

    A map built with the right poses and beam geometry has single, thin walls that the end
    points fall on; wrong geometry smears or doubles walls, the log-odds of the smeared cells
    cancel against the free space of other scans, and end points fall off the walls. End
    points outside the grid count as misses. Returns NaN for no end points.
    """
    pts = np.asarray(endpoints, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        return math.nan
    occ = grid.occupied_mask()
    if radius_cells > 0:
        size = 2 * int(radius_cells) + 1
        near = ndimage.maximum_filter(occ.astype(np.uint8), size=size, mode="constant") > 0
    else:
        near = occ
    cr = grid.world_to_cell(pts)
    ok = grid.in_bounds(cr)
    hits = np.zeros(pts.shape[0], dtype=np.bool_)
    hits[ok] = near[cr[ok, 1], cr[ok, 0]]
    return float(hits.mean())
