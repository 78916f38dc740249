"""How ``relocalize`` judges its result: the candidates and the evidence for each, then
:func:`vprtool.core.outcome.decide` (converged / ambiguous / failed).

Candidates are the filter's final mode and every VPR hypothesis (and, in scan mode, the
global matcher's poses), all brought to the time of the filter's last update with odometry,
refined against that scan and scored: scan fit there, appearance agreement over the whole
spin (:func:`vprtool.core.evidence.spin_evidence`), particle mass near them.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from vprtool.config import Config, OutcomeConfig, section_kwargs
from vprtool.core.clustering import Hypothesis
from vprtool.core.evidence import (
    beam_evidence,
    checked_queries,
    in_sight,
    mean_beam_evidence,
    query_similarity,
    spin_evidence,
    verified_views,
    view_profiles,
)
from vprtool.core.geometry import angle_diff, se2_between, se2_compose
from vprtool.core.globalmatch import MatchPyramid, match
from vprtool.core.grid import OccupancyGrid
from vprtool.core.outcome import Candidate, Outcome, beam_keeps, decide, same_mode, tie_margin
from vprtool.core.particle_filter import ParticleFilter
from vprtool.core.raycast import raycast
from vprtool.core.scanmatch import fit_poses
from vprtool.io.odometry import OdomTrack


def _mass_near(pf: ParticleFilter, poses: np.ndarray, sep_m: float, sep_rad: float) -> np.ndarray:
    p, w = pf.particles, pf.weights
    out = np.zeros(poses.shape[0])
    for i, c in enumerate(poses):
        near = (np.hypot(p[:, 0] - c[0], p[:, 1] - c[1]) < sep_m) & (
            np.abs(angle_diff(p[:, 2], c[2])) < sep_rad
        )
        out[i] = float(w[near].sum())
    return out


def _earlier(
    poses: np.ndarray,
    t_final: int,
    recent: Sequence[tuple[int, tuple[Any, Any, float, float]]],
    odom: OdomTrack,
) -> Iterator[tuple[np.ndarray, tuple[Any, Any, float, float]]]:
    """The poses (at ``t_final``) moved back by odometry to each earlier recent scan's time,
    with that scan (scans whose time has no odometry are left out)."""
    for t, beams in recent[:-1]:
        try:
            back = se2_between(*odom.at(np.array([t_final, t], dtype=np.int64)))
        except ValueError:
            continue
        yield se2_compose(poses, back), beams


def _mean_fit(
    pf: ParticleFilter,
    poses: np.ndarray,
    t_final: int,
    recent: Sequence[tuple[int, tuple[Any, Any, float, float]]],
    odom: OdomTrack,
    last_fit: np.ndarray,
) -> np.ndarray:
    """Mean fit of poses (at ``t_final``) over the recent scans, each pose moved back to each
    scan's time by odometry."""
    total, n = last_fit.astype(np.float64).copy(), 1
    for moved, beams in _earlier(poses, t_final, recent, odom):
        sel = pf.sensor.select_beams(*beams)
        if len(sel) == 0:
            continue
        total += np.array([pf.pose_score(q, sel) for q in moved])
        n += 1
    return np.asarray(total / n, dtype=np.float64)


def _beam_evidence(
    pf: ParticleFilter,
    poses: np.ndarray,
    t_final: int,
    recent: Sequence[tuple[int, tuple[Any, Any, float, float]]],
    odom: OdomTrack,
    tied: np.ndarray,
    o: OutcomeConfig,
) -> tuple[list[float | None], list[float | None]]:
    """Per pose (at ``t_final``): the share of the last scan's beams seen through the map's
    walls, and, for the ``tied`` ones (a boolean mask), the mean beam-model log-likelihood per
    beam over the recent scans (:func:`vprtool.core.evidence.beam_evidence`; None otherwise)."""
    grid, laser = pf.sensor.grid, pf.sensor.laser_pose
    tol, sigma, dmax = o.see_through_tol, o.beam_sigma, pf.sensor.max_dist
    last = recent[-1][1]
    views = [(poses[tied], last), *((p[tied], beams) for p, beams in _earlier(poses, t_final, recent, odom))]
    ev = mean_beam_evidence(grid, laser, views, tol, sigma, dmax)
    through = np.zeros(len(poses))
    through[tied] = ev.through
    if not tied.all():
        through[~tied] = beam_evidence(grid, poses[~tied], laser, *last, tol, sigma, max_dist=dmax).through
    ll: list[float | None] = [None] * len(poses)
    for k, v in zip(np.nonzero(tied)[0], ev.ll, strict=True):
        ll[int(k)] = float(v)
    return [float(v) for v in through], ll


