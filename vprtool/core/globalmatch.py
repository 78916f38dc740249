"""Global scan matching: exact branch-and-bound over (x, y, yaw) on a likelihood-field pyramid.

The idea is that of Cartographer's fast correlative scan matcher (Hess et al., "Real-time loop
closure in 2D LIDAR SLAM", ICRA 2016), written here from the paper's description:

- **Score.** A pose's score is the mean over the submap's points of the likelihood-field hit
  value ``exp(-d² / (2 sigma_hit²))`` (``d``: distance from the point's cell to the nearest
  occupied cell, capped at ``max_dist``) — the filter's convergence score
  (:meth:`vprtool.core.sensor.LikelihoodField.score`), on a lattice: positions are the centres
  of the search cells (``resolution`` metres), yaws are ``-pi + k * yaw_step``. For a fixed yaw
  every point lands ``floor(0.5 + R p / resolution)`` cells from the robot's cell, an integer
  offset, so moving the robot by whole cells moves every point by the same whole cells.
- **Pyramid.** Level ``k`` holds, at cell ``(u, v)``, the maximum of the hit table over the
  ``2^k x 2^k`` block ``[u, u + 2^k) x [v, v + 2^k)``. A node "yaw j, block of robot cells
  starting at (u, v) of size 2^k" scored on level ``k`` with the same integer offsets is
  therefore an upper bound of the score of every robot cell in the block at that yaw.
- **Search.** Every top-level node (all yaws x blocks of ``2^depth`` cells that contain free
  space) is bounded. A beam search (the best ``beam`` nodes of each level split) reaches real
  poses fast: its best score, the *incumbent*, sets the lowest threshold ever needed,
  ``incumbent - window``. Then thresholds from high to low: every node whose bound reaches the
  threshold is split in four and its children bounded, down to single cells, whose bound *is*
  their score; the pruned nodes are kept, so a lower threshold only expands what it newly
  admits. Once the best leaf ``b`` found satisfies ``b - window >= threshold``, nothing pruned
  can score within ``window`` of the optimum: every pose within ``window`` of it has been
  found — exactly, checked against :func:`brute_force` in the tests. (A high first threshold
  prunes hard: on real maps it takes 10-50x fewer nodes than starting at the incumbent.)
  Nodes bounded below every threshold still to come (the floor, then best - window) are
  dropped. :func:`match` needs only the best ``keep`` distinct poses, so by default it stops
  lowering the threshold as soon as the leaves found hold ``keep`` of them: every leaf not yet
  found scores below all found, so cannot change the picks (``exhaustive=True`` collects the
  whole window; the picks are the same, checked in the tests and by
  ``benchmarks/bench_scanmatch.py`` against brute force).
- **Free space.** The robot stands in free space: leaves are only the search cells that are
  free in the map, and blocks without a free cell are never expanded (a max-pooled free mask).
- **Tracking** (:func:`track_candidates`): look-alike places are told apart by following
  each candidate through later scans.
- **Candidates.** The leaves are merged into distinct poses (non-maximum suppression by
  ``min_separation_m`` / ``min_separation_rad``), the best ``keep`` are kept, and each is
  refined off the lattice by the pattern search of :mod:`vprtool.core.scanmatch` against the
  full-resolution likelihood field, whose score becomes the candidate's.

The bound kernel runs compiled by numba when available (see :mod:`vprtool.core._accel`) and
in numpy otherwise; both add the same float64 values in the same order, so they give the same
numbers bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, TypedDict

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core import _accel
from vprtool.core.geometry import yaw_gap
from vprtool.core.grid import OCCUPIED, OccupancyGrid
from vprtool.core.scanmatch import refine

__all__ = [
    "Leaves",
    "MatchPyramid",
    "MatchResult",
    "Separation",
    "brute_force",
    "build_pyramid",
    "match",
    "pick_leaves",
    "track_candidates",
    "yaw_grid",
]


def _bounds_py(
    table: NDArray[np.float64],
    base: NDArray[np.int64],
    yi: NDArray[np.int64],
    off: NDArray[np.int64],
    out: NDArray[np.float64],
) -> None:
    """``out[i] = sum_p table[base[i] + off[yi[i], p]]``, the points added in order."""
    acc = np.zeros(base.shape[0], dtype=np.float64)
    rows = off[yi]
    for p in range(off.shape[1]):
        acc += table[base + rows[:, p]]
    out[:] = acc


def _bounds_loop(table: Any, base: Any, yi: Any, off: Any, out: Any) -> None:  # pragma: no cover - compiled
    n = base.shape[0]
    m = off.shape[1]
    for i in _prange(n):
        b = base[i]
        j = yi[i]
        s = 0.0
        for p in range(m):
            s += table[b + off[j, p]]
        out[i] = s


# Nodes are independent: numba spreads them over the cores (each sum stays sequential, so the
# bits do not depend on the thread count). No fastmath: the compiled sum must add in the numpy
# path's order to give the same bits. One compiled variant only: numba's on-disk cache keys a
# function by its name, line and signature, not by ``parallel``, so a serial twin compiled from
# the same loop would share its cache entry and, compiled first, stand in for the parallel one
# in every later process (measured: 2x slower searches on 2 cores). The parallel kernel is as
# fast as a serial one down to a few nodes (7 us at 10 nodes, 2026-12-25).
_prange: Any = _accel._numba.prange if _accel.ENABLED else range
_bounds_nb: Any = (
    _accel._numba.njit(cache=True, nogil=True, parallel=True)(_bounds_loop) if _accel.ENABLED else None
)


def _bounds(
    table: NDArray[np.float64],
    base: NDArray[np.int64],
    yi: NDArray[np.int64],
    off: NDArray[np.int64],
) -> NDArray[np.float64]:
    out = np.empty(base.shape[0], dtype=np.float64)
    if base.shape[0] == 0:
        return out
    if _bounds_nb is not None:
        _bounds_nb(table, base, yi, off, out)
    else:
        # Chunks keep the (nodes x points) gather in cache.
        step = max(1, (1 << 16) // max(1, off.shape[1]))
        for s in range(0, base.shape[0], step):
            _bounds_py(table, base[s : s + step], yi[s : s + step], off, out[s : s + step])
    return out


@dataclass
class MatchPyramid:
    """Max-pooled likelihood-field tables of one map at one search resolution.

    ``tables[k]``: level ``k``, flattened, padded by ``pad`` cells on every side (plus
    ``2^depth`` on the high sides) with the off-map hit value ``floor``; ``free[k]``: for each
    ``2^k`` block of search cells (row = v >> k, col = u >> k), whether it holds a free cell.
    Search cell ``(u, v)`` has its lower-left corner at ``origin + (u, v) * resolution``
    (``map`` frame, metres). ``reach``: the largest point distance (m) the padding covers.
    """

    tables: list[NDArray[np.float64]]
    free: list[NDArray[np.bool_]]
    resolution: float
    origin: tuple[float, float]
    width: int
    height: int
    pad: int
    stride: int
    depth: int
    reach: float
    sigma_hit: float
    max_dist: float
    floor: float

    @property
    def free_cells(self) -> int:
        return int(self.free[0].sum())


def _coarsen(grid: OccupancyGrid, f: int) -> tuple[OccupancyGrid, NDArray[np.bool_]]:
    """The grid at ``f`` times its cell size: a block is occupied when any of its cells is, and
    the robot may stand in it when it has a free cell and no occupied one."""
    if f == 1:
        return grid, grid.free_mask()
    h, w = grid.height, grid.width
    H, W = -(-h // f), -(-w // f)
    data = np.full((H * f, W * f), -1, dtype=np.int16)
    data[:h, :w] = grid.data
    blocks = data.reshape(H, f, W, f)
    occ = (blocks >= OCCUPIED).any(axis=(1, 3))
    anyfree = (blocks == 0).any(axis=(1, 3))
    out = np.where(occ, np.int16(OCCUPIED), np.where(anyfree, np.int16(0), np.int16(-1)))
    coarse = OccupancyGrid(out.astype(np.int16), grid.resolution * f, grid.origin)
    return coarse, np.asarray(anyfree & ~occ)


def build_pyramid(
    grid: OccupancyGrid,
    resolution: float | None = None,
    sigma_hit: float = 0.2,
    max_dist: float = 2.0,
    reach: float = 12.0,
    depth: int = 6,
) -> MatchPyramid:
    """Precompute the search tables of ``grid`` (``map`` frame).

    ``resolution``: search cell size (m), rounded to a whole multiple of the map's (default:
    the map's). ``sigma_hit``/``max_dist``: the likelihood field's (m), as the filter's.
    ``reach``: the farthest submap point (m) from the robot that will be matched. ``depth``:
    pyramid levels above the cells (top blocks of ``2^depth`` cells).
    """
    if grid.origin[2] != 0.0:
        raise ValueError("global matching needs a map whose origin yaw is 0 (map_server maps are)")
    if sigma_hit <= 0 or max_dist <= 0 or reach <= 0 or depth < 0:
        raise ValueError("sigma_hit, max_dist and reach must be positive and depth >= 0")
    f = 1 if resolution is None else max(1, int(round(resolution / grid.resolution)))
    coarse, free = _coarsen(grid, f)
    res = float(coarse.resolution)
    dist = coarse.distance_field(max_dist).astype(np.float64)
    hit = np.exp(-(dist**2) / (2.0 * sigma_hit**2))
    floor = float(math.exp(-(max_dist**2) / (2.0 * sigma_hit**2)))
    h, w = hit.shape
    pad = int(math.ceil(reach / res)) + 2
    top = 1 << depth
    H, W = h + 2 * pad + top, w + 2 * pad + top
    t0 = np.full((H, W), floor, dtype=np.float64)
    t0[pad : pad + h, pad : pad + w] = hit
    tables = [t0]
    for k in range(1, depth + 1):
        s = 1 << (k - 1)
        prev = tables[-1]
        cur = prev.copy()
        # max over [u, u + 2^k): the previous level's blocks at u and u + 2^(k-1)
        cur[:, : W - s] = np.maximum(prev[:, : W - s], prev[:, s:])
        cur[: H - s, :] = np.maximum(cur[: H - s, :], cur[s:, :])
        tables.append(cur)
    frees = [free]
    for _ in range(depth):
        p = frees[-1]
        ph, pw = p.shape
        q = np.zeros((-(-ph // 2) * 2, -(-pw // 2) * 2), dtype=bool)
        q[:ph, :pw] = p
        frees.append(np.asarray(q.reshape(q.shape[0] // 2, 2, q.shape[1] // 2, 2).any(axis=(1, 3))))
    return MatchPyramid(
        tables=[t.ravel() for t in tables],
        free=frees,
        resolution=res,
        origin=(float(grid.origin[0]), float(grid.origin[1])),
        width=w,
        height=h,
        pad=pad,
        stride=W,
        depth=depth,
        reach=float(reach),
        sigma_hit=float(sigma_hit),
        max_dist=float(max_dist),
        floor=floor,
    )


def yaw_grid(yaw_step: float) -> NDArray[np.float64]:
    """The searched yaws (rad): ``-pi + k * yaw_step`` for every k with the yaw below pi."""
    if not yaw_step > 0:
        raise ValueError("yaw_step must be positive")
    n = int(math.ceil(2.0 * math.pi / yaw_step - 1e-9))
    return np.asarray(-math.pi + yaw_step * np.arange(n), dtype=np.float64)


def _offsets(pyr: MatchPyramid, points: NDArray[np.float64], yaws: NDArray[np.float64]) -> NDArray[np.int64]:
    """Flat table offsets (n_yaws, n_points) of each point from its robot cell, per yaw."""
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    px, py = points[None, :, 0], points[None, :, 1]
    du = np.floor(0.5 + (c * px - s * py) / pyr.resolution).astype(np.int64)
    dv = np.floor(0.5 + (s * px + c * py) / pyr.resolution).astype(np.int64)
    return np.asarray(dv * pyr.stride + du, dtype=np.int64)


def _check_points(pyr: MatchPyramid, points: ArrayLike) -> NDArray[np.float64]:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        raise ValueError("no points to match")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite")
    far = float(np.hypot(pts[:, 0], pts[:, 1]).max())
    if far > pyr.reach:
        raise ValueError(
            f"a point lies {far:.1f} m from the robot, beyond the pyramid's reach {pyr.reach:g} m"
        )
    return pts


class SearchStats(TypedDict, total=False):
    """What the branch and bound did: the submap's points and the yaws tried, the nodes
    expanded per level (coarsest first) and in all, the threshold passes, the incumbent
    (first lower bound) and final threshold (scores), and the leaves reached."""

    nodes: list[int]
    points: int
    yaws: int
    incumbent: float
    passes: int
    threshold: float
    leaves: int
    evaluated: int


@dataclass
class MatchResult:
    """Distinct best poses ``(k, 3)`` (``map``, m/rad) and scores ``(k,)``, best first.

    ``lattice_poses``/``lattice_scores``: the same candidates before refinement (on the search
    lattice, the exact branch-and-bound optimum first). ``stats``: node counts per level,
    leaves, incumbent, threshold.
    """

    poses: NDArray[np.float64]
    scores: NDArray[np.float64]
    lattice_poses: NDArray[np.float64]
    lattice_scores: NDArray[np.float64]
    stats: SearchStats = field(default_factory=lambda: SearchStats())


def _nms(
    poses: NDArray[np.float64], order: NDArray[np.int64], keep: int, sep_m: float, sep_rad: float
) -> NDArray[np.int64]:
    """Indices of the best ``keep`` poses (``order``: their indices, best first), each farther
    than the separations from better ones."""
    chosen: list[int] = []
    for i in order:
        if len(chosen) >= keep:
            break
        ok = True
        for c in chosen:
            dyaw = yaw_gap(poses[i, 2], poses[c, 2])
            if math.hypot(poses[i, 0] - poses[c, 0], poses[i, 1] - poses[c, 1]) < sep_m and dyaw < sep_rad:
                ok = False
                break
        if ok:
            chosen.append(int(i))
    return np.asarray(chosen, dtype=np.int64)


_SETTLE_STEP = 0.01  # score: the first step down of a settling search's threshold (then doubled)


class Leaves(NamedTuple):
    """Lattice nodes of the search: yaw indices, search cells (u, v) and scores (for nodes
    above the leaves: their bounds)."""

    yi: NDArray[np.int64]
    u: NDArray[np.int64]
    v: NDArray[np.int64]
    score: NDArray[np.float64]

    def take(self, m: NDArray[np.bool_] | NDArray[np.int64]) -> Leaves:
        return Leaves(self.yi[m], self.u[m], self.v[m], self.score[m])

    def poses(self, pyr: MatchPyramid, yaws: NDArray[np.float64]) -> NDArray[np.float64]:
        """As poses (k, 3): the search cells' centres and the yaws (``map``)."""
        ox, oy = pyr.origin
        r = pyr.resolution
        return np.column_stack([ox + (self.u + 0.5) * r, oy + (self.v + 0.5) * r, yaws[self.yi]]).reshape(
            -1, 3
        )

    @staticmethod
    def join(parts: Sequence[Leaves]) -> Leaves:
        def cat(i: int) -> NDArray[Any]:
            return np.concatenate(
                [np.zeros(0, dtype=np.int64 if i < 3 else np.float64)] + [p[i] for p in parts]
            )

        return Leaves(cat(0), cat(1), cat(2), cat(3))


