"""The ``vprtool`` command line: parse, load config, call ``vprtool.pipeline``, render. Nothing else.

Errors of type :class:`vprtool.errors.VprError` become one line on stderr and exit code 1;
usage errors exit 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import json
import sys
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from typer.core import TyperArgument, TyperCommand

from vprtool import __version__
from vprtool.config import write_effective_config
from vprtool.errors import ConfigError, VprError

# Piped output gets 120 columns rather than rich's 80, so tables and topic names stay whole.
out = Console(highlight=False, width=None if sys.stdout.isatty() else 120)
err = Console(stderr=True, highlight=False)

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


# --- shared options -------------------------------------------------------------------------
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


def _roles(scan: str | None, odom: str | None, image: str | None, base: str | None) -> dict[str, Any]:
    """The role flags as config values (flags win over the config; None = not given)."""
    return {"topics__scan": scan, "topics__odom": odom, "topics__image": image, "frames__base": base}


def _config(config: str | None, sets: list[str] | None, seed: int | None = None, **flags: Any) -> Any:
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


def _fmt_time(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns * 1e-9, tz=timezone.utc).isoformat(timespec="milliseconds")


# --- bag / map info -------------------------------------------------------------------------
@bag_app.command("info")
def bag_info(
    bag: Annotated[Path, typer.Argument(help="ROS 1 .bag, ROS 2 bag folder, or .mcap file.")],
    scan_topic: ScanTopicOpt = None,
    odom_topic: OdomTopicOpt = None,
    image_topic: ImageTopicOpt = None,
    base_frame: BaseFrameOpt = None,
    config: ConfigOpt = None,
    sets: SetOpt = None,
) -> None:
    """Storage format, duration, per-topic type/count/rate, the TF tree and each role's topic/frame."""
    from vprtool.io.bags import open_bag
    from vprtool.io.roles import describe_roles

    cfg = _config(config, sets, **_roles(scan_topic, odom_topic, image_topic, base_frame))
    with open_bag(bag) as reader:
        info = reader.info()
        roles = describe_roles(reader, cfg)
    out.print(f"[bold]{bag}[/bold]")
    out.print(f"storage   {info.storage}")
    out.print(f"duration  {info.duration_s:.3f} s")
    out.print(f"start     {_fmt_time(info.start_ns)}  ({info.start_ns} ns)")
    out.print(f"end       {_fmt_time(info.end_ns)}  ({info.end_ns} ns)")
    table = Table("topic", "type", "count", "rate (Hz)")
    for t in info.topics:
        table.add_row(t.name, t.msgtype, str(t.count), f"{t.rate_hz:.2f}")
    out.print(table)
    for line in roles:
        out.print(line, markup=False, soft_wrap=True)


@app.command(
    "check",
    short_help="Preflight: can this bag serve build-db, relocalize and detect?",
    help="Check a bag before build-db, relocalize and detect: topics, frames, mounts, odometry, spin; "
    "with --map and --db, that the database lies in the map. One line per problem with the fix; "
    "exit 0 when the bag is usable. Example: vprtool check run.bag --map map.yaml --db db",
)
def check_cmd(
    bag: Annotated[Path, typer.Argument(help="ROS 1 .bag, ROS 2 bag folder, or .mcap file.")],
    map_yaml: Annotated[Path | None, typer.Option("--map", help="Saved map (map_server YAML).")] = None,
    db: Annotated[Path | None, typer.Option("--db", help="Image database folder from build-db.")] = None,
    scan_topic: ScanTopicOpt = None,
    odom_topic: OdomTopicOpt = None,
    image_topic: ImageTopicOpt = None,
    base_frame: BaseFrameOpt = None,
    config: ConfigOpt = None,
    sets: SetOpt = None,
) -> None:
    from vprtool.pipeline.check import COMMANDS, check

    cfg = _config(config, sets, **_roles(scan_topic, odom_topic, image_topic, base_frame))
    res = check(bag, cfg, map_yaml, db)
    table = Table("item", "value", show_header=False)
    for k, v in res.info:
        table.add_row(k, v)
    out.print(table)
    for c in COMMANDS:
        out.print(f"{c:<11} {'yes' if res.serves.get(c) else 'no'}", markup=False)
    for p in res.problems:
        out.print(f"problem: {p}", markup=False, soft_wrap=True)
    out.print("usable" if res.usable else "not usable", markup=False)
    raise typer.Exit(0 if res.usable else 1)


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


