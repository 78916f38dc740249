"""Render metric tables (``vprtool.core.metrics.GroupedTable``) as Markdown, CSV, JSON and rich.

Cell conventions: None = not applicable, printed blank (the thesis leaves the initial-pose
success rate empty); NaN = applicable but no data, printed ``–`` (``null`` in JSON).
The rich renderers return a renderable; they never print.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.table import Table

from vprtool.core.metrics import GroupedTable, RunMetrics
from vprtool.io.files import atomic_write_text

NO_DATA = "–"


def format_value(v: float | None, decimals: int) -> str:
    """Fixed-point text of a cell: blank for None, ``–`` for NaN."""
    if v is None:
        return ""
    if not math.isfinite(v):
        return NO_DATA
    return f"{v:.{decimals}f}"


def _json_value(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


# --------------------------------------------------------------------------- grouped tables


def table_markdown(table: GroupedTable, caption: str | None = None) -> str:
    """Markdown in the thesis' layout: a header row of column groups, then a first body row of
    column labels (Markdown has one header level only), then one row per metric."""
    groups: list[str] = []
    prev = None
    for c in table.columns:
        groups.append(c.group if c.group != prev else "")
        prev = c.group
    lines = [
        "| " + " | ".join([""] + groups) + " |",
        "|:--" + "|--:" * len(table.columns) + "|",
        "| " + " | ".join([""] + [f"**{c.label}**" for c in table.columns]) + " |",
    ]
    for r in table.rows:
        cells = [format_value(v, r.decimals) for v in r.values]
        lines.append("| " + " | ".join([r.label] + cells) + " |")
    text = "\n".join(lines) + "\n"
    if caption:
        text += f"\n**{table.title}:** {caption}\n"
    if table.notes:
        text += "\n" + "\n".join(f"- {n}" for n in table.notes) + "\n"
    return text


def table_csv(table: GroupedTable) -> str:
    """CSV with header ``key,label,<column keys>``; cells at 6 decimals (counts as integers),
    empty for None/NaN."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["key", "label"] + [c.key for c in table.columns])
    for r in table.rows:
        prec = 6 if r.decimals > 0 else 0  # counts stay integers
        w.writerow([r.key, r.label] + ["" if _json_value(v) is None else f"{v:.{prec}f}" for v in r.values])
    return buf.getvalue()


def table_json(table: GroupedTable) -> dict[str, Any]:
    """JSON-ready dict (full precision; None and NaN become null)."""
    d = table.to_dict()
    for row in d["rows"]:  # type: ignore[attr-defined]
        row["values"] = {k: _json_value(v) for k, v in row["values"].items()}
    return d


def table_rich(table: GroupedTable) -> Table:
    """A rich Table with two-line headers (group / label); not printed."""
    t = Table(title=table.title, title_style="bold", show_lines=False)
    t.add_column("", style="bold")
    prev = None
    for c in table.columns:
        group = c.group if c.group != prev else ""
        prev = c.group
        t.add_column(f"{group}\n{c.label}", justify="right")
    for i, r in enumerate(table.rows):
        # A rule after the thesis' four rows sets them apart from the extra rows.
        t.add_row(
            r.label,
            *[format_value(v, r.decimals) for v in r.values],
            end_section=(i + 1 == table.primary_rows and i + 1 < len(table.rows)),
        )
    return t


def write_table(table: GroupedTable, out_dir: Path, stem: str, caption: str | None = None) -> list[Path]:
    """Write ``<stem>.md`` and ``<stem>.csv`` atomically into ``out_dir``; returns the paths."""
    md = Path(out_dir) / f"{stem}.md"
    cs = Path(out_dir) / f"{stem}.csv"
    atomic_write_text(md, f"# {table.title}\n\n" + table_markdown(table, caption))
    atomic_write_text(cs, table_csv(table))
    return [md, cs]


# --------------------------------------------------------------------------- per-run tables

RUN_FIELDS: tuple[str, ...] = (
    "mode",
    "name",
    "env",
    "position",
    "initial_error_m",
    "initial_yaw_error_deg",
    "final_error_m",
    "final_yaw_error_deg",
    "converged",
    "time_to_converge_s",
    "success",
    "spin_time_s",
    "filter_time_s",
)


