"""``vprtool evaluate``: score relocalization runs against motion-capture ground truth.

Inputs
------
- ``run_dirs``: folders holding one sub-folder per run (``<name>/result.json`` and
  ``<name>/trace.csv``, as written by ``vprtool relocalize``), or run folders themselves.
  The mode (``vpr`` / ``global``) comes from each ``result.json``; runs are grouped by mode,
  so the same trial names may appear in several RUN_DIRs (one per mode).
- ``gt``: one ground-truth file (used for every run), a folder of them (paired by file stem
  = run name), or a simulator ``manifest.json`` (``trials[].gt`` paired by trial name;
  ``trials[].env`` gives static/dynamic; ``mapping`` is the calibration run). A folder that
  holds a ``manifest.json`` is read as that manifest.

Frames and time
---------------
Ground truth lives in the motion-capture world frame ("vicon"); estimates in ``map``. The
transform between them is ``T = (x, y, yaw)``, **the pose of the Vicon world frame in the map
frame** (metres, radians): ``p_map = R(yaw) p_vicon + (x, y)`` and ``yaw_map = yaw_vicon + yaw``.
It is read from a calibration YAML (see :func:`vprtool.io.runs.read_calibration`), or estimated in closed
form (2-D Kabsch) from a calibration run whose bag has TF ``map → base_link`` and whose ground
truth covers it (``calibrate_bag`` + ``calibrate_gt``, or the manifest's ``mapping``), or —
with neither — taken as identity (ground truth already in ``map``; said in the report).

A result's times ``t_s`` are seconds from its bag's first message; ``bag_start_ns`` in
``result.json`` (or, failing that, the bag itself) turns them into absolute nanoseconds, the
clock of the ground truth. Ground truth is interpolated at each reference time (initial
pose, final pose, every trace row) and never extrapolated beyond ``cfg.gt_tolerance_s``.

Outputs (all in ``out_dir``, written by :mod:`vprtool.report.markdown` into a staged folder
that replaces ``out_dir`` as a whole on success — :func:`vprtool.io.files.staged_output`; an
existing ``out_dir`` is refused unless ``force``)
--------------------------------------------------------------------------------------------
``table51.md/.csv`` (Table 5.1 of the primary mode: ``vpr`` if present),
``table51_<mode>.md/.csv`` for the other modes, ``comparison.md/.csv/.png`` (two or more
modes), ``error_<position>.png`` (distance error over time per kidnap position, static and
dynamic side by side), ``runs.csv``, ``results.json`` (everything, full precision),
``calibration.yaml`` (the transform used), ``config.yaml`` and ``report.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vprtool.config import Config, EvalConfig
from vprtool.core.calibration import apply_se2
from vprtool.core.metrics import (
    GroupedTable,
    RunMetrics,
    comparison_table,
    mode_label,
    pose_errors,
    run_metrics,
    table51,
)
from vprtool.core.trajectory import Trajectory, TrajectoryRangeError
from vprtool.core.types import Progress
from vprtool.errors import GroundTruthError
from vprtool.io.files import staged_output
from vprtool.io.runs import (
    IDENTITY,
    Calibration,
    GtEntry,
    GtSource,
    RunFolder,
    estimate_calibration,
    find_runs,
    mode_rank,
    read_calibration,
    read_gt,
    resolve_gt,
    run_bag_start_ns,
    run_labels,
)


@dataclass
class RunEvaluation:
    """A run's metrics plus what they were computed from (times in absolute ns, ``map``)."""

    metrics: RunMetrics
    folder: Path
    gt_path: Path
    initial_t_ns: int | None
    final_t_ns: int | None
    initial_gt: NDArray[np.float64] | None
    final_gt: NDArray[np.float64] | None
    trace_t_s: NDArray[np.float64] | None = None
    trace_error_m: NDArray[np.float64] | None = None
    trace_yaw_error_deg: NDArray[np.float64] | None = None
    converge_t_s: float | None = None
    reason: str = ""

    def to_dict(self) -> dict[str, object]:
        """The run's entry of ``results.json`` (metrics, times, true poses, trace summary)."""
        from vprtool.report.markdown import run_json

        return run_json(self)


