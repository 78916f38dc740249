"""The ``vprtool`` command line: parse, load config, call ``vprtool.pipeline``, render. Nothing else.

Errors of type :class:`vprtool.errors.VprError` become one line on stderr and exit code 1;
usage errors exit 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import sys
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from vprtool import __version__
from vprtool.errors import VprError

out = Console(highlight=False)
err = Console(stderr=True, highlight=False)

EPILOG = """\b
Examples:
  vprtool demo                                  whole chain on the bundled samples
  vprtool sim out/lab --world lab --trials 10   simulated bags, map, Vicon ground truth
  vprtool build-db out/lab/mapping --out db     image database from a mapping bag
  vprtool relocalize out/lab/manifest.json --db db --map out/lab/map.yaml --out runs/vpr
  vprtool evaluate runs/vpr --gt out/lab/manifest.json --out report
  vprtool detect run.bag --map map.yaml         kidnap events in a recorded run
  vprtool bag info run.bag                      topics, types, counts and rates
  vprtool map info map.yaml                     size, resolution, free/occupied/unknown
"""

app = typer.Typer(
    name="vprtool",
    help="Relocalize a kidnapped robot from recorded data: visual place recognition + DBSCAN + lidar particle filter.",
    epilog=EPILOG,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)
bag_app = typer.Typer(help="Inspect bags.", no_args_is_help=True)
map_app = typer.Typer(help="Inspect occupancy maps.", no_args_is_help=True)
db_app = typer.Typer(help="Inspect and edit image databases.", no_args_is_help=True)
import_app = typer.Typer(help="Convert other data sets to bags and maps.", no_args_is_help=True)
app.add_typer(bag_app, name="bag", help="Inspect bags (bag info). Example: vprtool bag info run.bag")
app.add_typer(
    map_app, name="map", help="Inspect occupancy maps (map info). Example: vprtool map info map.yaml"
)
app.add_typer(
    db_app,
    name="db",
    help="Inspect/edit image databases (db info, sparsify, plot). Example: vprtool db info db",
)
app.add_typer(
    import_app,
    name="import",
    help="Convert data sets (import carmen). Example: vprtool import carmen intel.log.gz --out intel",
)

_state: dict[str, Any] = {"debug": False}


def _version(value: bool) -> None:
    if value:
        out.print(f"vprtool {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version and exit.")
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks for errors.")] = False,
) -> None:
    _state["debug"] = debug


# --- shared options -------------------------------------------------------------------------
ConfigOpt = Annotated[
    str | None,
    typer.Option("--config", "-c", help="YAML config file, or a name in configs/ (default, thesis)."),
]
SetOpt = Annotated[
    list[str] | None, typer.Option("--set", help="Override a config value: section.key=value (repeatable).")
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Random seed (same seed, same numbers).")]


def _config(config: str | None, sets: list[str] | None, seed: int | None = None) -> Any:
    from vprtool.config import load_config

    cfg = load_config(config, sets)
    if seed is not None:
        cfg.seed = seed
    return cfg


class RichProgress:
    """Adapter from the pipeline's ``progress(stage, done, total)`` callback to rich bars."""

    def __init__(self) -> None:
        self._p = Progress(
            TextColumn("{task.description:<22}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=err,
            transient=False,
            disable=not err.is_terminal,
        )
        self._tasks: dict[str, Any] = {}

    def __enter__(self) -> RichProgress:
        self._p.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._p.__exit__(*exc)  # type: ignore[arg-type]

    def __call__(self, stage: str, done: int, total: int | None = None) -> None:
        task = self._tasks.get(stage)
        if task is None:
            task = self._p.add_task(stage, total=total)
            self._tasks[stage] = task
        self._p.update(task, completed=done, total=total)


def _fmt_time(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns * 1e-9, tz=timezone.utc).isoformat(timespec="milliseconds")


# --- bag / map info -------------------------------------------------------------------------
@bag_app.command("info")
def bag_info(
    bag: Annotated[Path, typer.Argument(help="ROS 1 .bag, ROS 2 bag folder, or .mcap file.")],
) -> None:
    """Storage format, duration, start/end and per-topic type, count and rate of a bag."""
    from vprtool.io.bags import open_bag

    with open_bag(bag) as reader:
        info = reader.info()
    out.print(f"[bold]{bag}[/bold]")
    out.print(f"storage   {info.storage}")
    out.print(f"duration  {info.duration_s:.3f} s")
    out.print(f"start     {_fmt_time(info.start_ns)}  ({info.start_ns} ns)")
    out.print(f"end       {_fmt_time(info.end_ns)}  ({info.end_ns} ns)")
    table = Table("topic", "type", "count", "rate (Hz)")
    for t in info.topics:
        table.add_row(t.name, t.msgtype, str(t.count), f"{t.rate_hz:.2f}")
    out.print(table)


@map_app.command("info")
def map_info_cmd(map_yaml: Annotated[Path, typer.Argument(help="map_server YAML file.")]) -> None:
    """Size in cells and metres, resolution, origin and free/occupied/unknown fractions of a map."""
    from vprtool.io.maps import map_info

    info = map_info(map_yaml)
    table = Table("property", "value", show_header=False)
    table.add_row("map", str(map_yaml))
    table.add_row("image", info["image"])
    table.add_row("mode", info["mode"])
    table.add_row("size (cells)", f"{info['width_cells']} x {info['height_cells']}")
    table.add_row("size (m)", f"{info['width_m']:.2f} x {info['height_m']:.2f}")
    table.add_row("resolution (m/cell)", f"{info['resolution']:g}")
    ox, oy, oyaw = info["origin"]
    table.add_row("origin (x, y, yaw)", f"{ox:g} m, {oy:g} m, {oyaw:g} rad")
    table.add_row("free", f"{100 * info['free_fraction']:.1f} %")
    table.add_row("occupied", f"{100 * info['occupied_fraction']:.1f} %")
    table.add_row("unknown", f"{100 * info['unknown_fraction']:.1f} %")
    out.print(table)


# --- entry point ------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 ok, 1 bad input, 2 usage error)."""
    args = list(sys.argv[1:] if argv is None else argv)
    _state["debug"] = "--debug" in args
    try:
        # standalone mode lets typer/click render usage errors (exit 2) and --help itself
        app(args=args, prog_name="vprtool")
    except SystemExit as e:
        code = e.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    except KeyboardInterrupt:
        err.print("interrupted")
        return 130
    except VprError as e:
        if _state["debug"]:
            traceback.print_exc()
        msg = " ".join(str(e).split())
        print(f"error: {msg}", file=sys.stderr)
        return 1
    except OSError as e:
        if _state["debug"]:
            traceback.print_exc()
        where = f" ({e.filename})" if getattr(e, "filename", None) else ""
        print(f"error: {e.strerror or e}{where}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
