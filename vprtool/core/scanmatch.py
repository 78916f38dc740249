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

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.clustering import Hypothesis
from vprtool.core.geometry import angle_diff, se2_compose, wrap_angle
from vprtool.core.particle_filter import ParticleFilter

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


__all__ = [
    "region_search",
    "search_positions",
    "lattice_near",
    "refine",
    "refine_hypotheses",
    "fit_poses",
    "ScanCheckParams",
]


# --- checking VPR hypotheses against one scan ------------------------------------------------
@dataclass(frozen=True)
class ScanCheckParams:
    """Settings of :func:`refine_hypotheses` (config section ``cluster``, keys ``scan_*``).

    margin: metres searched around a cluster's matched positions; step, yaw_step: the
    coarse grid (m, rad) scored with ``coarse_beams`` beams; candidates: best coarse poses
    kept per region, at least ``separation`` m apart; refine_step, refine_yaw_step: finest
    pattern-search steps (m, rad) with all the filter's beams; accept: when even the best
    hypothesis scores less, the neighbourhoods of all the matches are searched too (if
    ``fallback``); keep: hypotheses scoring under this share of the best seed no particles.
    """

    margin: float = 1.0
    step: float = 0.1
    yaw_step: float = math.radians(4.0)
    coarse_beams: int = 30
    candidates: int = 5
    separation: float = 0.3
    refine_step: float = 0.05
    refine_yaw_step: float = math.radians(2.0)
    accept: float = 0.9
    keep: float = 0.8
    fallback: bool = False


def refine_hypotheses(
    pf: ParticleFilter,
    hyps: Sequence[Hypothesis],
    ranges: ArrayLike,
    angles: ArrayLike,
    range_min: float,
    range_max: float,
    back: ArrayLike,
    params: ScanCheckParams,
    matched_xy: ArrayLike | None = None,
) -> list[Hypothesis]:
    """Check each hypothesis against one scan and move it to where the scan fits.

    The matched database images were taken *near* the robot — often a metre or two off along
    the camera's line of sight — so a cluster only says where to look: every free position in
    the cluster's extent plus ``params.margin`` is scored at every yaw, and the best few are
    refined by pattern search with all the filter's beams and ranked by the filter's
    convergence score (:meth:`ParticleFilter.pose_score`).

    ``ranges``/``angles``: the scan (laser frame, deskewed if the filter deskews) taken at
    some time t_scan; ``back``: the odometry motion from t_scan to the reference time the
    hypotheses refer to (se2 ``odom(t_scan)^-1 ⊕ odom(t_ref)``), so results are moved back
    there. When even the best scores under ``params.accept`` (the right place got too few
    votes to form a cluster) and ``params.fallback`` is on, the neighbourhoods of *all*
    ``matched_xy`` (DBSCAN noise included) not searched yet are searched too, and the best
    place found there becomes one more hypothesis (``label`` -1, ``source`` ``matches``).
    Hypotheses scoring under ``params.keep`` of the best come back with ``kept`` False.
    """
    sensor = pf.sensor
    coarse = sensor.select_beams(ranges, angles, range_min, range_max, count=params.coarse_beams)
    fine = sensor.select_beams(ranges, angles, range_min, range_max)
    if len(fine) == 0:
        return list(hyps)
    grid = sensor.grid
    back_a = np.asarray(back, dtype=np.float64)

    def score_coarse(p: NDArray[np.float64]) -> NDArray[np.float64]:
        return sensor.score(p, coarse)

    def score_fine(p: NDArray[np.float64]) -> NDArray[np.float64]:
        return sensor.score(p, fine)

    def best_of(cands: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
        refined = [
            refine(score_fine, q, step=params.refine_step, yaw_step=params.refine_yaw_step)[0] for q in cands
        ]
        finals = [pf.pose_score(q, fine) for q in refined]
        k = int(np.argmax(finals))
        return refined[k], float(finals[k])

    def moved(h: Hypothesis, at_scan: NDArray[np.float64], sc: float) -> Hypothesis:
        pose = se2_compose(at_scan, back_a)
        return dataclasses.replace(
            h,
            x=float(pose[0]),
            y=float(pose[1]),
            yaw=float(angle_diff(pose[2], 0.0)),
            vpr_x=h.vpr_x,
            vpr_y=h.vpr_y,
            vpr_yaw=h.vpr_yaw,
            scan_score=sc,
        )

    out: list[Hypothesis] = []
    boxes = []
    for h in hyps:
        ext = h.extent or (h.x, h.y, h.x, h.y)
        lo = np.array(ext[:2]) - params.margin
        hi = np.array(ext[2:]) + params.margin
        boxes.append((lo, hi))
        cands, _ = region_search(
            score_coarse,
            lo,
            hi,
            params.step,
            params.yaw_step,
            free=grid.is_free,
            keep=params.candidates,
            min_separation=params.separation,
        )
        if cands.shape[0] == 0:
            cands = np.array([[h.x, h.y, h.yaw]])
        out.append(moved(h, *best_of(cands)))
    best = max(float(o.scan_score or 0.0) for o in out) if out else 0.0
    mxy = np.asarray(matched_xy, dtype=np.float64).reshape(-1, 2) if matched_xy is not None else None
    if params.fallback and best < params.accept and mxy is not None and len(mxy):
        xy = lattice_near(mxy, params.margin, params.step)
        for lo, hi in boxes:
            xy = xy[~np.all((xy >= lo) & (xy <= hi), axis=1)]
        xy = xy[grid.is_free(xy)] if xy.shape[0] else xy
        cands, _ = search_positions(
            score_coarse, xy, params.yaw_step, keep=params.candidates, min_separation=params.separation
        )
        if cands.shape[0]:
            at_scan, sc = best_of(cands)
            near = np.hypot(*(mxy - at_scan[:2]).T) <= params.margin
            votes = int(near.sum())
            h = Hypothesis(
                x=float(at_scan[0]),
                y=float(at_scan[1]),
                yaw=float(at_scan[2]),
                weight=votes / max(1, len(mxy)),
                label=-1,
                votes=votes,
                queries=0,
                source="matches",
            )
            out.append(moved(h, at_scan, sc))
            best = max(best, sc)
    return [dataclasses.replace(o, kept=bool(float(o.scan_score or 0.0) >= params.keep * best)) for o in out]


def fit_poses(
    pf: ParticleFilter,
    poses: ArrayLike,
    ranges: ArrayLike,
    angles: ArrayLike,
    range_min: float,
    range_max: float,
    refine_step: float = 0.05,
    refine_yaw_step: float = math.radians(2.0),
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each pose (n, 3) refined locally against one scan (pattern search with all the filter's
    beams) and its fit there (the filter's convergence score, [0, 1]). A scan without a
    usable beam gives the poses back with fit 0."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    fine = pf.sensor.select_beams(ranges, angles, range_min, range_max)
    if len(fine) == 0 or p.shape[0] == 0:
        return p.copy(), np.zeros(p.shape[0])

    def score_fine(q: NDArray[np.float64]) -> NDArray[np.float64]:
        return pf.sensor.score(q, fine)

    refined = np.array([refine(score_fine, q, step=refine_step, yaw_step=refine_yaw_step)[0] for q in p])
    fits = np.array([pf.pose_score(q, fine) for q in refined])
    return refined, fits
