"""The particle-filter stage of ``vprtool relocalize``: seeding the filter from the VPR
hypotheses, the scan check of those hypotheses on the scan at the query's end, and the
update loop over the bag's scans after it (thesis 3.5).

The bag is read through an opened reader and its :class:`vprtool.io.roles.RobotBag`
(the caller opens it once for every stage). Times: ``*_ns`` bag time in nanoseconds.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vprtool.config import ClusterConfig, Config, FilterConfig
from vprtool.core.clustering import Hypothesis
from vprtool.core.filter_loop import ConvergenceRule, ScanSample, run_updates
from vprtool.core.geometry import se2_between
from vprtool.core.particle_filter import ParticleFilter
from vprtool.core.scan import scan_beams
from vprtool.core.scanmatch import ScanCheckParams, refine_hypotheses
from vprtool.errors import RunError
from vprtool.io.mounts import prepare_scan
from vprtool.io.odometry import scans
from vprtool.io.roles import RobotBag

__all__ = ["FilterRun", "check_with_scan", "run_filter", "scan_check_params", "seed_filter"]


def scan_check_params(c: ClusterConfig) -> ScanCheckParams:
    """The scan check's settings from the ``cluster`` section (keys ``scan_*``)."""
    return ScanCheckParams(
        margin=c.scan_margin,
        step=c.scan_step,
        yaw_step=np.radians(c.scan_yaw_step_deg),
        coarse_beams=c.scan_beams,
        candidates=c.scan_candidates,
        separation=c.scan_separation,
        refine_step=c.scan_refine_step,
        refine_yaw_step=np.radians(c.scan_refine_yaw_deg),
        accept=c.scan_accept,
        keep=c.scan_keep,
        fallback=c.scan_fallback,
    )


def _scan_at(bag: Any, robot: RobotBag, time_source: str, t_ref: int) -> Any:
    """The first scan at or after ``t_ref`` (within 0.5 s), else the last one before it, as
    the filter sees it (:func:`vprtool.io.mounts.prepare_scan`)."""
    scan = None
    assert robot.topics.scan is not None
    for t, s in scans(bag, robot.topics.scan, time_source, t_ref - int(0.5e9), t_ref + int(0.5e9)):
        scan = s
        if t >= t_ref:
            break
    return prepare_scan(scan, robot.mount) if scan is not None else None


def check_with_scan(
    pf: ParticleFilter,
    hyps: list[Hypothesis],
    bag: Any,
    robot: RobotBag,
    cfg: Config,
    t_ref: int,
    matched_xy: np.ndarray | None,
) -> list[Hypothesis]:
    """The scan check on the scan nearest ``t_ref`` (deskewed when the filter deskews)."""
    odom, laser = robot.odom, robot.laser_pose
    scan = _scan_at(bag, robot, cfg.frames.time_source, t_ref)
    if scan is None:
        return hyps
    ranges, angles = scan_beams(scan, odom.at, laser, cfg.filter.deskew)
    # The search finds the pose at the scan's stamp; hypotheses refer to t_ref (the filter
    # starts there), so each result is moved back by the odometry in between (at 1 rad/s a
    # scan 0.1 s late is 6 degrees off).
    try:
        o_scan, o_ref = odom.at(np.array([scan.t_ns, t_ref], dtype=np.int64))
        back = se2_between(o_scan, o_ref)
    except ValueError:
        back = np.zeros(3)
    params = scan_check_params(cfg.cluster)
    return refine_hypotheses(
        pf, hyps, ranges, angles, scan.range_min, scan.range_max, back, params, matched_xy
    )


@dataclass
class FilterRun:
    """Trace rows (``t_s,x,y,yaw,score,spread,particles``), the final pose and its time
    (ns), whether the convergence rule was met, the map-frame scan endpoints at the final
    pose (for the plot) and how many recoveries respread the cloud; ``settled``: the last
    updates met the rule but for its score (:meth:`ConvergenceRule.settles`); ``bag_ended``:
    the odometry ended before ``filter.time_limit_s``."""

    trace: list[tuple[float, ...]]
    final: np.ndarray
    converged: bool
    t_final: int
    scan_xy: np.ndarray | None
    recoveries: int
    last_beams: tuple[Any, Any, float, float] | None = None
    recent: list[tuple[int, tuple[Any, Any, float, float]]] = field(default_factory=list)
    settled: bool = False
    bag_ended: bool = False