@dataclass
class EvalResult:
    """What :func:`evaluate` computed and wrote.

    ``tables``: Table 5.1 per mode; ``primary_mode``: the mode of ``table51.md`` (``vpr`` when
    present); ``comparison``: the Fig. 5.13 table (None with a single mode); ``missing``:
    ``(what, mode, name)`` for each result without ground truth (``what`` = "ground truth")
    and each ground truth without a result in a mode (``what`` = "result"); ``files``: output
    name → path.
    """

    out_dir: Path
    runs: list[RunEvaluation]
    tables: dict[str, GroupedTable]
    primary_mode: str
    comparison: GroupedTable | None
    calibration: Calibration
    missing: list[tuple[str, str, str]]
    files: dict[str, Path] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def table51(self) -> GroupedTable:
        return self.tables[self.primary_mode]

    @property
    def metrics(self) -> list[RunMetrics]:
        return [r.metrics for r in self.runs]

    def renderables(self) -> list[Any]:
        """rich renderables for the terminal: Table 5.1 per mode, the comparison, unpaired."""
        from vprtool.report.tables import pairing_rich, table_rich

        out: list[Any] = [table_rich(self.tables[m]) for m in self.tables]
        if self.comparison is not None:
            out.append(table_rich(self.comparison))
        if self.missing:
            out.append(pairing_rich(self.missing))
        return out


# =========================================================================== calibration


def _resolve_calibration(
    calibration: Path | None,
    calibrate_gt: Path | None,
    calibrate_bag: Path | None,
    src: GtSource,
    rotation: str,
    frames: tuple[str | None, str | None] = (None, None),
) -> Calibration:
    if calibration is not None:
        if calibrate_gt is not None or calibrate_bag is not None:
            raise GroundTruthError("give either a calibration file or a calibration run (gt + bag), not both")
        return read_calibration(calibration)
    if (calibrate_gt is None) != (calibrate_bag is None):
        raise GroundTruthError(
            "a calibration run needs both its ground truth (--calibrate) and its bag (--calibrate-bag)"
        )
    bag, gtp = calibrate_bag, calibrate_gt
    if bag is None and src.mapping_bag is not None:
        bag, gtp = src.mapping_bag, src.mapping_gt
    if bag is None or gtp is None:
        return IDENTITY
    return estimate_calibration(bag, gtp, read_gt(gtp, rotation, None), *frames)


# =========================================================================== evaluation


def _gt_at(
    traj: Trajectory, t_ns: NDArray[np.int64], tol_ns: int, rec: RunFolder, gt_path: Path, what: str
) -> NDArray[np.float64]:
    lo, hi = traj.start_ns - tol_ns, traj.end_ns + tol_ns
    bad = (t_ns < lo) | (t_ns > hi)
    if np.any(bad):
        b = t_ns[bad]
        shown = ", ".join(f"{t * 1e-9:.3f}" for t in b[:3]) + (" …" if b.size > 3 else "")
        raise GroundTruthError(
            f"ground truth {gt_path} does not cover run '{rec.name}' ({rec.mode}): {int(b.size)} {what} time(s) "
            f"outside [{traj.start_ns * 1e-9:.3f}, {traj.end_ns * 1e-9:.3f}] s (+/- {tol_ns * 1e-9:g} s), "
            f"e.g. {shown} s; check the pairing, the ground-truth start time (--gt-start) or eval.gt_tolerance_s"
        )
    try:
        return traj.interpolate(t_ns, tolerance_ns=tol_ns)
    except TrajectoryRangeError as e:
        raise GroundTruthError(f"ground truth {gt_path}, run '{rec.name}': {e}") from None


def _spin_time_s(res: Any) -> float | None:
    """Seconds from the trigger to the end of the query spin: the initial pose's time (VPR
    seeds the filter there; scan mode answers there); 0 without an initial pose (global mode
    starts its filter at the trigger)."""
    if res.trigger_t_s is None:
        return None
    if res.initial_pose is None:
        return 0.0
    return max(0.0, float(res.initial_pose.t_s) - float(res.trigger_t_s))


