"""Plots of the evaluation (thesis Figs 5.3–5.13) and of the pipeline on the map (Figs 3.2–3.9).

matplotlib's object API with the Agg canvas only (no pyplot, no global state, no display).
Every function renders to PNG bytes and writes the file atomically, returning its path.
Frames: everything drawn on a map is in the ``map`` frame, metres and radians.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.transforms import Affine2D
from numpy.typing import ArrayLike, NDArray

from vprtool.core.detectors import Event, TrackTrace
from vprtool.core.grid import OccupancyGrid
from vprtool.core.metrics import GroupedTable, env_label, mode_label
from vprtool.io.files import atomic_write_bytes

DPI = 130
LineStyle = Literal["-", "--", ":"]
MODE_LINESTYLES: dict[str, LineStyle] = {"vpr": "-", "global": "--"}
MODE_COLORS: dict[str, str] = {"vpr": "#1f77b4", "global": "#d62728"}
CLUSTER_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]


def _save(fig: Figure, out_png: Path | str) -> Path:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    path = Path(out_png)
    atomic_write_bytes(path, buf.getvalue())
    return path


def render_png(fig: Figure) -> bytes:
    """PNG bytes of a figure (Agg)."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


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


# --------------------------------------------------------------------------- map plots


def _map_rgb(grid: OccupancyGrid) -> NDArray[np.float64]:
    """map_server look: free white, occupied black, unknown grey, partial in between."""
    d = grid.data.astype(np.float64)
    img = np.where(d < 0, 0.80, 1.0 - np.clip(d, 0, 100) / 100.0)
    return img


def _points(a: ArrayLike) -> NDArray[np.float64]:
    """Any point/pose array as 2-D ``(N, k)`` (a single pose becomes one row)."""
    arr = np.asarray(a, dtype=np.float64)
    return arr.reshape(1, -1) if arr.ndim == 1 else arr.reshape(-1, arr.shape[-1])


def _known_bounds(grid: OccupancyGrid) -> tuple[float, float, float, float]:
    known = ~grid.unknown_mask()
    if not known.any():
        known = np.ones_like(known)
    rows, cols = np.nonzero(known)
    corners = grid.cell_to_world(
        np.array(
            [
                [cols.min(), rows.min()],
                [cols.max(), rows.max()],
                [cols.min(), rows.max()],
                [cols.max(), rows.min()],
            ]
        )
    )
    return (
        float(corners[:, 0].min()),
        float(corners[:, 0].max()),
        float(corners[:, 1].min()),
        float(corners[:, 1].max()),
    )


