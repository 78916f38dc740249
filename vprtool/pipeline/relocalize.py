"""``vprtool relocalize``: query spin → top-N retrieval → DBSCAN → initial pose → particle filter.

Thesis chapter 3.2–3.5. One call handles several bags (or a simulator ``manifest.json``) and
writes, per bag, ``RUN_DIR/<name>/result.json``, ``trace.csv`` and plots (atomically). This
module loads, calls core and writes: the VPR stage is :mod:`vprtool.pipeline.vpr`, the scan
check :func:`vprtool.core.scanmatch.refine_hypotheses`, the filter loop
:func:`vprtool.core.particle_filter.run_updates` (shared with ``detect``).

Times: ``t_s`` values are seconds from the bag's first message; ``bag_start_ns`` in
result.json turns them back into bag time (ns).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from vprtool.config import ClusterConfig, Config, FilterConfig, QueryConfig, write_effective_config
from vprtool.core.clustering import Hypothesis
from vprtool.core.geometry import se2_between
from vprtool.core.grid import OccupancyGrid
from vprtool.core.particle_filter import ConvergenceRule, ParticleFilter, ScanSample, run_updates
from vprtool.core.scan import scan_beams
from vprtool.core.scanmatch import ScanCheckParams, refine_hypotheses
from vprtool.core.spin import find_spins
from vprtool.errors import BagError, ConfigError, RunError, VprError
from vprtool.io.bags import open_bag
from vprtool.io.files import atomic_dir, atomic_write_json, staged_output
from vprtool.io.maps import load_map
from vprtool.io.mounts import prepare_scan
from vprtool.io.odometry import OdomTrack, scans
from vprtool.io.roles import RobotBag, open_robot
from vprtool.io.runs import (
    RunResult,
    Spin,
    TimedPose,
    Trace,
    read_events,
    read_manifest,
    write_result,
    write_trace,
)
from vprtool.pipeline.filtering import make_filter
from vprtool.pipeline.judge import judge
from vprtool.pipeline.vpr import VprContext, VprStage, load_vpr, vpr_stage

Progress = Callable[[str, int, "int | None"], None]
Mode = Literal["vpr", "global", "scan"]
MODES: tuple[str, ...] = get_args(Mode)


@dataclass
class BagJob:
    """One bag to relocalize and the name its results go under."""

    name: str
    bag: Path


class RelocBatch(list[RunResult]):
    """The results of one ``relocalize`` call, in bag order, and the bags that could not be
    relocalized (``failures``: (name, bag, one-line reason)); also in ``failures.json``."""

    def __init__(self, results: list[RunResult], failures: list[tuple[str, str, str]]) -> None:
        super().__init__(results)
        self.failures = failures


# --- inputs -----------------------------------------------------------------------------------
def expand_jobs(inputs: list[Path]) -> list[BagJob]:
    """Bags as given, or the trials of a simulator manifest.json (named by trial)."""
    jobs: list[BagJob] = []
    for p in inputs:
        p = Path(p)
        if p.suffix == ".json" and p.is_file():
            m = read_manifest(p, require=("bag",))
            jobs += [BagJob(t.name, m.resolve(str(t.bag)).resolve()) for t in m.trials]
        else:
            name = p.name[:-4] if p.name.endswith(".bag") else p.stem if p.suffix == ".mcap" else p.name
            jobs.append(BagJob(name, p))
    names = [j.name for j in jobs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise RunError(
            f"several bags share the run name(s) {', '.join(dup)}: rename them or run them separately"
        )
    if not jobs:
        raise RunError("no bags given")
    return jobs


def query_window(
    odom: OdomTrack, bag_start: int, q: QueryConfig, mode: str, bag_path: Path
) -> tuple[int, int, Spin | None]:
    """The query window (ns) and the spin in it: ``--start/--end`` when both are given, else
    the first in-place spin (after ``--start`` when given)."""
    win_start = bag_start + int(q.start_s * 1e9) if q.start_s is not None else None
    win_end = bag_start + int(q.end_s * 1e9) if q.end_s is not None else None
    from vprtool.pipeline.scanmode import past_end

    past_end(win_start, q.start_s, int(odom.t_ns[-1]), bag_start, bag_path)
    spin_info: Spin | None = None
    if win_start is None or win_end is None:
        p = odom.poses
        spins = find_spins(odom.t_ns, p[:, 0], p[:, 1], p[:, 2], q.spin_min_rate, q.spin_max_speed)
        if win_start is not None:
            spins = [s for s in spins if s.end_ns >= win_start]
        if spins:
            s0 = spins[0]
            # a given start (e.g. a detected kidnap) is only a lower bound: the query
            # images are those of the spin that follows it
            win_start = s0.start_ns if win_start is None else max(win_start, s0.start_ns)
            if win_end is None:
                win_end = s0.turn_ns if s0.turn_ns is not None else s0.end_ns
            spin_info = Spin(
                (s0.start_ns - bag_start) * 1e-9, (s0.end_ns - bag_start) * 1e-9, s0.total_rotation
            )
        elif mode == "vpr":
            raise RunError(
                f"{bag_path}: found no in-place spin in the odometry; give the query window with --start/--end (s)"
            )
        else:
            win_start = win_start if win_start is not None else int(odom.t_ns[0])
            win_end = win_end if win_end is not None else win_start
    if win_end < win_start:
        raise ConfigError(f"--end ({q.end_s}) is before --start ({q.start_s})")
    return win_start, win_end, spin_info


def check_db_on_map(db_poses: np.ndarray, grid: OccupancyGrid, db_dir: Path, map_yaml: Path) -> None:
    """A database whose images were taken outside the map's free space was built in another
    building (or the map is another one): refuse it rather than relocalize on it."""
    if db_poses.shape[0] == 0:
        return
    inside = float(np.mean(grid.near_free(db_poses[:, :2], 0.5)))
    if inside < 0.8:
        raise ConfigError(
            f"database {db_dir} does not belong to map {map_yaml}: only {100 * inside:.0f} % of its "
            "image poses lie in the map's free space; build the database from a mapping bag of this "
            "building (vprtool check BAG --map MAP --db DB shows the mismatch)"
        )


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


# --- the filter loop --------------------------------------------------------------------------
@dataclass
class FilterRun:
    """Trace rows (``t_s,x,y,yaw,score,spread,particles``), the final pose and its time
    (ns), whether the convergence rule was met, the map-frame scan endpoints at the final
    pose (for the plot) and how many recoveries respread the cloud."""

    trace: list[tuple[float, ...]]
    final: np.ndarray
    converged: bool
    t_final: int
    scan_xy: np.ndarray | None
    recoveries: int
    last_beams: tuple[Any, Any, float, float] | None = None
    recent: list[tuple[int, tuple[Any, Any, float, float]]] = field(default_factory=list)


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
    seeded_ns = t0_ns
    keep = max(1, cfg.outcome.fit_scans)
    for t, est in run_updates(pf, samples(), rng):
        run.recent = [*run.recent[-(keep - 1) :], (t, weighed[0])] if keep > 1 else [(t, weighed[0])]
        run.trace.append(
            ((t - bag_start_ns) * 1e-9, *(float(v) for v in est.pose), est.score, est.spread, float(pf.n))
        )
        run.final, run.t_final = est.pose, t
        if rule.observe(est):
            run.converged = True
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


def _pose(p: np.ndarray, t_s: float) -> TimedPose:
    return TimedPose(float(p[0]), float(p[1]), float(p[2]), float(t_s))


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


# --- lidar-only global matching ---------------------------------------------------------------
_PYRAMIDS: dict[tuple[int, str], tuple[OccupancyGrid, Any]] = {}


def pyramid_for(grid: OccupancyGrid, cfg: Config) -> Any:
    """The global matcher's tables of ``grid`` (built once per map and settings, then reused
    by every bag of the process: a batch, or a benchmark calling relocalize_bag)."""
    from vprtool.pipeline.scanmode import make_pyramid

    key = (id(grid), repr((cfg.scanmatch, cfg.filter.sigma_hit, cfg.filter.likelihood_max_dist)))
    hit = _PYRAMIDS.get(key)
    if hit is None or hit[0] is not grid:
        if len(_PYRAMIDS) > 4:
            _PYRAMIDS.clear()
        hit = _PYRAMIDS[key] = (grid, make_pyramid(grid, cfg))
    return hit[1]


def _lookalikes(
    job: BagJob, grid: OccupancyGrid, cfg: Config, pyramid: Any
) -> tuple[list[tuple[np.ndarray, int, str]], float]:
    """The global scan matcher's distinct poses for the query spin: the places that fit the
    spin's scans as well as the one VPR found (look-alike rooms), for the outcome to weigh.
    Each pose comes with the bag time (ns) of the matcher's reference scan it refers to."""
    from vprtool.pipeline.scanmode import scan_relocalize

    t = time.perf_counter()
    # As many look-alikes as the outcome asks for: a floor of identical rooms has more twins
    # than scan mode keeps, and a twin left out cannot make the outcome ambiguous.
    keep = max(cfg.scanmatch.keep, cfg.outcome.lookalikes)
    look = dataclasses.replace(cfg, scanmatch=dataclasses.replace(cfg.scanmatch, keep=keep))
    try:
        out, det = scan_relocalize(job.bag, grid, look, cfg.query.start_s, cfg.query.end_s, pyramid=pyramid)
    except VprError:
        return [], time.perf_counter() - t  # no window to match: the other evidence decides
    with open_bag(job.bag) as bag:
        t_ref = int(bag.start_ns) + int(round(float(det["ref_t_s"]) * 1e9))
    # Every look-alike, whatever its submap fit: people around the robot lower the fit of the
    # true place as much as of its twins (office, dynamic: 0.66 for the truth), and the
    # outcome refines and re-scores each one on the filter's last scans anyway.
    cands = [(c.pose, t_ref, "scan") for c in out.candidates]
    return cands, time.perf_counter() - t


