"""db info / sparsify / plot on a real (simulated) database."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.test_cli import run
from vprtool.io.database import load_database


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
    code, out, err = run(
        [
            "db",
            "plot",
            str(lab_db),
            "--map",
            str(lab / "map.yaml"),
            "--out",
            str(png),
            "--bag",
            str(lab / "bags" / "mapping"),
        ],
        capsys,
    )
    assert code == 0, err
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
