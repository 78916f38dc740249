"""Relocalization metrics: per-run pose errors and the aggregate tables of thesis chapter 5.

Everything here is pure: poses in, numbers and small table dataclasses out. Poses are
``(x, y, yaw)`` in the ``map`` frame (metres, radians); errors are reported in metres and
degrees, times in seconds.

Table 5.1 (thesis) has rows *Success (%)*, *Mean (m)*, *Min (m)*, *Max (m)* and columns
*Error Initial Pose* / *Error Final Pose* × *Static Env.* / *Dynamic Env.*, with the success
rate only under the final pose. :func:`table51` builds exactly those rows first, then adds
yaw-error rows, time-to-converge rows and the number of runs per column.

Population of each cell (the thesis does not say; this is the natural reading of its
numbers, e.g. a final-pose max of 0.744 m above any sensible success threshold):

- position/yaw rows: every run of that environment whose error could be computed (a run
  without an initial pose, as in global mode, is left out of the initial column);
- *Success (%)*: successful runs / all runs of that environment (a run without a final pose
  counts as a failure);
- time-to-converge rows: converged runs only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.geometry import angle_diff

FloatArray = NDArray[np.float64]

ENVS: tuple[str, ...] = ("static", "dynamic")
ENV_LABELS: dict[str, str] = {"static": "Static Env.", "dynamic": "Dynamic Env.", "all": "All"}
PHASE_LABELS: dict[str, str] = {"initial": "Error Initial Pose", "final": "Error Final Pose"}
MODE_LABELS: dict[str, str] = {"vpr": "VPR + PF", "global": "Global MCL", "scan": "Scan match"}


def env_label(env: str) -> str:
    """Column label of an environment (``static`` → ``Static Env.``)."""
    return ENV_LABELS.get(env, f"{env.capitalize()} Env.")


def mode_label(mode: str) -> str:
    """Human label of a relocalization mode (``vpr``, ``global``)."""
    return MODE_LABELS.get(mode, mode)


# --------------------------------------------------------------------------- per-run errors


def pose_errors(est: ArrayLike, gt: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Position error (metres, Euclidean in x, y) and absolute yaw error (radians, wrapped
    to [0, pi]) between estimated and true poses ``(…, 3)`` in the same frame."""
    e = np.asarray(est, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    dist = np.hypot(e[..., 0] - g[..., 0], e[..., 1] - g[..., 1])
    dyaw = np.abs(angle_diff(e[..., 2], g[..., 2]))
    return np.asarray(dist, dtype=np.float64), np.asarray(dyaw, dtype=np.float64)


def is_success(
    converged: bool,
    final_error_m: float | None,
    final_yaw_error_deg: float | None,
    success_dist: float,
    success_yaw_deg: float,
) -> bool:
    """Success: converged, and the final pose within ``success_dist`` metres and
    ``success_yaw_deg`` degrees of the truth. A run without a final error fails; a final pose
    without a yaw (unknown heading) is judged on position only."""
    if not converged or final_error_m is None or not math.isfinite(final_error_m):
        return False
    if final_error_m > success_dist:
        return False
    return final_yaw_error_deg is None or final_yaw_error_deg <= success_yaw_deg


@dataclass(frozen=True)
class RunMetrics:
    """Errors of one relocalization run against ground truth.

    Errors in metres and degrees (None where the run has no such pose or the pose has no
    yaw); ``time_to_converge_s`` in seconds (None when not converged), split into
    ``spin_time_s`` (trigger → end of the query spin, when the filter is seeded; 0 for modes
    that start the filter at the trigger) and ``filter_time_s`` (seeding → convergence).
    """

    name: str
    mode: str
    env: str
    position: str
    initial_error_m: float | None
    initial_yaw_error_deg: float | None
    final_error_m: float | None
    final_yaw_error_deg: float | None
    converged: bool
    time_to_converge_s: float | None
    success: bool
    spin_time_s: float | None = None
    filter_time_s: float | None = None
    status: str = ""  # converged | ambiguous | failed ("" = converged or failed, by ``converged``)

    @property
    def confident_wrong(self) -> bool:
        """The worst outcome: a pose given as the answer, outside the success bounds."""
        return self.converged and not self.success

    @property
    def ambiguous(self) -> bool:
        """No answer because several places fit alike (named no pose)."""
        return self.status == "ambiguous"


def _one_error(est: ArrayLike | None, gt: ArrayLike | None) -> tuple[float | None, float | None]:
    if est is None or gt is None:
        return None, None
    e = np.asarray(est, dtype=np.float64).reshape(3)
    g = np.asarray(gt, dtype=np.float64).reshape(3)
    if not (np.isfinite(e[:2]).all() and np.isfinite(g).all()):
        return None, None
    d, y = pose_errors(e, g)
    yaw_deg = float(np.degrees(y)) if np.isfinite(e[2]) else None
    return float(d), yaw_deg


def run_metrics(
    name: str,
    mode: str,
    env: str,
    position: str,
    initial_est: ArrayLike | None,
    initial_gt: ArrayLike | None,
    final_est: ArrayLike | None,
    final_gt: ArrayLike | None,
    converged: bool,
    time_to_converge_s: float | None,
    success_dist: float,
    success_yaw_deg: float,
    spin_time_s: float | None = None,
    status: str = "",
) -> RunMetrics:
    """Per-run metrics from estimated and true poses (``map`` frame, m/rad) at the times the
    estimates refer to. An estimate with NaN yaw means "heading unknown" (no yaw error).
    ``spin_time_s``: seconds of ``time_to_converge_s`` spent before the filter was seeded
    (the query spin); the rest is the filter's. ``status``: the run's own verdict
    (converged | ambiguous | failed)."""
    ie, iy = _one_error(initial_est, initial_gt)
    fe, fy = _one_error(final_est, final_gt)
    ttc = time_to_converge_s if converged and time_to_converge_s is not None else None
    if ttc is not None and not math.isfinite(ttc):
        ttc = None
    spin_t: float | None = None
    filter_t: float | None = None
    if ttc is not None:
        spin_t = 0.0 if spin_time_s is None or not math.isfinite(spin_time_s) else spin_time_s
        spin_t = min(max(spin_t, 0.0), ttc)
        filter_t = ttc - spin_t
    return RunMetrics(
        name=name,
        mode=mode,
        env=env,
        position=position,
        initial_error_m=ie,
        initial_yaw_error_deg=iy,
        final_error_m=fe,
        final_yaw_error_deg=fy,
        converged=bool(converged),
        time_to_converge_s=ttc,
        success=is_success(bool(converged), fe, fy, success_dist, success_yaw_deg),
        spin_time_s=spin_t,
        filter_time_s=filter_t,
        status=status or ("converged" if converged else "failed"),
    )


def precision(runs: Sequence[RunMetrics]) -> float | None:
    """Correct among answered (converged) runs, in percent; None without an answer."""
    answered = [r for r in runs if r.converged]
    return percent([r.success for r in answered]) if answered else None


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class Stats:
    """Summary of a sample; every field but ``n`` is None for an empty sample."""

    n: int
    mean: float | None
    median: float | None
    min: float | None
    max: float | None
    std: float | None


def summarize(values: Sequence[float | None]) -> Stats:
    """Mean, median, min, max and population std of the finite, non-None values."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return Stats(0, None, None, None, None, None)
    return Stats(
        n=int(v.size),
        mean=float(v.mean()),
        median=float(np.median(v)),
        min=float(v.min()),
        max=float(v.max()),
        std=float(v.std()),
    )


def percent(flags: Sequence[bool]) -> float | None:
    """Percentage of True values (0–100); None for an empty sequence."""
    if len(flags) == 0:
        return None
    return 100.0 * sum(1 for f in flags if f) / len(flags)


# --------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class Column:
    """A table column: machine ``key``, the header ``group`` above it and its own ``label``."""

    key: str
    group: str
    label: str


@dataclass(frozen=True)
class Row:
    """A table row: machine ``key``, printed ``label`` (with unit), the number of
    ``decimals`` to print and one value per column: None = not applicable (blank cell, e.g.
    the success rate of the initial pose), NaN = applicable but no runs to compute it from."""

    key: str
    label: str
    decimals: int
    values: tuple[float | None, ...]


@dataclass(frozen=True)
class GroupedTable:
    """A table with two header levels (column groups over column labels), like Table 5.1."""

    title: str
    columns: tuple[Column, ...]
    rows: tuple[Row, ...]
    notes: tuple[str, ...] = ()
    # How many leading rows are the thesis' own (renderers set them apart from the extras).
    primary_rows: int = 0

    def get(self, row_key: str, col_key: str) -> float | None:
        """The value at a row and column key (KeyError if either is unknown)."""
        ci = [c.key for c in self.columns].index(col_key)
        for r in self.rows:
            if r.key == row_key:
                return r.values[ci]
        raise KeyError(row_key)

    def row(self, row_key: str) -> Row:
        for r in self.rows:
            if r.key == row_key:
                return r
        raise KeyError(row_key)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form: columns, and rows as ``{row_key: {col_key: value}}``."""
        return {
            "title": self.title,
            "columns": [{"key": c.key, "group": c.group, "label": c.label} for c in self.columns],
            "rows": [
                {
                    "key": r.key,
                    "label": r.label,
                    "decimals": r.decimals,
                    "values": {c.key: v for c, v in zip(self.columns, r.values, strict=True)},
                }
                for r in self.rows
            ],
            "notes": list(self.notes),
        }


CellFn = Callable[[str, list[RunMetrics]], float | None]


def _stat(st: Stats, attr: str) -> float:
    # NaN marks "applicable but no data" (None is kept for "not applicable", e.g. the
    # success rate of the initial pose), so writers can print them differently.
    v = getattr(st, attr)
    return math.nan if v is None else float(v)


def _nan(v: float | None) -> float:
    return math.nan if v is None else v


def table_envs(runs: Sequence[RunMetrics]) -> tuple[str, ...]:
    """Static and dynamic always (the thesis' columns), then any other environments seen."""
    extra = sorted({r.env for r in runs} - set(ENVS))
    return ENVS + tuple(extra)


def table51(
    runs: Sequence[RunMetrics], title: str = "Table 5.1", envs: Sequence[str] | None = None
) -> GroupedTable:
    """Table 5.1 of the thesis from per-run metrics (all of one mode), plus extra rows.

    Rows, in order: ``success_pct`` Success (%), ``mean_m`` Mean (m), ``min_m`` Min (m),
    ``max_m`` Max (m) — the thesis' rows — then ``yaw_mean_deg``, ``yaw_median_deg``,
    ``ttc_mean_s``, ``ttc_max_s`` and ``runs``. Columns ``initial_<env>`` then
    ``final_<env>`` for each environment. Success and time to converge only under the final
    pose (empty cells under the initial pose), as in the thesis.
    """
    env_list = tuple(envs) if envs is not None else table_envs(runs)
    columns: list[Column] = []
    for phase in ("initial", "final"):
        for env in env_list:
            columns.append(Column(f"{phase}_{env}", PHASE_LABELS[phase], env_label(env)))

    def cells(fn: CellFn) -> tuple[float | None, ...]:
        out: list[float | None] = []
        for phase in ("initial", "final"):
            for env in env_list:
                out.append(fn(phase, [r for r in runs if r.env == env]))
        return tuple(out)

    def dist(r: RunMetrics, phase: str) -> float | None:
        return r.initial_error_m if phase == "initial" else r.final_error_m

    def yaw(r: RunMetrics, phase: str) -> float | None:
        return r.initial_yaw_error_deg if phase == "initial" else r.final_yaw_error_deg

    def success(phase: str, sel: list[RunMetrics]) -> float | None:
        if phase != "final":
            return None
        pct = percent([r.success for r in sel])
        return math.nan if pct is None else pct

    def dstat(attr: str) -> CellFn:
        return lambda phase, sel: _stat(summarize([dist(r, phase) for r in sel]), attr)

    def ystat(attr: str) -> CellFn:
        return lambda phase, sel: _stat(summarize([yaw(r, phase) for r in sel]), attr)

    def tstat(attr: str, field: str = "time_to_converge_s") -> CellFn:
        return lambda phase, sel: (
            _stat(summarize([getattr(r, field) for r in sel]), attr) if phase == "final" else None
        )

    def count(phase: str, sel: list[RunMetrics]) -> float | None:
        return float(sum(1 for r in sel if dist(r, phase) is not None))

    def share(flag: Callable[[RunMetrics], bool]) -> CellFn:
        def fn(phase: str, sel: list[RunMetrics]) -> float | None:
            if phase != "final":
                return None
            return _nan(percent([flag(r) for r in sel]))

        return fn

    def prec(phase: str, sel: list[RunMetrics]) -> float | None:
        return _nan(precision(sel)) if phase == "final" else None

    rows = (
        Row("success_pct", "Success (%)", 1, cells(success)),
        Row("mean_m", "Mean (m)", 3, cells(dstat("mean"))),
        Row("min_m", "Min (m)", 3, cells(dstat("min"))),
        Row("max_m", "Max (m)", 3, cells(dstat("max"))),
        Row("confident_wrong_pct", "Confident wrong (%)", 1, cells(share(lambda r: r.confident_wrong))),
        Row("ambiguous_pct", "Ambiguous (%)", 1, cells(share(lambda r: r.ambiguous))),
        Row("precision_pct", "Precision (%)", 1, cells(prec)),
        Row("recall_pct", "Recall (%)", 1, cells(share(lambda r: r.success))),
        Row("yaw_mean_deg", "Yaw mean (deg)", 1, cells(ystat("mean"))),
        Row("yaw_median_deg", "Yaw median (deg)", 1, cells(ystat("median"))),
        Row("ttc_mean_s", "Time to converge, mean (s)", 2, cells(tstat("mean"))),
        Row("ttc_max_s", "Time to converge, max (s)", 2, cells(tstat("max"))),
        Row("spin_mean_s", "Trigger → spin end, mean (s)", 2, cells(tstat("mean", "spin_time_s"))),
        Row(
            "filter_mean_s",
            "Spin end → converged, mean (s)",
            2,
            cells(tstat("mean", "filter_time_s")),
        ),
        Row("runs", "Runs (n)", 0, cells(count)),
    )
    notes = (
        "Distance error = Euclidean distance between the estimated and the ground-truth "
        "position at the time the estimate refers to; yaw error = absolute wrapped heading difference.",
        "Success = converged and final error within the success thresholds; time to converge over converged runs, "
        "from the trigger: the query spin (VPR needs its 360° of images before it seeds the filter, scan mode "
        "answers at the end of its window; global mode starts its filter at the trigger), then the filter's time from the spin end to convergence.",
        "Confident wrong = converged (a pose given as the answer) but outside the success thresholds; "
        "ambiguous = no answer, several places fit alike; precision = correct among answered; "
        "recall = correct among all (= success).",
    )
    return GroupedTable(title=title, columns=tuple(columns), rows=rows, notes=notes, primary_rows=4)


def comparison_table(
    runs: Sequence[RunMetrics], modes: Sequence[str], title: str = "Comparison (Fig. 5.13)"
) -> GroupedTable:
    """Mode-against-mode comparison (thesis Fig. 5.13: VPR-seeded filter vs global MCL).

    Columns ``<mode>_<env>`` for each environment present and ``<mode>_all``; rows
    ``success_pct``, ``converged_pct``, ``ttc_mean_s`` (converged runs) and its parts
    ``spin_mean_s`` (trigger → spin end) and ``filter_mean_s`` (spin end → converged), ``final_mean_m``,
    ``final_median_m`` and ``runs``.
    """
    present = [e for e in table_envs(runs) if any(r.env == e for r in runs)]
    groups = present + ["all"] if len(present) > 1 else present or ["all"]
    columns: list[Column] = []
    sels: list[list[RunMetrics]] = []
    for mode in modes:
        for g in groups:
            columns.append(Column(f"{mode}_{g}", mode_label(mode), env_label(g)))
            sels.append([r for r in runs if r.mode == mode and (g == "all" or r.env == g)])

    def row(key: str, label: str, dec: int, fn: Callable[[list[RunMetrics]], float | None]) -> Row:
        return Row(key, label, dec, tuple(fn(s) for s in sels))

    def stat(key: str, label: str, dec: int, attr: str, which: str) -> Row:
        """A row of one summary statistic (``mean``, ``median``) of a run attribute per column."""
        return row(key, label, dec, lambda s: _stat(summarize([getattr(r, attr) for r in s]), which))

    rows = (
        row("success_pct", "Success (%)", 1, lambda s: _nan(percent([r.success for r in s]))),
        row("converged_pct", "Converged (%)", 1, lambda s: _nan(percent([r.converged for r in s]))),
        row(
            "confident_wrong_pct",
            "Confident wrong (%)",
            1,
            lambda s: _nan(percent([r.confident_wrong for r in s])),
        ),
        row("ambiguous_pct", "Ambiguous (%)", 1, lambda s: _nan(percent([r.ambiguous for r in s]))),
        row("precision_pct", "Precision (%)", 1, lambda s: _nan(precision(s))),
        stat("ttc_mean_s", "Time to converge, mean (s)", 2, "time_to_converge_s", "mean"),
        stat("spin_mean_s", "Trigger → spin end, mean (s)", 2, "spin_time_s", "mean"),
        stat("filter_mean_s", "Spin end → converged, mean (s)", 2, "filter_time_s", "mean"),
        stat("final_mean_m", "Final error, mean (m)", 3, "final_error_m", "mean"),
        stat("final_median_m", "Final error, median (m)", 3, "final_error_m", "median"),
        row("runs", "Runs (n)", 0, lambda s: float(len(s))),
    )
    return GroupedTable(title=title, columns=tuple(columns), rows=rows)
