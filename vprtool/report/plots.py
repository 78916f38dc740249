"""Plots of the evaluation (thesis Figs 5.3-5.13: error over time, vpr vs global) and of the
kidnap detector's score (Fig. 3.4); the map plots (Figs 3.2-3.11) live in
:mod:`vprtool.report.plots_map` and are importable from here too.

matplotlib's object API with the Agg canvas only (no pyplot, no global state, no display).
Every function renders to PNG bytes and writes the file atomically, returning its path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.typing import NDArray

from vprtool.core.detectors import Event, TrackTrace
from vprtool.core.metrics import GroupedTable, env_label, mode_label
from vprtool.report.plot_common import (
    CLUSTER_COLORS,
    DPI,
    MODE_COLORS,
    MODE_LINESTYLES,
    LineStyle,
    render_png,
)
from vprtool.report.plot_common import save_png as _save
from vprtool.report.plots_map import (
    matches_figure,
    particles_figure,
    plot_coverage,
    plot_database,
    plot_matches_on_map,
    plot_particles,
    plot_relocalization,
)

__all__ = [
    "DPI",
    "CLUSTER_COLORS",
    "MODE_COLORS",
    "MODE_LINESTYLES",
    "LineStyle",
    "ErrorSeries",
    "comparison_figure",
    "matches_figure",
    "particles_figure",
    "plot_comparison",
    "plot_coverage",
    "plot_database",
    "plot_matches_on_map",
    "plot_particles",
    "plot_position_errors",
    "plot_relocalization",
    "plot_score",
    "position_errors_figure",
    "render_png",
]


# --------------------------------------------------------------------------- error over time


@dataclass
class ErrorSeries:
    """Distance error of one run over time.

    ``t_s``: seconds since the run's first trace row (the start of relocalization);
    ``error_m``: distance (metres) between the filter estimate and ground truth at those
    times; ``converge_t_s``: convergence time on the same axis (None if not converged).
    """

    name: str
    mode: str
    env: str
    t_s: NDArray[np.float64]
    error_m: NDArray[np.float64]
    converge_t_s: float | None = None
    success: bool = False


def plot_position_errors(
    position: str,
    series: Sequence[ErrorSeries],
    out_png: Path | str,
    success_dist: float | None = None,
    envs: Sequence[str] = ("static", "dynamic"),
) -> Path:
    """Write :func:`position_errors_figure` to ``out_png``."""
    return _save(position_errors_figure(position, series, success_dist, envs), out_png)


def position_errors_figure(
    position: str,
    series: Sequence[ErrorSeries],
    success_dist: float | None = None,
    envs: Sequence[str] = ("static", "dynamic"),
) -> Figure:
    """Distance error over time at one kidnap position, one panel per environment (static left,
    dynamic right, shared axes), like thesis Figs 5.3–5.12. Each run is a line, one colour per
    run name (VPR solid, global dashed); a dot marks convergence; the red dash-dot line is
    the success distance. Legends move under the panels when they hold many runs. Time runs
    from the trigger; one x-range shows every run to its end; errors spanning more than 30×
    get a log scale; the VPR query spin (before its filter starts) is shaded."""
    env_list = list(envs) + sorted({s.env for s in series} - set(envs))
    env_list = [e for e in env_list if e in envs or any(s.env == e for s in series)]
    fig = Figure(figsize=(5.2 * len(env_list), 4.0), layout="constrained")
    axes = fig.subplots(1, len(env_list), sharex=True, sharey=True, squeeze=False)[0]
    ymax = max([float(np.nanmax(s.error_m)) for s in series if s.error_m.size] + [success_dist or 0.0, 0.1])
    # One x-range for every panel that shows every run to its end (and its convergence).
    ends = [float(s.t_s[-1]) for s in series if s.t_s.size]
    ends += [float(s.converge_t_s) for s in series if s.converge_t_s is not None]
    xmax = max(ends + [1.0]) * 1.03
    # Errors spanning orders of magnitude (a converged VPR run at 2 cm beside a global run
    # 6 m off) would sit flat on zero on a linear scale.
    positive = [float(np.nanmin(s.error_m[s.error_m > 0])) for s in series if np.any(s.error_m > 0)]
    ymin_pos = max(min(positive + [ymax]), 1e-3)
    log_y = ymax / ymin_pos > 30.0
    vpr_starts = [float(s.t_s[0]) for s in series if s.mode == "vpr" and s.t_s.size]
    order = list(MODE_LINESTYLES)
    modes = sorted({x.mode for x in series}, key=lambda m: (order.index(m) if m in order else len(order), m))
    for ax, env in zip(axes, env_list, strict=True):
        sel = [s for s in series if s.env == env]
        # One colour per run name (a trial's VPR and global runs read as a pair), one line
        # style per mode; the legend lists each once.
        names = sorted({s.name for s in sel})
        for s in sel:
            color = CLUSTER_COLORS[names.index(s.name) % len(CLUSTER_COLORS)]
            ls = MODE_LINESTYLES.get(s.mode, ":")
            ax.plot(
                s.t_s, s.error_m, color=color, linewidth=1.6, linestyle=ls, alpha=0.95 if ls == "-" else 0.8
            )
            # A convergence time well outside the trace cannot be placed on the curve; a few
            # ms off (trace.csv rounds its times) is clamped onto it.
            tc = s.converge_t_s
            if tc is not None and s.t_s.size and s.t_s[0] - 0.05 <= tc:
                yc = float(np.interp(float(np.clip(tc, s.t_s[0], s.t_s[-1])), s.t_s, s.error_m))
                if log_y:
                    yc = max(yc, ymin_pos)
                ax.plot([tc], [yc], "o", color=color, markersize=6, markeredgecolor="black", zorder=5)
        if success_dist is not None:
            ax.axhline(success_dist, color="#b22222", linestyle="-.", linewidth=1.0, alpha=0.8)
        ax.set_title(env_label(env).replace(" Env.", " environment"))
        ax.set_xlabel("time since the trigger (s)")
        ax.grid(True, alpha=0.3)
        if log_y:
            ax.set_yscale("log")
            ax.set_ylim(ymin_pos * 0.5, ymax * 1.5)
        else:
            ax.set_ylim(0.0, ymax * 1.08)
        starts = [float(s.t_s[0]) for s in series if s.t_s.size]
        ax.set_xlim(min([0.0] + starts), xmax)
        if sel and vpr_starts and min(vpr_starts) > 0.5:
            # VPR's filter starts only when the 360-degree query spin is complete.
            ax.axvspan(0.0, min(vpr_starts), color="#1f77b4", alpha=0.07, lw=0)
            ax.text(
                0.5 * min(vpr_starts), 0.97, "VPR query spin", transform=ax.get_xaxis_transform(),
                ha="center", va="top", fontsize=8, color="#1f5fbf",
            )  # fmt: skip
        if not sel:
            ax.text(0.5, 0.5, "no runs", transform=ax.transAxes, ha="center", va="center", color="0.5")
            continue
        handles: list[Line2D] = [
            Line2D([], [], color=CLUSTER_COLORS[i % len(CLUSTER_COLORS)], linewidth=1.6, label=n)
            for i, n in enumerate(names)
        ]
        if len(modes) > 1:
            handles += [
                Line2D([], [], color="0.3", label=mode_label(m), linestyle=MODE_LINESTYLES.get(m, ":"))
                for m in modes
            ]
        handles.append(
            Line2D([], [], marker="o", color="0.3", linestyle="", markeredgecolor="black", label="converged")
        )
        if success_dist is not None:
            handles.append(
                Line2D(
                    [], [], color="#b22222", linestyle="-.", alpha=0.8, label=f"success ({success_dist:g} m)"
                )
            )
        if len(handles) <= 6:
            ax.legend(handles=handles, fontsize=8, loc="upper right", framealpha=0.9)
        else:
            # Many runs: the legend goes under the panel instead of over the curves.
            ax.legend(
                handles=handles,
                fontsize=8,
                loc="upper center",
                bbox_to_anchor=(0.5, -0.16),
                ncols=3,
                frameon=False,
            )
    axes[0].set_ylabel("distance error (m)" + (", log scale" if log_y else ""))
    trials = ", ".join(sorted({s.name for s in series})) or "no runs"
    fig.suptitle(
        f"Distance error at kidnap position {position}: {trials} ({', '.join(mode_label(m) for m in modes)})",
        fontweight="bold",
    )
    return fig


# --------------------------------------------------------------------------- comparison


def _row_values(
    table: GroupedTable, key: str, mode: str, groups: Sequence[str]
) -> NDArray[np.float64] | None:
    """A row's values for one mode across the groups (NaN where missing); None if no such row."""
    try:
        vals = [table.get(key, f"{mode}_{g}") for g in groups]
    except (KeyError, ValueError):
        return None
    return np.asarray([np.nan if v is None else v for v in vals], dtype=np.float64)