def run_filter(
    pf: ParticleFilter,
    bag: Any,
    robot: RobotBag,
    t0_ns: int,
    bag_start_ns: int,
    cfg: Config,
    rng: np.random.Generator,
) -> FilterRun:
    """Feed the scans after ``t0_ns`` with odometry until the convergence rule holds or the
    time limit. The particles describe the robot at t0, so the odometry is anchored there;
    like AMCL, the whole motion since the last update goes into one motion-model step."""
    f, odom, laser_pose = cfg.filter, robot.odom, robot.laser_pose
    end_ns = min(t0_ns + int(f.time_limit_s * 1e9), int(odom.t_ns[-1]))
    weighed: list[tuple[Any, Any, float, float]] = []  # the last scan as weighed, for the plot
    topic = str(robot.topics.scan)

    def samples() -> Iterator[ScanSample]:
        for t, raw in scans(bag, topic, cfg.frames.time_source, t0_ns + 1, end_ns):
            if t > end_ns:
                break

            def beams(raw: Any = raw) -> tuple[Any, Any, float, float]:
                scan = prepare_scan(raw, robot.mount)
                r, a = scan_beams(scan, odom.at, laser_pose, f.deskew)
                weighed[:] = [(r, a, scan.range_min, scan.range_max)]
                return weighed[0]

            yield t, odom.at_or_none(t), beams

    p0 = odom.at_or_none(t0_ns)
    if p0 is None:
        # no odometry sample near t0 (a sparse log): anchor at the first sample after it
        later = odom.t_ns[odom.t_ns >= t0_ns]
        if later.size == 0:
            raise RunError(
                f"no odometry after {(t0_ns - bag_start_ns) * 1e-9:.2f} s: nothing to run the filter on"
            )
        t0_ns = int(later[0])
        p0 = odom.at(t0_ns)[0]
    pf.anchor(p0)
    rule = ConvergenceRule(
        f.converge_score, f.converge_spread, f.converge_updates, dominance=f.converge_dominance
    )
    run = FilterRun([], pf.estimate().pose, False, t0_ns, None, 0)
    run.bag_ended = end_ns < t0_ns + int(f.time_limit_s * 1e9)
    seeded_ns = t0_ns
    keep = max(1, cfg.outcome.fit_scans)
    for t, est in run_updates(pf, samples(), rng):
        run.recent = [*run.recent[-(keep - 1) :], (t, weighed[0])] if keep > 1 else [(t, weighed[0])]
        run.trace.append(
            ((t - bag_start_ns) * 1e-9, *(float(v) for v in est.pose), est.score, est.spread, float(pf.n))
        )
        run.final, run.t_final = est.pose, t
        run.converged = rule.observe(est)
        run.settled = rule.settled
        if run.converged:
            break
        if f.recovery_after_s > 0 and rule.streak == 0 and t - seeded_ns >= f.recovery_after_s * 1e9:
            pf.respread(f.recovery_fraction, rng)
            seeded_ns = t
            run.recoveries += 1
    if weighed:
        run.scan_xy = pf.scan_points(run.final, *weighed[0])
        run.last_beams = weighed[0]
    run.final = np.asarray(run.final)
    return run


def seed_filter(
    pf: ParticleFilter, hyps: list[Hypothesis], f: FilterConfig, rng: np.random.Generator
) -> None:
    """Particles around the kept hypotheses, plus a uniform share over the map: VPR is a
    prior, not a certainty, so a look-alike place cannot trap the filter when retrieval
    picked the wrong one."""
    seeds = [h for h in hyps if h.kept] or hyps
    n_uniform = int(round(min(max(f.init_uniform_fraction, 0.0), 0.9) * f.particles))
    uniform = None
    if n_uniform > 0:
        pf.init_uniform(n_uniform, rng)
        uniform = pf.particles.copy()
    pf.init_gaussian(
        [h.as_tuple() for h in seeds], f.init_sigma_xy, f.init_sigma_yaw, f.particles - n_uniform, rng
    )
    if uniform is not None:
        pf.set_particles(np.vstack([pf.particles, uniform]))