# --- sim ----------------------------------------------------------------------------------
@app.command(
    "sim",
    short_help="Simulate bags, a saved map and Vicon ground truth.",
    help="Write realistic bags, a saved map and Vicon ground truth (static + dynamic trials). "
    "Example: vprtool sim work/lab --world lab --trials 10 --seed 1; "
    "vprtool sim work/kidnap --scenario kidnap --trials 1 --env static",
)
def sim_cmd(
    out_dir: Annotated[Path, typer.Argument(help="Output folder (must not exist, or be empty).")],
    world: Annotated[
        str | None, typer.Option(help="lab | office | willow | path of a map_server YAML.")
    ] = None,
    trials: Annotated[int | None, typer.Option(help="Number of kidnap positions.")] = None,
    env: Annotated[str | None, typer.Option(help="static | dynamic | both.")] = None,
    fmt: Annotated[str | None, typer.Option("--format", help="Bag format: mcap | sqlite3 | ros1.")] = None,
    image_size: Annotated[str | None, typer.Option(help="Camera image size WxH, e.g. 320x240.")] = None,
    camera_rate: Annotated[float | None, typer.Option(help="Trial camera rate (Hz).")] = None,
    gt_format: Annotated[str | None, typer.Option(help="timestamped | vicon-tracker.")] = None,
    profile: Annotated[
        str | None,
        typer.Option(
            help="default | nav2 (base_footprint, reversed lidar, yawed camera, 2 odom topics) | nav2-flipped."
        ),
    ] = None,
    scenario: Annotated[
        str,
        typer.Option(
            help="trials (each bag starts after the kidnap: stand, spin) | kidnap (each bag drives, "
            "is carried elsewhere, stands, spins: for detect → relocalize --after-event)."
        ),
    ] = "trials",
    force: ForceOpt = False,
    seed: SeedOpt = None,
    config: ConfigOpt = None,
    sets: SetOpt = None,
) -> None:
    from vprtool.pipeline.sim import simulate

    cfg = _config(config, sets, seed)
    sc = cfg.sim
    if world is not None:
        sc.world = world
    if trials is not None:
        sc.trials = trials
    if env is not None:
        sc.env = env
    if fmt is not None:
        sc.format = fmt
    if camera_rate is not None:
        sc.camera_rate_hz = camera_rate
    if gt_format is not None:
        sc.gt_format = gt_format
    if profile is not None:
        sc.profile = profile
    if image_size is not None:
        try:
            w, h = (int(v) for v in image_size.lower().split("x"))
        except ValueError:
            raise ConfigError(f"--image-size {image_size!r} must look like WxH, e.g. 320x240") from None
        sc.image_width, sc.image_height = w, h
    with RichProgress() as progress:
        result = simulate(
            out_dir, sc, cfg.seed, progress=progress, scenario=scenario, full_config=cfg, overwrite=force
        )
    out.print(f"wrote {out_dir} ({result.summary()})")
    out.print(f"manifest: {out_dir / 'manifest.json'}")