def _evaluate_run(
    rec: RunFolder, traj: Trajectory, gt_path: Path, entry: GtEntry | None, cal: Calibration, cfg: EvalConfig
) -> RunEvaluation:
    res = rec.result
    start = run_bag_start_ns(rec, entry.bag if entry is not None else None)
    tol = int(round(cfg.gt_tolerance_s * 1e9))

    def abs_ns(t_s: float) -> int:
        return start + int(round(t_s * 1e9))

    def gt_map(ts: NDArray[np.int64], what: str) -> NDArray[np.float64]:
        return apply_se2(cal.pose, _gt_at(traj, ts, tol, rec, gt_path, what))

    ini, fin = res.initial_pose, res.final_pose
    it = abs_ns(ini.t_s) if ini else None
    ft = abs_ns(fin.t_s) if fin else None
    igt = gt_map(np.array([it]), "initial-pose")[0] if it is not None else None
    fgt = gt_map(np.array([ft]), "final-pose")[0] if ft is not None else None
    env, position = run_labels(rec.name, entry, res.env, res.position)
    m = run_metrics(
        name=rec.name,
        mode=rec.mode,
        env=env,
        position=position,
        initial_est=ini.xyz() if ini else None,
        initial_gt=igt,
        final_est=fin.xyz() if fin else None,
        final_gt=fgt,
        converged=res.converged,
        time_to_converge_s=res.time_to_converge_s,
        spin_time_s=_spin_time_s(res),
        success_dist=cfg.success_dist,
        success_yaw_deg=cfg.success_yaw_deg,
        status=res.status,
    )
    ev = RunEvaluation(
        metrics=m,
        folder=rec.folder,
        gt_path=gt_path,
        initial_t_ns=it,
        final_t_ns=ft,
        initial_gt=igt,
        final_gt=fgt,
        reason=res.reason,
    )
    if rec.trace is not None and rec.trace.t_s.size:
        ts = np.array([abs_ns(t) for t in rec.trace.t_s], dtype=np.int64)
        d, y = pose_errors(rec.trace.poses, gt_map(ts, "trace"))
        # Time axis origin: the bag time the relocalization was triggered (what
        # time_to_converge_s counts from) when the result says so, else the first trace row.
        origin = res.trigger_t_s if res.trigger_t_s is not None else float(rec.trace.t_s[0])
        ev.trace_t_s = rec.trace.t_s - origin
        ev.trace_error_m = d
        ev.trace_yaw_error_deg = np.degrees(y)
        if m.converged:
            # relocalize stops the filter at convergence, so the final pose's time is the
            # moment of convergence (an explicit converged_t_s wins).
            if res.converged_t_s is not None:
                ev.converge_t_s = res.converged_t_s - origin
            elif fin is not None:
                ev.converge_t_s = fin.t_s - origin
    return ev


def _pair(
    runs: list[RunFolder], src: GtSource
) -> tuple[list[tuple[RunFolder, Path, GtEntry | None]], list[tuple[str, str, str]]]:
    paired: list[tuple[RunFolder, Path, GtEntry | None]] = []
    missing: list[tuple[str, str, str]] = []
    for r in runs:
        if src.single is not None:
            paired.append((r, src.single, None))
        elif r.name in src.entries:
            e = src.entries[r.name]
            paired.append((r, e.path, e))
        else:
            missing.append(("ground truth", r.mode, r.name))
    if src.single is None:
        for mode in sorted({r.mode for r in runs}, key=lambda m: (mode_rank(m), m)):
            have = {r.name for r in runs if r.mode == mode}
            missing += [("result", mode, n) for n in sorted(src.entries) if n not in have]
    return paired, missing


