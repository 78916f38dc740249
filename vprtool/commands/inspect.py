"""The inspection commands: ``check`` (can this bag serve the pipeline?), ``bag info``,
``map info`` and ``db info/sparsify/plot``. Registered on the app by :mod:`vprtool.cli`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vprtool.commands.common import (
    MapOpt,
    Shared,
    fmt_time,
    out,
    shared_options,
)


# --- bag / map info -------------------------------------------------------------------------
@shared_options("scan_topic", "odom_topic", "image_topic", "base_frame", "config", "sets")
def bag_info(
    bag: Annotated[Path, typer.Argument(help="ROS 1 .bag, ROS 2 bag folder, or .mcap file.")],
    *,
    shared: Shared,
) -> None:
    """Storage format, duration, per-topic type/count/rate, the TF tree and each role's topic/frame."""
    from vprtool.io.bags import open_bag
    from vprtool.io.roles import describe_roles

    cfg = shared.cfg()
    with open_bag(bag) as reader:
        info = reader.info()
        roles = describe_roles(reader, cfg)
    out.print(f"[bold]{bag}[/bold]")
    out.print(f"storage   {info.storage}")
    out.print(f"duration  {info.duration_s:.3f} s")
    out.print(f"start     {fmt_time(info.start_ns)}  ({info.start_ns} ns)")
    out.print(f"end       {fmt_time(info.end_ns)}  ({info.end_ns} ns)")
    table = Table("topic", "type", "count", "rate (Hz)")
    for t in info.topics:
        table.add_row(t.name, t.msgtype, str(t.count), f"{t.rate_hz:.2f}")
    out.print(table)
    for line in roles:
        out.print(line, markup=False, soft_wrap=True)


@shared_options("scan_topic", "odom_topic", "image_topic", "base_frame", "config", "sets")
def check_cmd(
    bag: Annotated[Path, typer.Argument(help="ROS 1 .bag, ROS 2 bag folder, or .mcap file.")],
    map_yaml: Annotated[Path | None, typer.Option("--map", help="Saved map (map_server YAML).")] = None,
    db: Annotated[Path | None, typer.Option("--db", help="Image database folder from build-db.")] = None,
    *,
    shared: Shared,
) -> None:
    from vprtool.pipeline.check import COMMANDS, check

    cfg = shared.cfg()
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


# --- db -------------------------------------------------------------------------------------
@shared_options("config", "sets")
def db_info_cmd(
    db: Annotated[Path, typer.Argument(help="Database folder written by build-db.")],
    map_yaml: Annotated[
        Path | None,
        typer.Option("--map", help="Its map: also say where a spin finds database views (spin coverage)."),
    ] = None,
    *,
    shared: Shared,
) -> None:
    from vprtool.io.database import database_info

    info = database_info(db)
    rows = list(info.summary_rows())
    if map_yaml is not None:
        from vprtool.pipeline.check import coverage_rows, database_on_map

        cfg = shared.cfg()
        rows += coverage_rows(database_on_map(db, map_yaml, cfg)[2], cfg)
    table = Table("property", "value", show_header=False, title=f"database {db}")
    for k, v in rows:
        table.add_row(k, v)
    out.print(table)


@shared_options("force")
def db_sparsify_cmd(
    db: Annotated[Path, typer.Argument(help="Database folder.")],
    out_dir: Annotated[Path, typer.Option("--out", "-o", help="New database folder.")],
    min_dist: Annotated[float, typer.Option(help="Keep when moved at least this far (m).")] = 0.15,
    min_yaw_deg: Annotated[float, typer.Option(help="Or turned at least this much (deg).")] = 10.0,
    *,
    shared: Shared,
) -> None:
    from vprtool.io.database import sparsify_database

    r = sparsify_database(db, out_dir, min_dist=min_dist, min_yaw_deg=min_yaw_deg, force=shared.force)
    out.print(f"kept {r.n_out} of {r.n_in} images (≥ {r.min_dist:g} m or ≥ {r.min_yaw_deg:g} deg) → {r.dst}")


@shared_options("config", "sets")
def db_plot_cmd(
    db: Annotated[Path, typer.Argument(help="Database folder.")],
    map_yaml: MapOpt,
    out_png: Annotated[Path, typer.Option("--out", "-o", help="PNG to write.")] = Path("database.png"),
    bag: Annotated[
        Path | None,
        typer.Option(help="The mapping bag, to draw the dense path (all images) under the database."),
    ] = None,
    coverage: Annotated[
        bool,
        typer.Option(
            "--coverage", help="Shade the free space by the share of a spin's turn with database views."
        ),
    ] = False,
    *,
    shared: Shared,
) -> None:
    from vprtool.io.database import load_database
    from vprtool.io.maps import load_map
    from vprtool.report.plots import plot_coverage, plot_database

    if coverage:
        from vprtool.pipeline.check import database_on_map

        cfg = shared.cfg()
        grid, poses, cov = database_on_map(db, map_yaml, cfg)
        path = None
        if bag is not None:
            from vprtool.pipeline.build_db import dense_poses

            path = dense_poses(bag, cfg)
        plot_coverage(grid, cov, out_png, db_poses=poses, path=path)
        out.print(
            f"wrote {out_png} (spin coverage: {100 * cov.ready:.0f} % of the free space has views for "
            f"at least {100 * cov.need:.0f} % of a turn)"
        )
        return
    grid = load_map(map_yaml)
    database = load_database(db, check_images=False)
    dense = database.poses
    if bag is not None:
        from vprtool.pipeline.build_db import dense_poses

        dense = dense_poses(bag, shared.cfg())
    plot_database(grid, dense, out_png, sparse_poses=database.poses)
    out.print(f"wrote {out_png} ({len(database.poses)} database poses)")