# --- build-db -------------------------------------------------------------------------------
@app.command(
    "build-db",
    short_help="Build the image database from a mapping bag.",
    help="Build an image/pose database from a mapping bag (extract, sparsify 15 cm / 10 deg, embed). "
    "Example: vprtool build-db work/lab/bags/mapping --out work/db",
)
def build_db_cmd(
    bag: Annotated[Path, typer.Argument(help="Mapping bag (ROS 1 .bag, ROS 2 folder, or .mcap).")],
    out_dir: Annotated[Path, typer.Option("--out", "-o", help="Database folder to write.")],
    image_topic: ImageTopicOpt = None,
    pose_source: Annotated[
        str | None, typer.Option(help="'tf' or a pose topic (PoseStamped, Odometry ...).")
    ] = None,
    map_frame: Annotated[str | None, typer.Option(help="Map frame id.")] = None,
    base_frame: BaseFrameOpt = None,
    scan_topic: ScanTopicOpt = None,
    odom_topic: OdomTopicOpt = None,
    rate: Annotated[float | None, typer.Option(help="At most this many images per second (Hz).")] = None,
    min_dist: Annotated[
        float | None, typer.Option(help="Sparsify: keep when moved at least this far (m).")
    ] = None,
    min_yaw_deg: Annotated[
        float | None, typer.Option(help="Sparsify: or turned at least this much (deg).")
    ] = None,
    backbone: Annotated[str | None, typer.Option(help="resnet50 | efficientnet-lite0.")] = None,
    weights: Annotated[
        Path | None, typer.Option(help="Backbone weights file (torchvision format for resnet50).")
    ] = None,
    device: Annotated[str | None, typer.Option(help="auto | cpu | cuda.")] = None,
    batch_size: Annotated[int | None, typer.Option(help="Images per forward pass.")] = None,
    float16: Annotated[bool, typer.Option("--float16", help="Store descriptors as float16.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace a different database in --out.")] = False,
    config: ConfigOpt = None,
    sets: SetOpt = None,
) -> None:
    from vprtool.pipeline.build_db import build_db

    cfg = _config(
        config,
        sets,
        **_roles(scan_topic, odom_topic, image_topic, base_frame),
        database__pose_source=pose_source,
        frames__map=map_frame,
        database__rate_hz=rate,
        database__min_dist=min_dist,
        database__min_yaw_deg=min_yaw_deg,
        model__backbone=backbone,
        model__weights=str(weights) if weights else None,
        model__device=device,
        model__batch_size=batch_size,
        model__dtype="float16" if float16 else None,
    )
    with RichProgress() as progress:
        result = build_db(bag, out_dir, cfg, force=force, progress=progress)
    table = Table("stage", "value", title=f"database {out_dir}")
    for k, v in result.summary_rows():
        table.add_row(k, v)
    out.print(table)


# --- relocalize -----------------------------------------------------------------------------
@app.command(
    "relocalize",
    short_help="Relocalize kidnapped robots (VPR + DBSCAN + particle filter).",
    help="Relocalize kidnapped robots: query spin, top-N retrieval, DBSCAN, particle filter on the map. "
    "Example: vprtool relocalize work/lab/manifest.json --db work/db --map work/lab/map.yaml --out work/runs/vpr",
)
def relocalize_cmd(
    bags: Annotated[list[Path], typer.Argument(help="Query bags, or a simulator manifest.json.")],
    map_yaml: Annotated[Path, typer.Option("--map", help="Saved map (map_server YAML).")],
    out_dir: Annotated[Path, typer.Option("--out", "-o", help="Run folder; one sub-folder per bag.")],
    db: Annotated[Path | None, typer.Option("--db", help="Image database (required in vpr mode).")] = None,
    mode: Annotated[
        str,
        typer.Option(
            help="vpr (VPR seeds the filter) | global (lidar only, uniform cloud) | scan (lidar only, global scan matching)."
        ),
    ] = "vpr",
    start: Annotated[
        float | None, typer.Option(help="Query window start, seconds from the bag's first message.")
    ] = None,
    end: Annotated[
        float | None, typer.Option(help="Query window end, seconds from the bag's first message.")
    ] = None,
    after_event: Annotated[
        Path | None,
        typer.Option(help="events.json from vprtool detect: relocalize at the spin after its first kidnap."),
    ] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the per-run PNGs.")] = True,
    scan_topic: ScanTopicOpt = None,
    odom_topic: OdomTopicOpt = None,
    image_topic: ImageTopicOpt = None,
    base_frame: BaseFrameOpt = None,
    force: ForceOpt = False,
    seed: SeedOpt = None,
    config: ConfigOpt = None,
    sets: SetOpt = None,
) -> None:
    from vprtool.pipeline.relocalize import event_start_s, relocalize
    from vprtool.report.tables import relocalization_rows

    if after_event is not None:
        start = event_start_s(after_event)
    cfg = _config(
        config,
        sets,
        seed,
        query__start_s=start,
        query__end_s=end,
        **_roles(scan_topic, odom_topic, image_topic, base_frame),
    )
    with RichProgress() as progress:
        results = relocalize(
            bags,
            map_yaml=map_yaml,
            out_dir=out_dir,
            db_dir=db,
            mode=mode,
            cfg=cfg,
            progress=progress,
            plots=plots,
            force=force,
        )
    header, rows = relocalization_rows(results)
    table = Table(*header, title=f"relocalization ({mode}) → {out_dir}")
    for r in rows:
        table.add_row(*r)
    out.print(table)
    for name, _bag, why in results.failures:
        err.print(f"{name}: {why}", markup=False, highlight=False)
    if results.failures:
        err.print(
            f"{len(results.failures)} of {len(results) + len(results.failures)} bags failed: see {out_dir}/failures.json"
        )
        raise typer.Exit(1)


