"""The demo end to end on a reduced setting: its Table 5.1 has the thesis' shape."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.pipeline.conftest import small_cfg
from vprtool.cli import main
from vprtool.pipeline.demo import run_demo


def test_demo_runs_the_whole_chain(lab: Path, tmp_path: Path) -> None:
    res = run_demo(tmp_path / "demo", small_cfg(), samples=lab)
    table = (res.report_dir / "table51.md").read_text()
    for label in (
        "Error Initial Pose",
        "Error Final Pose",
        "Static",
        "Dynamic",
        "Success (%)",
        "Mean (m)",
        "Min (m)",
        "Max (m)",
    ):
        assert label in table, label
    assert (res.report_dir / "comparison.md").exists() and (res.report_dir / "comparison.png").exists()
    assert (res.report_dir / "report.md").exists()
    for mode in ("vpr", "global"):
        runs = sorted(p.name for p in res.run_dirs[mode].iterdir() if p.is_dir())
        assert runs == ["trial_01_dynamic", "trial_01_static", "trial_02_dynamic", "trial_02_static"]
    assert (res.db_dir / "descriptors.npy").exists()
    # the last words: how it went, where report.md is and what it shows
    done, where, figures = res.closing_lines()
    n_ok = sum(m.success for m in res.evaluation.metrics if m.mode == "vpr")
    assert done.startswith("demo done in ") and f"VPR + PF {n_ok} of 4 runs succeeded" in done
    assert str(res.report_dir / "report.md") in where and "Table 5.1" in where
    assert str(res.run_dirs["vpr"]) in figures
    assert res.spin_coverage is not None and 0.0 < res.spin_coverage <= 1.0
    assert (
        f"spin coverage {100 * res.spin_coverage:.0f} % of the free space" in figures
        and "--coverage" in figures
    )
    report = (res.report_dir / "report.md").read_text()
    assert "![comparison](comparison.png)" in report and report.count("How to read") >= 2


def test_demo_cli_reports_bad_samples(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "samples"
    bad.mkdir()
    (bad / "manifest.json").write_text("{not json")
    code = main(["demo", "--samples", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 1 and err.startswith("error: ") and "manifest" in err
