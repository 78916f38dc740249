"""Where an image database lets a spin's images decide: heading coverage over the map.

The judge (:mod:`vprtool.pipeline.judge`) scores a place by the database views a robot
spinning there should resemble: images taken within ``radius`` m of it, in sight of it,
looking within ``yaw_tol`` of each spin image's heading
(:attr:`vprtool.core.evidence.ViewProfile.scores`). Where the mapping tour never turned around, most
headings have no such view, and a place tied on the scan with a look-alike ends
``ambiguous`` for want of pictures ("the database has views … for only 20 % of the spin").
:func:`heading_coverage` gives, for points of the free space, the share of a full turn's
headings that have at least one such view: what a spin there would find. Read against
``outcome.coverage_min`` it says, before any relocalization, where the images can decide and
where a mapping run that turns around would be needed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from vprtool.core.geometry import angle_diff
from vprtool.core.grid import OccupancyGrid

__all__ = ["Coverage", "coverage_points", "database_coverage", "heading_coverage"]

F64 = NDArray[np.float64]


def coverage_points(grid: OccupancyGrid, step: float, clearance: float) -> F64:
    """(k, 2) points of a lattice ``step`` m apart (centred in its squares, in ``map``) that lie
    on free cells at least ``clearance`` m from every occupied cell: where a robot can stand."""
    if step <= 0.0 or not math.isfinite(step):
        raise ValueError(f"step must be a positive number of metres, got {step}")
    free = grid.free_cells_world()
    if free.shape[0] == 0:
        return np.zeros((0, 2))
    ij = np.floor(free / step).astype(np.int64)
    lo = ij.min(axis=0)
    rows = int(ij[:, 1].max() - lo[1]) + 1
    flat = np.unique((ij[:, 0] - lo[0]) * rows + (ij[:, 1] - lo[1]))  # 1-D: far faster than rows
    squares = np.column_stack([flat // rows + lo[0], flat % rows + lo[1]])
    pts = (squares + 0.5) * step
    ok = grid.is_free(pts)
    if clearance > 0.0:
        ok &= grid.distance_at(pts, clearance + grid.resolution) >= clearance
    return np.asarray(pts[ok], dtype=np.float64)


def _in_sight(grid: OccupancyGrid, a: F64, b: F64) -> NDArray[np.bool_]:
    """(m,): no occupied cell on the segment from each ``a`` to ``b`` (both (m, 2), ``map``),
    sampled every half cell; the last 1.5 cells before ``b`` are not looked at (an image's own
    pose may stand in the cell a wall was drawn into, as in :func:`vprtool.core.evidence.in_sight`)."""
    if a.shape[0] == 0:
        return np.zeros(0, dtype=np.bool_)
    occ = grid.occupied_mask()
    h, w = occ.shape
    ca, cb = grid.world_to_cell_float(a), grid.world_to_cell_float(b)  # cell units from here on
    span = cb - ca
    d = np.hypot(span[:, 0], span[:, 1])
    n = int(np.ceil(float(d.max()) / 0.5)) + 1
    t = np.linspace(0.0, 1.0, n)
    ok = np.ones(a.shape[0], dtype=np.bool_)
    chunk = max(1, 4_000_000 // n)  # pairs at a time: a large map's lattice stays within memory
    for s in range(0, a.shape[0], chunk):
        e = slice(s, s + chunk)
        reach = np.maximum(d[e] - 1.5, 0.0) / np.maximum(d[e], 1e-12)
        u = np.floor(ca[e, 0, None] + t[None, :] * span[e, 0, None]).astype(np.int64)
        v = np.floor(ca[e, 1, None] + t[None, :] * span[e, 1, None]).astype(np.int64)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        hit = np.zeros(u.shape, dtype=np.bool_)
        hit[inside] = occ[v[inside], u[inside]]
        ok[e] = ~(hit & (t[None, :] <= reach[:, None])).any(axis=1)
    return ok


def heading_coverage(
    grid: OccupancyGrid,
    db_poses: ArrayLike,
    points: ArrayLike,
    radius: float = 1.5,
    yaw_tol: float = math.radians(30.0),
    sight: bool = True,
    headings: int = 36,
) -> F64:
    """(k,): for each point (``points`` (k, ≥2), ``map``), the share in [0, 1] of ``headings``
    evenly spaced headings of a full turn for which the database (``db_poses`` (n, 3), camera
    headings) holds an image taken within ``radius`` m, looking within ``yaw_tol`` rad of it,
    and (``sight``) in sight of the point on the map — the views the judge would predict for a
    spin there. Two approximations keep a whole floor to a second or two: images taken within
    one map cell of each other (a turn in place) share one line of sight, from their mean
    position, and sight is sampled every half cell where the judge walks the cells exactly; on
    random databases the shares come out equal (tests)."""
    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))[:, :2]
    db = np.asarray(db_poses, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] == 0 or db.shape[0] == 0:
        return np.zeros(pts.shape[0])
    # Views taken from one spot (a turn in place) share one line of sight: look at each spot
    # once, with the headings its views cover.
    res = float(grid.resolution)
    spots, which = np.unique(np.round(db[:, :2] / res).astype(np.int64), axis=0, return_inverse=True)
    spot_xy = np.zeros((spots.shape[0], 2))
    np.add.at(spot_xy, which.ravel(), db[:, :2])
    spot_xy /= np.bincount(which.ravel(), minlength=spots.shape[0])[:, None]
    h = np.arange(headings) * (2.0 * math.pi / headings)
    looks = np.zeros((spots.shape[0], headings), dtype=np.bool_)
    np.logical_or.at(looks, which.ravel(), np.abs(angle_diff(db[:, 2][:, None], h[None, :])) <= yaw_tol)
    near = cKDTree(spot_xy).query_ball_point(pts, r=radius)
    pi = np.repeat(np.arange(pts.shape[0]), [len(v) for v in near])
    si = np.fromiter((j for v in near for j in v), dtype=np.int64, count=pi.size)
    if sight and pi.size:
        keep = _in_sight(grid, pts[pi], spot_xy[si])
        pi, si = pi[keep], si[keep]
    seen = np.zeros((pts.shape[0], headings), dtype=np.bool_)
    if pi.size:
        np.logical_or.at(seen, pi, looks[si])
    return np.asarray(seen.mean(axis=1), dtype=np.float64)


@dataclass(frozen=True)
class Coverage:
    """Heading coverage of a database over a map's free space: the lattice ``points`` (k, 2),
    ``step`` m apart, and each point's ``share`` of a turn with views (:func:`heading_coverage`);
    ``need``: the share a spin needs for the images to decide (``outcome.coverage_min``)."""

    points: F64
    share: F64
    step: float
    need: float

    @property
    def ready(self) -> float:
        """Share of the free space where a spin finds views for at least ``need`` of its turn."""
        return float(np.mean(self.share >= self.need)) if self.share.size else 0.0

    @property
    def any_view(self) -> float:
        """Share of the free space with at least one view in sight and in reach."""
        return float(np.mean(self.share > 0.0)) if self.share.size else 0.0

    @property
    def mean(self) -> float:
        """Mean share of a turn with views, over the free space."""
        return float(np.mean(self.share)) if self.share.size else 0.0

    def at(self, xy: ArrayLike) -> F64:
        """The share at the lattice point nearest to each position (``xy`` (m, ≥2)); 0 where the
        nearest point is more than one ``step`` away (not free space with clearance)."""
        q = np.atleast_2d(np.asarray(xy, dtype=np.float64))[:, :2]
        if self.points.shape[0] == 0:
            return np.zeros(q.shape[0])
        d, i = cKDTree(self.points).query(q)
        return np.where(d <= self.step, self.share[i], 0.0)


def database_coverage(
    grid: OccupancyGrid,
    db_poses: ArrayLike,
    *,
    radius: float,
    yaw_tol: float,
    sight: bool,
    need: float,
    step: float = 0.25,
    clearance: float = 0.3,
) -> Coverage:
    """:func:`heading_coverage` on the free space of ``grid`` (:func:`coverage_points`)."""
    pts = coverage_points(grid, step, clearance)
    share = heading_coverage(grid, db_poses, pts, radius, yaw_tol, sight)
    return Coverage(pts, share, float(step), float(need))
