"""``vprtool relocalize``: query spin → top-N retrieval → DBSCAN → initial pose → particle filter.

Thesis chapter 3.2–3.5. One call handles several bags (or a simulator ``manifest.json``) and
writes, per bag, ``RUN_DIR/<name>/result.json``, ``trace.csv`` and plots (atomically). This
module loads, calls the stages and writes: the jobs and query window are
:mod:`vprtool.pipeline.reloc_jobs`, the VPR stage :mod:`vprtool.pipeline.vpr`, the scan check
and filter loop :mod:`vprtool.pipeline.reloc_filter`, ``--mode scan`` and the look-alike
search :mod:`vprtool.pipeline.reloc_scan`. Each bag is opened, and its odometry read, once.

Times: ``t_s`` values are seconds from the bag's first message; ``bag_start_ns`` in
result.json turns them back into bag time (ns).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from vprtool.config import Config, write_effective_config
from vprtool.core.clustering import Hypothesis
from vprtool.core.globalmatch import MatchPyramid
from vprtool.core.grid import OccupancyGrid
from vprtool.errors import BagError, ConfigError, VprError
from vprtool.io.bags import open_bag
from vprtool.io.files import atomic_dir, atomic_write_json, staged_output
from vprtool.io.maps import load_map
from vprtool.io.roles import open_robot
from vprtool.io.runs import RunResult, TimedPose, Trace, write_result, write_trace
from vprtool.pipeline.filtering import make_filter
from vprtool.pipeline.judge import judge
from vprtool.pipeline.reloc_filter import check_with_scan, run_filter, scan_check_params, seed_filter
from vprtool.pipeline.reloc_jobs import BagJob, check_db_on_map, event_start_s, expand_jobs, query_window
from vprtool.pipeline.reloc_scan import lookalikes, pyramid_for, scan_mode_bag
from vprtool.pipeline.reloc_scan import timed_pose as _pose
from vprtool.pipeline.vpr import VprContext, VprStage, load_vpr, vpr_stage

Progress = Callable[[str, int, "int | None"], None]
Mode = Literal["vpr", "global", "scan"]
MODES: tuple[str, ...] = get_args(Mode)


class RelocBatch(list[RunResult]):
    """The results of one ``relocalize`` call, in bag order, and the bags that could not be
    relocalized (``failures``: (name, bag, one-line reason)); also in ``failures.json``."""

    def __init__(self, results: list[RunResult], failures: list[tuple[str, str, str]]) -> None:
        super().__init__(results)
        self.failures = failures


# --- one bag ----------------------------------------------------------------------------------
def relocalize_bag(
    job: BagJob,
    grid: OccupancyGrid,
    mode: str,
    cfg: Config,
    vpr: VprContext | None,
    run_dir: Path,
    plots: bool = True,
    pyramid: MatchPyramid | None = None,
) -> RunResult:
    """Relocalize one bag and write its folder under ``run_dir`` (atomically). ``pyramid``:
    the global scan matcher's tables of ``grid`` (:func:`vprtool.pipeline.scanmode.make_pyramid`),
    built once per map; needed by ``--mode scan`` and by the outcome's look-alike search."""
    if pyramid is None and (mode == "scan" or (cfg.outcome.enabled and cfg.outcome.global_candidates)):
        pyramid = pyramid_for(grid, cfg)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    f = cfg.filter
    extra: list[tuple[np.ndarray, int, str]] = []
    with open_bag(job.bag) as bag:
        bag_start = int(bag.start_ns)
        robot = open_robot(bag, cfg, ("scan", "odom", "image") if mode == "vpr" else ("scan", "odom"))
        if mode == "scan":
            assert pyramid is not None
            return scan_mode_bag(job, bag, robot, grid, cfg, run_dir, pyramid, plots, t_start)
        odom, laser = robot.odom, robot.laser_pose
        timings["read_s"] = time.perf_counter() - t_start
        if cfg.outcome.enabled and cfg.outcome.global_candidates and pyramid is not None:
            # the same opened bag and odometry as the filter's (one read of the bag)
            extra, timings["lookalikes_s"] = lookalikes(bag, robot, grid, cfg, pyramid)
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
    elif run.trace and run.bag_ended:
        reason = (
            f"the bag ended {(run.t_final - t_ref) * 1e-9:.1f} s after the filter started, before it converged "
            f"(filter.time_limit_s {f.time_limit_s:g} s)"
        )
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
            pf,
            run.final,
            run.t_final,
            run.recent,
            run.converged,
            hyps,
            t_ref,
            odom,
            cfg,
            spin,
            extra,
            filter_settled=run.settled,
            pyramid=pyramid,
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
        extra={"recoveries": run.recoveries},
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
                candidates=np.array([c.pose for c in candidates]) if candidates else None,
            )
        timings["write_s"] = time.perf_counter() - t3
        timings["total_s"] = time.perf_counter() - t_start
        write_result(tmp, result)
    return result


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


__all__ = [
    "MODES",
    "BagJob",
    "RelocBatch",
    "VprContext",
    "check_db_on_map",
    "event_start_s",
    "expand_jobs",
    "load_vpr",
    "query_window",
    "relocalize",
    "relocalize_bag",
    "scan_check_params",
]
