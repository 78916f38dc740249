"""Two processes on one ``--out``: the second is refused with one line while the first writes,
and the folder that results is the first one's, whole (never a mix of the two)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

from tests.test_fault_injection import _build, _env, _reloc, ref_db, small, tree

__all__ = ["ref_db", "small"]  # module-scoped fixtures shared with the fault-injection test


def _wait_for(path: Path, proc: subprocess.Popen[str], timeout_s: float = 120.0) -> None:
    """Until ``path`` exists (the first writer holds its lock); fails if ``proc`` ends first."""
    t_end = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, f"the first writer ended before taking its lock: {proc.communicate()}"
        assert time.monotonic() < t_end, f"{path} never appeared"
        time.sleep(0.02)


def _second_refused(argv: list[str], *accepted: str) -> None:
    p = subprocess.run(argv, env=_env(), capture_output=True, text=True, timeout=300)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in p.stderr
    assert p.returncode == 1, p.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), p.stderr
    assert any(a in lines[0] for a in accepted), lines[0]
    assert "Traceback" not in p.stderr


def test_second_relocalize_on_the_same_out_is_refused(
    small: dict[str, Path], ref_db: tuple[Path, float]
) -> None:
    parent = small["root"] / "two-runs"
    parent.mkdir()
    out = parent / "run"
    argv = _reloc(small, ref_db[0], out)
    first = subprocess.Popen(argv, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for(parent / ".run.lock", first)
    _second_refused(argv, "another vprtool is writing")
    assert first.wait(timeout=300) == 0, first.stderr.read() if first.stderr else ""
    # The first run's output, whole, and nothing else beside it.
    files = tree(out)
    assert {"config.yaml"} <= set(files)
    assert any(k.endswith("result.json") for k in files) and any(k.endswith("trace.csv") for k in files)
    assert sorted(p.name for p in parent.iterdir()) == ["run"]


def test_second_build_db_on_the_same_out_is_refused(small: dict[str, Path]) -> None:
    from vprtool.io.database import load_database

    parent = small["root"] / "two-dbs"
    parent.mkdir()
    out = parent / "db"
    # Every image, one per forward pass: a first writer slow enough for the second to meet it.
    argv = [*_build(small, out)[:-4], "--min-dist", "0", "--min-yaw-deg", "0", "--batch-size", "1"]
    first = subprocess.Popen(argv, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for(parent / ".db.lock", first)
    second = subprocess.run(argv, env=_env(), capture_output=True, text=True, timeout=300)
    assert first.wait(timeout=300) == 0, first.stderr.read() if first.stderr else ""
    lines = [ln for ln in second.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in second.stderr
    if second.returncode != 0:
        # build-db takes the lock before it loads its model: the second one meets it...
        assert second.returncode == 1 and len(lines) == 1, second.stderr
        assert "another vprtool is writing" in lines[0], lines[0]
    # ...unless the first had finished by then, when the same recipe is simply rebuilt.
    db = load_database(out)
    assert db.n == db.meta["counts"]["kept"] == db.meta["counts"]["with_pose"]
    assert sorted(p.name for p in parent.iterdir()) == ["db"]