# --- evaluate -------------------------------------------------------------------------------
@app.command(
    "evaluate",
    short_help="Score runs against ground truth: Table 5.1 and plots.",
    help="Score relocalization runs against (Vicon) ground truth: Table 5.1, error plots, vpr vs global. "
    "Example: vprtool evaluate work/runs/vpr work/runs/global --gt work/lab/manifest.json --out work/report",
)
def evaluate_cmd(
    run_dirs: Annotated[list[Path], typer.Argument(help="Run folders written by relocalize.")],
    gt: Annotated[
        Path, typer.Option("--gt", help="Ground-truth file, folder of them, or simulator manifest.json.")
    ],
    out_dir: Annotated[Path, typer.Option("--out", "-o", help="Report folder.")] = Path("report"),
    calibration: Annotated[Path | None, typer.Option(help="SE(2) Vicon→map calibration YAML.")] = None,
    calibrate: Annotated[
        Path | None, typer.Option(help="Ground truth of a calibration (mapping) run.")
    ] = None,
    calibrate_bag: Annotated[
        Path | None, typer.Option(help="Bag of the calibration run (TF map→base_link).")
    ] = None,
    success_dist: Annotated[
        float | None, typer.Option(help="Success: final position error at most this (m).")
    ] = None,
    success_yaw_deg: Annotated[
        float | None, typer.Option(help="Success: final yaw error at most this (deg).")
    ] = None,
    gt_start: Annotated[
        float | None, typer.Option(help="Vicon recording start (s since epoch) if no sidecar.")
    ] = None,
    rotation: Annotated[
        str, typer.Option(help="Vicon rotation convention: euler-xyz | helical.")
    ] = "euler-xyz",
    base_frame: BaseFrameOpt = None,
    force: ForceOpt = False,
    config: ConfigOpt = None,
    sets: SetOpt = None,
) -> None:
    from vprtool.pipeline.evaluate import evaluate

    cfg = _config(
        config,
        sets,
        eval__success_dist=success_dist,
        eval__success_yaw_deg=success_yaw_deg,
        frames__base=base_frame,
    )
    result = evaluate(
        run_dirs,
        gt,
        out_dir,
        cfg.eval,
        calibration=calibration,
        calibrate_gt=calibrate,
        calibrate_bag=calibrate_bag,
        gt_start_ns=None if gt_start is None else int(round(gt_start * 1e9)),
        rotation=rotation,
        full_config=cfg,
        force=force,
    )
    for renderable in result.renderables():
        out.print(renderable)
    if result.calibration.source == "identity":
        err.print(
            "warning: no Vicon→map calibration (no --calibration, --calibrate or mapping run in the manifest): "
            "ground truth is taken as already in the map frame",
            markup=False,
            highlight=False,
        )
    out.print(f"report: {out_dir / 'report.md'}")