def _scan_mode_bag(
    job: BagJob, grid: OccupancyGrid, cfg: Config, run_dir: Path, pyramid: Any, plots: bool
) -> RunResult:
    """``--mode scan``: the window's submap matched against the whole map, then decided."""
    from vprtool.pipeline.scanmode import scan_relocalize

    t_start = time.perf_counter()
    out, det = scan_relocalize(job.bag, grid, cfg, cfg.query.start_s, cfg.query.end_s, pyramid=pyramid)
    with open_bag(job.bag) as bag:
        bag_start = int(bag.start_ns)
    t_ref = float(det["ref_t_s"])
    best = out.best.pose if out.best is not None else None
    pose = _pose(best, t_ref) if best is not None else None
    timings = {k: float(v) for k, v in det["timings"].items()}
    result = RunResult(
        name=job.name,
        bag=str(job.bag),
        mode="scan",
        bag_start_ns=bag_start,
        initial_pose=None,  # no seed: the matcher's answer is the final pose
        final_pose=pose,
        status=out.status,
        final_fit=out.best.scan_score if out.best is not None else None,
        time_to_converge_s=t_ref - det["window"]["start_s"] if out.converged else None,
        trigger_t_s=det["window"]["start_s"],
        converged_t_s=t_ref if out.converged else None,
        reason=out.reason if not out.converged else "",
        candidates=list(out.candidates),
        timings=timings,
        extra={"window": det["window"], "scans_used": len(det["used"]), "travel_m": det["travel_m"]},
    )
    with atomic_dir(run_dir / job.name, overwrite=True) as tmp:
        if plots and best is not None:
            from vprtool.report.plots import plot_particles

            cands = np.array([[c.x, c.y, c.yaw] for c in out.candidates])
            plot_particles(
                grid, cands, estimate=best if out.converged else None, out_png=tmp / "candidates.png"
            )
        timings["total_s"] = time.perf_counter() - t_start
        write_result(tmp, result)
    return result


