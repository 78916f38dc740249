"""The files of ``vprtool evaluate``: tables, plots, ``runs.csv``, ``results.json`` and ``report.md``.

:func:`write_report` writes everything into one folder (the staged ``--out`` of evaluate);
:func:`report_markdown` is the text of ``report.md``, which links the other files. Errors are
in metres and degrees, poses in ``map``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml
from numpy.typing import NDArray

from vprtool.config import Config, EvalConfig, config_to_yaml
from vprtool.core.metrics import ENVS, mode_label, summarize
from vprtool.core.types import Progress
from vprtool.io.files import atomic_write_json, atomic_write_text
from vprtool.io.runs import Calibration, calibration_yaml
from vprtool.io.runs._json import jsonable

if TYPE_CHECKING:
    from vprtool.pipeline.evaluate import EvalResult, RunEvaluation

TABLE_CAPTION = "Results of the tests on relocalization phase"
# A calibration worse than this (RMS, metres) is flagged in the report: every error in the
# table carries it.
CALIB_WARN_RMS_M = 0.10


def run_json(e: RunEvaluation) -> dict[str, object]:
    """A run's entry of ``results.json``: its metrics, reference times (ns), true poses in
    ``map`` and a summary of its error trace."""
    d: dict[str, object] = dict(dataclasses.asdict(e.metrics))
    d["reason"] = e.reason
    d["run_dir"] = str(e.folder)
    d["gt"] = str(e.gt_path)
    d["initial_t_ns"] = e.initial_t_ns
    d["final_t_ns"] = e.final_t_ns
    d["initial_gt_pose"] = _pose_dict(e.initial_gt)
    d["final_gt_pose"] = _pose_dict(e.final_gt)
    d["trace"] = None
    if e.trace_error_m is not None and e.trace_error_m.size:
        st = summarize(list(e.trace_error_m))
        d["trace"] = {
            "rows": int(e.trace_error_m.size),
            "error_first_m": float(e.trace_error_m[0]),
            "error_last_m": float(e.trace_error_m[-1]),
            "error_min_m": st.min,
            "error_mean_m": st.mean,
        }
    return d


def _pose_dict(p: NDArray[np.float64] | None) -> dict[str, float] | None:
    return None if p is None else {"x": float(p[0]), "y": float(p[1]), "yaw": float(p[2])}


def evaluation_notes(cal: Calibration, evals: Sequence[RunEvaluation]) -> list[str]:
    """Notes for the reader of the report: no calibration, a poor one, runs without a trace."""
    notes: list[str] = []
    if cal.source == "identity":
        notes.append(
            "No calibration given and none in the manifest: ground truth is taken to be in the map frame already."
        )
    elif cal.rms_m is not None and cal.rms_m > CALIB_WARN_RMS_M:
        notes.append(
            f"Calibration residual is {cal.rms_m:.3f} m RMS (> {CALIB_WARN_RMS_M} m): every error carries it; "
            "check the calibration run."
        )
    no_trace = [f"{e.metrics.name} ({e.metrics.mode})" for e in evals if e.trace_error_m is None]
    if no_trace:
        notes.append(f"No trace.csv, so no error-over-time curve: {', '.join(no_trace)}.")
    return notes


def safe_name(name: str) -> str:
    """``name`` as a file-name part (letters, digits, ``_.-``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "run"


def position_title(pos: str) -> str:
    """Display name of a kidnap position: ``p03`` / ``pos_3`` / ``3`` → ``3``; others as they are."""
    m = re.fullmatch(r"(?i)(?:p|pos|position|trial|t)?[_\-]?0*(\d+)", pos)
    return m.group(1) if m else pos


def _natural(s: str) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


def table_stem(res: EvalResult, mode: str) -> str:
    """File stem of a mode's Table 5.1: ``table51`` for the primary mode, else ``table51_<mode>``."""
    return "table51" if mode == res.primary_mode else f"table51_{safe_name(mode)}"


def _position_plots(
    res: EvalResult, folder: Path, cfg: EvalConfig, progress: Progress | None, make_plots: bool
) -> list[tuple[str, str]]:
    """``error_<position>.png`` (distance error over time, static and dynamic side by side)."""
    from vprtool.report import plots

    positions: dict[str, list[RunEvaluation]] = {}
    for e in res.runs:
        positions.setdefault(e.metrics.position, []).append(e)
    made: list[tuple[str, str]] = []
    for k, (pos, evs) in enumerate(sorted(positions.items(), key=lambda kv: _natural(kv[0]))):
        if progress is not None:
            progress("plots", k, len(positions))
        series = [
            plots.ErrorSeries(
                name=e.metrics.name,
                mode=e.metrics.mode,
                env=e.metrics.env,
                t_s=e.trace_t_s,
                error_m=e.trace_error_m,
                converge_t_s=e.converge_t_s,
                success=e.metrics.success,
            )
            for e in evs
            if e.trace_t_s is not None and e.trace_error_m is not None
        ]
        if not series or not make_plots:
            continue
        fname = f"error_{safe_name(pos)}.png"
        plots.plot_position_errors(
            position_title(pos), series, folder / fname, success_dist=cfg.success_dist, envs=ENVS
        )
        made.append((pos, fname))
    if progress is not None:
        progress("plots", len(positions), len(positions))
    return made


def write_report(
    res: EvalResult,
    folder: Path,
    cfg: EvalConfig,
    full_config: Config | None,
    inputs: dict[str, Any],
    progress: Progress | None = None,
    make_plots: bool = True,
) -> list[str]:
    """Write every output of ``res`` into ``folder``; returns the file names written.

    ``full_config``: written as ``config.yaml`` when given (else the ``eval`` section alone);
    ``inputs``: what the run read (RUN_DIRs, ground truth), recorded in ``results.json``.
    ``make_plots=False`` skips the PNG figures.
    """
    from vprtool.report import plots
    from vprtool.report.tables import runs_csv, table_json, write_table

    files: list[str] = []
    for mode, tab in res.tables.items():
        stem = table_stem(res, mode)
        write_table(tab, folder, stem, caption=TABLE_CAPTION)
        files += [f"{stem}.md", f"{stem}.csv"]
    if res.comparison is not None:
        write_table(res.comparison, folder, "comparison")
        files += ["comparison.md", "comparison.csv"]
        if make_plots:
            plots.plot_comparison(res.comparison, folder / "comparison.png")
            files.append("comparison.png")
    pos_files = _position_plots(res, folder, cfg, progress, make_plots)
    files += [f for _, f in pos_files]

    atomic_write_text(folder / "runs.csv", runs_csv(res.metrics))
    atomic_write_text(folder / "calibration.yaml", calibration_yaml(res.calibration))
    if full_config is not None:
        cfg_text = config_to_yaml(full_config)
    else:
        cfg_text = yaml.safe_dump({"eval": dataclasses.asdict(cfg)}, sort_keys=False)
    atomic_write_text(folder / "config.yaml", "# effective config of vprtool evaluate\n" + cfg_text)
    files += ["runs.csv", "calibration.yaml", "config.yaml", "results.json", "report.md"]

    doc = {
        "inputs": inputs,
        "config": dataclasses.asdict(cfg),
        "calibration": res.calibration.to_dict(),
        "primary_mode": res.primary_mode,
        "tables": {m: table_json(t) for m, t in res.tables.items()},
        "comparison": table_json(res.comparison) if res.comparison is not None else None,
        "runs": [run_json(e) for e in res.runs],
        "missing": [{"missing": w, "mode": m, "name": n} for w, m, n in res.missing],
        "notes": res.notes,
        "files": sorted(files),
    }
    atomic_write_json(folder / "results.json", jsonable(doc))
    atomic_write_text(folder / "report.md", report_markdown(res, cfg, pos_files, set(files), folder))
    return files


def _calibration_lines(res: EvalResult) -> list[str]:
    cal = res.calibration
    x, y, yaw = cal.pose
    lines = [
        f"Pose of the Vicon frame in the map: x = {x:.4f} m, y = {y:.4f} m, yaw = {yaw:.5f} rad ({math.degrees(yaw):.2f}°)."
    ]
    if cal.source == "file":
        lines.append(f"Read from `{cal.path}`.")
    elif cal.source == "estimated":
        yr = f", heading residual {cal.yaw_rms_deg:.2f}° RMS" if cal.yaw_rms_deg is not None else ""
        lines.append(
            f"Estimated (closed-form SE(2)) from the calibration run `{cal.bag}` with ground truth `{cal.gt}`: "
            f"{cal.n} pose pairs, residual {cal.rms_m:.4f} m RMS, {cal.max_m:.4f} m max{yr}."
        )
    else:
        lines.append("Identity: no calibration given.")
    return lines


COMPARISON_HOWTO = (
    "How to read it: left, the share of runs that converged within the success thresholds; middle, "
    "the mean time from the trigger to convergence, hatched the query spin (VPR needs the images of a "
    "whole turn before it can seed the filter; global mode starts its filter at the trigger) "
    "and solid the filter's time from the spin end on; right, the mean final position error."
)
ERROR_HOWTO = (
    "How to read them: each line is one run's distance between the filter's estimate and the ground "
    "truth, over the time since the trigger (solid VPR + PF, dashed global); a dot marks convergence, "
    "the red dash-dot line the success distance, the shaded band VPR's query spin before its filter "
    "starts; the distance axis is logarithmic when the errors span more than 30×."
)
RUN_FIGURES_HOWTO = (
    "In each run's folder: `matches.png` (where the retrieved database images of the query spin lie, "
    "and the chosen seed), `clusters.png` (the same matches by DBSCAN cluster, stars at the cluster "
    "centres; crosses are noise), `particles_init.png` (the cloud the filter starts from) and "
    "`particles_final.png` (the last cloud, its estimate and the scan drawn from it: a scan on the "
    "walls means the pose fits; a converged cloud gets a 1.5 m zoom)."
)
RUN_FIGURES = ("matches.png", "clusters.png", "particles_init.png", "particles_final.png")


def _run_figures(res: EvalResult, folder: Path | None) -> list[str]:
    """One line per run with links to the per-run PNGs that exist, relative to ``folder``."""
    if folder is None:
        return []
    lines = []
    for e in res.runs:
        there = [f for f in RUN_FIGURES if (Path(e.folder) / f).is_file()]
        if not there:
            continue
        rel = Path(os.path.relpath(Path(e.folder).resolve(), Path(folder).resolve()))
        links = ", ".join(f"[{f[:-4]}]({(rel / f).as_posix()})" for f in there)
        lines.append(f"- `{e.metrics.name}` ({mode_label(e.metrics.mode)}): {links}")
    return lines


def report_markdown(
    res: EvalResult,
    cfg: EvalConfig,
    pos_files: Sequence[tuple[str, str]],
    files: set[str],
    folder: Path | None = None,
) -> str:
    """Text of ``report.md``: per-mode Table 5.1, the comparison, error plots per position
    (``pos_files``: (position, png)), the runs, links to each run's figures (when ``folder``,
    the report's folder, is given), the pairing, the calibration and notes; each figure comes
    with a sentence on how to read it. ``files``: the names written, so only existing files
    are linked."""
    from vprtool.report.tables import pairing_markdown, runs_markdown, table_markdown

    L: list[str] = ["# Relocalization evaluation", ""]
    n_by_mode = {m: sum(1 for e in res.runs if e.metrics.mode == m) for m in res.tables}
    L.append(
        "Runs evaluated: "
        + ", ".join(f"{n} × {mode_label(m)} (`{m}`)" for m, n in n_by_mode.items())
        + f". Success: converged and final error ≤ {cfg.success_dist:g} m and ≤ {cfg.success_yaw_deg:g}°."
    )
    L.append("")
    for m, tab in res.tables.items():
        stem = table_stem(res, m)
        L += [
            f"## {tab.title}",
            "",
            table_markdown(tab),
            f"Files: [{stem}.md]({stem}.md), [{stem}.csv]({stem}.csv)",
            "",
        ]
    if res.comparison is not None:
        L += [
            "## Comparison (Fig. 5.13)",
            "",
            table_markdown(res.comparison),
            "![comparison](comparison.png)" if "comparison.png" in files else "",
            "",
            COMPARISON_HOWTO if "comparison.png" in files else "",
            "",
            "Files: [comparison.md](comparison.md), [comparison.csv](comparison.csv)",
            "",
        ]
    if pos_files:
        L += ["## Distance error over time per position (Figs 5.3–5.12)", "", ERROR_HOWTO, ""]
        for pos, f in pos_files:
            L += [f"### Position {position_title(pos)}", "", f"![error at {pos}]({f})", ""]
    L += [
        "## Runs",
        "",
        runs_markdown(res.metrics),
        "Machine-readable: [runs.csv](runs.csv), [results.json](results.json)",
        "",
    ]
    figs = _run_figures(res, folder)
    if figs:
        L += ["## Per-run figures", "", RUN_FIGURES_HOWTO, ""] + figs + [""]
    L += ["## Pairing", "", pairing_markdown(res.missing)]
    L += ["## Calibration (Vicon → map)", ""] + _calibration_lines(res)
    L += ["", "File: [calibration.yaml](calibration.yaml); effective config: [config.yaml](config.yaml)", ""]
    if res.notes:
        L += ["## Notes", ""] + [f"- {n}" for n in res.notes] + [""]
    return "\n".join(L)