def _still_tied(
    tied_mask: np.ndarray, fits: np.ndarray, beam_ll: list[float | None], o: OutcomeConfig
) -> np.ndarray:
    """Indices of the places the images may have to tell apart: tied on the fit
    (``tied_mask``) and kept by the beam model (:func:`vprtool.core.outcome.beam_keeps`)."""
    tied = np.nonzero(tied_mask)[0]
    lls = [beam_ll[int(k)] for k in tied]
    if any(v is None for v in lls):
        return tied
    keeps = beam_keeps(
        [float(fits[k]) for k in tied], [float(v or 0.0) for v in lls], o.scan_lead, o.fit_trade, o.beam_min
    )
    return np.asarray(tied[np.asarray(keeps, dtype=bool)], dtype=np.int64)


def map_twins(
    pyr: MatchPyramid, grid: OccupancyGrid, pose: np.ndarray, cfg: Config, beams: int = 180
) -> tuple[np.ndarray, np.ndarray]:
    """Places where the *map* looks as it does around ``pose`` (x, y, yaw in ``map``): a
    noise-free full turn of ``beams`` ranges ray-cast on the map from ``pose``, matched against
    the whole map by the global matcher (section ``scanmatch``: every distinct pose within
    ``outcome.twin_window`` of the best, up to ``outcome.lookalikes`` + 1). Poses (k, 3) and their
    lattice scores (k,); ``pose`` itself is among them. The scan the robot took there may
    have missed a twin room (people in the way, moved furniture): the map does not."""
    a = np.linspace(-math.pi, math.pi, beams, endpoint=False)
    r = raycast(grid, pose, a, pyr.reach)
    ok = np.isfinite(r) & (r > 0.0)
    if not ok.any():
        return np.zeros((0, 3)), np.zeros(0)
    pts = np.column_stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])])
    s = cfg.scanmatch
    res = match(
        pyr,
        pts,
        math.radians(s.yaw_step_deg),
        keep=max(1, cfg.outcome.lookalikes) + 1,
        window=cfg.outcome.twin_window,
        min_separation_m=cfg.outcome.separation_m,
        min_separation_rad=math.radians(cfg.outcome.separation_deg),
    )
    return np.asarray(res.poses, dtype=np.float64).reshape(-1, 3), np.asarray(res.scores, dtype=np.float64)


