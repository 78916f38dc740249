"""Smoke test of ``benchmarks/``: every script runs at a tiny size and prints RESULT lines.

Benchmarks are not tests (no timing is asserted here); this only keeps them from rotting.
Each script runs as ``python benchmarks/<name>.py --quick`` with ``VPRTOOL_BENCH_SMOKE=1``
(the scripts' "smaller than --quick" switch, see ``benchmarks/_common.py``) and its cache in
a temporary folder. It must exit 0 and print at least one well-formed RESULT line, the first of
which is its headline. Plus unit tests of the shared RESULT-line helpers and of the two
pieces of benchmark logic that compute numbers (recall@K, database padding).
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
BENCH = REPO / "benchmarks"
DATASETS = REPO.parent / "shared" / "datasets"
sys.path.insert(0, str(BENCH))

import _common  # noqa: E402

SCRIPTS = sorted(p.name for p in BENCH.glob("*.py") if not p.name.startswith("_"))
# Per-script wall-clock cap of the smoke run (seconds): generous for a loaded 2-core machine;
# the smoke sizes aim at a few seconds each.
TIMEOUT_S = 240


def _needs_datasets(script: Path) -> bool:
    text = script.read_text()
    return "DATASETS" in text or "shared/datasets" in text or '"shared"' in text


@pytest.fixture(scope="module")
def bench_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # One cache for all scripts: accuracy.py and bench_reloc.py share their tiny simulation.
    return tmp_path_factory.mktemp("bench-cache")


@pytest.mark.parametrize("name", SCRIPTS)
def test_benchmark_smoke(name: str, tmp_path: Path, bench_cache: Path) -> None:
    script = BENCH / name
    if _needs_datasets(script) and not DATASETS.exists() and name != "accuracy.py":
        pytest.skip(f"{name} reads the real data sets, not found at {DATASETS}")
    env = dict(os.environ)
    env.update(
        {
            _common.SMOKE_ENV: "1",
            _common.CACHE_ENV: str(bench_cache),
            "VPRTOOL_OFFLINE": "1",
            "PYTHONPATH": str(REPO),
            "MPLBACKEND": "Agg",
        }
    )
    args = [sys.executable, str(script), "--quick"]
    if name == "accuracy.py":
        args += ["--out", str(tmp_path / "out")]
    try:
        p = subprocess.run(args, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{name} --quick (smoke) ran past {TIMEOUT_S} s: it must honour {_common.SMOKE_ENV}=1")
    tail = (p.stdout[-3000:] + "\n--- stderr ---\n" + p.stderr[-3000:]).strip()
    assert p.returncode == 0, f"{name} exited {p.returncode}:\n{tail}"
    results = _common.results_in(p.stdout)
    assert results, f"{name} printed no well-formed RESULT line:\n{tail}"
    bad = [
        ln
        for ln in p.stdout.splitlines()
        if ln.startswith("RESULT ") and _common.parse_result_line(ln) is None
    ]
    assert not bad, f"{name} printed malformed RESULT lines: {bad}"
    if name == "accuracy.py":
        assert results[0].name == "lab_default_vpr_success"
        assert 0.0 <= results[0].value("value") <= 100.0
        assert (tmp_path / "out" / "results.json").is_file()
    if name == "honesty.py":
        # Each run's kidnap place is split by the database's spin coverage there.
        assert re.search(r"spin coverage procedural seed \d+: \d+ % of the free space", p.stdout), tail
        assert re.search(r"\| procedural \| vpr \| spin_(covered|thin) \| [1-9]", p.stdout), tail
    if name == "wrong_map.py":
        # Every run on a wrong map is counted, and a converged one is confident wrong.
        assert results[0].name == "wrong_map_confident_wrong"
        assert re.search(r"\| procedural100 → procedural101 \| global \| [1-9]", p.stdout), tail
    if name == "bench_reloc.py":
        first = results[0]
        assert first.name == "reloc_one"  # default configuration vs model.runtime=torch
        assert first.fields["baseline"][1] == "s" and first.value("baseline") > 0.0
        assert math.isclose(first.value("ratio"), first.value("baseline") / first.value("ours"), rel_tol=0.01)


# --------------------------------------------------------------------------- helpers


def test_result_line_round_trip() -> None:
    line = _common.result_line("pf_2000x60", 0.002, 0.0235, "s")
    assert line == "RESULT pf_2000x60 ours=0.002s baseline=0.0235s ratio=11.8"
    r = _common.parse_result_line(line)
    assert r is not None and r.name == "pf_2000x60"
    assert r.fields["ours"] == (0.002, "s") and r.fields["baseline"] == (0.0235, "s")
    assert r.value("ratio") == pytest.approx(11.8)
    rate = _common.result_line("beams", 3.0e8, 1.0e8, "/s", higher_is_better=True)
    assert _common.parse_result_line(rate).value("ratio") == pytest.approx(3.0)
    v = _common.value_line("lab_default_vpr_success", 95.0, "%")
    assert v == "RESULT lab_default_vpr_success value=95%"
    assert _common.parse_result_line(v).fields["value"] == (95.0, "%")


@pytest.mark.parametrize(
    "line",
    [
        "RESULT x",
        "RESULT x ours=1s",
        "RESULT x baseline=1s ours=2s ratio=2",
        "RESULT x ours=fast baseline=1s ratio=2",
        "RESULT two words ours=1 baseline=1 ratio=1",
        "RESULTS x value=1",
        "RESULT x value=",
    ],
)
def test_malformed_result_lines_rejected(line: str) -> None:
    assert _common.parse_result_line(line) is None


def test_fmt_num() -> None:
    assert _common.fmt_num(1234.5678) == "1235"
    assert _common.fmt_num(0.0012345) == "0.001234" or _common.fmt_num(0.0012345) == "0.001235"
    assert _common.fmt_num(2.5e10) == "2.500e+10"
    assert _common.fmt_num(float("nan")) == "nan"
    assert _common.parse_result_line(f"RESULT a value={_common.fmt_num(float('nan'))}") is not None


def test_recall_at_k_hand_computed() -> None:
    import accuracy

    ranked = np.array([[3, 0, 1], [2, 5, 4], [9, 8, 7], [1, 1, 1]])
    gt = [{0}, {4}, {6}, set()]
    rec = accuracy.recall_at_k(ranked, gt, ks=(1, 2, 3))
    # q0 hit at rank 2, q1 at rank 3, q2 never, q3 has no correct reference.
    assert rec == {1: 0.0, 2: 25.0, 3: 50.0}


def test_pad_database_keeps_real_rows(tmp_path: Path) -> None:
    import bench_reloc
    import cv2

    from vprtool.io.database import load_database, save_database

    rng = np.random.default_rng(1)
    n, dim = 7, 16
    poses = np.column_stack([np.arange(n) * 0.2, np.zeros(n), np.linspace(-3.0, 3.0, n)])
    desc = rng.normal(size=(n, dim)).astype(np.float32)
    ok, jpg = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))
    assert ok
    meta = {"backbone": "efficientnet-lite0", "weights_sha256": "abc", "dim": dim}
    save_database(
        tmp_path / "db", poses, [i * 10**8 for i in range(n)], [(jpg.tobytes(), "jpg")] * n, desc, meta
    )
    db = load_database(tmp_path / "db")
    bench_reloc.pad_database(db, tmp_path / "big", 30, np.random.default_rng(0))
    big = load_database(tmp_path / "big")
    assert big.n == 30 and big.dim == dim
    np.testing.assert_array_equal(big.descriptors[:n], desc)
    np.testing.assert_allclose(big.poses[:n], poses)
    assert big.meta["weights_sha256"] == "abc"
    assert big.meta["replicated"] == {
        "real_rows": n,
        "copies": 23,
        "descriptor_noise": "0.05 * per-dimension std",
        "pose_noise": "0.05 m, 2 deg",
    }
    # Each copy is near one real row (jitter of 5 % of the spread), not a new random vector.
    d = np.linalg.norm(big.descriptors[n:, None, :] - desc[None, :, :], axis=2)
    spread = np.linalg.norm(desc.std(axis=0))
    assert np.all(d.min(axis=1) < 0.2 * spread)
    assert np.all(np.abs(big.poses[n:, 2]) <= math.pi)


def test_source_hash_ignores_comments_and_docstrings_not_code(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The cache key of the simulated data sets: a comment or docstring edit keeps it (the
    data sets take hours to re-simulate), a code edit changes it."""
    monkeypatch.setattr(_common, "ROOT", tmp_path)
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    f = pkg / "m.py"
    f.write_text('"""Module."""\n\n\ndef g(x):\n    """Doc."""\n    return x + 1  # one\n')
    base = _common.source_hash(("pkg",))
    f.write_text(
        '"""Another module doc."""\n\n\ndef g(x):\n    # a comment\n    """Other doc."""\n\n    return x + 1\n'
    )
    assert _common.source_hash(("pkg",)) == base
    f.write_text('"""Module."""\n\n\ndef g(x):\n    """Doc."""\n    return x + 2\n')
    assert _common.source_hash(("pkg",)) != base
    f.write_text("def g(:\n")  # does not parse: its bytes count
    broken = _common.source_hash(("pkg",))
    f.write_text("def g(:  \n")
    assert _common.source_hash(("pkg",)) != broken
    (pkg / "n.py").write_text("x = 1\n")  # a new file counts
    assert _common.source_hash(("pkg",)) != _common.source_hash(("pkg/m.py",))
