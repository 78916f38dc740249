"""`vprtool check`: what each command would use, one line per problem with its fix, exit codes."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.pipeline.test_build_db import Tiny
from vprtool.cli import main
from vprtool.config import Config, SimConfig, load_config
from vprtool.core.grid import OccupancyGrid
from vprtool.core.types import LaserScan, Odometry, Transform
from vprtool.io.bags import BagWriter
from vprtool.io.maps import load_map, save_map
from vprtool.models import BACKBONES
from vprtool.pipeline.build_db import build_db
from vprtool.pipeline.check import check
from vprtool.pipeline.sim import simulate
from vprtool.sim.world import RouteParams

S = 1_000_000_000


def _cfg(*sets: str) -> Config:
    return load_config("default", ["model.backbone=tiny", *sets])


@pytest.fixture(scope="module")
def nav2(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path]]:
    """A small nav2-profile set and a database of its mapping run (tiny backbone)."""
    out = tmp_path_factory.mktemp("nav2") / "sim"
    cfg = SimConfig(world="lab", trials=1, env="static", image_width=64, image_height=48, profile="nav2")
    simulate(out, cfg, seed=3, route=RouteParams(spacing=4.0, spin_every=2, max_waypoints=3))
    BACKBONES["tiny"] = Tiny
    try:
        db = out.parent / "db"
        build_db(out / "bags" / "mapping", db, _cfg())
        yield out, db
    finally:
        BACKBONES.pop("tiny", None)


def test_nav2_trial_reports_topics_frames_mounts_and_spin(nav2: tuple[Path, Path]) -> None:
    out, db = nav2
    res = check(out / "bags" / "trial_01_static", _cfg("topics.odom=/odom"), out / "map.yaml", db)
    info = dict(res.info)
    assert info["base frame"] == "base_footprint" and info["laser frame"] == "base_scan"
    assert "yaw +180.0°" in info["laser mount"] and "x -0.064 m" in info["laser mount"]
    assert info["camera yaw"] == "+20.1°"  # 0.35 rad
    assert info["spin"].startswith(("1 found", "2 found"))
    assert res.serves == {"build-db": False, "relocalize": True, "detect": True}
    assert any("build-db poses" in p and "map" in p for p in res.problems)  # trials have no map→odom
    assert res.usable and "database" in info and "100 %" in info["database"]
    # where a spin finds database views: the share the judge's settings give
    assert "% of the free space" in info["spin coverage"] and "any view" in info
    strict = dict(
        check(
            out / "bags" / "trial_01_static",
            _cfg("topics.odom=/odom", "outcome.view_yaw_deg=1"),
            out / "map.yaml",
            db,
        ).info
    )
    assert int(strict["spin coverage"].split(" %")[0]) < int(info["spin coverage"].split(" %")[0])


def test_two_odometry_topics_need_a_choice(nav2: tuple[Path, Path]) -> None:
    out, _ = nav2
    res = check(out / "bags" / "mapping", _cfg())
    assert not res.usable and res.needs_choice
    (line,) = [p for p in res.problems if p.startswith("odom:")]
    assert "/odom, /odometry/filtered" in line and "--odom-topic /odom" in line
    # the rest was still checked, with the first candidate
    assert res.serves["build-db"] and dict(res.info)["odometry samples"].endswith("(topic /odom)")


def test_database_of_another_building_is_an_error(nav2: tuple[Path, Path], tmp_path: Path) -> None:
    out, db = nav2
    grid = load_map(out / "map.yaml")
    ox, oy, oyaw = grid.origin
    elsewhere = OccupancyGrid(data=grid.data, resolution=grid.resolution, origin=(ox + 40.0, oy, oyaw))
    other = save_map(elsewhere, tmp_path / "other.yaml")
    res = check(out / "bags" / "mapping", _cfg("topics.odom=/odom"), other, db)
    (line,) = [p for p in res.problems if p.startswith("database:")]
    assert "another building" in line and "0 %" in line
    assert not res.usable
    code = main(
        [
            "check",
            str(out / "bags" / "mapping"),
            "--odom-topic",
            "/odom",
            "--map",
            str(other),
            "--db",
            str(db),
        ]
    )
    assert code == 1
    assert (
        main(
            ["check", str(out / "bags" / "mapping"), "--odom-topic", "/odom", "--map", str(out / "map.yaml")]
        )
        == 0
    )


def test_missing_laser_transform_names_frames_and_override(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "b"
    with BagWriter(bag, "mcap") as w:
        for k in range(40):
            t = 1_700_000_000 * S + k * S // 10
            w.write_odometry("/odom", Odometry(t, "odom", "base_footprint", 0.0, 0.0, 0.0))
            w.write_tf([Transform(t, "odom", "base_footprint", 0.0, 0.0, 0.0)])
            if k % 2 == 0:
                w.write_scan("/scan", LaserScan(t, "laser", -1.0, 0.1, 0.1, 8.0, np.ones(21, np.float32)))
    res = check(bag, _cfg())
    (line,) = [p for p in res.problems if p.startswith("laser mount:")]
    assert "base_footprint→laser" in line and "--set frames.laser_pose=x,y,yaw" in line
    assert res.serves == {"build-db": False, "relocalize": False, "detect": False} and not res.usable
    assert main(["check", str(bag)]) == 1
    printed = capsys.readouterr().out
    assert "problem: laser mount: no transform base_footprint→laser" in printed
    # given by hand, the same bag serves relocalize (global mode) and detect
    fixed = check(bag, _cfg("frames.laser_pose=0.1,0,3.14159"))
    assert (
        fixed.serves["detect"]
        and fixed.serves["relocalize"]
        and "(config)" in dict(fixed.info)["laser mount"]
    )