def evaluate(
    run_dirs: list[Path],
    gt: Path,
    out_dir: Path,
    cfg: EvalConfig,
    calibration: Path | None = None,
    calibrate_gt: Path | None = None,
    calibrate_bag: Path | None = None,
    gt_start_ns: int | None = None,
    rotation: str = "euler-xyz",
    full_config: Config | None = None,
    progress: Progress | None = None,
    plots: bool = True,
    force: bool = False,
) -> EvalResult:
    """Score relocalization runs against ground truth and write the report into ``out_dir``.

    ``run_dirs``: RUN_DIRs of ``vprtool relocalize`` (or run folders). ``gt``: a ground-truth
    file (for every run), a folder of ``<run name>.csv``, or a simulator ``manifest.json``.
    ``calibration``: a YAML with the pose of the Vicon frame in ``map`` (see
    :func:`vprtool.io.runs.read_calibration`); or ``calibrate_gt`` + ``calibrate_bag``: a
    calibration run to estimate it; with neither, the manifest's mapping run, else identity.
    ``gt_start_ns``: absolute start (ns) of a single Vicon export without a sidecar.
    ``rotation``: the Vicon rotation convention (``euler-xyz`` or ``helical``).
    ``full_config``: when given, its effective YAML is written as ``config.yaml`` (else the
    ``eval`` section alone). ``progress(stage, done, total)``: optional progress callback.
    ``plots=False`` skips the PNG figures (tables and JSON only). ``force``: replace an
    existing, non-empty ``out_dir`` as a whole (else it is refused).

    Success thresholds come from ``cfg`` (``success_dist`` m, ``success_yaw_deg`` deg);
    ``cfg.gt_tolerance_s`` bounds how far outside the ground truth a time may be.

    Raises RunError (no results, malformed result/trace, ``out_dir`` taken), GroundTruthError
    (malformed or non-covering ground truth, bad calibration). Nothing is written unless
    everything succeeded.
    """
    from vprtool.report.markdown import evaluation_notes, write_report

    out_dir = Path(out_dir)
    read_from = [Path(d) for d in run_dirs] + [Path(gt)]
    with staged_output(out_dir, force, "report", inputs=read_from) as stage:
        runs = find_runs([Path(d) for d in run_dirs])
        src = resolve_gt(Path(gt))
        if gt_start_ns is not None and src.kind != "file":
            raise GroundTruthError(
                "--gt-start applies to a single ground-truth file; for a folder or manifest give each "
                "Vicon export its own start time (sidecar)"
            )
        fr = (full_config.frames.map, full_config.frames.base) if full_config is not None else (None, None)
        cal = _resolve_calibration(calibration, calibrate_gt, calibrate_bag, src, rotation, fr)
        paired, missing = _pair(runs, src)
        if not paired:
            names = ", ".join(sorted({r.name for r in runs})[:5])
            raise GroundTruthError(
                f"no run has ground truth in {gt} (runs: {names}…); ground-truth files must be named "
                "<run name>.csv or listed in the manifest's trials"
            )
        cache: dict[Path, Trajectory] = {}
        evals: list[RunEvaluation] = []
        for i, (rec, gpath, entry) in enumerate(paired):
            if progress is not None:
                progress("evaluate", i, len(paired))
            if gpath not in cache:
                cache[gpath] = read_gt(gpath, rotation, gt_start_ns if src.kind == "file" else None)
            evals.append(_evaluate_run(rec, cache[gpath], gpath, entry, cal, cfg))
        if progress is not None:
            progress("evaluate", len(paired), len(paired))

        modes = sorted({e.metrics.mode for e in evals}, key=lambda m: (mode_rank(m), m))
        tables = {
            m: table51(
                [e.metrics for e in evals if e.metrics.mode == m],
                title=f"Table 5.1 — {mode_label(m)} ({m})",
            )
            for m in modes
        }
        comparison = comparison_table([e.metrics for e in evals], modes) if len(modes) >= 2 else None
        notes = evaluation_notes(cal, evals)
        primary = modes[0]
        result = EvalResult(
            out_dir=out_dir,
            runs=evals,
            tables=tables,
            primary_mode=primary,
            comparison=comparison,
            calibration=cal,
            missing=missing,
            notes=notes,
        )
        inputs = {"run_dirs": [str(d) for d in run_dirs], "gt": str(gt)}
        files = write_report(result, stage, cfg, full_config, inputs, progress, plots)
    result.files = {f: out_dir / f for f in files}
    return result


__all__ = ["EvalResult", "RunEvaluation", "evaluate"]