# --- demo -----------------------------------------------------------------------------------
@app.command(
    "demo",
    short_help="Run the whole chain on the bundled samples.",
    help="Run the whole chain on the bundled samples (build-db, relocalize vpr + global, evaluate). "
    "Example: vprtool demo --out demo-out",
)
def demo_cmd(
    out_dir: Annotated[
        Path, typer.Option("--out", "-o", help="Folder for the database, runs and report.")
    ] = Path("demo-out"),
    samples: Annotated[
        Path | None, typer.Option(help="Simulator output to use instead of data-samples/lab.")
    ] = None,
    simulate: Annotated[
        int | None, typer.Option(help="Simulate a fresh lab set with this many trials instead.")
    ] = None,
    seed: SeedOpt = None,
    config: ConfigOpt = None,
    sets: SetOpt = None,
) -> None:
    from vprtool.pipeline.demo import run_demo

    cfg = _config(config, sets, seed)
    with RichProgress() as progress:
        result = run_demo(out_dir, cfg, samples=samples, simulate_trials=simulate, progress=progress)
    write_effective_config(cfg, out_dir)
    for renderable in result.evaluation.renderables():
        out.print(renderable)
    for line in result.closing_lines():
        out.print(line, markup=False, soft_wrap=True)


# --- detect ---------------------------------------------------------------------------------
def _parse_pose(text: str) -> tuple[float, float, float]:
    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--initial-pose {text!r} must be x,y,yaw (metres, metres, radians)") from None
    return x, y, yaw


@app.command(
    "detect",
    short_help="Find kidnap events in a recorded run.",
    help="Find kidnap events in a recorded run with a tracking particle filter (max-weight, entropy, w_fast/w_slow). "
    "Example: vprtool detect run.bag --map map.yaml --out detect",
)
def detect_cmd(
    bag: Annotated[Path, typer.Argument(help="A recorded run (scans + odometry).")],
    map_yaml: Annotated[Path, typer.Option("--map", help="Saved map (map_server YAML).")],
    out_dir: Annotated[
        Path, typer.Option("--out", "-o", help="Folder for the score CSV, plot and events.")
    ] = Path("detect"),
    initial_pose: Annotated[
        str | None, typer.Option(help="x,y,yaw at the first scan (default: from the bag's TF map→base_link).")
    ] = None,
    detector: Annotated[
        str | None, typer.Option(help="scan-fit | max-weight (thesis) | entropy | wfast-wslow.")
    ] = None,
    threshold: Annotated[
        float | None, typer.Option(help="Detector threshold (default: the detector's own).")
    ] = None,
    truth: Annotated[
        str | None,
        typer.Option(help="True kidnap times (s from bag start), comma-separated, to score detection."),
    ] = None,
    scan_topic: ScanTopicOpt = None,
    odom_topic: OdomTopicOpt = None,
    base_frame: BaseFrameOpt = None,
    force: ForceOpt = False,
    seed: SeedOpt = None,
    config: ConfigOpt = None,
    sets: SetOpt = None,
) -> None:
    from vprtool.pipeline.detect import detect

    cfg = _config(
        config,
        sets,
        seed,
        detect__detector=detector,
        detect__threshold=threshold,
        **_roles(scan_topic, odom_topic, None, base_frame),
    )
    times = None
    if truth is not None:
        try:
            times = [float(v) for v in truth.split(",") if v.strip()]
        except ValueError:
            raise ConfigError(f"--truth {truth!r} must be comma-separated seconds, e.g. 12.5,40") from None
    pose = _parse_pose(initial_pose) if initial_pose else None
    with RichProgress() as progress:
        result = detect(
            bag,
            map_yaml,
            out_dir,
            cfg,
            initial_pose=pose,
            progress=progress,
            true_kidnap_times_s=times,
            overwrite=force,
        )
    table = Table(
        "event",
        "start (s)",
        "detected (s)",
        "end (s)",
        "peak score",
        title=f"kidnap events ({result.detector})",
    )
    for i, e in enumerate(result.events, 1):
        end = f"{e.t_end:.2f}" if e.t_end is not None else "—"
        table.add_row(str(i), f"{e.t_start:.2f}", f"{e.t_detect:.2f}", end, f"{e.peak:.3f}")
    out.print(table)
    if result.evaluation:
        ev = result.evaluation
        out.print(f"detection vs truth: {json.dumps(ev, default=str)}")
    out.print(f"scores: {result.score_csv}   plot: {result.plot}   events: {result.events_json}")


