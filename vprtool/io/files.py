"""Atomic file and folder writes: outputs appear whole or not at all.

:func:`staged_output` is the one rule for a command's ``--out`` folder: refused when it
holds something unless ``--force`` (which replaces it as a whole), written into a hidden
sibling folder and renamed into place on success, one writer at a time.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import re
import secrets
import shutil
import signal
import stat
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from vprtool.errors import RunError, VprError


def require_regular(path: Path, what: str, error: type[VprError] = VprError) -> None:
    """Refuse anything but a regular file (symlinks to one are fine) before reading it.

    A named pipe would block the reader forever, a device or socket never ends; a folder
    gives a confusing OS error. Missing files are left to the caller's own message.
    ``what``: how the message names the file ("ground-truth file", ...).
    """
    try:
        st = os.stat(path)
    except OSError:
        return
    if stat.S_ISREG(st.st_mode):
        return
    if stat.S_ISFIFO(st.st_mode):
        kind = "a named pipe"
    elif stat.S_ISDIR(st.st_mode):
        kind = "a folder"
    elif stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode):
        kind = "a device"
    elif stat.S_ISSOCK(st.st_mode):
        kind = "a socket"
    else:
        kind = "not a regular file"
    raise error(f"{what} {path} is {kind}; give a regular file")


def require_file(path: Path, what: str, error: type[VprError], fix: str) -> None:
    """A file to read: it exists, is not a folder and is a regular file (:func:`require_regular`);
    otherwise ``error`` with one line naming ``what`` and the ``fix`` ("give a ... file")."""
    if not path.exists():
        raise error(f"{what} {path} does not exist; {fix}")
    if path.is_dir():
        raise error(f"{what} {path} is a folder; {fix}")
    require_regular(path, what, error)


def temp_name(parent: Path, prefix: str, suffix: str) -> Path:
    """A new name in ``parent`` for a temporary (64 random bits between prefix and suffix).

    Callers hold the name *before* they create the file or folder (``os.mkdir``,
    ``O_CREAT | O_EXCL``, which refuse an existing name), so a Ctrl-C that lands just after
    the creation still finds the temporary to remove. ``tempfile.mkdtemp`` hands the name over
    only on return: a signal in between left a stray ``.partial`` folder beside ``--out``.
    """
    return parent / f"{prefix}{secrets.token_hex(8)}{suffix}"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and a rename.

    The file gets the permissions a plain ``open()`` would give (0666 less the umask), not
    mkstemp's private 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(path.parent, f".{path.name}.", ".tmp")
    try:
        # O_EXCL: never an existing file; 0o666 less the umask, as open() gives.
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def _swap_in(tmp: Path, target: Path, aside: Path) -> None:
    """Put the finished folder ``tmp`` at ``target``: one rename when ``target`` is absent;
    else ``target`` is renamed to ``aside``, ``tmp`` renamed in (``aside`` renamed back if that
    fails), and ``aside`` deleted, so ``target`` is always either the old or the new folder."""
    if not target.exists() and not target.is_symlink():
        os.replace(tmp, target)
        return
    os.replace(target, aside)
    try:
        os.replace(tmp, target)
    except BaseException:
        os.replace(aside, target)
        raise
    shutil.rmtree(aside, ignore_errors=True)


@contextmanager
def atomic_dir(target: Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces ``target`` in one rename.

    On any exception the temporary folder is removed and ``target`` is left as it was. An
    existing ``target`` raises FileExistsError (after the work) unless ``overwrite``. Commands
    writing a user's ``--out`` use :func:`staged_output` instead.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(target.parent, f".{target.name}.", ".partial")
    try:
        os.mkdir(tmp)  # 0o777 less the umask, as a plain mkdir gives
        yield tmp
        if target.exists() and not overwrite:
            raise FileExistsError(str(target))
        old = target.with_name(f".{target.name}.old")
        if old.exists():
            shutil.rmtree(old)
        _swap_in(tmp, target, old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


# --------------------------------------------------------------------------- the --out rule

# Our own temporaries, next to OUT: ``.OUT.vprtool-<pid>-<random>.partial`` (being written) and
# ``.OUT.vprtool-<pid>-<random>.old`` (the replaced folder, between two renames).
_TAG = "vprtool"


def _own_temp(name: str) -> re.Pattern[str]:
    return re.compile(rf"^\.{re.escape(name)}\.{_TAG}-(\d+)-[a-z0-9_]+\.(partial|old)$")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


def _clean_stale(out: Path) -> None:
    """Remove the temporaries a killed vprtool left next to ``out`` (never anyone else's).

    A stale ``.old`` is the user's previous folder caught between the two renames of a
    replace: it is put back when ``out`` is missing, else deleted.
    """
    pat = _own_temp(out.name)
    for p in out.parent.iterdir():
        m = pat.match(p.name)
        if m is None or _alive(int(m.group(1))):
            continue
        if m.group(2) == "old" and not out.exists():
            os.replace(p, out)
        else:
            shutil.rmtree(p, ignore_errors=True)


def _empty_dir(p: Path) -> bool:
    return p.is_dir() and not p.is_symlink() and not any(p.iterdir())


def _missing_parents(p: Path) -> list[Path]:
    """Ancestors of ``p`` that do not exist yet, outermost first."""
    out = []
    for a in p.parents:
        if a.exists():
            break
        out.append(a)
    return out[::-1]


def _why(e: OSError) -> str:
    if e.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return f"{e.strerror} (is its folder read-only?)"
    return e.strerror or type(e).__name__


# Interrupts held back while a lock or temporary is taken and recorded. The CLI's signal
# handler asks :func:`hold_interrupt` first; a held signal is raised again on leaving.
_held = {"depth": 0, "signal": 0}


def hold_interrupt(signum: int) -> bool:
    """For a signal handler: True when ``signum`` arrived inside :func:`interrupts_held` and
    waits (it is raised again when the section ends); False when it should act now."""
    if _held["depth"] == 0 or threading.current_thread() is not threading.main_thread():
        return False
    _held["signal"] = _held["signal"] or signum
    return True


@contextmanager
def interrupts_held() -> Iterator[None]:
    """Defer SIGINT/SIGTERM (as the CLI handles them) until the block ends.

    For the few statements that make a file and record that it is ours (the ``--out`` lock):
    a Ctrl-C between the two would leave the file behind, or remove someone else's.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _held["depth"] += 1
    try:
        yield
    finally:
        _held["depth"] -= 1
        if _held["depth"] == 0 and _held["signal"]:
            signum, _held["signal"] = _held["signal"], 0
            signal.raise_signal(signum)


@contextmanager
def _out_lock(out: Path, label: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out`` (``flock`` on the sibling ``.OUT.lock``) while inside.

    The lock file is removed on release; a process that locked a removed file notices (its
    inode is no longer the path's) and locks the new one instead. ``label``: the user's
    spelling of ``out``, for messages. A Ctrl-C at any point removes the lock file exactly
    when this process held it (never another writer's).
    """
    path = out.parent / f".{out.name}.lock"
    fd, ours = -1, False
    try:
        while not ours:
            with interrupts_held():
                try:
                    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
                except OSError as e:
                    raise RunError(f"cannot write to --out {label}: {_why(e)}") from None
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    raise RunError(
                        f"another vprtool is writing {label}; wait for it to finish or choose another --out"
                    ) from None
                try:
                    ours = os.stat(path).st_ino == os.fstat(fd).st_ino
                except FileNotFoundError:
                    ours = False
                if not ours:  # the last holder removed it after we opened it: take the new one
                    os.close(fd)
                    fd = -1
        yield
    finally:
        with interrupts_held():
            if ours:
                with suppress(OSError):
                    os.unlink(path)
            if fd >= 0:
                os.close(fd)


@contextmanager
def staged_output(
    out: Path, force: bool = False, what: str = "output", inputs: Sequence[Path] = ()
) -> Iterator[Path]:
    """The one ``--out`` rule: yield a hidden folder to write ``what`` into; on success it
    becomes ``out``.

    - An existing ``out`` that is not an empty folder is refused (RunError naming ``--out``
      and ``--force``) unless ``force``; with ``force`` it is replaced as a whole (renamed
      aside, the new folder renamed in, the old one deleted).
    - ``inputs`` (what the command reads) must not lie in ``out``, which ``force`` would delete.
    - Another vprtool writing the same ``out`` is refused ("another vprtool is writing OUT").
    - Temporaries of vprtool processes that died next to ``out`` are cleaned up first.
    - On any error, KeyboardInterrupt included, ``out`` is left exactly as it was (and folders
      created for it are removed again); errors name ``out``, never the hidden folder.

    Enter it before the long work, so that a refusal comes at once.
    """
    label = Path(out)
    out = Path(os.path.abspath(label))
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise RunError(f"--out {label} exists and is not a folder; choose another --out")
    for p in inputs:
        a = Path(os.path.abspath(p))
        if a == out or out in a.parents:
            raise RunError(
                f"--out {label} holds the input {p}, which writing there would remove; choose another --out"
            )
    created = _missing_parents(out)
    try:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RunError(f"cannot create --out {label}: {_why(e)}") from None
        with _out_lock(out, label):
            with suppress(OSError):
                _clean_stale(out)
            if out.exists() and not force and not _empty_dir(out):
                raise RunError(
                    f"--out {label} already holds files; choose another --out, or pass --force to replace "
                    f"the whole folder with the new {what}"
                )
            tmp = temp_name(out.parent, f".{out.name}.{_TAG}-{os.getpid()}-", ".partial")
            try:
                try:
                    os.mkdir(tmp)  # 0o777 less the umask, as a plain mkdir gives
                except OSError as e:
                    raise RunError(f"cannot write to --out {label}: {_why(e)}") from None
                try:
                    yield tmp
                except OSError as e:
                    if e.filename is None or not str(e.filename).startswith(str(tmp)):
                        raise
                    # The user knows --out, not our hidden folder: say where it would have gone.
                    rel = os.path.relpath(e.filename, tmp)
                    where = label if rel == "." else label / rel
                    raise RunError(f"cannot write the {what} to --out {label} ({where}): {_why(e)}") from None
                try:
                    _swap_in(tmp, out, tmp.with_name(tmp.name[: -len(".partial")] + ".old"))
                except OSError as e:
                    raise RunError(f"cannot put the {what} in place at --out {label}: {_why(e)}") from None
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        for p in reversed(created):
            with suppress(OSError):
                p.rmdir()
        raise
