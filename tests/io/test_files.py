from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from vprtool.io.files import atomic_dir, atomic_write_text


def test_atomic_write_has_normal_permissions(tmp_path: Path) -> None:
    p = tmp_path / "a.txt"
    atomic_write_text(p, "hi")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    assert p.read_text() == "hi"
    assert [q.name for q in tmp_path.iterdir()] == ["a.txt"]


def test_atomic_dir_leaves_nothing_on_error(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with atomic_dir(target) as tmp:
            (tmp / "half.txt").write_text("x")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_atomic_dir_replaces_only_with_overwrite(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with atomic_dir(target) as tmp:
        (tmp / "v1").write_text("1")
    with pytest.raises(FileExistsError):
        with atomic_dir(target) as tmp:
            (tmp / "v2").write_text("2")
    assert sorted(p.name for p in target.iterdir()) == ["v1"]
    with atomic_dir(target, overwrite=True) as tmp:
        (tmp / "v2").write_text("2")
    assert sorted(p.name for p in target.iterdir()) == ["v2"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
