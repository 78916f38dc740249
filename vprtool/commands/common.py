"""What every command of the CLI shares: the consoles, the option types that several commands
take with the same flag and help (``--config``, ``--set``, ``--seed``, ``--force``, the role
flags), the effective config from those flags, and the progress display.
"""

from __future__ import annotations

import functools
import inspect
import sys
import time
import typing
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

__all__ = [
    "BaseFrameOpt",
    "ConfigOpt",
    "ForceOpt",
    "ImageTopicOpt",
    "MapOpt",
    "OdomTopicOpt",
    "RichProgress",
    "ScanTopicOpt",
    "SeedOpt",
    "SetOpt",
    "Shared",
    "err",
    "fmt_time",
    "load_cfg",
    "out",
    "role_flags",
    "shared_options",
]

# Piped output gets 120 columns rather than rich's 80, so tables and topic names stay whole.
out = Console(highlight=False, width=None if sys.stdout.isatty() else 120)
err = Console(stderr=True, highlight=False)

ConfigOpt = Annotated[
    str | None,
    typer.Option(
        "--config", "-c", help="YAML config file, or a name in configs/: default (used when omitted), thesis."
    ),
]
SetOpt = Annotated[
    list[str] | None, typer.Option("--set", help="Override a config value: section.key=value (repeatable).")
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Random seed (same seed, same numbers).")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace an existing --out as a whole.")]
# Topic/frame roles, the same flags on every command that reads a bag (see vprtool.io.roles).
ScanTopicOpt = Annotated[str | None, typer.Option("--scan-topic", help="LaserScan topic (auto by type).")]
OdomTopicOpt = Annotated[
    str | None, typer.Option("--odom-topic", help="Odometry topic, or 'tf' for TF odom→base (auto by type).")
]
ImageTopicOpt = Annotated[str | None, typer.Option("--image-topic", help="Image topic (auto by type).")]
BaseFrameOpt = Annotated[
    str | None, typer.Option("--base-frame", help="Robot base frame (auto: odometry child).")
]
MapOpt = Annotated[Path, typer.Option("--map", help="Saved map (map_server YAML).")]


def role_flags(scan: str | None, odom: str | None, image: str | None, base: str | None) -> dict[str, Any]:
    """The role flags as config values (flags win over the config; None = not given)."""
    return {"topics__scan": scan, "topics__odom": odom, "topics__image": image, "frames__base": base}


def load_cfg(config: str | None, sets: list[str] | None, seed: int | None = None, **flags: Any) -> Any:
    """The effective config: configs/default.yaml (the best settings) unless --config names
    another file, then --set, then the command's own flags (``section__key=value``; None =
    not given), all through the same checked assignment."""
    from vprtool.config import load_config

    values = {k.replace("__", "."): v for k, v in flags.items()}
    values["seed"] = seed
    return load_config(config or "default", sets, values=values)


class RichProgress:
    """Adapter from the pipeline's ``progress(stage, done, total)`` callback to rich bars.

    On a terminal: one bar per stage. Otherwise (a log file, CI): one line per stage on
    stderr when it finishes (or when the command ends), with its count and elapsed time, so a
    log shows where the time went. Stages shorter than ``min_s`` seconds and stages cut short
    by an error print nothing: bad input stays one line on stderr.
    """

    def __init__(self, console: Console | None = None, min_s: float = 1.0) -> None:
        self._min_s = min_s
        self._console = console or err
        self._tty = self._console.is_terminal
        self._p = Progress(
            TextColumn("{task.description:<22}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=self._console,
            transient=False,
            disable=not self._tty,
        )
        self._tasks: dict[str, Any] = {}
        # stage -> [start time (s), done, total, reported]
        self._lines: dict[str, list[Any]] = {}

    def __enter__(self) -> RichProgress:
        self._p.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._p.__exit__(*exc)  # type: ignore[arg-type]
        if not self._tty and exc[0] is None:
            for stage, st in self._lines.items():
                if not st[3]:
                    self._line(stage, st)

    def _line(self, stage: str, st: list[Any]) -> None:
        st[3] = True
        elapsed = time.perf_counter() - st[0]
        if elapsed < self._min_s:
            return
        done, total = st[1], st[2]
        count = f"{done}/{total}" if total is not None else f"{done}"
        self._console.print(f"{stage}: done, {count} in {elapsed:.1f} s", markup=False, highlight=False)

    def __call__(self, stage: str, done: int, total: int | None = None) -> None:
        if not self._tty:
            st = self._lines.get(stage)
            if st is None:
                st = self._lines[stage] = [time.perf_counter(), done, total, False]
            st[1], st[2] = done, total
            if total is not None and done >= total and not st[3]:
                self._line(stage, st)
            return
        task = self._tasks.get(stage)
        if task is None:
            task = self._p.add_task(stage, total=total)
            self._tasks[stage] = task
        self._p.update(task, completed=done, total=total)


def fmt_time(t_ns: int) -> str:
    """Bag time (ns since the epoch) as an ISO-8601 UTC string with milliseconds."""
    return datetime.fromtimestamp(t_ns * 1e-9, tz=timezone.utc).isoformat(timespec="milliseconds")


@dataclass(frozen=True)
class Shared:
    """The shared trailing options a command was given (None / False: not given), as
    :func:`shared_options` hands them to the command."""

    scan_topic: str | None = None
    odom_topic: str | None = None
    image_topic: str | None = None
    base_frame: str | None = None
    force: bool = False
    seed: int | None = None
    config: str | None = None
    sets: list[str] | None = None

    def cfg(self, **flags: Any) -> Any:
        """The effective config (:func:`load_cfg`) with the role flags given, then ``flags`` (which win)."""
        roles = role_flags(self.scan_topic, self.odom_topic, self.image_topic, self.base_frame)
        return load_cfg(self.config, self.sets, self.seed, **(roles | flags))


#: The shared trailing options: name → (annotated type, default), in --help order.
_SHARED: dict[str, tuple[Any, Any]] = {
    "scan_topic": (ScanTopicOpt, None),
    "odom_topic": (OdomTopicOpt, None),
    "image_topic": (ImageTopicOpt, None),
    "base_frame": (BaseFrameOpt, None),
    "force": (ForceOpt, False),
    "seed": (SeedOpt, None),
    "config": (ConfigOpt, None),
    "sets": (SetOpt, None),
}

F = TypeVar("F", bound=Callable[..., Any])


def shared_options(*names: str) -> Callable[[F], F]:
    """Give a command the shared options ``names`` (keys of ``_SHARED``) after its own, with
    the same flag and help everywhere; the command takes them as one ``shared:`` :class:`Shared`
    parameter instead of declaring each."""

    def decorate(fn: F) -> F:
        hints = typing.get_type_hints(fn, include_extras=True)
        sig = inspect.signature(fn)
        own = [p.replace(annotation=hints[p.name]) for p in sig.parameters.values() if p.name != "shared"]
        extra = [
            inspect.Parameter(
                n, inspect.Parameter.KEYWORD_ONLY, default=_SHARED[n][1], annotation=_SHARED[n][0]
            )
            for n in names
        ]

        @functools.wraps(fn)
        def command(*args: Any, **kwargs: Any) -> Any:
            given = {n: kwargs.pop(n) for n in names}
            return fn(*args, shared=Shared(**given), **kwargs)

        params = own + extra
        command.__signature__ = sig.replace(parameters=params, return_annotation=None)  # type: ignore[attr-defined]
        command.__annotations__ = {p.name: p.annotation for p in params} | {"return": None}
        return command  # type: ignore[return-value]

    return decorate