def plot_comparison(table: GroupedTable, out_png: Path | str) -> Path:
    """Write :func:`comparison_figure` to ``out_png``."""
    return _save(comparison_figure(table), out_png)


def comparison_figure(table: GroupedTable) -> Figure:
    """Bar chart of the mode comparison (thesis Fig. 5.13): success rate, mean time to
    converge and mean final error, bars per mode grouped by environment, values on the bars.
    The time bars are split (when the table has ``spin_mean_s``): hatched the time from the
    trigger to the spin end, solid the filter's time from there to convergence.

    ``table`` is :func:`vprtool.core.metrics.comparison_table`'s output (column keys
    ``<mode>_<env>``)."""
    modes: list[str] = []
    groups: list[str] = []
    for c in table.columns:
        mode, grp = c.key.rsplit("_", 1)
        if mode not in modes:
            modes.append(mode)
        if grp not in groups:
            groups.append(grp)
    has_cw = any(r.key == "confident_wrong_pct" for r in table.rows)
    panels = [
        (
            "success_pct",
            "Outcome: success (solid),\nconfident wrong (×), ambiguous (light)" if has_cw else "Success rate",
            "runs (%)" if has_cw else "success (%)",
        ),
        (
            "ttc_mean_s",
            "Time to converge (mean of converged):\nhatched = trigger → spin end, solid = spin end → converged",
            "time (s)",
        ),
        ("final_mean_m", "Final position error (mean)", "error (m)"),
    ]
    fig = Figure(figsize=(14.5, 4.3), layout="constrained")
    axes = fig.subplots(1, 3)
    width = 0.8 / max(len(modes), 1)
    x = np.arange(len(groups), dtype=np.float64)
    for ax, (key, title, ylabel) in zip(axes, panels, strict=True):
        row = table.row(key)
        top = 0.0
        for j, mode in enumerate(modes):
            vals = []
            for g in groups:
                v = table.get(key, f"{mode}_{g}")
                vals.append(np.nan if v is None else v)
            arr = np.asarray(vals, dtype=np.float64)
            xs = x + (j - (len(modes) - 1) / 2) * width
            color = MODE_COLORS.get(mode, CLUSTER_COLORS[(j + 2) % len(CLUSTER_COLORS)])
            spin = _row_values(table, "spin_mean_s", mode, groups) if key == "ttc_mean_s" else None
            if spin is not None:
                # The query spin is time VPR must spend before it can seed the filter; drawn
                # apart so a slower total is not read as a slower filter.
                spin = np.minimum(np.nan_to_num(spin), np.nan_to_num(arr))
                ax.bar(xs, spin, width * 0.92, color=color, alpha=0.35, hatch="//", edgecolor=color)
                bars = ax.bar(
                    xs,
                    np.nan_to_num(arr) - spin,
                    width * 0.92,
                    bottom=spin,
                    label=mode_label(mode),
                    color=color,
                )
                for b, sp, v in zip(bars, spin, arr, strict=True):
                    if math.isfinite(v) and sp > 0.05 * max(float(np.nanmax(arr)), 1e-9):
                        ax.annotate(
                            f"{sp:.1f}",
                            (b.get_x() + b.get_width() / 2, sp / 2),
                            ha="center",
                            va="center",
                            fontsize=7,
                        )
            else:
                bars = ax.bar(xs, np.nan_to_num(arr), width * 0.92, label=mode_label(mode), color=color)
            if key == "success_pct" and has_cw:
                # the worst outcome stacked right on top of the best, then the runs with no answer
                zeros = np.zeros(len(groups))
                cw_row = _row_values(table, "confident_wrong_pct", mode, groups)
                amb_row = _row_values(table, "ambiguous_pct", mode, groups)
                cw = np.nan_to_num(cw_row if cw_row is not None else zeros)
                amb = np.nan_to_num(amb_row if amb_row is not None else zeros)
                base = np.nan_to_num(arr)
                ax.bar(
                    xs, cw, width * 0.92, bottom=base, color="white", edgecolor="black", hatch="xx", lw=0.6
                )
                ax.bar(xs, amb, width * 0.92, bottom=base + cw, color=color, alpha=0.25, lw=0)
                for xx, c0, b0 in zip(xs, cw, base, strict=True):
                    if c0 > 0:
                        ax.annotate(
                            f"×{c0:.0f}",
                            (xx + width * 0.46, b0 + c0 / 2),
                            ha="left",
                            va="center",
                            fontsize=7,
                            fontweight="bold",
                        )
            for b, v in zip(bars, arr, strict=True):
                txt = "–" if not math.isfinite(v) else f"{v:.{row.decimals}f}"
                inside = key == "success_pct" and has_cw and math.isfinite(v) and v >= 8
                ax.annotate(
                    txt,
                    (b.get_x() + b.get_width() / 2, b.get_y() + b.get_height() * (0.5 if inside else 1.0)),
                    xytext=(0, 0 if inside else 2),
                    textcoords="offset points",
                    ha="center",
                    va="center" if inside else "bottom",
                    fontsize=8,
                    color="white" if inside else "black",
                )
            if np.isfinite(arr).any():
                top = max(top, float(np.nanmax(arr)))
        ax.set_xticks(x, [env_label(g) for g in groups])
        ax.set_title(title)
        ax.set_ylabel(ylabel)
        ax.set_ylim(0, 105 if key == "success_pct" else max(top * 1.18, 1e-3))
        ax.grid(True, axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="outside lower center", ncols=max(len(modes), 1), fontsize=9, frameon=False
    )
    fig.suptitle("Relocalization: VPR-seeded filter vs global localization", fontweight="bold")
    return fig


