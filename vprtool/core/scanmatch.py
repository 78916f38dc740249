"""Scan matching against the map: exhaustive search over a region, then local refinement.

Used to check VPR hypotheses against the laser before the filter is seeded (default mode):
the VPR cluster says *where to look* — the matched database images were taken somewhere near
the robot, often a metre off along the camera's line of sight — and one 360-degree scan says
*where exactly*, or that the place is a look-alike.

Both stages maximise a score function ``score(poses) -> (n,)`` (e.g. the likelihood-field
convergence score, :meth:`vprtool.core.sensor.LikelihoodField.score`), so they work for any
sensor model.

- :func:`region_search`: every free position on a ``step`` grid inside a box, every yaw in
  ``yaw_step`` steps; returns the best few poses, at least ``min_separation`` apart.
- :func:`search_positions`: the same over any set of positions, e.g. :func:`lattice_near`
  (the union of discs around points: every matched database position).
- :func:`refine`: coordinate-free pattern search around one pose, halving the steps each
  round (x, y, yaw together on a 3x3x3 stencil) until the finest step.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.geometry import wrap_angle

ScoreFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]
FreeFn = Callable[[NDArray[np.float64]], NDArray[np.bool_]]


def region_search(
    score: ScoreFn,
    lo: ArrayLike,
    hi: ArrayLike,
    step: float,
    yaw_step: float,
    free: FreeFn | None = None,
    keep: int = 5,
    min_separation: float = 0.3,
    chunk: int = 65536,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Best poses (k, 3) and their scores (k,), best first, over a box of positions × all yaws.

    ``lo``/``hi``: (x, y) corners of the box (metres); positions on a ``step`` grid centred in
    it; ``free``: keeps only positions it returns True for (e.g. the map's free space).
    See :func:`search_positions` for what is returned.
    """
    if step <= 0:
        raise ValueError("step must be positive")
    lo_a = np.asarray(lo, dtype=np.float64).reshape(2)
    hi_a = np.asarray(hi, dtype=np.float64).reshape(2)
    size = np.maximum(hi_a - lo_a, 0.0)
    counts = np.floor(size / step).astype(np.int64) + 1
    start = lo_a + 0.5 * (size - (counts - 1) * step)
    xs = start[0] + step * np.arange(counts[0])
    ys = start[1] + step * np.arange(counts[1])
    xy = np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1).reshape(-1, 2)
    if free is not None and xy.shape[0]:
        xy = xy[np.asarray(free(xy), dtype=bool)]
    return search_positions(score, xy, yaw_step, keep, min_separation, chunk)


def search_positions(
    score: ScoreFn,
    xy: ArrayLike,
    yaw_step: float,
    keep: int = 5,
    min_separation: float = 0.3,
    chunk: int = 65536,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Best poses (k, 3) and scores (k,), best first, over given positions (m, 2) × all yaws.

    Every yaw in ``yaw_step`` steps from -pi is tried at every position; per position only
    its best yaw is a candidate; of those, the ``keep`` best that lie at least
    ``min_separation`` m from every better one are returned (empty when ``xy`` is).
    """
    if yaw_step <= 0:
        raise ValueError("yaw_step must be positive")
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if xy.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros(0)
    yaws = -math.pi + yaw_step * np.arange(int(math.ceil(2.0 * math.pi / yaw_step - 1e-9)))
    ny = yaws.size
    best_s = np.empty(xy.shape[0])
    best_y = np.empty(xy.shape[0])
    per = max(1, chunk // ny)
    for s0 in range(0, xy.shape[0], per):
        part = xy[s0 : s0 + per]
        cand = np.column_stack([np.repeat(part, ny, axis=0), np.tile(yaws, part.shape[0])])
        sc = np.asarray(score(cand), dtype=np.float64).reshape(part.shape[0], ny)
        j = np.argmax(sc, axis=1)
        best_s[s0 : s0 + part.shape[0]] = sc[np.arange(part.shape[0]), j]
        best_y[s0 : s0 + part.shape[0]] = yaws[j]
    order = np.argsort(-best_s, kind="stable")
    chosen: list[int] = []
    for i in order:
        if len(chosen) >= keep:
            break
        if all(math.hypot(*(xy[i] - xy[c])) >= min_separation for c in chosen):
            chosen.append(int(i))
    idx = np.asarray(chosen, dtype=np.int64)
    poses = np.column_stack([xy[idx], best_y[idx]])
    return poses, best_s[idx]


def lattice_near(points: ArrayLike, radius: float, step: float) -> NDArray[np.float64]:
    """Positions (k, 2) of the ``step`` lattice (multiples of ``step``) within ``radius`` of any
    of ``points`` (m, 2): the union of discs around them, each lattice point once."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if p.shape[0] == 0 or radius < 0:
        return np.zeros((0, 2))
    from scipy.spatial import cKDTree

    lo = np.floor((p.min(axis=0) - radius) / step).astype(np.int64)
    hi = np.ceil((p.max(axis=0) + radius) / step).astype(np.int64)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="xy")
    xy = np.column_stack([gx.ravel(), gy.ravel()]) * step
    d, _ = cKDTree(p).query(xy, distance_upper_bound=radius + 1e-9)
    return np.asarray(xy[np.isfinite(d)], dtype=np.float64)


def refine(
    score: ScoreFn,
    pose: ArrayLike,
    step: float = 0.1,
    yaw_step: float = math.radians(4.0),
    min_step: float = 0.01,
    max_rounds: int = 40,
) -> tuple[NDArray[np.float64], float]:
    """Local maximum of ``score`` near ``pose`` (x, y, yaw): pattern search on a 3×3×3
    stencil of (±step, ±step, ±yaw_step), moving while it improves and halving both steps
    when it does not, until ``step`` < ``min_step``. Returns the pose and its score."""
    p = np.asarray(pose, dtype=np.float64).reshape(3).copy()
    cur = float(np.asarray(score(p[None, :]))[0])
    d = np.array([-1.0, 0.0, 1.0])
    stencil = np.stack(np.meshgrid(d, d, d, indexing="ij"), axis=-1).reshape(-1, 3)
    stencil = stencil[np.any(stencil != 0, axis=1)]
    s, ys = float(step), float(yaw_step)
    for _ in range(max_rounds):
        if s < min_step:
            break
        cand = p + stencil * np.array([s, s, ys])
        sc = np.asarray(score(cand), dtype=np.float64)
        k = int(np.argmax(sc))
        if sc[k] > cur + 1e-12:
            p, cur = cand[k], float(sc[k])
        else:
            s, ys = 0.5 * s, 0.5 * ys
    p[2] = float(wrap_angle(p[2]))
    return p, cur


__all__ = ["region_search", "search_positions", "lattice_near", "refine"]