def _map_axes(
    grid: OccupancyGrid, extra_xy: Sequence[ArrayLike] = (), title: str = ""
) -> tuple[Figure, Axes]:
    """A figure sized to the shown area (known cells plus ``extra_xy``), the map drawn in it."""
    x0, x1, y0, y1 = _known_bounds(grid)
    for a in extra_xy:
        p = _points(a)
        if p.size and p.shape[1] >= 2:
            ok = np.isfinite(p[:, :2]).all(axis=1)
            if ok.any():
                x0, x1 = min(x0, float(p[ok, 0].min())), max(x1, float(p[ok, 0].max()))
                y0, y1 = min(y0, float(p[ok, 1].min())), max(y1, float(p[ok, 1].max()))
    m = 0.5 + 0.03 * max(x1 - x0, y1 - y0)
    x0, x1, y0, y1 = x0 - m, x1 + m, y0 - m, y1 + m
    aspect = (y1 - y0) / max(x1 - x0, 1e-6)
    # Size the figure to the data's aspect so the equal-aspect axes fill it (no dead bands).
    fw = 8.0
    fh = float(np.clip(fw * aspect * 0.92 + 1.0, 3.0, 11.0))
    fig = Figure(figsize=(fw, fh), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ox, oy, oyaw = grid.origin
    w, h = grid.size_m
    tr = Affine2D().rotate(oyaw).translate(ox, oy) + ax.transData
    ax.imshow(
        _map_rgb(grid),
        cmap="gray",
        vmin=0.0,
        vmax=1.0,
        origin="lower",
        extent=(0.0, w, 0.0, h),
        interpolation="nearest",
        transform=tr,
        zorder=0,
    )
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        fig.suptitle(title, fontweight="bold")
    return fig, ax


def _legend(ax: Axes) -> None:
    ax.legend(loc="best", fontsize=8, framealpha=0.9)


def _arrows(
    ax: Axes,
    poses: NDArray[np.float64],
    length: float,
    color: str,
    label: str | None,
    zorder: int = 3,
    width: float = 0.004,
    alpha: float = 1.0,
) -> None:
    ax.quiver(
        poses[:, 0],
        poses[:, 1],
        np.cos(poses[:, 2]),
        np.sin(poses[:, 2]),
        color=color,
        angles="xy",
        scale_units="xy",
        scale=1.0 / length,
        width=width,
        headwidth=4,
        headlength=5,
        headaxislength=4.5,
        alpha=alpha,
        label=label,
        zorder=zorder,
    )


def _pose_marker(ax: Axes, pose: ArrayLike, color: str, label: str, length: float, marker: str = "o") -> None:
    p = np.asarray(pose, dtype=np.float64).reshape(-1)
    ax.plot([p[0]], [p[1]], marker, color=color, markersize=9, markeredgecolor="black", label=label, zorder=6)
    if p.size >= 3 and math.isfinite(p[2]):
        ax.annotate(
            "",
            xy=(p[0] + length * math.cos(p[2]), p[1] + length * math.sin(p[2])),
            xytext=(p[0], p[1]),
            arrowprops={"arrowstyle": "-|>", "color": color, "lw": 2.0},
            zorder=6,
        )


def _arrow_len(grid: OccupancyGrid) -> float:
    x0, x1, y0, y1 = _known_bounds(grid)
    return float(np.clip(0.035 * max(x1 - x0, y1 - y0), 0.1, 1.0))


def plot_database(
    grid: OccupancyGrid,
    poses: ArrayLike,
    out_png: Path | str,
    sparse_poses: ArrayLike | None = None,
    title: str | None = None,
) -> Path:
    """The image database on the map: the dense path of all poses ``(N, 3)`` in red (thesis
    Fig. 3.2) and the sparse poses kept after sparsification as blue arrows (Fig. 3.3).
    Without ``sparse_poses`` the given poses themselves are drawn as arrows too."""
    dense = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    sparse = dense if sparse_poses is None else np.asarray(sparse_poses, dtype=np.float64).reshape(-1, 3)
    fig, ax = _map_axes(
        grid,
        [dense, sparse],
        title or f"Image database on the map: {len(sparse)} of {len(dense)} images kept",
    )
    if sparse.shape[0]:
        # Light and thin, under the path: where the database images lie and which way they
        # look, without hiding the route (the arrows pile up at every 360-degree turn).
        _arrows(
            ax, sparse, 0.6 * _arrow_len(grid), "#1f5fbf", f"database images ({len(sparse)})",
            zorder=3, width=0.0025, alpha=0.45,
        )  # fmt: skip
    if dense.shape[0]:
        ax.plot(
            dense[:, 0],
            dense[:, 1],
            "-",
            color="#d62728",
            linewidth=1.1,
            label=f"dense path ({len(dense)} images)",
            zorder=4,
        )
    _legend(ax)
    return _save(fig, out_png)


def plot_matches_on_map(
    grid: OccupancyGrid,
    matched_xy: ArrayLike,
    labels: ArrayLike | None,
    out_png: Path | str,
    db_xy: ArrayLike | None = None,
    centroids: ArrayLike | None = None,
    true_pose: ArrayLike | None = None,
    title: str | None = None,
    seed: ArrayLike | None = None,
) -> Path:
    """Retrieved database poses on the map coloured by DBSCAN cluster (thesis Figs 3.6, 3.8).

    ``matched_xy`` ``(N, 2+)``: positions of the top-N matches (m, ``map``); ``labels`` (N,):
    DBSCAN labels, -1 = noise (grey crosses); ``labels=None``: all matches in one colour,
    before clustering. Optional: all database positions ``db_xy`` as small dots, cluster
    ``centroids`` ``(K, 2|3)`` as stars (with heading if given), the chosen ``seed`` (x, y,
    yaw: the pose the filter was seeded at) and the ``true_pose`` ``(x, y, yaw)``."""
    m = _points(matched_xy)
    if labels is None:
        lab = np.full(m.shape[0], -2, dtype=np.int64)
    else:
        lab = np.asarray(labels).reshape(-1)
    if lab.size != m.shape[0]:
        raise ValueError(f"labels has {lab.size} entries for {m.shape[0]} matches")
    extra: list[ArrayLike] = [m]
    if db_xy is not None:
        extra.append(np.asarray(db_xy, dtype=np.float64))
    fig, ax = _map_axes(grid, extra, title or "Retrieved matches and DBSCAN clusters")
    if db_xy is not None:
        d = _points(db_xy)
        ax.plot(d[:, 0], d[:, 1], ".", color="0.55", markersize=3, label="database poses", zorder=1)
    if labels is None and m.shape[0]:
        ax.plot(
            m[:, 0], m[:, 1], "o", color="#1f77b4", markersize=5, alpha=0.7, markeredgecolor="black",
            markeredgewidth=0.4, label=f"retrieved matches ({m.shape[0]}, before DBSCAN)", zorder=4,
        )  # fmt: skip
    noise = lab == -1
    if noise.any():
        ax.plot(
            m[noise, 0],
            m[noise, 1],
            "x",
            color="0.35",
            markersize=5,
            label=f"noise ({int(noise.sum())})",
            zorder=3,
        )
    sizes = {int(k): int((lab == k).sum()) for k in np.unique(lab[lab >= 0])}
    for i, k in enumerate(sorted(sizes, key=lambda k: -sizes[k])):
        sel = lab == k
        color = CLUSTER_COLORS[i % len(CLUSTER_COLORS)]
        ax.plot(
            m[sel, 0],
            m[sel, 1],
            "o",
            color=color,
            markersize=5,
            alpha=0.8,
            markeredgecolor="black",
            markeredgewidth=0.4,
            label=f"cluster {k} ({sizes[k]})",
            zorder=4,
        )
    L = _arrow_len(grid)
    if centroids is not None:
        for j, row in enumerate(_points(centroids)):
            _pose_marker(ax, row, "#ffd700", "cluster centroid" if j == 0 else "_", L * 1.5, marker="*")
    if seed is not None:
        _pose_marker(ax, seed, "#ff7f0e", "chosen seed", L * 1.5, marker="D")
    if true_pose is not None:
        _pose_marker(ax, true_pose, "#2ca02c", "true pose", L * 1.5)
    _legend(ax)
    return _save(fig, out_png)


def plot_particles(
    grid: OccupancyGrid,
    particles: ArrayLike,
    scan_xy: ArrayLike | None = None,
    true_pose: ArrayLike | None = None,
    out_png: Path | str | None = None,
    weights: ArrayLike | None = None,
    estimate: ArrayLike | None = None,
    title: str | None = None,
    seed: ArrayLike | None = None,
    estimate_label: str = "estimate",
) -> Path:
    """Particle cloud on the map (thesis Figs 3.9–3.11): particles ``(N, 3)`` as short arrows
    (coloured by ``weights`` if given), the laser scan ``scan_xy`` ``(M, 2)`` already in the
    ``map`` frame as red dots, the filter ``estimate`` (labelled ``estimate_label``), the VPR
    ``seed`` and the ``true_pose``. ``out_png`` is required (it has a default only so the
    signature can keep this argument order)."""
    if out_png is None:
        raise ValueError("plot_particles needs out_png")
    p = _points(particles)
    if p.shape[1] == 2:
        p = np.column_stack([p, np.full(p.shape[0], np.nan)])
    extra: list[ArrayLike] = [p]
    if true_pose is not None:
        extra.append(_points(true_pose))
    fig, ax = _map_axes(grid, extra, title or "Particle filter")
    L = _arrow_len(grid) * 0.6
    has_yaw = np.isfinite(p[:, 2]).any()
    if weights is not None:
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        order = np.argsort(w)
        sc = ax.scatter(
            p[order, 0], p[order, 1], c=w[order], s=6, cmap="viridis", zorder=3, label=f"particles ({len(p)})"
        )
        fig.colorbar(sc, ax=ax, shrink=0.7, label="weight")
    elif has_yaw:
        _arrows(ax, p, L, "#1f5fbf", f"particles ({len(p)})", width=0.0022, alpha=0.6)
    else:
        ax.plot(p[:, 0], p[:, 1], ".", color="#1f5fbf", markersize=2, label=f"particles ({len(p)})", zorder=3)
    if scan_xy is not None:
        s = np.asarray(scan_xy, dtype=np.float64).reshape(-1, 2)
        ax.plot(s[:, 0], s[:, 1], ".", color="#d62728", markersize=3, label="laser scan", zorder=4)
    if seed is not None:
        _pose_marker(ax, seed, "#ff7f0e", "VPR seed", L * 2.5, marker="D")
    if estimate is not None:
        _pose_marker(ax, estimate, "#9467bd", estimate_label, L * 2.5)
    if true_pose is not None:
        _pose_marker(ax, true_pose, "#2ca02c", "true pose", L * 2.5)
    _legend(ax)
    return _save(fig, out_png)


def plot_relocalization(
    folder: Path,
    grid: OccupancyGrid,
    matched_xy: ArrayLike | None,
    labels: ArrayLike | None,
    init_particles: ArrayLike,
    particles: ArrayLike,
    scan_xy: ArrayLike | None,
    *,
    name: str | None = None,
    mode: str | None = None,
    init_t_s: float | None = None,
    final_t_s: float | None = None,
    seed: ArrayLike | None = None,
    estimate: ArrayLike | None = None,
    status: str | None = None,
    truth: ArrayLike | None = None,
) -> None:
    """The per-run figures of ``relocalize`` in ``folder``: ``matches.png`` and
    ``clusters.png`` (vpr mode: retrieved database positions, all, then by DBSCAN label),
    ``particles_init.png`` and ``particles_final.png`` (with the deskewed scan at the
    final pose).

    Optional, for the titles and markers: the run's ``name`` and ``mode``; ``init_t_s`` /
    ``final_t_s``, bag times (s from the first message) of the two particle clouds; the
    chosen VPR ``seed`` and the filter's final ``estimate`` (x, y, yaw in ``map``); the run's
    ``status`` (converged | ambiguous | failed); ``truth`` (x, y, yaw), the true pose when known.
    """
    folder = Path(folder)
    who = " ".join(p for p in (name, f"({mode_label(mode)})" if mode else None) if p) or "relocalization"

    def at(t: float | None) -> str:
        return f", t = {t:.1f} s" if t is not None else ""

    if matched_xy is not None and labels is not None:
        xy = np.asarray(matched_xy, dtype=np.float64).reshape(-1, 2)
        plot_matches_on_map(
            grid, xy, None, folder / "matches.png", true_pose=truth, seed=seed,
            title=f"{who}: {len(xy)} retrieved matches of the query spin{at(init_t_s)}",
        )  # fmt: skip
        plot_matches_on_map(
            grid, xy, labels, folder / "clusters.png", true_pose=truth, seed=seed,
            title=f"{who}: DBSCAN clusters of the matches{at(init_t_s)}",
        )  # fmt: skip
    plot_particles(
        grid, init_particles, out_png=folder / "particles_init.png", seed=seed, true_pose=truth,
        title=f"{who}: particles at the start of the filter{at(init_t_s)}",
    )  # fmt: skip
    word = f" ({status})" if status else ""
    plot_particles(
        grid, particles, scan_xy=scan_xy, out_png=folder / "particles_final.png", estimate=estimate,
        true_pose=truth, estimate_label=f"final estimate{word}",
        title=f"{who}: final particles and scan{at(final_t_s)}{word}",
    )  # fmt: skip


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
