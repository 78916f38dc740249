"""The relocalization chain's commands: ``build-db``, ``relocalize``, ``evaluate``, ``demo`` and
``detect``: parse, call :mod:`vprtool.pipeline`, render. Registered by :mod:`vprtool.cli`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vprtool.commands.common import (
    BaseFrameOpt,
    ImageTopicOpt,
    MapOpt,
    OdomTopicOpt,
    RichProgress,
    ScanTopicOpt,
    Shared,
    err,
    out,
    role_flags,
    shared_options,
)
from vprtool.config import write_effective_config
from vprtool.errors import ConfigError


# --- build-db -------------------------------------------------------------------------------
@shared_options("config", "sets")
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
    *,
    shared: Shared,
) -> None:
    from vprtool.pipeline.build_db import build_db

    cfg = shared.cfg(
        **role_flags(scan_topic, odom_topic, image_topic, base_frame),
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
@shared_options("scan_topic", "odom_topic", "image_topic", "base_frame", "force", "seed", "config", "sets")
def relocalize_cmd(
    bags: Annotated[list[Path], typer.Argument(help="Query bags, or a simulator manifest.json.")],
    map_yaml: MapOpt,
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
    *,
    shared: Shared,
) -> None:
    from vprtool.pipeline.relocalize import event_start_s, relocalize
    from vprtool.report.tables import relocalization_rows, unanswered_lines

    if after_event is not None:
        start = event_start_s(after_event)
    cfg = shared.cfg(query__start_s=start, query__end_s=end)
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
            force=shared.force,
        )
    header, rows = relocalization_rows(results)
    table = Table(*header, title=f"relocalization ({mode}) → {out_dir}")
    for r in rows:
        table.add_row(*r)
    out.print(table)
    for line in unanswered_lines(results):
        out.print(line, markup=False, highlight=False, soft_wrap=True)
    for name, _bag, why in results.failures:
        err.print(f"{name}: {why}", markup=False, highlight=False)
    if results.failures:
        err.print(
            f"{len(results.failures)} of {len(results) + len(results.failures)} bags failed: see {out_dir}/failures.json"
        )
        raise typer.Exit(1)


# --- evaluate -------------------------------------------------------------------------------
@shared_options("base_frame", "force", "config", "sets")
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
    *,
    shared: Shared,
) -> None:
    from vprtool.pipeline.evaluate import evaluate

    cfg = shared.cfg(eval__success_dist=success_dist, eval__success_yaw_deg=success_yaw_deg)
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
        force=shared.force,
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
@shared_options("seed", "config", "sets")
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
    *,
    shared: Shared,
) -> None:
    from vprtool.pipeline.demo import run_demo

    cfg = shared.cfg()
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


@shared_options("scan_topic", "odom_topic", "base_frame", "force", "seed", "config", "sets")
def detect_cmd(
    bag: Annotated[Path, typer.Argument(help="A recorded run (scans + odometry).")],
    map_yaml: MapOpt,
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
    *,
    shared: Shared,
) -> None:
    from vprtool.pipeline.detect import detect

    cfg = shared.cfg(detect__detector=detector, detect__threshold=threshold)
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
            overwrite=shared.force,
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