def judge(
    pf: ParticleFilter,
    final_pose: np.ndarray,
    t_final: int,
    recent: Sequence[tuple[int, tuple[Any, Any, float, float]]],
    filter_converged: bool,
    hyps: Sequence[Hypothesis],
    t_ref: int,
    odom: OdomTrack,
    cfg: Config,
    spin: dict[str, Any] | None = None,
    extra: Sequence[tuple[np.ndarray, int, str]] = (),
    filter_settled: bool = False,
    pyramid: MatchPyramid | None = None,
) -> Outcome:
    """The outcome of one relocalization.

    ``final_pose``/``t_final``: the filter's estimate and its time (ns); ``recent``: the last
    scans it weighed, ``(t_ns, (ranges, angles, range_min, range_max))``, the last at
    ``t_final``: candidates are refined on the last and their fit is the mean over all of them
    (one scan's fit is noisy where people stand near the robot); ``hyps``: VPR
    hypotheses at ``t_ref``; ``spin``: for the appearance score, ``query_t_ns``,
    ``query_desc``, ``db_desc``, ``db_poses`` and ``metric``; ``extra``: more candidate poses
    with the bag time (ns) each refers to and their source (the lidar-only global matcher);
    ``filter_settled``: the filter did not converge, but its last updates held one tight,
    dominant mode (at ``final_pose``) with a best-particle score under ``converge_score``;
    ``pyramid``: the global matcher's tables of the map, for ``outcome.map_twins``.
    """
    o = cfg.outcome
    sep_rad = math.radians(o.separation_deg)
    poses = [np.asarray(final_pose, dtype=np.float64)]
    sources = ["filter"]
    if pf.mode_quota > 0.0:
        # The other modes the filter kept apart (look-alike places it could not yet rule out).
        for pose, _mass in pf.modes(cfg.filter.mode_max, cfg.filter.mode_min_mass)[1:]:
            poses.append(pose)
            sources.append("filter")
    try:
        fwd = se2_between(*odom.at(np.array([t_ref, t_final], dtype=np.int64)))
    except ValueError:
        fwd = np.zeros(3)
    for h in hyps:
        poses.append(se2_compose(h.pose, fwd))
        sources.append(h.source)
    for p, t_p, src in extra:
        try:
            move = se2_between(*odom.at(np.array([t_p, t_final], dtype=np.int64)))
        except ValueError:
            continue  # the pose's time has no odometry: it cannot be brought to t_final
        poses.append(se2_compose(np.asarray(p, dtype=np.float64), move))
        sources.append(src)
    at_final = np.array(poses)
    through: list[float | None] = [None] * len(poses)
    beam_ll: list[float | None] = [None] * len(poses)
    if recent:
        r, a, rmin, rmax = recent[-1][1]
        refined, last_fit = fit_poses(pf, at_final, r, a, rmin, rmax)
        fits = _mean_fit(pf, refined, t_final, recent, odom, last_fit)
        if o.map_twins and pyramid is not None and len(fits):
            # The places the map cannot tell from the best-fitting one: a twin that neither
            # the filter, the images nor the scan's own search put forward would otherwise
            # leave the best one alone, "converged" in the wrong room.
            twins, _ = map_twins(pyramid, pf.sensor.grid, refined[int(np.argmax(fits))], cfg)
            new = [q for q in twins if not any(same_mode(q, p, o.separation_m, sep_rad) for p in refined)]
            if new:
                # Refine only those the robot's own scan could tie: at the lattice pose it
                # already fits within two tie margins of the best (refining gains ~0.01-0.05).
                sel = pf.sensor.select_beams(r, a, rmin, rmax)
                quick = [pf.pose_score(q, sel) for q in new] if len(sel) else [0.0] * len(new)
                floor = float(np.max(fits)) - 2.0 * max(o.margin, o.weak_margin)
                new = [q for q, f_q in zip(new, quick, strict=True) if f_q >= floor]
            if new:
                tw, tw_last = fit_poses(pf, np.array(new), r, a, rmin, rmax)
                refined = np.vstack([refined, tw])
                fits = np.concatenate([fits, _mean_fit(pf, tw, t_final, recent, odom, tw_last)])
                poses.extend(list(new))
                sources.extend(["twin"] * len(new))
        tied = fits >= np.max(fits) - o.margin
        through, beam_ll = _beam_evidence(pf, refined, t_final, recent, odom, tied, o)
        wide = tie_margin(o.margin, beam_ll[int(np.argmax(fits))], o.weak_beams, o.weak_margin)
        if wide > o.margin:
            # The best place explains its beams poorly: more places are tied, and need the
            # beam model (and the images) too.
            tied = fits >= np.max(fits) - wide
            through, beam_ll = _beam_evidence(pf, refined, t_final, recent, odom, tied, o)
    else:
        refined, fits = at_final, np.zeros(len(poses))
        tied = np.ones(len(poses), dtype=bool)
    appearance: list[float | None] = [None] * len(poses)
    coverage: list[float | None] = [None] * len(poses)
    per_view: list[tuple[float, ...] | None] = [None] * len(poses)
    near_d: list[tuple[float, ...] | None] = [None] * len(poses)
    far_d: list[tuple[tuple[float, ...], ...] | None] = [None] * len(poses)
    if spin is not None and len(spin["query_t_ns"]):
        back = se2_between(*odom.at(np.array([t_final, t_ref], dtype=np.int64)))
        at_ref = se2_compose(refined, back)
        o_ref = odom.at(np.array([t_ref], dtype=np.int64))[0]
        rel = se2_between(o_ref, odom.at(np.asarray(spin["query_t_ns"], dtype=np.int64)))
        sim = query_similarity(spin["query_desc"], spin["db_desc"], spin["metric"])
        vis = in_sight(pf.sensor.grid, at_ref, spin["db_poses"], o.view_radius) if o.view_sight else None
        profile = view_profiles(
            at_ref, rel, sim, spin["db_poses"], o.view_radius, math.radians(o.view_yaw_deg), vis
        )
        scores, cover = spin_evidence(profile.scores)
        coverage = [float(v) for v in cover]
        verifier = spin.get("verifier")
        # Local features decide between the places the scan cannot tell apart (the only ones
        # whose appearance matters to the decision): per checked spin image, and in the
        # whole-spin score, they blend with the global-descriptor agreement
        # (outcome.verify_weight). One place fitting best is decided whatever the images
        # say, so then the cost is skipped; so is it for the places the beams rule out.
        near = _still_tied(tied, fits, beam_ll, o)
        if verifier is not None and near.size >= 2:
            images = spin["query_images"]
            checked = verified_views(
                at_ref[near],
                rel,
                sim,
                spin["db_poses"],
                lambda pairs: verifier.pair_inliers(images, pairs),
                o.view_radius,
                math.radians(o.view_yaw_deg),
                o.verify_queries,
                o.verify_views,
                o.verify_inliers,
                None if vis is None else vis[near],
            )
            share = o.verify_weight
            picked = checked_queries(profile.far.shape[1], o.verify_queries)
            whole = spin_evidence(checked[:, picked])[0]  # the verified whole-spin score
            for row, k in enumerate(near):
                scores[k] = (1.0 - share) * scores[k] + share * whole[row]
                ok = np.isfinite(checked[row])
                profile.far[k, ok] = (1.0 - share) * profile.far[k, ok] + share * checked[row, ok, None]
        appearance = [float(v) for v in scores]
        per_view = [tuple(float(v) for v in row) for row in profile.scores]
        if o.view_match:
            near_d = [tuple(float(v) for v in row) for row in profile.near]
            far_d = [tuple(tuple(float(v) for v in col) for col in row) for row in profile.far]
    mass = _mass_near(pf, refined, o.separation_m, sep_rad) + 1e-9
    cands = [
        Candidate(float(p[0]), float(p[1]), float(p[2]), float(m), a, float(f), s, c, st, v, ll, vn, vf)
        for p, m, a, f, s, c, st, v, ll, vn, vf in zip(
            refined,
            mass,
            appearance,
            fits,
            sources,
            coverage,
            through,
            per_view,
            beam_ll,
            near_d,
            far_d,
            strict=True,
        )
    ]
    out = decide(
        cands, **section_kwargs(decide, o), min_separation_m=o.separation_m, min_separation_rad=sep_rad
    )
    if not filter_converged:
        out = _unconverged(out, o, cfg, filter_settled, final_pose, sep_rad)
    if spin is None and out.status == "converged" and out.best is not None:
        # No images tie the bag to this map. A bag from another building fits it up to ~0.9
        # somewhere and sends many beams through its walls there (benchmarks/wrong_map.py);
        # people round the robot pull a true fit that low too, but only shorten its beams.
        through_walls = out.best.see_through if out.best.see_through is not None else 1.0
        if out.best.scan_score < o.lidar_min_fit and through_walls > o.lidar_see_through:
            return Outcome(
                "failed",
                None,
                out.candidates,
                f"best scan fit {out.best.scan_score:.3f} is below outcome.lidar_min_fit {o.lidar_min_fit:.2f} "
                f"and {100 * through_walls:.0f} % of its beams pass through the map's walls (over "
                f"outcome.lidar_see_through {100 * o.lidar_see_through:.0f} %): with no images to tie the bag "
                "to this map, that is what a bag from another building reaches on it",
            )
    return out


def _unconverged(
    out: Outcome, o: OutcomeConfig, cfg: Config, filter_settled: bool, final_pose: np.ndarray, sep_rad: float
) -> Outcome:
    """The outcome when the filter did not converge: the candidates may still name the place
    (the global matcher's pose, refined), only on clearer evidence."""
    if out.status == "converged" and out.best is not None:
        if out.best.scan_score >= o.unconverged_min_fit:
            return Outcome(
                "converged",
                out.best,
                out.candidates,
                f"{out.reason} (the filter did not converge; the candidate's fit is above "
                f"{o.unconverged_min_fit:.2f})",
            )
        if (
            o.settled_answers
            and filter_settled
            and same_mode(out.best.pose, final_pose, o.separation_m, sep_rad)
        ):
            # Two sources agree: the filter settled on this very place over its last
            # updates, and the candidates' evidence names it against every rival.
            return Outcome(
                "converged",
                out.best,
                out.candidates,
                f"{out.reason} (the filter settled here, its score under "
                f"filter.converge_score {cfg.filter.converge_score:.2f}: the scan holds much the map lacks)",
            )
    return Outcome("failed", None, out.candidates, "the filter did not converge")