def _run_cell(r: RunMetrics, key: str, decimals: int = 3) -> str:
    v = getattr(r, key)
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return format_value(v, 1 if key.endswith("_deg") else (2 if key.endswith("_s") else decimals))
    if v is None:
        return NO_DATA
    return str(v)


def runs_csv(runs: Sequence[RunMetrics]) -> str:
    """One line per run with :data:`RUN_FIELDS` (errors in m and deg at 6 decimals)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RUN_FIELDS)
    for r in runs:
        row: list[str] = []
        for k in RUN_FIELDS:
            v = getattr(r, k)
            if isinstance(v, bool):
                row.append("true" if v else "false")
            elif isinstance(v, float):
                row.append(f"{v:.6f}")
            else:
                row.append("" if v is None else str(v))
        w.writerow(row)
    return buf.getvalue()


_RUN_HEADERS = (
    "mode",
    "run",
    "env",
    "position",
    "initial (m)",
    "initial yaw (deg)",
    "final (m)",
    "final yaw (deg)",
    "converged",
    "converge (s)",
    "success",
)


def runs_markdown(runs: Sequence[RunMetrics]) -> str:
    """Markdown table of every run's errors."""
    lines = ["| " + " | ".join(_RUN_HEADERS) + " |", "|" + "|".join([":--"] * 4 + ["--:"] * 7) + "|"]
    for r in runs:
        lines.append("| " + " | ".join(_run_cell(r, k) for k in RUN_FIELDS) + " |")
    return "\n".join(lines) + "\n"


def pairing_rich(missing: Sequence[tuple[str, str, str]], title: str = "Not evaluated") -> Table:
    """Rich table of runs and ground truth left unpaired: rows ``(what, mode, name)``."""
    t = Table(title=title, title_style="bold yellow")
    t.add_column("missing")
    t.add_column("mode")
    t.add_column("name")
    for what, mode, name in missing:
        t.add_row(what, mode, name)
    return t


def pairing_markdown(missing: Sequence[tuple[str, str, str]]) -> str:
    """Markdown list of unpaired results / ground truth, or a line saying all were paired."""
    if not missing:
        return "Every result was paired with ground truth and every ground truth with a result.\n"
    lines = ["| missing | mode | name |", "|:--|:--|:--|"]
    lines += [f"| {w} | {m} | {n} |" for w, m, n in missing]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- relocalize summary
def relocalization_rows(results: Sequence[Any]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of relocalize's per-bag summary (:class:`vprtool.io.runs.RunResult`): the
    status, poses as ``x y yaw° @ t`` in ``map`` (``t``: the bag time in s the pose refers to —
    the VPR seed refers to the spin's end, the final pose to the filter's last update), the
    final scan fit and the times. An ambiguous or failed run names no answer."""
    header = [
        "run",
        "status",
        "VPR seed (x y yaw° @ t)",
        "answer (x y yaw° @ t)",
        "fit",
        "t conv. (s)",
        "wall (s)",
    ]
    rows = []
    for r in results:
        ip = r.initial_pose
        ini = f"{ip.x:.2f} {ip.y:.2f} {math.degrees(ip.yaw):.0f} @ {ip.t_s:.1f}" if ip else "—"
        fp = r.final_pose
        status = r.status
        if status == "converged" and fp is not None:
            fin = f"{fp.x:.2f} {fp.y:.2f} {math.degrees(fp.yaw):.0f} @ {fp.t_s:.1f}"
        else:
            n = len(r.candidates)
            fin = f"no answer ({n} candidate{'s' if n != 1 else ''})"
        fit = r.final_fit
        ttc = f"{r.time_to_converge_s:.1f}" if r.time_to_converge_s is not None else "—"
        rows.append(
            [
                r.name,
                status,
                ini,
                fin,
                f"{fit:.3f}" if fit is not None else "—",
                ttc,
                f"{r.timings.get('total_s', 0):.1f}",
            ]
        )
    return header, rows


def unanswered_lines(results: Sequence[Any]) -> list[str]:
    """One line per run that names no answer (ambiguous or failed): its name, status and why,
    as ``result.json`` says it — what the summary table has no room for."""
    return [f"{r.name}: {r.status}: {r.reason}" for r in results if r.status != "converged" and r.reason]
