"""kill -9 ``build-db`` and ``relocalize`` at seeded random moments; every rerun must give the
same bytes as an uninterrupted run (timings and the creation stamp aside) and leave nothing
beside ``--out``. Also: two same-seed runs differ only in ``timings``."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
KILLS_PER_COMMAND = 6  # a dozen kill points in all


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "vprtool", *args]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _run(argv: list[str]) -> float:
    t = time.perf_counter()
    p = subprocess.run(argv, env=_env(), capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    return time.perf_counter() - t


def _kill_after(argv: list[str], delay_s: float) -> bool:
    """Start ``argv``, kill -9 it after ``delay_s``; False when it finished before that."""
    p = subprocess.Popen(argv, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        p.wait(timeout=delay_s)
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGKILL)
        p.wait()
        return True
    assert p.returncode == 0
    return False


def _json_without(path: Path, *keys: str) -> object:
    data = json.loads(path.read_text())
    for k in keys:
        data.pop(k, None)
    return data


def tree(root: Path) -> dict[str, object]:
    """Every file under ``root``: its bytes' sha256, or for the JSON files with run-dependent
    stamps (``timings``, ``created``) the parsed content without them."""
    out: dict[str, object] = {}
    for p in sorted(root.rglob("*")):
        if not p.is_file():
            continue
        rel = str(p.relative_to(root))
        if p.name == "result.json":
            out[rel] = _json_without(p, "timings")
        elif p.name == "meta.json":
            out[rel] = _json_without(p, "created")
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from vprtool.config import load_config
    from vprtool.pipeline.sim import simulate
    from vprtool.sim.world import RouteParams

    root = tmp_path_factory.mktemp("faults")
    cfg = load_config(
        "default", ["sim.trials=1", "sim.env=static", "sim.image_width=160", "sim.image_height=120"]
    )
    simulate(root / "lab", cfg.sim, seed=9, route=RouteParams(spacing=2.5, spin_every=1, max_waypoints=3))
    manifest = json.loads((root / "lab" / "manifest.json").read_text())
    return {
        "root": root,
        "mapping": root / "lab" / "bags" / "mapping",
        "trial": root / "lab" / manifest["trials"][0]["bag"],
        "map": root / "lab" / "map.yaml",
    }


BUILD = ("--min-dist", "1.0", "--min-yaw-deg", "45")
RELOC = ("--no-plots", "--seed", "3", "--set", "filter.time_limit_s=4")


def _build(small: dict[str, Path], out: Path) -> list[str]:
    return _cli("build-db", str(small["mapping"]), "--out", str(out), *BUILD)


def _reloc(small: dict[str, Path], db: Path, out: Path) -> list[str]:
    return _cli(
        "relocalize",
        str(small["trial"]),
        "--map",
        str(small["map"]),
        "--db",
        str(db),
        "--out",
        str(out),
        *RELOC,
    )


def _delays(seed: int, wall_s: float) -> list[float]:
    # From just after start-up (imports) to the end of a clean run's wall time.
    rng = np.random.default_rng(seed)
    return sorted(float(v) for v in rng.uniform(0.3 * wall_s, 0.9 * wall_s, KILLS_PER_COMMAND))


def _assert_clean(parent: Path, out: Path) -> None:
    assert sorted(p.name for p in parent.iterdir()) == [out.name], "leftovers beside --out"


@pytest.fixture(scope="module")
def ref_db(small: dict[str, Path]) -> tuple[Path, float]:
    """An uninterrupted build and its wall time (s)."""
    parent = small["root"] / "ref-db"
    parent.mkdir()
    wall = _run(_build(small, parent / "db"))
    return parent / "db", wall


def _kill_and_rerun(argv: list[str], delay: float, parent: Path, out: Path, ref: dict[str, object]) -> None:
    # A kill after the final rename (while the process prints its table) leaves the finished
    # --out: it must be whole, and a rerun without --force is then rightly refused.
    if _kill_after(argv, delay) and not out.exists():
        _run(argv)
    assert tree(out) == ref, f"rerun after kill -9 at {delay:.2f} s differs"
    _assert_clean(parent, out)


def test_build_db_killed_then_rerun_gives_the_same_database(
    small: dict[str, Path], ref_db: tuple[Path, float]
) -> None:
    db, wall = ref_db
    ref = tree(db)
    assert "descriptors.npy" in ref and "poses.csv" in ref
    for i, delay in enumerate(_delays(2026, wall)):
        parent = small["root"] / f"kill-db-{i}"
        parent.mkdir()
        _kill_and_rerun(_build(small, parent / "db"), delay, parent, parent / "db", ref)


def test_relocalize_killed_then_rerun_gives_the_same_run(
    small: dict[str, Path], ref_db: tuple[Path, float]
) -> None:
    db = ref_db[0]
    ref_parent = small["root"] / "ref-run"
    ref_parent.mkdir()
    wall = _run(_reloc(small, db, ref_parent / "run"))
    ref = tree(ref_parent / "run")
    assert any(k.endswith("result.json") for k in ref)
    for i, delay in enumerate(_delays(17, wall)):
        parent = small["root"] / f"kill-run-{i}"
        parent.mkdir()
        _kill_and_rerun(_reloc(small, db, parent / "run"), delay, parent, parent / "run", ref)

    # Two clean same-seed runs: only `timings` in result.json differs (and it does exist).
    again = small["root"] / "again"
    again.mkdir()
    _run(_reloc(small, db, again / "run"))
    assert tree(again / "run") == ref
    a = json.loads(next((ref_parent / "run").rglob("result.json")).read_text())
    b = json.loads(next((again / "run").rglob("result.json")).read_text())
    assert set(a) == set(b) and "timings" in a
    assert {k for k in a if a[k] != b[k]} <= {"timings"}