# --- one bag ----------------------------------------------------------------------------------
def relocalize_bag(
    job: BagJob,
    grid: OccupancyGrid,
    mode: str,
    cfg: Config,
    vpr: VprContext | None,
    run_dir: Path,
    plots: bool = True,
    pyramid: Any = None,
) -> RunResult:
    """Relocalize one bag and write its folder under ``run_dir`` (atomically). ``pyramid``:
    the global scan matcher's tables of ``grid`` (:func:`vprtool.pipeline.scanmode.make_pyramid`),
    built once per map; needed by ``--mode scan`` and by the outcome's look-alike search."""
    if pyramid is None and (mode == "scan" or (cfg.outcome.enabled and cfg.outcome.global_candidates)):
        pyramid = pyramid_for(grid, cfg)
    if mode == "scan":
        return _scan_mode_bag(job, grid, cfg, run_dir, pyramid, plots)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    f = cfg.filter
    extra: list[tuple[np.ndarray, int, str]] = []
    if cfg.outcome.enabled and cfg.outcome.global_candidates and pyramid is not None:
        extra, t_gm = _lookalikes(job, grid, cfg, pyramid)
        timings["lookalikes_s"] = t_gm
    with open_bag(job.bag) as bag:
        bag_start = int(bag.start_ns)
        robot = open_robot(bag, cfg, ("scan", "odom", "image") if mode == "vpr" else ("scan", "odom"))
        odom, laser = robot.odom, robot.laser_pose
        timings["read_s"] = time.perf_counter() - t_start
        win_start, win_end, spin_info = query_window(odom, bag_start, cfg.query, mode, job.bag)

        pf = make_filter(grid, f, laser)
        stage: VprStage | None = None
        hyps: list[Hypothesis] = []
        initial: TimedPose | None = None
        t1 = time.perf_counter()
        if mode == "vpr":
            assert vpr is not None
            assert robot.topics.image is not None
            # a database of camera headings: the base looks camera_yaw to the right of them
            cam = robot.camera_yaw if vpr.db.meta.get("heading") == "camera" else 0.0
            stage = vpr_stage(vpr, bag, robot.topics.image, win_start, win_end, odom.at, cfg, cam)
            timings.update(stage.timings)
            hyps = stage.hypotheses
            timings["vpr_s"] = time.perf_counter() - t1
            t_ref = win_end
            if cfg.cluster.scan_check and hyps:
                t_sc = time.perf_counter()
                hyps = check_with_scan(pf, hyps, bag, robot, cfg, t_ref, stage.matched[:, :2])
                timings["scan_check_s"] = time.perf_counter() - t_sc
            seeds = [h for h in hyps if h.kept] or hyps
            # the reported VPR estimate: the best-scoring hypothesis against the scan, else the most voted
            best = max(seeds, key=lambda h: (h.scan_score or 0.0, h.weight))
            initial = _pose(best.pose, (t_ref - bag_start) * 1e-9)
            seed_filter(pf, hyps, f, rng)
        else:
            t_ref = win_start
            pf.init_uniform(f.particles, rng)
        init_particles = pf.particles.copy()
        t2 = time.perf_counter()
        run = run_filter(pf, bag, robot, t_ref, bag_start, cfg, rng)
        timings["filter_s"] = time.perf_counter() - t2

    trigger = win_start if mode == "vpr" else t_ref
    final, status, candidates, fit = run.final, "converged" if run.converged else "failed", [], None
    if run.converged:
        reason = ""
    elif run.trace:
        reason = f"no convergence within {f.time_limit_s:g} s of bag time"
    else:
        reason = "no scans after the query window"
    if cfg.outcome.enabled and run.trace:
        spin = None
        if stage is not None and vpr is not None:
            spin = {
                "query_t_ns": stage.query_t_ns,
                "query_desc": stage.query_desc,
                # the rows retrieval searched (whitened like the queries when retrieval.whitening)
                "db_desc": vpr.descriptors if vpr.descriptors is not None else np.asarray(vpr.db.descriptors),
                "db_poses": np.asarray(vpr.db.poses, dtype=np.float64),
                "metric": cfg.retrieval.metric,
                "query_images": stage.query_images,
                "verifier": vpr.verifier,
            }
        t_j = time.perf_counter()
        outcome = judge(
            pf, run.final, run.t_final, run.recent, run.converged, hyps, t_ref, odom, cfg, spin, extra
        )
        timings["judge_s"] = time.perf_counter() - t_j
        status, candidates = outcome.status, list(outcome.candidates)
        fit = candidates[0].scan_score if candidates else None
        if outcome.best is not None:
            final = outcome.best.pose
            fit = outcome.best.scan_score
        elif candidates:
            final = candidates[0].pose  # for the plots only: an unsure run names no answer
        # an answer the candidates gave although the filter did not converge says so itself
        reason = outcome.reason if status == "converged" else reason or outcome.reason
    converged = status == "converged"
    result = RunResult(
        name=job.name,
        bag=str(job.bag),
        mode=mode,
        bag_start_ns=bag_start,
        initial_pose=initial,
        final_pose=_pose(final, (run.t_final - bag_start) * 1e-9),
        status=status,
        final_fit=fit,
        time_to_converge_s=(run.t_final - trigger) * 1e-9 if converged else None,
        trigger_t_s=(trigger - bag_start) * 1e-9,
        converged_t_s=(run.t_final - bag_start) * 1e-9 if converged else None,
        reason=reason,
        spin=spin_info,
        queries=len(stage.query_t_ns) if stage else 0,
        matches=len(stage.matches) if stage else 0,
        clusters=stage.clusters if stage else [],
        hypotheses=[h.to_dict() for h in hyps],
        candidates=candidates,
        timings=timings,
    )
    t3 = time.perf_counter()
    with atomic_dir(run_dir / job.name, overwrite=True) as tmp:
        write_trace(tmp, Trace.from_rows(run.trace))
        if plots:
            from vprtool.report.plots import plot_relocalization

            xy = stage.matched[:, :2] if stage is not None else None
            labels = stage.labels if stage is not None else None
            plot_relocalization(
                tmp,
                grid,
                xy,
                labels,
                init_particles,
                pf.particles,
                run.scan_xy,
                name=job.name,
                mode=mode,
                init_t_s=(t_ref - bag_start) * 1e-9,
                final_t_s=(run.t_final - bag_start) * 1e-9,
                seed=initial.xyz() if initial is not None else None,
                estimate=np.asarray(final, dtype=np.float64),
                status=status,
            )
        timings["write_s"] = time.perf_counter() - t3
        timings["total_s"] = time.perf_counter() - t_start
        write_result(tmp, result)
    return result