#: (keep, min_separation_m, min_separation_rad): how many distinct poses, and how far apart.
Separation = tuple[int, float, float]


def pick_leaves(
    pyr: MatchPyramid, yaws: NDArray[np.float64], leaves: Leaves, sep: Separation
) -> NDArray[np.int64]:
    """The best ``sep[0]`` distinct leaves (indices): by score, exact ties broken by yaw index,
    then cell row, then column, so the picks do not depend on the order the search found
    the leaves in."""
    order = np.lexsort((leaves.u, leaves.v, leaves.yi, -leaves.score)).astype(np.int64)
    return _nms(leaves.poses(pyr, yaws), order, *sep)


def _lattice_search(
    pyr: MatchPyramid,
    pts: NDArray[np.float64],
    yaws: NDArray[np.float64],
    window: float,
    min_score: float,
    beam: int,
    settle: Separation | None = None,
) -> tuple[Leaves, SearchStats]:
    """Branch and bound: every free lattice pose scoring >= max(min_score, best - window).

    ``settle``: stop as soon as the best distinct poses (:func:`pick_leaves`) are known; the
    leaves returned are then those down to the last threshold, a subset holding every pose
    that can be picked. Returns the leaves (unsorted) and stats.
    """
    off = _offsets(pyr, pts, yaws)
    n_pts = float(pts.shape[0])
    D = pyr.depth
    stats: SearchStats = {"nodes": [], "points": int(pts.shape[0]), "yaws": int(yaws.size)}

    def base_of(u: NDArray[np.int64], v: NDArray[np.int64]) -> NDArray[np.int64]:
        return (v + pyr.pad) * pyr.stride + (u + pyr.pad)

    def bound(
        k: int, yi: NDArray[np.int64], u: NDArray[np.int64], v: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        return _bounds(pyr.tables[k], base_of(u, v), yi, off) / n_pts

    def children(
        k: int, yi: NDArray[np.int64], u: NDArray[np.int64], v: NDArray[np.int64]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
        """The four sub-blocks (level k - 1) of level-k nodes that hold free space."""
        s = 1 << (k - 1)
        cy = np.repeat(yi, 4)
        cu = np.repeat(u, 4) + np.tile(np.array([0, s, 0, s], dtype=np.int64), u.size)
        cv = np.repeat(v, 4) + np.tile(np.array([0, 0, s, s], dtype=np.int64), v.size)
        fr = pyr.free[k - 1]
        ru, rv = cu >> (k - 1), cv >> (k - 1)
        inside = (ru < fr.shape[1]) & (rv < fr.shape[0])
        ok = np.zeros(cu.size, dtype=bool)
        ok[inside] = fr[rv[inside], ru[inside]]
        return cy[ok], cu[ok], cv[ok]

    fr = pyr.free[D]
    rv, ru = np.nonzero(fr)
    top_u = (ru.astype(np.int64) << D).astype(np.int64)
    top_v = (rv.astype(np.int64) << D).astype(np.int64)
    ny = yaws.size
    yi = np.repeat(np.arange(ny, dtype=np.int64), top_u.size)
    u = np.tile(top_u, ny)
    v = np.tile(top_v, ny)
    b = bound(D, yi, u, v)
    # Incumbent: a beam search (the ``beam`` best nodes of each level, expanded) reaches
    # real poses fast, and one of them is usually the optimum; its score sets the threshold
    # of the exact pass. A poor incumbent costs time only, never exactness.
    incumbent = -math.inf
    if b.size:
        order = np.argsort(-b, kind="stable")[: max(1, beam)]
        gy, gu, gv = yi[order], u[order], v[order]
        for k in range(D, 0, -1):
            gy, gu, gv = children(k, gy, gu, gv)
            gb = bound(k - 1, gy, gu, gv)
            order = np.argsort(-gb, kind="stable")[: max(1, beam)]
            gy, gu, gv = gy[order], gu[order], gv[order]
        incumbent = float(bound(0, gy, gu, gv).max()) if gy.size else -math.inf
    stats["incumbent"] = incumbent
    floor = max(min_score, incumbent - window)
    eps = 1e-12  # keep ties with the threshold (float sums of equal values)
    # pending[k]: chunks of level-k nodes bounded but not expanded (bound below the threshold
    # so far), each with its highest and lowest bound, so that a pass touches only the chunks
    # it admits from or drops from; in the order they were bounded.
    pending: list[list[tuple[Leaves, float, float]]] = [[] for _ in range(D + 1)]
    if b.size:
        pending[D].append((Leaves(yi, u, v, b), float(b.max()), float(b.min())))
    leaves: list[Leaves] = []
    counts = [0] * (D + 1)
    counts[D] = int(b.size)

    def lower_to(thr: float, dead: float) -> None:
        """Expand every node whose bound reaches ``thr``; leaves reaching it are collected.
        Nodes expanded by an earlier (higher) threshold are not visited again, and nodes
        bounded below ``dead`` (no later threshold goes that low) are dropped."""
        new: tuple[NDArray[np.int64], ...] | None = None
        for k in range(D, -1, -1):
            chunks = pending[k]
            if new is not None and new[0].size:
                cy, cu, cv = children(k + 1, *new)
                cb = bound(k, cy, cu, cv)
                counts[k] += int(cb.size)
                if cb.size:
                    chunks.append((Leaves(cy, cu, cv, cb), float(cb.max()), float(cb.min())))
            admitted: list[Leaves] = []
            kept: list[tuple[Leaves, float, float]] = []
            for nodes, hi, lo in chunks:
                if hi < thr - eps and lo >= dead - eps:
                    kept.append((nodes, hi, lo))  # nothing to admit, nothing to drop
                    continue
                admit = nodes.score >= thr - eps
                if admit.any():
                    admitted.append(nodes.take(admit))
                live = ~admit & (nodes.score >= dead - eps)
                if live.any():
                    rest = nodes.take(live)
                    kept.append((rest, float(rest.score.max()), float(rest.score.min())))
            pending[k] = kept
            got = Leaves.join(admitted)
            if k == 0:
                leaves.append(got)
            else:
                new = (got.yi, got.u, got.v)

    # Thresholds from high to low: a high one prunes hard and is cheap. Once the best leaf b
    # satisfies b - window >= threshold, every pose within the window of the optimum has been
    # collected: done. The floor (incumbent - window) always satisfies it.
    thr = max(floor, min(1.0, float(b.max()) if b.size else 0.0) - 0.1)
    passes = 0
    best = -math.inf
    step = _SETTLE_STEP
    while True:
        passes += 1
        # thresholds never go below the floor, nor, once a leaf is known, below best - window
        lower_to(thr, max(floor, best - window) if math.isfinite(best) else floor)
        best = max([best] + [float(lf.score.max()) for lf in leaves if lf.score.size])
        if thr <= floor or best - window >= thr - eps:
            break
        if not math.isfinite(best):
            thr = max(floor, thr - 0.1)
            continue
        low = max(floor, best - window)
        if settle is not None:
            # Every leaf not yet collected scores below thr - eps, so below every leaf
            # collected: once those hold ``keep`` distinct picks, nothing left can change
            # them. Lower the threshold in growing steps until they do (each pass expands
            # only what it newly admits: a step too small costs one pass, not nodes).
            found = Leaves.join(leaves)
            found = found.take(found.score >= max(min_score, best - window) - eps)
            if pick_leaves(pyr, yaws, found, settle).size >= settle[0]:
                break
            thr = max(low, thr - step)
            step *= 2.0
        else:
            thr = low
    out = Leaves.join(leaves)
    stats["nodes"] = counts[::-1]
    stats["passes"] = passes
    if out.score.size:
        thr = max(min_score, best - window)
        out = out.take(out.score >= thr - eps)
    stats["threshold"] = thr
    stats["leaves"] = int(out.score.size)
    stats["evaluated"] = int(sum(stats["nodes"]))
    return out, stats


def match(
    pyr: MatchPyramid,
    points: ArrayLike,
    yaw_step: float = math.radians(1.0),
    *,
    keep: int = 5,
    window: float = 0.2,
    min_score: float = 0.0,
    min_separation_m: float = 1.0,
    min_separation_rad: float = math.radians(30.0),
    beam: int = 256,
    refine_score: Any = None,
    refine_free: Any = None,
    exhaustive: bool = False,
) -> MatchResult:
    """The best ``keep`` distinct poses of the robot (``base_link`` in ``map``) for ``points``.

    ``points``: (n, 2) submap points in ``base_link`` (metres), none farther than the
    pyramid's reach. ``yaw_step``: radians between searched yaws. Every free lattice pose that
    scores at least ``max(min_score, best - window)`` is considered (exactly); of those, the
    best ``keep`` that lie ``min_separation_m`` / ``min_separation_rad`` from better ones are
    returned. ``refine_score(poses (m, 3)) -> (m,)``: when given (e.g. the full-resolution
    :meth:`~vprtool.core.sensor.LikelihoodField.score` of the same points), each candidate is
    refined by :func:`vprtool.core.scanmatch.refine` on it and scored with it; a refined pose
    that ``refine_free(xy)`` says is not free keeps its lattice pose. Without it the lattice
    poses and scores are returned. ``beam``: nodes per level of the incumbent's beam search
    (speed only; the result does not depend on it). ``exhaustive``: collect every pose within
    the window (``stats["leaves"]`` counts them all) instead of stopping once the ``keep``
    picks are settled; the picks are the same either way.
    """
    if keep < 1:
        raise ValueError("keep must be >= 1")
    pts = _check_points(pyr, points)
    yaws = yaw_grid(yaw_step)
    sep = (keep, float(min_separation_m), float(min_separation_rad))
    found, stats = _lattice_search(
        pyr, pts, yaws, max(0.0, window), min_score, beam, None if exhaustive else sep
    )
    picked = found.take(pick_leaves(pyr, yaws, found, sep))
    lat_p, lat_s = picked.poses(pyr, yaws), picked.score
    if refine_score is None:
        return MatchResult(lat_p.copy(), lat_s.copy(), lat_p, lat_s, stats)
    ref_p = np.empty_like(lat_p)
    ref_s = np.empty_like(lat_s)
    for i in range(lat_p.shape[0]):
        p, s = refine(
            refine_score, lat_p[i], step=0.5 * pyr.resolution, yaw_step=0.5 * yaw_step, min_step=0.005
        )
        if refine_free is not None and not bool(np.asarray(refine_free(p[None, :2]))[0]):
            p, s = lat_p[i].copy(), float(np.asarray(refine_score(lat_p[i][None, :]))[0])
        ref_p[i], ref_s[i] = p, s
    # Refinement can walk two lattice peaks onto one pose: merge again, best first.
    j = _nms(ref_p, np.argsort(-ref_s, kind="stable"), keep, min_separation_m, min_separation_rad)
    return MatchResult(ref_p[j], ref_s[j], lat_p, lat_s, stats)


def brute_force(pyr: MatchPyramid, points: ArrayLike, yaw_step: float) -> NDArray[np.float64]:
    """The lattice score of every pose, (n_yaws, height, width); ``-inf`` where the robot
    cell is not free. The reference :func:`match` is checked against (same lattice, same sums)."""
    pts = _check_points(pyr, points)
    yaws = yaw_grid(yaw_step)
    off = _offsets(pyr, pts, yaws)
    vv, uu = np.nonzero(pyr.free[0])
    u = uu.astype(np.int64)
    v = vv.astype(np.int64)
    base = (v + pyr.pad) * pyr.stride + (u + pyr.pad)
    out = np.full((yaws.size, pyr.height, pyr.width), -math.inf)
    for j in range(yaws.size):
        yi = np.full(base.size, j, dtype=np.int64)
        out[j, v, u] = _bounds(pyr.tables[0], base, yi, off) / float(pts.shape[0])
    return out


def track_candidates(
    poses: ArrayLike,
    motions: ArrayLike,
    scorers: list[Any],
    step: float = 0.05,
    yaw_step: float = math.radians(2.0),
    rounds: int = 10,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Follow each candidate through later scans: the decider between look-alike places.

    A look-alike place fits the window's submap, but as the robot drives on, the scans of the
    true place keep fitting and those of the wrong one fall off the map. Each candidate pose
    (k, 3) is moved by each odometry motion ``motions[j]`` (m, 3; ``base_link`` at scan j seen
    from ``base_link`` at the scan before, metres/radians), then re-fitted locally to scan j
    (:func:`vprtool.core.scanmatch.refine`, ``rounds`` rounds from ``step``/``yaw_step``, so
    odometry drift does not accumulate), and scored with ``scorers[j](poses) -> (n,)``.
    Returns the final poses (k, 3) and each candidate's mean score over the scans (k,).
    """
    from vprtool.core.geometry import se2_compose

    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3).copy()
    mv = np.asarray(motions, dtype=np.float64).reshape(-1, 3)
    if mv.shape[0] != len(scorers):
        raise ValueError("one scorer per motion")
    total = np.zeros(p.shape[0])
    for j in range(mv.shape[0]):
        for i in range(p.shape[0]):
            q = se2_compose(p[i], mv[j])
            p[i], sc = refine(scorers[j], q, step=step, yaw_step=yaw_step, min_step=0.01, max_rounds=rounds)
            total[i] += sc
    n = max(1, mv.shape[0])
    return p, total / n
