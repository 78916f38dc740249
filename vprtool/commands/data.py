"""The commands that make data sets: ``sim`` (simulated bags, map and ground truth) and
``import carmen`` (a CARMEN laser log to a bag, map and truth). Registered by :mod:`vprtool.cli`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vprtool.commands.common import (
    ForceOpt,
    RichProgress,
    SeedOpt,
    Shared,
    out,
    shared_options,
)
from vprtool.errors import ConfigError


# --- sim ----------------------------------------------------------------------------------
@shared_options("force", "seed", "config", "sets")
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
    *,
    shared: Shared,
) -> None:
    from vprtool.pipeline.sim import simulate

    cfg = shared.cfg()
    sc = cfg.sim
    given = {"world": world, "trials": trials, "env": env, "format": fmt, "camera_rate_hz": camera_rate}
    given |= {"gt_format": gt_format, "profile": profile}
    for key, value in given.items():
        if value is not None:  # a flag wins over the config; simulate() checks the values
            setattr(sc, key, value)
    if image_size is not None:
        try:
            w, h = (int(v) for v in image_size.lower().split("x"))
        except ValueError:
            raise ConfigError(f"--image-size {image_size!r} must look like WxH, e.g. 320x240") from None
        sc.image_width, sc.image_height = w, h
    with RichProgress() as progress:
        result = simulate(
            out_dir,
            sc,
            cfg.seed,
            progress=progress,
            scenario=scenario,
            full_config=cfg,
            overwrite=shared.force,
        )
    out.print(f"wrote {out_dir} ({result.summary()})")
    out.print(f"manifest: {out_dir / 'manifest.json'}")


# --- import carmen ---------------------------------------------------------------------------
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
