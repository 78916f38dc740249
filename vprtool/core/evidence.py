"""Evidence for and against pose hypotheses from a whole in-place spin.

Retrieval votes one query image at a time: in a floor of look-alike rooms a single picture
recurs, and the votes of a few distinctive-looking but wrong matches can outweigh the rest.
A *hypothesis* ``(x, y, yaw)`` says more: for every query image of the spin it predicts the
robot's pose when that image was taken (the hypothesis moved by the odometry between the
reference time and the query), and so *which* database images that query should resemble —
those taken near that position, looking the same way. :func:`spin_evidence` scores each
hypothesis by how well the spin's images agree with those predictions, over the whole turn.

:func:`query_similarity` turns descriptor distances into per-query similarities in [0, 1]
(1 = the query's best database match, 0 = its median), so that queries of different
contrast weigh alike and the two metrics compare.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.geometry import angle_diff, se2_compose
from vprtool.core.grid import OccupancyGrid
from vprtool.core.raycast import raycast


def query_similarity(
    query_desc: ArrayLike, db_desc: ArrayLike, metric: str = "euclidean"
) -> NDArray[np.float64]:
    """(q, n) similarity of every query to every database descriptor, per query rescaled so
    its best match is 1 and its median 0 (clipped at 0). ``metric``: euclidean | cosine."""
    q = np.asarray(query_desc, dtype=np.float64)
    d = np.asarray(db_desc, dtype=np.float64)
    if metric == "cosine":
        qn = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
        dn = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        raw = qn @ dn.T
    else:
        sq = np.sum(q * q, axis=1)[:, None] + np.sum(d * d, axis=1)[None, :] - 2.0 * (q @ d.T)
        raw = -np.sqrt(np.maximum(sq, 0.0))
    best = raw.max(axis=1, keepdims=True)
    med = np.median(raw, axis=1, keepdims=True)
    span = np.maximum(best - med, 1e-12)
    return np.asarray(np.clip((raw - med) / span, 0.0, 1.0), dtype=np.float64)


def _predicted_views(
    pred: NDArray[np.float64],
    db: NDArray[np.float64],
    radius: float,
    yaw_tol: float,
    visible: NDArray[np.bool_] | None = None,
) -> NDArray[np.bool_]:
    """(q, n): which database images (poses ``db``) show what a camera at each predicted pose
    (``pred``, (q, 3)) sees: taken within ``radius`` m, heading within ``yaw_tol`` rad, and
    (``visible``, (n,), when given) in sight of the place."""
    dxy = np.hypot(db[None, :, 0] - pred[:, None, 0], db[None, :, 1] - pred[:, None, 1])
    dyaw = np.abs(angle_diff(db[None, :, 2], pred[:, None, 2]))
    ok = (dxy <= radius) & (dyaw <= yaw_tol)
    if visible is not None:
        ok &= np.asarray(visible, dtype=np.bool_)[None, :]
    return np.asarray(ok, dtype=np.bool_)


def in_sight(grid: OccupancyGrid, places: ArrayLike, db_poses: ArrayLike, radius: float) -> NDArray[np.bool_]:
    """(k, n): which database images were taken within ``radius`` m of each place (``places``
    (k, ≥2), ``map``) *and* in sight of it on the map — no occupied cell on the straight line
    between them. An image taken 1 m away on the other side of a wall shows the next room,
    not what a robot here sees; counting it as a predicted view would score the place by
    its neighbour's looks."""
    pl = np.atleast_2d(np.asarray(places, dtype=np.float64))[:, :2]
    db = np.asarray(db_poses, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((pl.shape[0], db.shape[0]), dtype=np.bool_)
    slack = 1.5 * float(grid.resolution)  # the first occupied cell may hold the image's own pose
    for i, c in enumerate(pl):
        d = np.hypot(db[:, 0] - c[0], db[:, 1] - c[1])
        near = np.nonzero(d <= radius)[0]
        if near.size == 0:
            continue
        bearing = np.arctan2(db[near, 1] - c[1], db[near, 0] - c[0])
        hit = raycast(grid, (c[0], c[1], 0.0), bearing, radius + slack)
        out[i, near] = ~(hit < d[near] - slack)  # inf (nothing hit) is in sight
    return out


#: Distance step (m) of :func:`view_profiles`: column b holds the views taken at least
#: ``b * PROFILE_STEP`` m from the predicted pose.
PROFILE_STEP = 0.1


def view_profiles(
    candidates: ArrayLike,
    query_rel: ArrayLike,
    similarity: ArrayLike,
    db_poses: ArrayLike,
    radius: float = 1.5,
    yaw_tol: float = math.radians(30.0),
    visible: ArrayLike | None = None,
    bins: int | None = None,
) -> ViewProfile:
    """Per candidate and spin image, how well the image agrees with the views the candidate
    predicts it shows, by the distance those views were taken at.

    ``candidates`` (k, 3): base poses in ``map`` at the reference time t_ref (m, rad);
    ``query_rel`` (q, 3): the base pose at each query's time seen from the base at t_ref
    (odometry ``odom(t_ref)^-1 ⊕ odom(t_query)``; yaw only, for a spin in place);
    ``similarity`` (q, n): :func:`query_similarity`; ``db_poses`` (n, 3): the database
    images' poses (``map``, the camera heading as the database records it).

    For candidate c and query j the predicted pose is ``c ⊕ query_rel[j]``; the database
    images within ``radius`` m of it whose heading is within ``yaw_tol`` of its heading are
    what query j should look like. :attr:`ViewProfile.scores` (k, q) is the query's best
    similarity among them — NaN when there is none: the mapping tour never looked that way
    from there, which says nothing about the place. ``visible`` (k, n), when given
    (:func:`in_sight`), leaves out database images not in sight of the candidate.

    A picture taken 0.1 m from a place resembles what a camera there sees more than one
    taken 1 m away, so two places are compared fairly only on views taken at like distances
    from each (:func:`matched_views`): a twin room the mapping run crossed near the
    predicted spot must not outscore the true room it passed a metre from. ``bins``
    distance columns (default: up to ``radius``, every :data:`PROFILE_STEP` m)."""
    cand = np.asarray(candidates, dtype=np.float64).reshape(-1, 3)
    rel = np.asarray(query_rel, dtype=np.float64).reshape(-1, 3)
    sim = np.asarray(similarity, dtype=np.float64)
    db = np.asarray(db_poses, dtype=np.float64).reshape(-1, 3)
    if sim.shape != (rel.shape[0], db.shape[0]):
        raise ValueError(
            f"similarity must be (queries, database) = {(rel.shape[0], db.shape[0])}, got {sim.shape}"
        )
    nb = int(bins) if bins is not None else int(math.floor(radius / PROFILE_STEP + 1e-9)) + 1
    nb = max(nb, 1)
    near = np.full((cand.shape[0], rel.shape[0]), np.nan)
    far = np.full((cand.shape[0], rel.shape[0], nb), np.nan)
    if rel.shape[0] == 0 or db.shape[0] == 0:
        return ViewProfile(near, far)
    vis = _visibility(visible, cand.shape[0], db.shape[0])
    for i, c in enumerate(cand):
        pred = se2_compose(c, rel)
        ok = _predicted_views(pred, db, radius, yaw_tol, None if vis is None else vis[i])
        seen = ok.any(axis=1)
        if not seen.any():
            continue
        qi, vi = np.nonzero(ok)  # the few predicted views of each image
        d = np.hypot(db[vi, 0] - pred[qi, 0], db[vi, 1] - pred[qi, 1])
        lo = np.full(rel.shape[0], np.inf)
        np.minimum.at(lo, qi, d)
        near[i, seen] = lo[seen]
        # best per distance bin, then the best of every bin at or beyond each one
        by_bin = np.full((rel.shape[0], nb), -np.inf)
        np.maximum.at(
            by_bin, (qi, np.minimum(np.floor(d / PROFILE_STEP + 1e-9), nb - 1).astype(np.int64)), sim[qi, vi]
        )
        best = np.maximum.accumulate(by_bin[:, ::-1], axis=1)[:, ::-1]
        far[i] = np.where(np.isfinite(best), best, np.nan)
    return ViewProfile(near, far)


class ViewProfile(NamedTuple):
    """Per candidate and spin image, the predicted database views by distance
    (:func:`view_profiles`): ``near`` (k, q), how far from the predicted pose the nearest
    was taken (m; NaN: none); ``far`` (k, q, B), the best similarity among those taken at
    least ``b * PROFILE_STEP`` m away (non-increasing in b; NaN: none that far)."""

    near: NDArray[np.float64]
    far: NDArray[np.float64]

    @property
    def scores(self) -> NDArray[np.float64]:
        """(k, q): each image's best score over all its predicted views (column 0)."""
        return self.far[:, :, 0]


def matched_views(
    near_a: ArrayLike, far_a: ArrayLike, near_b: ArrayLike, far_b: ArrayLike, slack: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two places' per-image view scores on views taken at like distances: for each spin
    image, only the views of either place taken at least (the farther of the two nearest
    views) − ``slack`` m from its predicted pose count (the :data:`PROFILE_STEP` column at
    or just beyond that distance). ``near_*`` (q,), ``far_*`` (q, B): one candidate's rows of
    :func:`view_profiles`. NaN where either place has no view that far; compare the two
    with :func:`paired_lead`."""
    na, nb_ = np.asarray(near_a, dtype=np.float64).ravel(), np.asarray(near_b, dtype=np.float64).ravel()
    fa, fb = np.asarray(far_a, dtype=np.float64), np.asarray(far_b, dtype=np.float64)
    if fa.ndim != 2 or fa.shape != fb.shape or na.shape != nb_.shape or fa.shape[0] != na.size:
        raise ValueError(
            f"view profiles of different shapes: {fa.shape}/{na.shape} and {fb.shape}/{nb_.shape}"
        )
    va, vb = np.full(na.size, np.nan), np.full(na.size, np.nan)
    both = np.isfinite(na) & np.isfinite(nb_)
    if not both.any() or fa.shape[1] == 0:
        return va, vb
    floor = np.maximum(na[both], nb_[both]) - max(float(slack), 0.0)
    col = np.clip(np.ceil(floor / PROFILE_STEP - 1e-9), 0, fa.shape[1] - 1).astype(np.int64)
    rows = np.nonzero(both)[0]
    va[rows], vb[rows] = fa[rows, col], fb[rows, col]
    return va, vb


def _visibility(visible: ArrayLike | None, k: int, n: int) -> NDArray[np.bool_] | None:
    if visible is None:
        return None
    v = np.asarray(visible, dtype=np.bool_)
    if v.shape != (k, n):
        raise ValueError(f"visible must be (candidates, database) = {(k, n)}, got {v.shape}")
    return v


def spin_evidence(views: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Whole-spin appearance score in [0, 1] of each candidate, and its coverage, from its
    per-image :attr:`ViewProfile.scores` (k, q).

    The score is the mean over the spin's images (0 where the candidate predicts a view the
    database never saw); the *coverage* is the share of the images for which such a
    database view exists: a low score with a low coverage says the mapping tour never
    looked around there, not that the place looks different, so the score of a poorly
    covered candidate is no evidence against it (:func:`paired_lead` compares two
    candidates on the views both have).
    """
    v = np.asarray(views, dtype=np.float64)
    if v.ndim != 2:
        raise ValueError(f"view scores must be (candidates, images), got shape {v.shape}")
    if v.shape[1] == 0:
        return np.zeros(v.shape[0]), np.zeros(v.shape[0])
    seen = np.isfinite(v)
    return np.where(seen, v, 0.0).mean(axis=1), seen.mean(axis=1)


def paired_lead(a: ArrayLike, b: ArrayLike) -> tuple[float, float, float]:
    """Compare two candidates' per-query view scores (:attr:`ViewProfile.scores`, NaN = no view) on
    the queries *both* have a database view for: ``(mean a, mean b, shared share of the
    spin)`` over those queries (means 0 when none is shared). A place the mapping tour saw
    from fewer headings is thus neither punished nor favoured for it."""
    va, vb = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    if va.shape != vb.shape:
        raise ValueError(f"view scores of different spins: {va.shape} and {vb.shape}")
    both = np.isfinite(va) & np.isfinite(vb)
    if va.size == 0 or not both.any():
        return 0.0, 0.0, 0.0
    return float(va[both].mean()), float(vb[both].mean()), float(both.mean())


def verified_views(
    candidates: ArrayLike,
    query_rel: ArrayLike,
    similarity: ArrayLike,
    db_poses: ArrayLike,
    inliers: Callable[[NDArray[np.int64]], ArrayLike],
    radius: float = 1.5,
    yaw_tol: float = math.radians(30.0),
    queries: int = 8,
    views: int = 2,
    full: int = 30,
    visible: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """(k, q): per spin image, the agreement in [0, 1] of each candidate's predicted views
    with it from geometrically verified local-feature matches instead of global descriptors.

    Global descriptors of two rooms furnished from the same catalogue are close; which
    poster hangs on *this* wall, seen from *here*, is not. For ``queries`` spin images
    spread evenly over the turn, each candidate predicts its views as in
    :func:`view_profiles`; the ``views`` predicted database images most alike in the global
    descriptor are checked, the best count is taken, and ``min(count / full, 1)`` is the
    entry. NaN for the images not checked and where the candidate predicts no view.
    ``inliers(pairs)``: the counts (RANSAC inliers of local features,
    :class:`vprtool.models.rerank.Reranker`) for an (n, 2) array of distinct
    ``(query index, db index)`` pairs, asked once for all of them, so the caller may check
    them in parallel. Arguments otherwise as in :func:`view_profiles`.
    """
    cand = np.asarray(candidates, dtype=np.float64).reshape(-1, 3)
    rel = np.asarray(query_rel, dtype=np.float64).reshape(-1, 3)
    sim = np.asarray(similarity, dtype=np.float64)
    db = np.asarray(db_poses, dtype=np.float64).reshape(-1, 3)
    nq = rel.shape[0]
    out = np.full((cand.shape[0], nq), np.nan)
    if nq == 0 or db.shape[0] == 0:
        return out
    picked = checked_queries(nq, queries)
    vis = _visibility(visible, cand.shape[0], db.shape[0])
    wanted: list[tuple[int, int, NDArray[np.int64]]] = []  # (candidate, query, views to check)
    for i, c in enumerate(cand):
        seen = _predicted_views(
            se2_compose(c, rel[picked]), db, radius, yaw_tol, None if vis is None else vis[i]
        )
        for row, j in enumerate(picked):
            ok = np.nonzero(seen[row])[0]
            if ok.size:
                wanted.append((i, int(j), ok[np.argsort(-sim[j, ok], kind="stable")[: max(views, 1)]]))
    if not wanted:
        return out
    pairs = np.unique(np.array([(j, b) for _, j, best in wanted for b in best], dtype=np.int64), axis=0)
    counts = np.asarray(inliers(pairs), dtype=np.int64).ravel()
    if counts.shape != (pairs.shape[0],):
        raise ValueError(f"inliers gave {counts.size} counts for {pairs.shape[0]} pairs")
    got = {(int(j), int(b)): int(n) for (j, b), n in zip(pairs, counts, strict=True)}
    for i, j, best in wanted:
        count = max(got[(j, int(b))] for b in best)
        out[i, j] = min(count / float(max(full, 1)), 1.0)
    return out


def checked_queries(n_queries: int, queries: int) -> NDArray[np.int64]:
    """The indices of ``queries`` spin images spread evenly over ``n_queries`` (all when fewer)."""
    if n_queries <= 0:
        return np.zeros(0, dtype=np.int64)
    k = min(max(queries, 1), n_queries)
    return np.unique(np.linspace(0, n_queries - 1, k).round().astype(np.int64))


def _valid_beams(
    ranges: ArrayLike, angles: ArrayLike, range_min: float, range_max: float, max_beams: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The beams with a return (not below ``range_min``, not at ``range_max``), at most
    ``max_beams`` of them evenly spaced over the scan."""
    r = np.asarray(ranges, dtype=np.float64).ravel()
    a = np.asarray(angles, dtype=np.float64).ravel()
    ok = np.isfinite(r) & (r >= max(range_min, 0.05)) & (r < range_max - 1e-3)
    idx = np.nonzero(ok)[0]
    if idx.size > max_beams:
        idx = idx[np.linspace(0, idx.size - 1, max_beams).round().astype(np.int64)]
    return r[idx], a[idx]


#: Beam-model mixture of :func:`beam_evidence`: a return where the map has an obstacle, one
#: stopped short by something the map lacks (people, moved furniture), and noise.
BEAM_HIT, BEAM_SHORT, BEAM_RANDOM = 0.75, 0.2, 0.05


class BeamEvidence(NamedTuple):
    """Per base pose: ``through``, the share of the beams that pass through the map's walls;
    ``ll``, the mean log-likelihood per beam (see :func:`beam_evidence`)."""

    through: NDArray[np.float64]
    ll: NDArray[np.float64]


def beam_evidence(
    grid: OccupancyGrid,
    poses: ArrayLike,
    laser_pose: ArrayLike,
    ranges: ArrayLike,
    angles: ArrayLike,
    range_min: float,
    range_max: float,
    tol: float = 0.3,
    sigma: float = 0.08,
    max_beams: int = 180,
    max_dist: float = 1.0,
) -> BeamEvidence:
    """What one scan says of each base pose (k, 3) in ``map``, with the map ray-cast along
    every beam as well as looked up at its end (``laser_pose``: the laser in the base frame;
    ranges/angles in the laser frame; ``max_beams`` valid beams, evenly spaced, are used).

    *Through*: a beam that ends more than ``tol`` m (+5 % of its range) beyond the first
    occupied cell the map has along it saw through a wall the map says is there. People and
    moved furniture only ever shorten beams, so at the true pose on the right map this share
    stays near 0 even in a crowd; a pose on the wrong map, or in a wrong room whose walls
    happen to catch the scan's end points, has many such beams. (The tolerance absorbs the
    speckle a mapping run leaves along walls.)

    *Log-likelihood*: each beam is a mixture of three explanations: it ended on an obstacle of
    the map (Gaussian in the distance from its end point to the nearest occupied cell,
    ``sigma`` m), it was stopped short of the first wall along it, at range ``e`` (uniform on
    [0, e): a person, a moved chair), or noise (uniform on [0, range_max)); a beam seen through
    a wall is explained by noise alone, so it costs the most. Two places with the same walls
    but furniture half a metre apart differ on every beam that reaches the furniture, where
    the likelihood-field fit, which looks only at end points, forgives both (and trimming
    drops them); identical twin rooms score alike. The value compares between poses scored
    on the same scan: their difference is a log-likelihood ratio per beam.

    Both are 0 when the scan has no usable beam.
    """
    r, a = _valid_beams(ranges, angles, range_min, range_max, max_beams)
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    through, ll = np.zeros(p.shape[0]), np.zeros(p.shape[0])
    if r.size == 0:
        return BeamEvidence(through, ll)
    norm = BEAM_HIT / (sigma * math.sqrt(2.0 * math.pi))
    lp = np.asarray(laser_pose, dtype=np.float64).reshape(3)
    noise = BEAM_RANDOM / range_max
    for i, base in enumerate(p):
        laser = se2_compose(base, lp)
        e = np.minimum(raycast(grid, laser, a, range_max), range_max)
        th = laser[2] + a
        ends = np.stack([laser[0] + r * np.cos(th), laser[1] + r * np.sin(th)], axis=-1)
        d = grid.distance_at(ends, max_dist).astype(np.float64)
        seen_through = r > e + tol + 0.05 * r
        hit = norm * np.exp(-0.5 * (d / sigma) ** 2)
        short = np.where(r < e, BEAM_SHORT / np.maximum(e, 1e-3), 0.0)
        through[i] = float(np.mean(seen_through))
        ll[i] = float(np.mean(np.log(np.where(seen_through, noise, hit + short + noise))))
    return BeamEvidence(through, ll)


def mean_beam_evidence(
    grid: OccupancyGrid,
    laser_pose: ArrayLike,
    views: Iterable[tuple[ArrayLike, tuple[ArrayLike, ArrayLike, float, float]]],
    tol: float = 0.3,
    sigma: float = 0.08,
    max_dist: float = 1.0,
) -> BeamEvidence:
    """:func:`beam_evidence` of the same places over several scans: ``views`` gives, per scan,
    the places' base poses (k, 3) at that scan's time and the scan ``(ranges, angles,
    range_min, range_max)``. ``through`` is the first scan's (the latest, by convention);
    ``ll`` the mean over the scans — one scan's is noisy where people pass the robot. Zeros
    when there is no scan."""
    through: NDArray[np.float64] | None = None
    lls: list[NDArray[np.float64]] = []
    for poses, (ranges, angles, rmin, rmax) in views:
        ev = beam_evidence(grid, poses, laser_pose, ranges, angles, rmin, rmax, tol, sigma, max_dist=max_dist)
        through = ev.through if through is None else through
        lls.append(ev.ll)
    if through is None:
        return BeamEvidence(np.zeros(0), np.zeros(0))
    return BeamEvidence(through, np.asarray(np.mean(lls, axis=0), dtype=np.float64))