# --- import carmen ---------------------------------------------------------------------------
@import_app.command(
    "carmen",
    help="Convert a CARMEN laser log (FLASER lines, .log or .log.gz) to a ROS 2 bag, a map and ground truth. "
    "Example: vprtool import carmen intel-corrected.log.gz --out intel",
)
def import_carmen_cmd(
    log: Annotated[Path, typer.Argument(help="CARMEN log file (plain or gzip).")],
    out_dir: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")],
    fov_deg: Annotated[
        float, typer.Option(help="Laser field of view (deg), centred on the heading.")
    ] = 180.0,
    odom_noise: Annotated[
        str | None, typer.Option(help="Odometry noise alphas a1,a2,a3,a4 for the synthesised drift.")
    ] = None,
    fmt: Annotated[str, typer.Option("--format", help="Bag format: mcap | sqlite3 | ros1.")] = "mcap",
    resolution: Annotated[float, typer.Option(help="Map resolution (m/cell).")] = 0.05,
    force: ForceOpt = False,
    seed: SeedOpt = None,
    scan_rate: Annotated[
        float,
        typer.Option(
            "--scan-rate",
            help="Nominal laser rate (Hz) used to retime a log whose stamps are degenerate "
            "(too few digits: many scans share one stamp).",
        ),
    ] = 5.0,
    skip_malformed: Annotated[
        bool,
        typer.Option(
            "--skip-malformed",
            help="Skip malformed lines and scans whose pose jumps implausibly, with a count.",
        ),
    ] = False,
) -> None:
    from vprtool.pipeline.carmen import DEFAULT_ODOM_NOISE, import_carmen

    noise = DEFAULT_ODOM_NOISE
    if odom_noise is not None:
        try:
            vals = tuple(float(v) for v in odom_noise.split(","))
            if len(vals) != 4:
                raise ValueError
        except ValueError:
            raise ConfigError(f"--odom-noise {odom_noise!r} must be four numbers a1,a2,a3,a4") from None
        noise = vals
    with RichProgress() as progress:
        r = import_carmen(
            log,
            out_dir,
            fov_deg=fov_deg,
            odom_noise=noise,
            seed=seed or 0,
            fmt=fmt,
            resolution=resolution,
            progress=progress,
            overwrite=force,
            scan_rate_hz=scan_rate,
            skip_malformed=skip_malformed,
        )
    for note in r.notes:
        out.print(f"warning: {note}")
    table = Table("property", "value", show_header=False, title=f"imported {log.name}")
    table.add_row("bag", str(r.bag))
    table.add_row(
        "map", f"{r.map_yaml} ({r.map_size_cells[0]} x {r.map_size_cells[1]} cells at {r.map_resolution:g} m)"
    )
    table.add_row(
        "scans x beams", f"{r.scans} x {r.beams} (first beam {r.first_beam_deg:g} deg, FOV {r.fov_deg:g} deg)"
    )
    table.add_row("duration", f"{r.duration_s:.1f} s, path {r.path_length_m:.1f} m")
    table.add_row("map crispness", f"{100 * r.crispness:.1f} % of endpoints within one cell of a wall")
    table.add_row(
        "synthetic odometry drift",
        f"{r.odom_final_error_m:.2f} m, {r.odom_final_error_deg:.1f} deg at the end",
    )
    out.print(table)


# --- db -------------------------------------------------------------------------------------
@db_app.command(
    "info", help="Counts, extent, backbone and thresholds of a database. Example: vprtool db info db"
)
def db_info_cmd(db: Annotated[Path, typer.Argument(help="Database folder written by build-db.")]) -> None:
    from vprtool.io.database import database_info

    info = database_info(db)
    table = Table("property", "value", show_header=False, title=f"database {db}")
    for k, v in info.summary_rows():
        table.add_row(k, v)
    out.print(table)


