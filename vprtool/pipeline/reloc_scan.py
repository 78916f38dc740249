"""The lidar-only parts of ``vprtool relocalize``: ``--mode scan`` for one bag, and the
look-alike search (the global scan matcher's distinct poses for the query spin, weighed by
the outcome beside VPR's), both on the caller's already opened bag
(:func:`vprtool.pipeline.scanmode.scan_relocalize_in`), and the matcher's tables, built once
per map.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from vprtool.config import Config
from vprtool.core.globalmatch import MatchPyramid
from vprtool.core.grid import OccupancyGrid
from vprtool.errors import VprError
from vprtool.io.files import atomic_dir
from vprtool.io.roles import RobotBag
from vprtool.io.runs import RunResult, TimedPose, write_result
from vprtool.pipeline.reloc_jobs import BagJob
from vprtool.pipeline.scanmode import make_pyramid, scan_relocalize_in

__all__ = ["lookalikes", "pyramid_for", "scan_mode_bag", "timed_pose"]


def timed_pose(p: np.ndarray, t_s: float) -> TimedPose:
    """A result.json pose from an (x, y, yaw) array (``map``, m/rad) at ``t_s`` (s from the bag's start)."""
    return TimedPose(float(p[0]), float(p[1]), float(p[2]), float(t_s))


_PYRAMIDS: dict[tuple[int, str], tuple[OccupancyGrid, MatchPyramid]] = {}


def pyramid_for(grid: OccupancyGrid, cfg: Config) -> MatchPyramid:
    """The global matcher's tables of ``grid`` (built once per map and settings, then reused
    by every bag of the process: a batch, or a benchmark calling relocalize_bag)."""
    key = (id(grid), repr((cfg.scanmatch, cfg.filter.sigma_hit, cfg.filter.likelihood_max_dist)))
    hit = _PYRAMIDS.get(key)
    if hit is None or hit[0] is not grid:
        if len(_PYRAMIDS) > 4:
            _PYRAMIDS.clear()
        hit = _PYRAMIDS[key] = (grid, make_pyramid(grid, cfg))
    return hit[1]


def lookalikes(
    bag: Any, robot: RobotBag, grid: OccupancyGrid, cfg: Config, pyramid: MatchPyramid
) -> tuple[list[tuple[np.ndarray, int, str]], float]:
    """The global scan matcher's distinct poses for the query spin of the opened ``bag``: the
    places that fit the spin's scans as well as the one VPR found (look-alike rooms), for the
    outcome to weigh. Each pose (``map``, m/rad) comes with the bag time (ns) of the matcher's
    reference scan it refers to; also the seconds the search took."""
    t = time.perf_counter()
    # As many look-alikes as the outcome asks for: a floor of identical rooms has more twins
    # than scan mode keeps, and a twin left out cannot make the outcome ambiguous.
    keep = max(cfg.scanmatch.keep, cfg.outcome.lookalikes)
    look = dataclasses.replace(cfg, scanmatch=dataclasses.replace(cfg.scanmatch, keep=keep))
    try:
        out, det = scan_relocalize_in(
            bag, robot, grid, look, cfg.query.start_s, cfg.query.end_s, pyramid=pyramid
        )
    except VprError:
        return [], time.perf_counter() - t  # no window to match: the other evidence decides
    t_ref = int(bag.start_ns) + int(round(float(det["ref_t_s"]) * 1e9))
    # Every look-alike, whatever its submap fit: people around the robot lower the fit of the
    # true place as much as of its twins (office, dynamic: 0.66 for the truth), and the
    # outcome refines and re-scores each one on the filter's last scans anyway.
    cands = [(c.pose, t_ref, "scan") for c in out.candidates]
    return cands, time.perf_counter() - t


def scan_mode_bag(
    job: BagJob,
    bag: Any,
    robot: RobotBag,
    grid: OccupancyGrid,
    cfg: Config,
    run_dir: Path,
    pyramid: MatchPyramid,
    plots: bool,
    t_start: float,
) -> RunResult:
    """``--mode scan`` on the opened ``bag``: the window's submap matched against the whole
    map, then decided; writes ``run_dir/<name>/`` (atomically). ``t_start``: the
    ``time.perf_counter()`` the bag's timing started at."""
    out, det = scan_relocalize_in(
        bag, robot, grid, cfg, cfg.query.start_s, cfg.query.end_s, pyramid=pyramid, t_all=t_start
    )
    bag_start = int(bag.start_ns)
    t_ref = float(det["ref_t_s"])
    window = det["window"]
    best = out.best.pose if out.best is not None else None
    pose = timed_pose(best, t_ref) if best is not None else None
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
        time_to_converge_s=t_ref - window["start_s"] if out.converged else None,
        trigger_t_s=window["start_s"],
        converged_t_s=t_ref if out.converged else None,
        reason=out.reason,
        candidates=list(out.candidates),
        timings=timings,
        extra={"window": dict(window), "scans_used": len(det["used"]), "travel_m": det["travel_m"]},
    )
    with atomic_dir(run_dir / job.name, overwrite=True) as tmp:
        if plots and best is not None:
            from vprtool.report.plots import plot_particles

            cands = np.array([[c.x, c.y, c.yaw] for c in out.candidates])
            n = len(out.candidates)
            plot_particles(
                grid,
                np.zeros((0, 3)),
                estimate=best if out.converged else None,
                estimate_label="answer",
                candidates=None if out.converged else cands,
                title=f"Scan match ({job.name}): {out.status}"
                + ("" if out.converged else f", {n} candidate{'s' if n != 1 else ''}"),
                out_png=tmp / "candidates.png",
            )
        timings["total_s"] = time.perf_counter() - t_start
        write_result(tmp, result)
    return result