def event_start_s(events_json: Path, index: int = 0) -> float:
    """Bag time (s from the first message) of a kidnap detected by ``vprtool detect``: the
    thesis chain detect → spin → VPR → filter. ``index`` picks the event."""
    return read_events(Path(events_json)).start_s(index)


# --- many bags --------------------------------------------------------------------------------
def relocalize(
    bags: list[Path],
    map_yaml: Path,
    out_dir: Path,
    db_dir: Path | None,
    mode: str,
    cfg: Config,
    progress: Progress | None = None,
    plots: bool = True,
    force: bool = False,
) -> RelocBatch:
    """Relocalize every bag (or manifest trial); one result folder per bag under ``out_dir``.

    ``out_dir`` follows the one ``--out`` rule (:func:`vprtool.io.files.staged_output`): it is
    written whole or not at all. A bag that cannot be relocalized (a bad bag among several)
    does not stop the others: it is listed in ``failures.json`` and in the returned batch's
    ``failures``. When every bag fails, the first error is raised and nothing is written.
    """
    if mode not in MODES:
        raise ConfigError(f"--mode {mode!r} is not one of {', '.join(MODES)}")
    if mode == "vpr" and db_dir is None:
        raise ConfigError("--mode vpr needs --db DB (an image database from build-db); or use --mode global")
    jobs = expand_jobs(bags)
    inputs = [j.bag for j in jobs] + [Path(map_yaml)] + ([Path(db_dir)] if db_dir is not None else [])
    with staged_output(Path(out_dir), force, "relocalization runs", inputs=inputs) as tmp:
        grid = load_map(map_yaml)
        vpr = load_vpr(Path(db_dir), cfg) if mode == "vpr" and db_dir is not None else None
        pyramid = None
        if mode == "scan" or (cfg.outcome.enabled and cfg.outcome.global_candidates):
            pyramid = pyramid_for(grid, cfg)
        if vpr is not None:
            check_db_on_map(
                np.asarray(vpr.db.poses, dtype=np.float64), grid, Path(db_dir or ""), Path(map_yaml)
            )
        write_effective_config(cfg, tmp)
        results: list[RunResult] = []
        failures: list[tuple[str, str, str]] = []
        first: VprError | None = None
        for i, job in enumerate(jobs):
            if progress:
                progress(f"relocalize ({mode})", i, len(jobs))
            try:
                if not job.bag.exists():
                    raise BagError(f"bag {job.bag} does not exist")
                results.append(relocalize_bag(job, grid, mode, cfg, vpr, tmp, plots=plots, pyramid=pyramid))
            except VprError as e:
                first = first or e
                failures.append((job.name, str(job.bag), str(e)))
        if progress:
            progress(f"relocalize ({mode})", len(jobs), len(jobs))
        if not results and first is not None:
            raise first
        if failures:
            atomic_write_json(
                tmp / "failures.json",
                {"failures": [{"name": n, "bag": b, "error": e} for n, b, e in failures]},
            )
    return RelocBatch(results, failures)


__all__ = ["relocalize", "relocalize_bag", "RelocBatch", "BagJob", "expand_jobs", "load_vpr", "VprContext"]
