"""The ``vprtool`` command line: parse, load config, call ``vprtool.pipeline``, render. Nothing else.

This module builds the app and its command table; the command bodies live in
:mod:`vprtool.commands` (one module per group).

Errors of type :class:`vprtool.errors.VprError` become one line on stderr and exit code 1;
usage errors exit 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable
from typing import Annotated, Any

import typer

from vprtool import __version__
from vprtool.commands import chain, data, inspect
from vprtool.commands.common import RichProgress, out
from vprtool.commands.help import polish_help
from vprtool.errors import VprError
from vprtool.io.files import hold_interrupt

EPILOG = """\b
Examples:
  vprtool demo                                          whole chain on the bundled samples
  vprtool sim work/lab --world lab --trials 10          simulated bags, map, Vicon ground truth
  vprtool build-db work/lab/bags/mapping --out work/db  image database from a mapping bag
  vprtool relocalize work/lab/manifest.json --db work/db --map work/lab/map.yaml --out work/runs/vpr
  vprtool evaluate work/runs/vpr --gt work/lab/manifest.json --out work/report
  vprtool sim work/kidnap --scenario kidnap --trials 1  runs that drive, are kidnapped, spin
  vprtool detect run.bag --map map.yaml --out work/detect   kidnap events in a recorded run
  vprtool bag info run.bag                              topics, types, counts and rates
  vprtool map info map.yaml                             size, resolution, free/occupied/unknown
  (the README's "Worked examples" has the whole set, writing into work/)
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


# --- the command table (registration order = the order --help lists them) ------------------
# One row a command: group, name, short help (None: the first sentence of the help), help
# (None: the function's docstring), function.
_COMMANDS: tuple[tuple[typer.Typer, str, str | None, str | None, Callable[..., Any]], ...] = (
    (bag_app, "info", None, None, inspect.bag_info),
    (
        app,
        "check",
        "Preflight: can this bag serve build-db, relocalize and detect?",
        "Check a bag before build-db, relocalize and detect: topics, frames, mounts, odometry, spin; "
        "with --map and --db, that the database lies in the map and where a spin finds its views. "
        "One line per problem with the fix; exit 0 when the bag is usable. "
        "Example: vprtool check run.bag --map map.yaml --db db",
        inspect.check_cmd,
    ),
    (map_app, "info", None, None, inspect.map_info_cmd),
    (
        app,
        "sim",
        "Simulate bags, a saved map and Vicon ground truth.",
        "Write realistic bags, a saved map and Vicon ground truth (static + dynamic trials). "
        "Example: vprtool sim work/lab --world lab --trials 10 --seed 1; "
        "vprtool sim work/kidnap --scenario kidnap --trials 1 --env static",
        data.sim_cmd,
    ),
    (
        app,
        "build-db",
        "Build the image database from a mapping bag.",
        "Build an image/pose database from a mapping bag (extract, sparsify 15 cm / 10 deg, embed). "
        "Example: vprtool build-db work/lab/bags/mapping --out work/db",
        chain.build_db_cmd,
    ),
    (
        app,
        "relocalize",
        "Relocalize kidnapped robots (VPR + DBSCAN + particle filter).",
        "Relocalize kidnapped robots: query spin, top-N retrieval, DBSCAN, particle filter on the map. "
        "Example: vprtool relocalize work/lab/manifest.json --db work/db --map work/lab/map.yaml --out work/runs/vpr",
        chain.relocalize_cmd,
    ),
    (
        app,
        "evaluate",
        "Score runs against ground truth: Table 5.1 and plots.",
        "Score relocalization runs against (Vicon) ground truth: Table 5.1, error plots, vpr vs global. "
        "Example: vprtool evaluate work/runs/vpr work/runs/global --gt work/lab/manifest.json --out work/report",
        chain.evaluate_cmd,
    ),
    (
        app,
        "demo",
        "Run the whole chain on the bundled samples.",
        "Run the whole chain on the bundled samples (build-db, relocalize vpr + global, evaluate). "
        "Example: vprtool demo --out demo-out",
        chain.demo_cmd,
    ),
    (
        app,
        "detect",
        "Find kidnap events in a recorded run.",
        "Find kidnap events in a recorded run with a tracking particle filter (max-weight, entropy, "
        "w_fast/w_slow). Example: vprtool detect run.bag --map map.yaml --out detect",
        chain.detect_cmd,
    ),
    (
        import_app,
        "carmen",
        None,
        "Convert a CARMEN laser log (FLASER lines, .log or .log.gz) to a ROS 2 bag, a map and ground truth. "
        "Example: vprtool import carmen intel-corrected.log.gz --out intel",
        data.import_carmen_cmd,
    ),
    (
        db_app,
        "info",
        None,
        "Counts, extent, backbone and thresholds of a database; with --map, its spin coverage: the share of the "
        "free space where a spin finds database views for outcome.coverage_min of its turn (less: look-alike places "
        "there end ambiguous). Example: vprtool db info db --map map.yaml",
        inspect.db_info_cmd,
    ),
    (
        db_app,
        "sparsify",
        None,
        "Write a sparser copy of a database (distance OR yaw threshold), without re-embedding. "
        "Example: vprtool db sparsify db --out db-30cm --min-dist 0.3 --min-yaw-deg 20",
        inspect.db_sparsify_cmd,
    ),
    (
        db_app,
        "plot",
        None,
        "Plot database poses as arrows on the map (dense path vs sparse database, like thesis Figs 3.2/3.3); "
        "--coverage shades the free space by the share of a spin's turn with database views instead. "
        "Example: vprtool db plot db --map map.yaml --out db.png",
        inspect.db_plot_cmd,
    ),
)
for _group, _name, _short, _help, _fn in _COMMANDS:
    _group.command(_name, short_help=_short, help=_help)(_fn)

polish_help((app, bag_app, map_app, db_app, import_app))

__all__ = ["RichProgress", "app", "main"]


# --- entry point ------------------------------------------------------------------------------
class _Interrupted(BaseException):
    """Ctrl-C or SIGTERM. Not a KeyboardInterrupt: typer turns those into a silent exit 130
    before main() sees them; this one passes through, so cleanup (``finally``, staged
    output folders) runs and main() prints one line."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_interrupted(signum: int, _frame: Any) -> None:
    if not hold_interrupt(signum):  # inside a few statements that take the --out lock: soon
        raise _Interrupted(signum)


# An error line longer than this is cut: a message quoting a whole garbage file must not flood
# the terminal (the cut keeps the start, which says what and where).
_MAX_ERROR_CHARS = 400


def _one_line(text: str) -> str:
    msg = " ".join(str(text).split())
    if len(msg) > _MAX_ERROR_CHARS:
        msg = msg[: _MAX_ERROR_CHARS - 1].rstrip() + "…"
    return msg


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 ok, 1 bad input, 2 usage error, 130 Ctrl-C,
    143 SIGTERM)."""
    import signal
    import threading

    args = list(sys.argv[1:] if argv is None else argv)
    _state["debug"] = "--debug" in args
    saved: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            saved[sig] = signal.signal(sig, _raise_interrupted)
    try:
        # standalone mode lets typer/click render usage errors (exit 2) and --help itself
        app(args=args, prog_name="vprtool")
    except SystemExit as e:
        code = e.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    except (_Interrupted, KeyboardInterrupt) as e:
        signum = int(e.signum) if isinstance(e, _Interrupted) else int(signal.SIGINT)
        name = "interrupted" if signum == signal.SIGINT else "terminated"
        print(name, file=sys.stderr)
        return 128 + int(signum)
    except VprError as e:
        if _state["debug"]:
            traceback.print_exc()
        print(f"error: {_one_line(str(e))}", file=sys.stderr)
        return 1
    except OSError as e:
        if _state["debug"]:
            traceback.print_exc()
        where = f" ({e.filename})" if getattr(e, "filename", None) else ""
        print(f"error: {_one_line(f'{e.strerror or e}{where}')}", file=sys.stderr)
        return 1
    finally:
        for signum_, handler in saved.items():
            signal.signal(signum_, handler)
    return 0


if __name__ == "__main__":
    sys.exit(main())