@db_app.command(
    "sparsify",
    help="Write a sparser copy of a database (distance OR yaw threshold), without re-embedding. "
    "Example: vprtool db sparsify db --out db-30cm --min-dist 0.3 --min-yaw-deg 20",
)
def db_sparsify_cmd(
    db: Annotated[Path, typer.Argument(help="Database folder.")],
    out_dir: Annotated[Path, typer.Option("--out", "-o", help="New database folder.")],
    min_dist: Annotated[float, typer.Option(help="Keep when moved at least this far (m).")] = 0.15,
    min_yaw_deg: Annotated[float, typer.Option(help="Or turned at least this much (deg).")] = 10.0,
    force: ForceOpt = False,
) -> None:
    from vprtool.io.database import sparsify_database

    r = sparsify_database(db, out_dir, min_dist=min_dist, min_yaw_deg=min_yaw_deg, force=force)
    out.print(f"kept {r.n_out} of {r.n_in} images (≥ {r.min_dist:g} m or ≥ {r.min_yaw_deg:g} deg) → {r.dst}")


@db_app.command(
    "plot",
    help="Plot database poses as arrows on the map (dense path vs sparse database, like thesis Figs 3.2/3.3). "
    "Example: vprtool db plot db --map map.yaml --out db.png",
)
def db_plot_cmd(
    db: Annotated[Path, typer.Argument(help="Database folder.")],
    map_yaml: Annotated[Path, typer.Option("--map", help="Saved map (map_server YAML).")],
    out_png: Annotated[Path, typer.Option("--out", "-o", help="PNG to write.")] = Path("database.png"),
    bag: Annotated[
        Path | None,
        typer.Option(help="The mapping bag, to draw the dense path (all images) under the database."),
    ] = None,
) -> None:
    from vprtool.io.database import load_database
    from vprtool.io.maps import load_map
    from vprtool.report.plots import plot_database

    grid = load_map(map_yaml)
    database = load_database(db, check_images=False)
    dense = database.poses
    if bag is not None:
        from vprtool.pipeline.build_db import dense_poses

        dense = dense_poses(bag, _config(None, None))
    plot_database(grid, dense, out_png, sparse_poses=database.poses)
    out.print(f"wrote {out_png} ({len(database.poses)} database poses)")


# --- help: readable metavars and the config's defaults -----------------------------------------
# Metavars by parameter name (typer's own read like code: <list[Path]>); the rest by type.
_METAVARS: dict[str, str] = {
    "bags": "BAG", "bag": "BAG", "out_dir": "DIR", "map_yaml": "MAP", "db": "DB", "config": "FILE|NAME",
    "sets": "KEY=VALUE", "seed": "N", "world": "NAME|MAP", "trials": "N", "env": "ENV", "fmt": "FORMAT",
    "image_size": "WxH", "camera_rate": "HZ", "gt_format": "FORMAT", "profile": "NAME", "scenario": "NAME",
    "scan_topic": "TOPIC", "odom_topic": "TOPIC|tf", "image_topic": "TOPIC", "base_frame": "FRAME",
    "map_frame": "FRAME", "pose_source": "tf|TOPIC", "rate": "HZ", "min_dist": "M", "min_yaw_deg": "DEG",
    "backbone": "NAME", "weights": "FILE", "device": "DEVICE", "batch_size": "N", "mode": "MODE",
    "start": "S", "end": "S", "after_event": "EVENTS", "run_dirs": "RUN", "gt": "GT",
    "calibration": "FILE", "calibrate": "GT", "calibrate_bag": "BAG", "success_dist": "M",
    "success_yaw_deg": "DEG", "gt_start": "S", "rotation": "NAME", "samples": "DIR", "simulate": "N",
    "initial_pose": "X,Y,YAW", "detector": "NAME", "threshold": "X", "truth": "T1,T2,...", "log": "LOG",
    "fov_deg": "DEG", "odom_noise": "A1,A2,A3,A4", "resolution": "M", "scan_rate": "HZ", "out_png": "PNG",
}  # fmt: skip
_BY_TYPE: dict[Any, str] = {Path: "PATH", int: "N", float: "X", str: "TEXT"}
# Options whose default comes from the config: (command, parameter) -> config key.
_CONFIG_DEFAULTS: dict[tuple[str, str], str] = {
    ("sim", "world"): "sim.world", ("sim", "trials"): "sim.trials", ("sim", "env"): "sim.env",
    ("sim", "fmt"): "sim.format", ("sim", "camera_rate"): "sim.camera_rate_hz",
    ("sim", "gt_format"): "sim.gt_format", ("sim", "profile"): "sim.profile",
    ("build-db", "pose_source"): "database.pose_source", ("build-db", "rate"): "database.rate_hz",
    ("build-db", "min_dist"): "database.min_dist", ("build-db", "min_yaw_deg"): "database.min_yaw_deg",
    ("build-db", "backbone"): "model.backbone", ("build-db", "device"): "model.device",
    ("build-db", "batch_size"): "model.batch_size", ("evaluate", "success_dist"): "eval.success_dist",
    ("evaluate", "success_yaw_deg"): "eval.success_yaw_deg", ("detect", "detector"): "detect.detector",
}  # fmt: skip


