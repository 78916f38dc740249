"""db info / sparsify / plot on a real (simulated) database."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.pipeline.conftest import other_building_map
from tests.test_cli import run
from vprtool.io.database import load_database


def _plot(
    lab: Path, db: Path, png: Path, capsys: pytest.CaptureFixture[str], *extra: str
) -> tuple[int, str, str]:
    """``vprtool db plot`` of ``db`` on the lab map with its mapping bag, into ``png``."""
    args = ["db", "plot", str(db), "--map", str(lab / "map.yaml"), "--out", str(png)]
    return run([*args, "--bag", str(lab / "bags" / "mapping"), *extra], capsys)


def test_db_info_sparsify_plot(
    lab: Path, lab_db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = load_database(lab_db)
    code, out, err = run(["db", "info", str(lab_db)], capsys)
    assert code == 0, err
    assert str(db.n) in out and "efficientnet-lite0" in out
    code, out, err = run(
        [
            "db",
            "sparsify",
            str(lab_db),
            "--out",
            str(tmp_path / "sp"),
            "--min-dist",
            "1.0",
            "--min-yaw-deg",
            "60",
        ],
        capsys,
    )
    assert code == 0, err
    sp = load_database(tmp_path / "sp")
    assert 0 < sp.n < db.n and f"kept {sp.n} of {db.n}" in out
    # descriptors are a subset, not re-embedded
    idx = [int(np.nonzero(db.t_ns == t)[0][0]) for t in sp.t_ns]
    assert np.array_equal(np.asarray(sp.descriptors), np.asarray(db.descriptors)[idx])
    png = tmp_path / "db.png"
    code, out, err = _plot(lab, lab_db, png, capsys)
    assert code == 0, err
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_db_info_and_plot_say_where_a_spin_finds_views(
    lab: Path, lab_db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """With --map, db info reports the spin coverage the judge's settings give, and a
    stricter --set changes it; db plot --coverage draws it; a map of elsewhere is one line."""
    import re

    from tests.test_cli import assert_one_line_error

    def ready(args: list[str]) -> tuple[int, bool]:
        code, out, err = run(["db", "info", str(lab_db), "--map", str(lab / "map.yaml"), *args], capsys)
        assert code == 0, err
        assert "any view" in out
        m = re.search(r"spin coverage\s*│\s*(\d+) % of the free space", out)
        assert m, out
        return int(m.group(1)), "coverage hint" in out

    base, hint = ready([])
    assert 90 <= base <= 100 and not hint  # the lab's mapping run turns around often
    assert ready(["--set", "outcome.coverage_min=1.0"])[0] < base  # a whole turn asked: fewer places
    near, hint = ready(["--set", "outcome.view_radius=0.5"])
    assert near < 50 and hint  # views from within 0.5 m only: thin, and the hint says where to map again
    png = tmp_path / "cov.png"
    code, out, err = _plot(lab, lab_db, png, capsys, "--coverage")
    assert code == 0, err
    assert f"spin coverage: {base} %" in out
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    other = other_building_map(tmp_path)
    for cmd in (
        ["db", "info", str(lab_db)],
        ["db", "plot", str(lab_db), "--coverage", "--out", str(tmp_path / "x.png")],
    ):
        code, _, err = run([*cmd, "--map", str(other)], capsys)
        assert_one_line_error(code, err, "does not belong to map")
    assert not (tmp_path / "x.png").exists()
