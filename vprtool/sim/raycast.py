"""Vectorised 2-D ray casting against segments, circles and occupancy grids.

All functions take rays as origins ``(N, 2)`` (or one ``(2,)`` origin shared by every ray) and
unit directions ``(N, 2)`` in the world (``map``) frame, metres. They return the distance along
each ray to the first hit (``inf`` where nothing is hit within ``max_range``) plus what was hit,
so the lidar (distances) and the camera (surface, texture coordinate, incidence) share one code
path. Pure numpy; no Python loop over rays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

_EPS = 1e-12
_BLOCK_ELEMS = 50_000  # rays × segments per block in cast_segments (cache-sized temporaries)


def _grid_rays(
    ox: np.ndarray,
    oy: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    origin: tuple[float, float, float],
    resolution: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Ray origins (cell units) and unit directions in the grid frame of a map with ``origin``."""
    gx0, gy0, gyaw = origin
    c, s = np.cos(gyaw), np.sin(gyaw)
    px = (c * (ox - gx0) + s * (oy - gy0)) / resolution
    py = (-s * (ox - gx0) + c * (oy - gy0)) / resolution
    return px, py, c * dx + s * dy, -s * dx + c * dy


def _rays(origins: np.ndarray, dirs: np.ndarray) -> tuple[F64, F64, F64, F64]:
    d = np.asarray(dirs, dtype=np.float64).reshape(-1, 2)
    o = np.asarray(origins, dtype=np.float64)
    if o.ndim == 1:
        o = np.broadcast_to(o.reshape(1, 2), d.shape)
    o = o.reshape(-1, 2)
    return o[:, 0], o[:, 1], d[:, 0], d[:, 1]


@dataclass
class SegmentHits:
    """Nearest segment hit per ray: ``t`` metres (inf = none), segment ``index`` (-1 = none),
    ``s`` the hit's fraction along the segment from p0 to p1 (0..1)."""

    t: F64
    index: I64
    s: F64


def segment_matrix(
    origins: np.ndarray,
    dirs: np.ndarray,
    p0: np.ndarray,
    p1: np.ndarray,
    max_range: float = np.inf,
    min_range: float = 1e-9,
) -> tuple[F64, F64]:
    """Distances ``t`` (N, M) along every ray to every segment (inf = no hit) and the hit
    fractions ``s`` (N, M) along the segments."""
    ox, oy, dx, dy = _rays(origins, dirs)
    a = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
    return _segment_ts(ox, oy, dx, dy, a, b, max_range, min_range)