def _config_value(cfg: Any, key: str) -> Any:
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


class _ReadableCommand(TyperCommand):
    """A command whose arguments show their metavar only (typer adds ``<list[Path]>``)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        for p in self.params:
            if isinstance(p, TyperArgument) and p.metavar:
                p.display_type_rich = lambda ctx: None  # type: ignore[method-assign]


def _polish_help() -> None:
    """Give every parameter a readable metavar and show the effective default (from
    configs/default.yaml) of the options that take theirs from the config."""
    import typing

    from typer.models import ParameterInfo

    try:
        from vprtool.config import load_config

        defaults: Any = load_config("default")
    except Exception:  # a broken default.yaml must not break --help; its error shows on use
        defaults = None
    for typer_app in (app, bag_app, map_app, db_app, import_app):
        for cmd in typer_app.registered_commands:
            cb = cmd.callback
            if cb is None:
                continue
            name = cmd.name or cb.__name__
            if cmd.cls in (None, TyperCommand):
                cmd.cls = _ReadableCommand
            # Evaluated once and stored back: the string annotations (``from __future__ import
            # annotations``) would otherwise give typer fresh, unpolished parameter infos.
            hints = typing.get_type_hints(cb, include_extras=True)
            cb.__annotations__ = hints
            for pname, hint in hints.items():
                args = typing.get_args(hint)
                infos = [a for a in args[1:] if isinstance(a, ParameterInfo)]
                if not infos:
                    continue
                info = infos[0]
                if info.metavar is None:
                    base = [t for t in typing.get_args(args[0]) if t is not type(None)] or [args[0]]
                    inner = typing.get_args(base[0]) or base
                    info.metavar = _METAVARS.get(pname, _BY_TYPE.get(inner[0], "VALUE"))
                if pname == "seed" and defaults is not None and info.help and "[default" not in info.help:
                    info.help += f"  [default: {defaults.seed}, config seed]"
                key = _CONFIG_DEFAULTS.get((name, pname))
                if key and defaults is not None and info.help and "[default" not in info.help:
                    info.help += f"  [default: {_config_value(defaults, key)}, config {key}]"
                if (name, pname) == ("sim", "image_size") and defaults is not None and info.help:
                    sc = defaults.sim
                    info.help += f"  [default: {sc.image_width}x{sc.image_height}, config sim.image_*]"


_polish_help()


# --- entry point ------------------------------------------------------------------------------
class _Interrupted(BaseException):
    """Ctrl-C or SIGTERM. Not a KeyboardInterrupt: typer turns those into a silent exit 130
    before main() sees them; this one passes through, so cleanup (``finally``, staged
    output folders) runs and main() prints one line."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_interrupted(signum: int, _frame: Any) -> None:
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
