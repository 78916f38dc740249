"""Markdown / CSV / JSON / rich renderings of the metric tables."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from rich.console import Console

from vprtool.core.metrics import RunMetrics, comparison_table, table51
from vprtool.report.tables import (
    format_value,
    pairing_markdown,
    pairing_rich,
    runs_csv,
    runs_markdown,
    table_csv,
    table_json,
    table_markdown,
    table_rich,
    unanswered_lines,
    write_table,
)


def _runs() -> list[RunMetrics]:
    return [
        RunMetrics("p1_static", "vpr", "static", "p1", 0.666, 10.0, 0.340, 3.0, True, 4.0, True),
        RunMetrics("p1_dynamic", "vpr", "dynamic", "p1", 0.734, None, 0.328, 5.0, True, 6.5, True),
    ]


def _render(obj: object) -> str:
    c = Console(width=140, record=True)
    c.print(obj)
    return c.export_text()


def test_format_value() -> None:
    assert format_value(None, 3) == ""
    assert format_value(math.nan, 3) == "–"
    assert format_value(0.6664, 3) == "0.666"
    assert format_value(85.0, 1) == "85.0"


def test_markdown_has_the_thesis_layout() -> None:
    md = table_markdown(table51(_runs(), title="Table 5.1"), caption="Results")
    lines = md.splitlines()
    assert lines[0] == "|  | Error Initial Pose |  | Error Final Pose |  |"
    assert lines[1] == "|:--|--:|--:|--:|--:|"
    assert lines[2] == "|  | **Static Env.** | **Dynamic Env.** | **Static Env.** | **Dynamic Env.** |"
    assert lines[3] == "| Success (%) |  |  | 100.0 | 100.0 |"
    assert lines[4] == "| Mean (m) | 0.666 | 0.734 | 0.340 | 0.328 |"
    assert lines[5].startswith("| Min (m) |") and lines[6].startswith("| Max (m) |")
    assert "| Yaw mean (deg) | 10.0 | – | 3.0 | 5.0 |" in lines
    assert "**Table 5.1:** Results" in md


def test_csv_and_json_round_trip(tmp_path: Path) -> None:
    t = table51(_runs())
    rows = {r["key"]: r for r in csv.DictReader(table_csv(t).splitlines())}
    assert rows["mean_m"]["final_static"] == "0.340000"
    assert rows["success_pct"]["initial_static"] == ""
    assert rows["yaw_mean_deg"]["initial_dynamic"] == ""  # NaN: no data
    assert rows["runs"]["final_dynamic"] == "1"
    j = json.loads(json.dumps(table_json(t)))
    vals = {r["key"]: r["values"] for r in j["rows"]}
    assert vals["mean_m"]["initial_dynamic"] == 0.734
    assert vals["yaw_mean_deg"]["initial_dynamic"] is None
    assert vals["success_pct"]["initial_static"] is None
    paths = write_table(t, tmp_path, "table51")
    assert [p.name for p in paths] == ["table51.md", "table51.csv"]
    assert (tmp_path / "table51.md").read_text().startswith("# Table 5.1")


def test_rich_tables_render() -> None:
    txt = _render(table_rich(table51(_runs(), title="Table 5.1")))
    assert "Error Initial Pose" in txt and "Dynamic Env." in txt
    assert "0.666" in txt and "100.0" in txt
    comp = comparison_table(
        _runs()
        + [RunMetrics("p1_static", "global", "static", "p1", None, None, 2.0, 9.0, False, None, False)],
        ["vpr", "global"],
    )
    txt = _render(table_rich(comp))
    assert "Global MCL" in txt and "VPR + PF" in txt and "5.25" in txt


def test_run_and_pairing_tables() -> None:
    runs = _runs()
    lines = runs_csv(runs).splitlines()
    assert lines[0].startswith("mode,name,env,position,initial_error_m")
    assert lines[2].startswith("vpr,p1_dynamic,dynamic,p1,0.734000,,0.328000,5.000000,true,6.500000,true")
    md = runs_markdown(runs)
    assert "| vpr | p1_static | static | p1 | 0.666 | 10.0 | 0.340 | 3.0 | yes | 4.00 | yes |" in md
    missing = [("ground truth", "vpr", "stray"), ("result", "global", "t3")]
    assert "| ground truth | vpr | stray |" in pairing_markdown(missing)
    assert "every ground truth" in pairing_markdown([])
    assert "stray" in _render(pairing_rich(missing))


def test_unanswered_lines_say_why_each_run_names_no_answer() -> None:
    from vprtool.io.runs import RunResult

    runs = [
        RunResult("a", "vpr", status="converged", reason="best scan fit 0.990; next distinct place 0.700"),
        RunResult(
            "b",
            "global",
            status="failed",
            reason="best scan fit 0.867 is below outcome.lidar_min_fit 0.90 and",
        ),
        RunResult("c", "vpr", status="ambiguous", reason="2 places fit alike"),
        RunResult("d", "vpr", status="failed", reason=""),
    ]
    assert unanswered_lines(runs) == [
        "b: failed: best scan fit 0.867 is below outcome.lidar_min_fit 0.90 and",
        "c: ambiguous: 2 places fit alike",
    ]
