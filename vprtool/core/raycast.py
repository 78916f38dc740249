"""A small exact grid ray caster, for tests and benchmarks of the filter.

``raycast`` walks every beam through the grid cell by cell (Amanatides & Woo traversal),
all beams of one scan at once, and returns the distance to the first occupied cell. It is
the reference "perfect laser"; the simulator has its own, richer sensor model.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.grid import OccupancyGrid


def raycast(
    grid: OccupancyGrid,
    pose: ArrayLike,
    angles: ArrayLike,
    max_range: float,
    unknown_is_occupied: bool = False,
) -> NDArray[np.float64]:
    """Ranges (m) from a laser at ``pose`` (x, y, yaw in ``map``) along ``angles`` (rad,
    laser frame) to the first occupied cell; ``inf`` when nothing is hit within
    ``max_range`` or the ray leaves the grid. A laser inside an occupied cell reads 0.
    """
    p = np.asarray(pose, dtype=np.float64).reshape(3)
    a = np.asarray(angles, dtype=np.float64).ravel()
    res = float(grid.resolution)
    ox, oy, oyaw = (float(v) for v in grid.origin)
    co, so = math.cos(oyaw), math.sin(oyaw)
    # Start point and directions in grid-frame cell units.
    sx = (co * (p[0] - ox) + so * (p[1] - oy)) / res
    sy = (-so * (p[0] - ox) + co * (p[1] - oy)) / res
    th = a + p[2] - oyaw
    dx = np.cos(th)
    dy = np.sin(th)
    occ = grid.occupied_mask()
    if unknown_is_occupied:
        occ = occ | grid.unknown_mask()
    h, w = occ.shape
    nb = a.size
    limit = float(max_range) / res
    # Every cell a ray enters is entered at an x- or a y-boundary crossing; the crossings
    # along each axis are evenly spaced in t, so build them all, merge them by t and walk
    # the merged sequence: the k-th event moves the cell one step along its axis.
    kmax = int(math.ceil(limit)) + 2
    ix0, iy0 = math.floor(sx), math.floor(sy)
    fx, fy = sx - ix0, sy - iy0
    with np.errstate(divide="ignore", invalid="ignore"):
        t_dx = np.where(dx != 0, np.abs(1.0 / dx), np.inf)
        t_dy = np.where(dy != 0, np.abs(1.0 / dy), np.inf)
        t_x0 = np.where(dx > 0, (1.0 - fx) * t_dx, fx * t_dx)
        t_y0 = np.where(dy > 0, (1.0 - fy) * t_dy, fy * t_dy)
        k = np.arange(kmax, dtype=np.float64)
        tx = t_x0[:, None] + k[None, :] * t_dx[:, None]
        ty = t_y0[:, None] + k[None, :] * t_dy[:, None]
    tx[~np.isfinite(tx)] = np.inf
    ty[~np.isfinite(ty)] = np.inf
    t_all = np.concatenate([np.zeros((nb, 1)), tx, ty], axis=1)
    is_x = np.concatenate([np.zeros((nb, 1)), np.ones((nb, kmax)), np.zeros((nb, kmax))], axis=1)
    is_y = np.concatenate([np.zeros((nb, 1)), np.zeros((nb, kmax)), np.ones((nb, kmax))], axis=1)
    order = np.argsort(t_all, axis=1, kind="stable")
    t_sorted = np.take_along_axis(t_all, order, axis=1)
    nx = np.cumsum(np.take_along_axis(is_x, order, axis=1), axis=1).astype(np.int64)
    ny = np.cumsum(np.take_along_axis(is_y, order, axis=1), axis=1).astype(np.int64)
    step_x = np.where(dx > 0, 1, -1)[:, None]
    step_y = np.where(dy > 0, 1, -1)[:, None]
    cx = ix0 + step_x * nx
    cy = iy0 + step_y * ny
    inside = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
    # The grid is convex: once a ray has been in it and left, it never comes back.
    left = (np.cumsum(inside, axis=1) > 0) & ~inside
    inside &= np.cumsum(left, axis=1) == 0
    hit = np.zeros(inside.shape, dtype=bool)
    hit[inside] = occ[cy[inside], cx[inside]]
    hit &= t_sorted <= limit
    first = np.argmax(hit, axis=1)
    out = np.full(nb, np.inf)
    has = hit[np.arange(nb), first]
    out[has] = t_sorted[np.arange(nb), first][has] * res
    out[out > max_range] = np.inf
    return out
