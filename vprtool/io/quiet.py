"""Keep C libraries' own stderr chatter out of vprtool's output, and count it.

libjpeg prints ``Corrupt JPEG data: N extraneous bytes before marker`` once per damaged image,
libpng ``libpng warning: ...``, and OpenCV ``[ WARN:0@...] imread_(...)`` lines. They write to
the C-level file descriptor 2, below Python's ``sys.stderr``, so redirecting ``sys.stderr`` does
not catch them: :func:`captured_stderr` points fd 2 at a temporary file for the duration of a
block and hands back what was written there. Callers count the messages and print one summary
line instead.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field

# fd 2 is process-wide: two threads swapping it at once would restore the wrong descriptor.
_LOCK = threading.RLock()


@dataclass
class Captured:
    """What a :func:`captured_stderr` block wrote to fd 2 (filled when the block ends)."""

    text: str = ""
    lines: list[str] = field(default_factory=list)


def _opencv_quiet() -> None:
    """Ask OpenCV to log errors only (its warnings about unreadable files go to fd 2 too)."""
    try:
        import cv2

        utils = getattr(cv2, "utils", None)
        logging = getattr(utils, "logging", None) if utils is not None else None
        if logging is not None:
            logging.setLogLevel(logging.LOG_LEVEL_ERROR)
    except Exception:  # noqa: BLE001 - a missing/odd OpenCV build only means more noise
        return


@contextlib.contextmanager
def captured_stderr() -> Iterator[Captured]:
    """Redirect the process's fd 2 (C libraries included) into a buffer for the block.

    Yields a :class:`Captured`; its ``text``/``lines`` hold what was written once the block
    exits (also when it raises). Python-level ``sys.stderr`` writes inside the block are flushed
    into the same buffer. Nested use is fine (the inner block sees only its own output).
    """
    cap = Captured()
    with _LOCK:
        try:
            sys.stderr.flush()
        except (AttributeError, ValueError, OSError):
            pass
        try:
            saved = os.dup(2)
        except OSError:
            # No fd 2 at all (daemonised): nothing can leak, nothing to capture.
            yield cap
            return
        with tempfile.TemporaryFile(mode="w+b") as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                yield cap
            finally:
                try:
                    sys.stderr.flush()
                except (AttributeError, ValueError, OSError):
                    pass
                os.dup2(saved, 2)
                os.close(saved)
                tmp.seek(0)
                cap.text = tmp.read().decode("utf-8", errors="replace")
                cap.lines = [ln for ln in cap.text.splitlines() if ln.strip()]


class NoiseCounter:
    """Counts codec messages caught by :meth:`quiet` blocks, for one summary line at the end."""

    def __init__(self) -> None:
        self.lines = 0
        self.first: str | None = None
        _opencv_quiet()

    @contextlib.contextmanager
    def quiet(self) -> Iterator[None]:
        """Run the block with fd 2 captured; its lines are counted, not printed."""
        with captured_stderr() as cap:
            yield
        self.lines += len(cap.lines)
        if self.first is None and cap.lines:
            self.first = cap.lines[0]

    def summary(self) -> str:
        """``""`` when nothing was caught, else e.g. ``3 decoder messages (first: Corrupt JPEG ...)``."""
        if not self.lines:
            return ""
        return f"{self.lines} decoder message{'s' if self.lines != 1 else ''} (first: {self.first})"
