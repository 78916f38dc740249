from __future__ import annotations

import errno
import multiprocessing
import os
import stat
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from vprtool.errors import RunError
from vprtool.io.files import atomic_dir, atomic_write_text, staged_output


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


# --------------------------------------------------------------------------- staged_output


def _tree(root: Path) -> dict[str, str]:
    """Every file below ``root`` (hidden ones included) with its text."""
    return {str(p.relative_to(root)): p.read_text() for p in sorted(root.rglob("*")) if p.is_file()}


def _write_out(out: Path, files: dict[str, str], force: bool = False) -> None:
    with staged_output(out, force=force, what="report") as stage:
        assert stage.parent == out.parent.absolute() and stage.name.startswith(f".{out.name}.")
        for name, text in files.items():
            (stage / name).write_text(text)


def test_staged_output_writes_then_refuses_without_force(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _write_out(out, {"a.txt": "1"})
    assert _tree(tmp_path) == {"out/a.txt": "1"}
    with pytest.raises(RunError, match=r"--out .*out already holds files.*--force"):
        _write_out(out, {"b.txt": "2"})
    assert _tree(tmp_path) == {"out/a.txt": "1"}  # untouched, no temporaries, no lock file
    # an empty folder is no one's work: it is simply filled
    (tmp_path / "empty").mkdir()
    _write_out(tmp_path / "empty", {"c.txt": "3"})
    assert _tree(tmp_path / "empty") == {"c.txt": "3"}


def test_staged_output_force_replaces_the_whole_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _write_out(out, {"a.txt": "1", "keep.txt": "user"})
    _write_out(out, {"b.txt": "2"}, force=True)
    assert _tree(tmp_path) == {"out/b.txt": "2"}
    with pytest.raises(RunError, match="not a folder"):
        (tmp_path / "file").write_text("x")
        _write_out(tmp_path / "file", {"a": "1"}, force=True)


def _hold_lock(out: str, ready: Any, go: Any) -> None:
    with staged_output(Path(out), what="report") as stage:
        (stage / "first.txt").write_text("first")
        ready.set()
        go.wait(30)


def test_staged_output_refuses_a_second_writer(tmp_path: Path) -> None:
    out = tmp_path / "out"
    ctx = multiprocessing.get_context("fork")
    ready, go = ctx.Event(), ctx.Event()
    proc = ctx.Process(target=_hold_lock, args=(str(out), ready, go))
    proc.start()
    try:
        assert ready.wait(30)
        with pytest.raises(RunError, match=f"another vprtool is writing {out}"):
            _write_out(out, {"second.txt": "2"}, force=True)
    finally:
        go.set()
        proc.join(30)
    assert proc.exitcode == 0
    assert _tree(tmp_path) == {"out/first.txt": "first"}
    _write_out(out, {"third.txt": "3"}, force=True)  # the lock is free again
    assert _tree(tmp_path) == {"out/third.txt": "3"}


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_staged_output_removes_only_its_own_stale_temporaries(tmp_path: Path) -> None:
    dead = _dead_pid()
    stale = tmp_path / f".out.vprtool-{dead}-abc_1234.partial"
    live = tmp_path / f".out.vprtool-{os.getppid()}-abc_1234.partial"  # a process that is alive
    other_cmd = tmp_path / ".out.k3j4h5g6.partial"  # atomic_dir's, not ours
    other_out = tmp_path / f".out2.vprtool-{dead}-abc_1234.partial"  # another --out's
    for d in (stale, live, other_cmd, other_out):
        d.mkdir()
        (d / "x").write_text("half")
    _write_out(tmp_path / "out", {"a.txt": "1"})
    assert not stale.exists()
    assert live.exists() and other_cmd.exists() and other_out.exists()


def test_staged_output_puts_back_a_folder_caught_between_renames(tmp_path: Path) -> None:
    # a vprtool killed after renaming the old --out aside and before renaming the new one in
    old = tmp_path / f".out.vprtool-{_dead_pid()}-abc_1234.old"
    old.mkdir()
    (old / "a.txt").write_text("old")
    with pytest.raises(RunError, match="already holds files"):
        _write_out(tmp_path / "out", {"b.txt": "new"})
    assert _tree(tmp_path) == {"out/a.txt": "old"}


@pytest.mark.parametrize("force", [False, True])
def test_staged_output_interrupt_leaves_everything_as_it_was(tmp_path: Path, force: bool) -> None:
    out = tmp_path / "out"
    if force:
        _write_out(out, {"a.txt": "1"})
    before = _tree(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        with staged_output(out, force=force) as stage:
            (stage / "half.txt").write_text("x")
            raise KeyboardInterrupt
    assert _tree(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == (["out"] if force else [])
    # folders made for a nested --out go again too
    with pytest.raises(ValueError):
        with staged_output(tmp_path / "a" / "b" / "out"):
            raise ValueError("boom")
    assert not (tmp_path / "a").exists()


def test_staged_output_errors_name_out_not_the_hidden_folder(tmp_path: Path, monkeypatch: Any) -> None:
    out = tmp_path / "out"
    with pytest.raises(RunError) as e:
        with staged_output(out, what="report") as stage:
            (stage / "sub" / "x.txt").write_text("no sub folder")
    assert f"--out {out} ({out / 'sub' / 'x.txt'})" in str(e.value) and "partial" not in str(e.value)

    def refuse(*args: Any, **kw: Any) -> str:
        hidden = str(tmp_path / ".out.vprtool-1-abcdefgh.partial")
        raise PermissionError(errno.EACCES, "Permission denied", hidden)

    real_mkdir = os.mkdir

    def refuse_partial(path: Any, *args: Any, **kw: Any) -> None:
        if str(path).endswith(".partial"):
            refuse()
        real_mkdir(path, *args, **kw)

    monkeypatch.setattr(os, "mkdir", refuse_partial)
    with pytest.raises(RunError) as e:
        _write_out(out, {"a": "1"})
    assert str(e.value) == f"cannot write to --out {out}: Permission denied (is its folder read-only?)"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_staged_output_read_only_parent(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(
            RunError, match=rf"--out {ro / 'out'}: Permission denied \(is its folder read-only\?\)"
        ):
            _write_out(ro / "out", {"a": "1"})
    finally:
        ro.chmod(0o755)
    assert list(ro.iterdir()) == []


def test_staged_output_never_replaces_a_folder_holding_its_inputs(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    (runs / "r1").mkdir(parents=True)
    (runs / "r1" / "result.json").write_text("{}")
    for out in (runs, tmp_path):
        with pytest.raises(RunError, match="holds the input"):
            _write_out_with_inputs(out, [runs / "r1"])
    assert (runs / "r1" / "result.json").read_text() == "{}"
    _write_out_with_inputs(tmp_path / "report", [runs / "r1"])
    assert (tmp_path / "report" / "a.txt").is_file()


def _write_out_with_inputs(out: Path, inputs: list[Path]) -> None:
    with staged_output(out, force=True, inputs=inputs) as stage:
        (stage / "a.txt").write_text("1")


# --------------------------------------------------------------------------- Ctrl-C right after a temporary is made


def _interrupt_after(monkeypatch: Any, name: str, suffix: str) -> None:
    """``os.<name>`` (mkdir or open) does its work on a path ending in ``suffix``, then a
    KeyboardInterrupt arrives before the caller's next statement: the window in which
    ``tempfile.mkdtemp`` had made the folder but not yet handed its name over."""
    real = getattr(os, name)

    def made_then_interrupted(path: Any, *args: Any, **kw: Any) -> Any:
        r = real(path, *args, **kw)
        if str(path).endswith(suffix):
            if isinstance(r, int):
                os.close(r)
            raise KeyboardInterrupt
        return r

    monkeypatch.setattr(os, name, made_then_interrupted)


@pytest.mark.parametrize("force", [False, True])
def test_staged_output_interrupt_just_after_making_its_folder_leaves_nothing(
    tmp_path: Path, monkeypatch: Any, force: bool
) -> None:
    out = tmp_path / "out"
    if force:
        _write_out(out, {"a.txt": "1"})
    before = _tree(tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    _interrupt_after(monkeypatch, "mkdir", ".partial")
    with pytest.raises(KeyboardInterrupt):
        _write_out(out, {"b.txt": "2"}, force=force)
    assert _tree(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == names


def test_atomic_dir_interrupt_just_after_making_its_folder_leaves_nothing(
    tmp_path: Path, monkeypatch: Any
) -> None:
    _interrupt_after(monkeypatch, "mkdir", ".partial")
    with pytest.raises(KeyboardInterrupt):
        with atomic_dir(tmp_path / "out") as tmp:
            (tmp / "a").write_text("1")
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_interrupt_just_after_making_its_file_leaves_nothing(
    tmp_path: Path, monkeypatch: Any
) -> None:
    (tmp_path / "a.txt").write_text("old")
    _interrupt_after(monkeypatch, "open", ".tmp")
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(tmp_path / "a.txt", "new")
    assert _tree(tmp_path) == {"a.txt": "old"}


def test_bag_writer_interrupt_just_after_making_its_folder_leaves_nothing(
    tmp_path: Path, monkeypatch: Any
) -> None:
    from vprtool.io.bag_writer import BagWriter

    _interrupt_after(monkeypatch, "mkdir", ".partial")
    with pytest.raises(KeyboardInterrupt):
        with BagWriter(tmp_path / "trial.mcap"):
            pass
    assert list(tmp_path.iterdir()) == []


class _Stop(BaseException):
    pass


def _cli_like_handler(signum: int, frame: Any) -> None:
    """What the CLI's handler does: wait inside a held section, else raise at once."""
    from vprtool.io.files import hold_interrupt

    if not hold_interrupt(signum):
        raise _Stop(signum)


def test_interrupts_held_defers_the_signal_to_the_end_of_the_block() -> None:
    import signal

    from vprtool.io.files import interrupts_held

    saved = signal.signal(signal.SIGINT, _cli_like_handler)
    try:
        done = []
        with pytest.raises(_Stop):
            with interrupts_held():
                signal.raise_signal(signal.SIGINT)
                done.append("after the signal")
            done.append("after the block")  # never: the held signal is raised on leaving
        assert done == ["after the signal"]
        with pytest.raises(_Stop):  # outside a held block it acts at once
            signal.raise_signal(signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, saved)


@pytest.mark.parametrize("after", ["open", "flock"])
def test_out_lock_interrupt_while_taking_it_leaves_no_lock_file(
    tmp_path: Path, monkeypatch: Any, after: str
) -> None:
    """Ctrl-C the moment the lock file is made (or locked): it is removed, nothing else is made."""
    import fcntl
    import signal

    real = getattr(os, after) if after == "open" else fcntl.flock

    def then_ctrl_c(*args: Any, **kw: Any) -> Any:
        r = real(*args, **kw)
        signal.raise_signal(signal.SIGINT)
        return r

    saved = signal.signal(signal.SIGINT, _cli_like_handler)
    try:
        monkeypatch.setattr(*((os, "open") if after == "open" else (fcntl, "flock")), then_ctrl_c)
        with pytest.raises(_Stop):
            _write_out(tmp_path / "out", {"a": "1"})
    finally:
        monkeypatch.undo()
        signal.signal(signal.SIGINT, saved)
    assert list(tmp_path.iterdir()) == []