def _segment_ts(
    ox: F64, oy: F64, dx: F64, dy: F64, a: F64, b: F64, max_range: float, min_range: float
) -> tuple[F64, F64]:
    """Ray parameter t (inf where no hit) and segment fraction s for every (ray, segment).

    With e = b - a and w = a - o: t = (w × e) / (d × e), s = (w × d) / (d × e). The cross
    products are expanded so that only a few (rays × segments) temporaries are made.
    """
    ex = b[:, 0] - a[:, 0]
    ey = b[:, 1] - a[:, 1]
    ca = a[:, 0] * ey - a[:, 1] * ex  # a × e, per segment
    ko = ox * dy - oy * dx  # o × d, per ray
    denom = dx[:, None] * ey[None, :] - dy[:, None] * ex[None, :]
    num_t = ca[None, :] - (ox[:, None] * ey[None, :] - oy[:, None] * ex[None, :])
    num_s = (a[None, :, 0] * dy[:, None] - a[None, :, 1] * dx[:, None]) - ko[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / denom
        t = num_t * inv
        s = num_s * inv
    ok = (np.abs(denom) > _EPS) & (t >= min_range) & (t <= max_range) & (s >= 0.0) & (s <= 1.0)
    return np.where(ok, t, np.inf), s


def cast_segments(
    origins: np.ndarray,
    dirs: np.ndarray,
    p0: np.ndarray,
    p1: np.ndarray,
    max_range: float = np.inf,
    min_range: float = 1e-9,
) -> SegmentHits:
    """Exact ray/segment intersection, nearest hit per ray.

    ``p0``, ``p1``: segment end points ``(M, 2)`` in the world frame. Work is O(N·M) memory and
    time, vectorised; callers cull segments out of range first when M is large.
    """
    ox, oy, dx, dy = _rays(origins, dirs)
    n = ox.size
    a = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
    if a.shape[0] == 0 or n == 0:
        return SegmentHits(np.full(n, np.inf), np.full(n, -1, dtype=np.int64), np.zeros(n))
    block = max(1, _BLOCK_ELEMS // a.shape[0])
    if n > block:
        # Bound the (rays × segments) temporaries by casting blocks of rays.
        parts = [
            cast_segments(
                np.stack([ox[i : i + block], oy[i : i + block]], 1),
                np.stack([dx[i : i + block], dy[i : i + block]], 1),
                a,
                b,
                max_range,
                min_range,
            )
            for i in range(0, n, block)
        ]
        return SegmentHits(
            np.concatenate([q.t for q in parts]),
            np.concatenate([q.index for q in parts]),
            np.concatenate([q.s for q in parts]),
        )
    t, s = _segment_ts(ox, oy, dx, dy, a, b, max_range, min_range)
    idx = np.argmin(t, axis=1)
    rows = np.arange(n)
    tmin = t[rows, idx]
    hit = np.isfinite(tmin)
    return SegmentHits(tmin, np.where(hit, idx, -1).astype(np.int64), np.where(hit, s[rows, idx], 0.0))


@dataclass
class CircleHits:
    """Nearest circle hit per ray: ``t`` metres, circle ``index`` (-1 = none), ``angle`` of the
    hit point around the circle centre (radians, world frame)."""

    t: F64
    index: I64
    angle: F64


def cast_circles(
    origins: np.ndarray,
    dirs: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    max_range: float = np.inf,
) -> CircleHits:
    """Exact ray/circle (vertical cylinder footprint) intersection, nearest entry point per ray."""
    ox, oy, dx, dy = _rays(origins, dirs)
    n = ox.size
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    if c.shape[0] == 0 or n == 0:
        return CircleHits(np.full(n, np.inf), np.full(n, -1, dtype=np.int64), np.zeros(n))
    fx = ox[:, None] - c[None, :, 0]
    fy = oy[:, None] - c[None, :, 1]
    bb = fx * dx[:, None] + fy * dy[:, None]
    cc = fx * fx + fy * fy - r[None, :] ** 2
    disc = bb * bb - cc
    with np.errstate(invalid="ignore"):
        sq = np.sqrt(np.maximum(disc, 0.0))
    t = -bb - sq
    ok = (disc >= 0.0) & (t > 0.0) & (t <= max_range)
    t = np.where(ok, t, np.inf)
    idx = np.argmin(t, axis=1)
    rows = np.arange(n)
    tmin = t[rows, idx]
    hit = np.isfinite(tmin)
    tt = np.where(hit, tmin, 0.0)
    hx = ox + tt * dx - c[idx, 0]
    hy = oy + tt * dy - c[idx, 1]
    ang = np.where(hit, np.arctan2(hy, hx), 0.0)
    return CircleHits(tmin, np.where(hit, idx, -1).astype(np.int64), ang)


@dataclass
class GridHits:
    """First occupied cell per ray: ``t`` metres (inf = none), its ``row``/``col`` (-1 = none) and
    ``side`` (0: entered through a face of constant grid x, 1: of constant grid y)."""

    t: F64
    row: I64
    col: I64
    side: I64

    def record(self, rays: I64, t: F64, row: I64, col: I64, side: I64) -> None:
        """Set the hit of the rays at indices ``rays``."""
        self.t[rays] = t
        self.row[rays] = row
        self.col[rays] = col
        self.side[rays] = side


class _Start(NamedTuple):
    """The rays in grid units: start ``px``, ``py`` and direction ``vx``, ``vy`` (cells from
    the corner of cell (0, 0)), the column ``ci`` and row ``ri`` of each start cell, and
    whether it is ``inside`` the grid."""

    px: F64
    py: F64
    vx: F64
    vy: F64
    ci: I64
    ri: I64
    inside: NDArray[np.bool_]


def _start_cells(
    occupied: NDArray[np.bool_],
    resolution: float,
    origin: tuple[float, float, float],
    origins: np.ndarray,
    dirs: np.ndarray,
) -> _Start:
    """Where each ray starts, in grid units (:class:`_Start`)."""
    ox, oy, dx, dy = _rays(origins, dirs)
    h, w = occupied.shape
    px, py, vx, vy = _grid_rays(ox, oy, dx, dy, origin, resolution)
    ci = np.floor(px).astype(np.int64)
    ri = np.floor(py).astype(np.int64)
    inside = (ci >= 0) & (ci < w) & (ri >= 0) & (ri < h)
    return _Start(px, py, vx, vy, ci, ri, inside)


def _hits_at_start(start_hit: NDArray[np.bool_], ri: I64, ci: I64) -> GridHits:
    """The result before the walk: a ray that starts in an occupied cell (``start_hit``) hits
    it at 0, face 0; the others have no hit yet."""
    return GridHits(
        np.where(start_hit, 0.0, np.inf),
        np.where(start_hit, ri, -1).astype(np.int64),
        np.where(start_hit, ci, -1).astype(np.int64),
        np.where(start_hit, 0, -1).astype(np.int64),
    )


def _cell_steps(vx: F64, vy: F64) -> tuple[I64, I64, F64, F64]:
    """Per ray (direction ``vx``, ``vy`` in cells): the cell step in x and y (+1 or -1) and the
    ray length between two x and two y cell faces (inf along an axis the ray is parallel to)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        stepx = np.where(vx > 0, 1, -1).astype(np.int64)
        stepy = np.where(vy > 0, 1, -1).astype(np.int64)
        tdx = np.where(np.abs(vx) > _EPS, 1.0 / np.abs(vx), np.inf)
        tdy = np.where(np.abs(vy) > _EPS, 1.0 / np.abs(vy), np.inf)
    return stepx, stepy, tdx, tdy


def _next_face(q: F64, v: F64, cell: F64 | I64, td: F64) -> F64:
    """Ray length (cells) from ``q``, a coordinate inside ``cell`` along one grid axis, to the
    cell's next face that way: ``v`` is the ray's direction component and ``td`` its length
    between two faces (inf, and the result inf, where the ray is parallel to the axis)."""
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(td), np.where(v > 0, cell + 1 - q, q - cell) * td, np.inf)


def cast_grid(
    occupied: NDArray[np.bool_],
    resolution: float,
    origin: tuple[float, float, float],
    origins: np.ndarray,
    dirs: np.ndarray,
    max_range: float,
    dist_cells: NDArray[np.float32] | None = None,
) -> GridHits:
    """First occupied cell along each ray through an occupancy grid.

    ``occupied[row, col]`` with row 0 at the bottom (the ROS/`OccupancyGrid` convention);
    ``origin`` is the pose of cell (0, 0)'s lower-left corner. Rays leaving the grid or going
    further than ``max_range`` (metres) miss. A ray starting inside an occupied cell hits at 0.

    Without ``dist_cells`` this is an Amanatides–Woo DDA, all rays in lock-step (the loop is
    over cell steps, at most about 2·max_range/resolution, vectorised over rays still
    travelling). With ``dist_cells`` (:func:`grid_distance_cells` of ``occupied``) and every
    ray starting inside the grid, the same result comes much faster in open space: far from
    walls a ray jumps by a safe distance (sphere tracing: a point in a cell whose centre is
    D cells from the nearest occupied cell centre is at least D - sqrt(2) cells from any
    occupied cell); within a few cells of a wall it walks cell by cell, so the hit cell and
    face are exactly the DDA's.
    """
    start = _start_cells(occupied, resolution, origin, origins, dirs)
    if dist_cells is not None and np.all(start.inside):
        return _walk_traced(occupied, dist_cells, resolution, max_range, start)
    return _walk_dda(occupied, resolution, max_range, start)


def _walk_dda(occupied: NDArray[np.bool_], resolution: float, max_range: float, start: _Start) -> GridHits:
    """:func:`cast_grid` by DDA from the rays' start cells (updated in place)."""
    px, py, vx, vy, ci, ri, inside = start
    n = px.size
    h, w = occupied.shape
    start_hit = np.zeros(n, dtype=bool)
    start_hit[inside] = occupied[ri[inside], ci[inside]]
    hits = _hits_at_start(start_hit, ri, ci)
    stepx, stepy, tdx, tdy = _cell_steps(vx, vy)
    tmx = _next_face(px, vx, ci, tdx)
    tmy = _next_face(py, vy, ri, tdy)

    # Rays starting outside the grid are advanced to where they enter it (slab test), so the
    # DDA only walks cells inside.
    act = np.nonzero(~start_hit)[0]
    if act.size:
        out = ~inside[act]
        if np.any(out):
            oi = act[out]
            with np.errstate(divide="ignore", invalid="ignore"):
                t1x = np.where(np.abs(vx[oi]) > _EPS, (0.0 - px[oi]) / vx[oi], -np.inf)
                t2x = np.where(np.abs(vx[oi]) > _EPS, (w - px[oi]) / vx[oi], np.inf)
                t1y = np.where(np.abs(vy[oi]) > _EPS, (0.0 - py[oi]) / vy[oi], -np.inf)
                t2y = np.where(np.abs(vy[oi]) > _EPS, (h - py[oi]) / vy[oi], np.inf)
            tx_lo = np.minimum(t1x, t2x)
            tx_hi = np.maximum(t1x, t2x)
            ty_lo = np.minimum(t1y, t2y)
            ty_hi = np.maximum(t1y, t2y)
            # Parallel rays outside the slab never enter.
            par_x = np.abs(vx[oi]) <= _EPS
            par_y = np.abs(vy[oi]) <= _EPS
            tx_lo = np.where(par_x, np.where((px[oi] >= 0) & (px[oi] < w), -np.inf, np.inf), tx_lo)
            tx_hi = np.where(par_x, np.where((px[oi] >= 0) & (px[oi] < w), np.inf, -np.inf), tx_hi)
            ty_lo = np.where(par_y, np.where((py[oi] >= 0) & (py[oi] < h), -np.inf, np.inf), ty_lo)
            ty_hi = np.where(par_y, np.where((py[oi] >= 0) & (py[oi] < h), np.inf, -np.inf), ty_hi)
            t_in = np.maximum(tx_lo, ty_lo)
            t_ex = np.minimum(tx_hi, ty_hi)
            enters = (t_in <= t_ex) & (t_in >= 0) & (t_in * resolution <= max_range)
            # Re-seed the DDA state at the entry point for rays that enter.
            keep = oi[enters]
            te = t_in[enters] + 1e-9
            qx = px[keep] + te * vx[keep]
            qy = py[keep] + te * vy[keep]
            cik = np.clip(np.floor(qx).astype(np.int64), 0, w - 1)
            rik = np.clip(np.floor(qy).astype(np.int64), 0, h - 1)
            ci[keep] = cik
            ri[keep] = rik
            tmx[keep] = _next_face(px[keep], vx[keep], cik, tdx[keep])
            tmy[keep] = _next_face(py[keep], vy[keep], rik, tdy[keep])
            entry_side = np.where(tx_lo[enters] >= ty_lo[enters], 0, 1)
            hit_now = occupied[rik, cik]
            if np.any(hit_now):
                hits.record(
                    keep[hit_now],
                    np.maximum(t_in[enters][hit_now], 0.0) * resolution,
                    rik[hit_now],
                    cik[hit_now],
                    entry_side[hit_now],
                )
            drop = np.zeros(n, dtype=bool)
            drop[oi[~enters]] = True
            drop[keep[hit_now]] = True
            act = act[~drop[act]]

    max_t = max_range / resolution
    # Lock-step walk over the rays still travelling; compacting each step keeps the arrays
    # short once most rays have hit.
    a_ci, a_ri = ci[act], ri[act]
    a_tmx, a_tmy = tmx[act], tmy[act]
    a_sx, a_sy, a_tdx, a_tdy = stepx[act], stepy[act], tdx[act], tdy[act]
    max_steps = int(2 * max_t + 4) if np.isfinite(max_t) else 2 * (w + h) + 4
    for _ in range(max_steps):
        if act.size == 0:
            break
        mx = a_tmx < a_tmy
        tc = np.where(mx, a_tmx, a_tmy)
        a_ci = a_ci + np.where(mx, a_sx, 0)
        a_ri = a_ri + np.where(mx, 0, a_sy)
        a_tmx = np.where(mx, a_tmx + a_tdx, a_tmx)
        a_tmy = np.where(mx, a_tmy, a_tmy + a_tdy)
        inb = (a_ci >= 0) & (a_ci < w) & (a_ri >= 0) & (a_ri < h) & (tc <= max_t)
        hit = np.zeros(act.size, dtype=bool)
        hit[inb] = occupied[a_ri[inb], a_ci[inb]]
        if np.any(hit):
            hits.record(act[hit], tc[hit] * resolution, a_ri[hit], a_ci[hit], np.where(mx[hit], 0, 1))
        keep = inb & ~hit
        if not np.all(keep):
            act = act[keep]
            a_ci, a_ri, a_tmx, a_tmy = a_ci[keep], a_ri[keep], a_tmx[keep], a_tmy[keep]
            a_sx, a_sy, a_tdx, a_tdy = a_sx[keep], a_sy[keep], a_tdx[keep], a_tdy[keep]
    return hits


def cast_naive(
    origin: tuple[float, float],
    angle: float,
    p0: np.ndarray,
    p1: np.ndarray,
    max_range: float = np.inf,
) -> float:
    """One ray against all segments with a plain Python loop (the benchmark/test reference)."""
    ox, oy = float(origin[0]), float(origin[1])
    dx, dy = float(np.cos(angle)), float(np.sin(angle))
    best = np.inf
    for (ax, ay), (bx, by) in zip(np.asarray(p0).tolist(), np.asarray(p1).tolist(), strict=True):
        ex, ey = bx - ax, by - ay
        den = dx * ey - dy * ex
        if abs(den) <= _EPS:
            continue
        wx, wy = ax - ox, ay - oy
        t = (wx * ey - wy * ex) / den
        s = (wx * dy - wy * dx) / den
        if 0.0 <= s <= 1.0 and 1e-9 <= t <= max_range and t < best:
            best = t
    return best


def grid_distance_cells(occupied: NDArray[np.bool_]) -> NDArray[np.float32]:
    """Distance (in cells, centre to centre) from every cell to the nearest occupied cell."""
    from scipy import ndimage

    if not occupied.any():
        return np.full(occupied.shape, np.float32(1e6), dtype=np.float32)
    return np.asarray(ndimage.distance_transform_edt(~occupied), dtype=np.float32)


def _walk_traced(
    occupied: NDArray[np.bool_],
    dist_cells: NDArray[np.float32],
    resolution: float,
    max_range: float,
    start: _Start,
) -> GridHits:
    """:func:`cast_grid` by sphere tracing from start cells all inside the grid."""
    px, py, vx, vy, ci, ri, _ = start
    h, w = occupied.shape
    start_hit = occupied[ri, ci]
    hits = _hits_at_start(start_hit, ri, ci)

    max_t = max_range / resolution if np.isfinite(max_range) else float(2 * (w + h))
    stepx, stepy, tdx, tdy = _cell_steps(vx, vy)
    dflat = dist_cells.ravel()
    oflat = occupied.ravel()

    # All per-ray state in one array so that dropping finished rays is a single gather.
    a0 = np.nonzero(~start_hit)[0]
    S = np.empty((15, a0.size))
    T, TMX, TMY, PX, PY, VX, VY, TDX, TDY, SX, SY, CI, RI, DDA, IDX = range(15)
    S[T] = 0.0
    S[TMX] = 0.0
    S[TMY] = 0.0
    S[PX], S[PY], S[VX], S[VY] = px[a0], py[a0], vx[a0], vy[a0]
    S[TDX], S[TDY], S[SX], S[SY] = tdx[a0], tdy[a0], stepx[a0], stepy[a0]
    S[CI], S[RI] = ci[a0], ri[a0]
    S[DDA] = 0.0
    S[IDX] = a0
    near, far = 1.5, 1.9
    for _ in range(int(4 * max_t) + 16):
        if S.shape[1] == 0:
            break
        cic = S[CI].astype(np.int64)
        ric = S[RI].astype(np.int64)
        dcur = dflat[ric * w + cic]
        dda = S[DDA] > 0.5
        # Rays next to a wall switch to cell-by-cell walking (DDA state from the current point).
        enter = ~dda & (dcur < near)
        if np.any(enter):
            tt = S[T, enter]
            qx = S[PX, enter] + tt * S[VX, enter]
            qy = S[PY, enter] + tt * S[VY, enter]
            S[TMX, enter] = tt + _next_face(qx, S[VX, enter], cic[enter], S[TDX, enter])
            S[TMY, enter] = tt + _next_face(qy, S[VY, enter], ric[enter], S[TDY, enter])
            dda = dda | enter
        dda &= dcur < far
        # Candidate moves: a safe sphere step, or one DDA cell step.
        ts = S[T] + dcur - 1.42
        mx = S[TMX] < S[TMY]
        td = np.where(mx, S[TMX], S[TMY])
        t_new = np.where(dda, td, ts)
        sc = np.floor(S[PX] + ts * S[VX])
        sr = np.floor(S[PY] + ts * S[VY])
        nc = np.where(dda, S[CI] + np.where(mx, S[SX], 0.0), sc)
        nr = np.where(dda, S[RI] + np.where(mx, 0.0, S[SY]), sr)
        S[TMX] = np.where(dda & mx, S[TMX] + S[TDX], S[TMX])
        S[TMY] = np.where(dda & ~mx, S[TMY] + S[TDY], S[TMY])
        S[T] = t_new
        S[CI], S[RI] = nc, nr
        S[DDA] = dda
        ok = (nc >= 0) & (nc < w) & (nr >= 0) & (nr < h) & (t_new <= max_t)
        lin = np.where(ok, nr * w + nc, 0).astype(np.int64)
        hit = ok & dda & oflat[lin]
        if np.any(hit):
            hits.record(
                S[IDX, hit].astype(np.int64),
                t_new[hit] * resolution,
                nr[hit].astype(np.int64),
                nc[hit].astype(np.int64),
                np.where(mx[hit], 0, 1),
            )
        keep = ok & ~hit
        if not np.all(keep):
            S = S[:, keep]
    return hits
