"""What a new user reads: --help with readable metavars and the config's defaults, and
progress that shows up in a log (one line per stage) when stderr is not a terminal."""

from __future__ import annotations

import io
import re

import pytest
from rich.console import Console

from vprtool.cli import RichProgress, main
from vprtool.config import load_config


def _help(args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main([*args, "--help"]) == 0
    return " ".join(capsys.readouterr().out.split())


def test_help_shows_config_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    cfg = load_config("default")
    sim = _help(["sim"], capsys)
    assert f"[default: {cfg.sim.trials}, config sim.trials]" in sim
    assert f"[default: {cfg.sim.world}, config sim.world]" in sim
    assert "--scenario NAME" in sim and "kidnap" in sim
    bdb = _help(["build-db"], capsys)
    assert f"[default: {cfg.model.backbone}, config model.backbone]" in bdb
    assert f"[default: {cfg.database.min_dist}, config database.min_dist]" in bdb
    det = _help(["detect"], capsys)
    assert f"[default: {cfg.detect.detector}, config detect.detector]" in det


@pytest.mark.parametrize(
    "cmd",
    [["sim"], ["build-db"], ["relocalize"], ["evaluate"], ["detect"], ["demo"], ["check"], ["bag", "info"],
     ["map", "info"], ["db", "info"], ["db", "sparsify"], ["db", "plot"], ["import", "carmen"]],
)  # fmt: skip
def test_help_metavars_read_like_words(cmd: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(cmd, capsys)
    assert not re.search(r"<(list\[|path|str|int|float)", text), text
    assert "Usage:" in text


def test_relocalize_help_names_its_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(["relocalize"], capsys)
    assert "{BAG}..." in text and "--map MAP" in text and "--out DIR" in text and "--set KEY=VALUE" in text


def test_progress_off_a_terminal_is_one_line_per_stage() -> None:
    buf = io.StringIO()
    console = Console(file=buf, force_terminal=False, width=200)
    with RichProgress(console, min_s=0.0) as progress:
        for i in range(1, 6):
            progress("mapping", i, 5)
        progress("embed", 3, 10)  # never finished: reported when the command ends
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2, lines
    assert re.fullmatch(r"mapping: done, 5/5 in \d+\.\d s", lines[0])
    assert re.fullmatch(r"embed: done, 3/10 in \d+\.\d s", lines[1])


def test_progress_stays_quiet_for_short_stages_and_errors() -> None:
    buf = io.StringIO()
    console = Console(file=buf, force_terminal=False, width=200)
    with RichProgress(console) as progress:  # default: stages under 1 s print nothing
        progress("map", 1, 1)
    with pytest.raises(RuntimeError), RichProgress(console, min_s=0.0) as progress:
        progress("trials", 1, 4)
        raise RuntimeError("boom")  # the error line says what happened; no "trials" line
    assert buf.getvalue() == ""