def plot_score(
    trace: TrackTrace,
    detector: str,
    threshold: float,
    events: Sequence[Event],
    title: str,
    true_kidnap_times_s: Sequence[float] | None = None,
) -> bytes:
    """PNG of the score over time (like thesis Fig. 3.4): the chosen detector's score, the
    threshold, detected events (shaded from start to end, a marker at detection), true kidnaps."""
    fig = Figure(figsize=(8.0, 3.6))
    ax = fig.add_subplot(1, 1, 1)
    t = trace.t_s
    s = trace.series(detector)
    names = {
        "max-weight": "normalised max weight",
        "entropy": "weight entropy / log N",
        "wfast-wslow": "w_fast / w_slow",
        "scan-fit": "scan fit of the best particle",
    }
    ax.plot(t, s, color="#1f77b4", lw=1.4, label=names.get(detector, detector))
    if detector != "max-weight" and trace.max_weight.size:
        ax.plot(t, trace.max_weight, color="#7f7f7f", lw=0.8, alpha=0.6, label="normalised max weight")
    ax.axhline(threshold, color="#ff7f0e", ls="--", lw=1.0, label=f"threshold {threshold:g}")
    t_end = float(t[-1]) if t.size else 0.0
    for i, e in enumerate(events):
        ax.axvspan(e.t_start, e.t_end if e.t_end is not None else t_end, color="#d62728", alpha=0.12, lw=0)
        ax.axvline(e.t_detect, color="#d62728", lw=1.2, label="detected" if i == 0 else None)
    for i, k in enumerate(true_kidnap_times_s or []):
        ax.axvline(k, color="k", ls=":", lw=1.2, label="true kidnap" if i == 0 else None)
    top = max(1.05, float(np.nanmax(s)) * 1.05) if s.size else 1.05
    ax.set_ylim(-0.02, top)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("score")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8, framealpha=0.85)
    fig.tight_layout()
    return render_png(fig)
