"""``benchmarks/readme_assets.py``: it knows every README figure, and its smoke run writes the
figures and a manifest naming the command, date and machine."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "benchmarks" / "readme_assets.py"
sys.path.insert(0, str(REPO / "benchmarks"))

import readme_assets  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


def _run(args: list[str], tmp_path: Path) -> subprocess.CompletedProcess[str]:
    env = dict(
        os.environ, PYTHONPATH=str(REPO), VPRTOOL_BENCH_CACHE=str(tmp_path / "cache"), VPRTOOL_OFFLINE="1"
    )
    env.pop("VPRTOOL_BENCH_SMOKE", None)
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_every_readme_figure_has_an_asset() -> None:
    figures = set()
    for md in (REPO / "README.md", REPO / "benchmarks" / "README.md"):
        figures |= set(re.findall(r"!\[[^\]]*\]\((?:benchmarks/)?figures/([^)]+)\)", md.read_text()))
    known = {f for a in readme_assets.ASSETS.values() for f in a.files}
    assert figures, "the README shows no figure: the pattern is wrong"
    assert figures <= known, f"README figures no asset makes: {sorted(figures - known)}"


def test_list_names_each_asset_and_its_command(tmp_path: Path) -> None:
    p = _run(["--list"], tmp_path)
    assert p.returncode == 0, p.stderr
    for name, a in readme_assets.ASSETS.items():
        assert name in p.stdout
        assert a.command.format(work="out/readme-assets") in p.stdout


def test_unknown_asset_is_one_line_and_exit_1(tmp_path: Path) -> None:
    p = _run(["--only", "lab_run,nope"], tmp_path)
    assert p.returncode == 1
    assert p.stderr.strip().count("\n") == 0 and "nope" in p.stderr and "lab_run" in p.stderr


def test_quick_lab_run_writes_figures_and_manifest(tmp_path: Path) -> None:
    out = tmp_path / "figs"
    p = _run(["--quick", "--only", "lab_run", "--out", str(out)], tmp_path)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    for f in readme_assets.ASSETS["lab_run"].files:
        assert (out / f).read_bytes()[:8] == PNG
    entries = json.loads((out / "MANIFEST.json").read_text())
    e = entries["lab_run"]
    assert e["command"] == "python benchmarks/readme_assets.py --quick --only lab_run"
    assert e["quick"] is True and e["numbers"]["trial"] == "trial_01_static"
    assert re.match(r"\d{4}-\d\d-\d\dT", e["date"]) and "cores" in e["machine"]
    md = (out / "MANIFEST.md").read_text()
    assert "## lab_run" in md and e["command"] in md and e["machine"] in md
    # The committed figures are never touched by a quick run.
    assert not (REPO / "benchmarks" / "figures" / "MANIFEST.json").exists() or "quick" not in json.loads(
        (REPO / "benchmarks" / "figures" / "MANIFEST.json").read_text()
    ).get("lab_run", {}).get("command", "")


def test_pooled_numbers_are_the_all_columns_of_evaluates_comparison(tmp_path: Path) -> None:
    from vprtool.core.metrics import RunMetrics, comparison_table
    from vprtool.report.tables import write_table

    def run(mode: str, env: str, i: int, outcome: str) -> RunMetrics:
        ok = outcome == "success"
        conv = outcome in ("success", "wrong")
        return RunMetrics(
            f"t{i}", mode, env, str(i), 0.1, 1.0, 0.1 if ok else 3.0, 1.0, conv, 2.0 if conv else None, ok,
            status="converged" if conv else outcome,
        )  # fmt: skip

    runs = [run("vpr", "static", i, o) for i, o in enumerate(["success", "success", "wrong", "ambiguous"])]
    runs += [
        run("vpr", "dynamic", i, o) for i, o in enumerate(["success", "ambiguous", "ambiguous", "failed"])
    ]
    runs += [run("global", "static", i, "failed") for i in range(4)]
    write_table(comparison_table(runs, ["vpr", "global"]), tmp_path, "comparison")
    got = readme_assets._pooled(tmp_path / "comparison.csv")
    assert got["vpr_runs"] == "8" and got["global_runs"] == "4"
    assert got["vpr_success_pct"] == "37.5"  # 3 of 8
    assert got["vpr_confident_wrong_pct"] == "12.5"  # 1 of 8
    assert got["vpr_ambiguous_pct"] == "37.5"  # 3 of 8
    assert got["global_success_pct"] == "0.0"


def test_every_script_behind_a_readme_number_has_an_asset() -> None:
    # README.md's tables name `python benchmarks/X.py ...` or `benchmarks/X.py ...` beside a
    # number; benchmarks/README.md's result tables name the script in their first column.
    scripts: set[str] = set()
    for line in (REPO / "README.md").read_text().splitlines():
        if line.startswith("|"):
            scripts |= set(re.findall(r"benchmarks/(\w+\.py)", line))
    for line in (REPO / "benchmarks" / "README.md").read_text().splitlines():
        m = re.match(r"\|\s*(\w+\.py)\b", line)
        if m:
            scripts.add(m.group(1))
    assert {"honesty.py", "accuracy.py", "bench_pf.py", "bench_bag.py"} <= scripts
    covered = {
        s for a in readme_assets.ASSETS.values() for s in re.findall(r"benchmarks/(\w+\.py)", a.command)
    }
    # the Scripts table lists every script; only those with results need an asset
    listed_only = {"carmen_global.py"}  # runs inside accuracy.py's full variant (asset accuracy_full)
    assert scripts - listed_only <= covered, (
        f"scripts with README numbers but no asset: {sorted(scripts - covered)}"
    )
