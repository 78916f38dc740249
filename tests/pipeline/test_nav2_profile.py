"""`vprtool sim --profile nav2`: bags shaped like a TurtleBot under Nav2 (base_footprint, a
lidar facing backwards and offset, a yawed camera on another topic, /odom and
/odometry/filtered) go through build-db and relocalize as well as our own profile's."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.pipeline.conftest import small_cfg
from tests.pipeline.test_build_db import Tiny
from vprtool.config import SimConfig, load_config
from vprtool.core.geometry import angle_diff
from vprtool.io.bags import open_bag
from vprtool.io.database import load_database
from vprtool.io.groundtruth import read_trajectory
from vprtool.models import BACKBONES
from vprtool.pipeline.build_db import build_db
from vprtool.pipeline.sim import simulate
from vprtool.sim.world import RouteParams

CAMERA_YAW = 0.35  # rad, the nav2 rig's camera (vprtool.sim.record.rig_for_profile)


@pytest.fixture(scope="module")
def small_nav2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("nav2s") / "sim"
    cfg = SimConfig(world="lab", trials=1, env="static", image_width=64, image_height=48, profile="nav2")
    simulate(out, cfg, seed=5, route=RouteParams(spacing=4.0, spin_every=2, max_waypoints=3))
    return out


@pytest.fixture()
def tiny() -> Iterator[None]:
    BACKBONES["tiny"] = Tiny
    yield
    BACKBONES.pop("tiny", None)


def test_nav2_bags_look_like_a_turtlebot(small_nav2: Path) -> None:
    manifest = json.loads((small_nav2 / "manifest.json").read_text())
    assert manifest["profile"] == "nav2" and manifest["frames"]["base"] == "base_footprint"
    with open_bag(small_nav2 / "bags" / "mapping") as bag:
        assert {"/odom", "/odometry/filtered", "/scan", "/oak/rgb/image_raw/compressed"} <= set(bag.topics)
        tf = bag.read_tf()
        laser = tf.lookup("base_footprint", "base_scan", bag.start_ns)
        cam = tf.lookup("base_footprint", "oak_rgb_camera_frame", bag.start_ns)
        a = [m for _, _, m in bag.messages("/odom")]
        b = [m for _, _, m in bag.messages("/odometry/filtered")]
    np.testing.assert_allclose(laser, [-0.064, 0.012, math.pi], atol=1e-9)
    assert cam[2] == pytest.approx(CAMERA_YAW)
    assert len(a) == len(b) and a[5].x == b[5].x and a[5].child_frame_id == "base_footprint"


def test_upside_down_lidar_gives_the_same_beams_once_mounted(small_nav2: Path, tmp_path: Path) -> None:
    from vprtool.io.mounts import laser_mount, mount_tf_from_bag, prepare_scan

    cfg = SimConfig(
        world="lab", trials=1, env="static", image_width=64, image_height=48, profile="nav2-flipped"
    )
    simulate(tmp_path / "f", cfg, seed=5, route=RouteParams(spacing=4.0, spin_every=2, max_waypoints=3))
    seen = []
    for root in (small_nav2, tmp_path / "f"):
        with open_bag(root / "bags" / "trial_01_static") as bag:
            mount = laser_mount(mount_tf_from_bag(bag), "base_footprint", "base_scan", bag.start_ns, None)
            _, _, scan = next(iter(bag.messages("/scan")))
            seen.append((mount, scan, prepare_scan(scan, mount)))
    (m_up, s_up, p_up), (m_fl, s_fl, p_fl) = seen
    assert not m_up.flipped and m_fl.flipped
    assert s_fl.angle_increment == pytest.approx(-s_up.angle_increment)  # published mirrored
    np.testing.assert_array_equal(s_fl.ranges, s_up.ranges)
    # in the base frame the beams point the same way
    np.testing.assert_allclose(np.cos(p_fl.angles()), np.cos(p_up.angles()), atol=1e-9)
    np.testing.assert_allclose(np.sin(p_fl.angles()), np.sin(p_up.angles()), atol=1e-9)


def test_unknown_profile_is_refused(tmp_path: Path) -> None:
    from vprtool.errors import SimError

    with pytest.raises(SimError, match="sim.profile must be one of default, nav2, nav2-flipped"):
        simulate(tmp_path / "x", SimConfig(profile="turtlebot"), seed=1)
    assert not (tmp_path / "x").exists()


def test_build_db_headings_are_where_the_camera_looked(small_nav2: Path, tmp_path: Path, tiny: None) -> None:
    # base_footprint is found from the odometry's child frame; no --base-frame needed
    res = build_db(
        small_nav2 / "bags" / "mapping", tmp_path / "db", load_config("default", ["model.backbone=tiny"])
    )
    assert res.base_frame == "base_footprint" and res.camera_yaw == pytest.approx(CAMERA_YAW)
    db = load_database(tmp_path / "db")
    assert db.meta["camera_yaw"] == pytest.approx(CAMERA_YAW) and db.meta["heading"] == "camera"
    truth = read_trajectory(small_nav2 / "truth" / "trajectories" / "mapping.csv")
    true_yaw = truth.interpolate(db.t_ns, tolerance_ns=int(1e8))[:, 2]
    # every database heading is the true base heading turned by the camera's yaw (+ SLAM error)
    off = angle_diff(db.poses[:, 2], true_yaw)
    assert np.median(off) == pytest.approx(CAMERA_YAW, abs=0.03)
    assert np.percentile(np.abs(off - CAMERA_YAW), 90) < 0.06


# --- end to end: needs relocalize to use vprtool.io.roles / mounts / odometry -----------------


@pytest.fixture(scope="module")
def nav2_lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The lab of tests/pipeline/conftest.py (same seed, route and config), nav2 profile."""
    out = tmp_path_factory.mktemp("nav2lab") / "sim"
    simulate(
        out, small_cfg(**{"sim.profile": "nav2"}).sim, seed=11, route=RouteParams(spacing=2.5, spin_every=1)
    )
    return out


def test_nav2_relocalizes_as_well_as_the_default_profile(nav2_lab: Path, tmp_path: Path) -> None:
    from tests.pipeline.test_relocalize import _truth_at
    from vprtool.pipeline.relocalize import relocalize

    db = tmp_path / "db"
    build_db(nav2_lab / "bags" / "mapping", db, small_cfg())
    cfg = small_cfg(**{"topics.odom": "/odom"})
    results = relocalize(
        [nav2_lab / "manifest.json"], nav2_lab / "map.yaml", tmp_path / "runs", db, "vpr", cfg, plots=False
    )
    assert len(results) == 4
    good = []
    for r in results:
        ok = False
        if r.converged:
            t = _truth_at(nav2_lab, r.name, r.final_pose.t_s, r.bag_start_ns)
            err = math.hypot(r.final_pose.x - t[0], r.final_pose.y - t[1])
            yaw = abs(math.remainder(r.final_pose.yaw - t[2], 2 * math.pi))
            ok = err < 0.3 and yaw < math.radians(15)
        good.append(ok)
    # the same bar as test_relocalize.test_vpr_mode_converges_close_to_the_truth
    assert all(good), [(r.name, r.converged, r.final_pose) for r in results]


def test_evaluate_calibrates_vicon_to_map_on_a_base_footprint_robot(small_nav2: Path) -> None:
    """The calibration run's base frame is read from the bag (base_footprint), not assumed."""
    from vprtool.errors import GroundTruthError
    from vprtool.io.groundtruth import read_trajectory
    from vprtool.io.runs import estimate_calibration

    manifest = json.loads((small_nav2 / "manifest.json").read_text())
    gt_path = small_nav2 / manifest["mapping"]["gt"]
    gt = read_trajectory(gt_path)
    cal = estimate_calibration(small_nav2 / "bags" / "mapping", gt_path, gt)
    truth = json.loads((small_nav2 / "truth" / "vicon_to_map.json").read_text())
    assert math.hypot(cal.pose[0] - truth["x"], cal.pose[1] - truth["y"]) < 0.01
    assert abs(math.remainder(cal.pose[2] - truth["yaw"], 2 * math.pi)) < math.radians(0.2)
    # the old assumption, base_link, does not exist on this robot: one line naming it
    with pytest.raises(GroundTruthError, match="base_link"):
        estimate_calibration(small_nav2 / "bags" / "mapping", gt_path, gt, base_frame="base_link")


def _with_rival_topics(src: Path, dst: Path) -> None:
    """A copy of ``src`` with what real robots add: a second odometry topic (a filtered copy)
    and a second lidar whose scans see nothing useful (every beam at range_max)."""
    import dataclasses

    from vprtool.io.bag_types import ODOM, SCAN, TF
    from vprtool.io.bags import BagWriter

    with open_bag(src) as bag, BagWriter(dst) as w:
        types = {name: info.msgtype for name, info in bag.topics.items()}
        for topic, _t, msg in bag.messages(decode_images=False):
            ty = types[topic]
            if ty == SCAN:
                w.write_scan(topic, msg)
                blind = np.full(msg.ranges.shape, msg.range_max, dtype=np.float32)
                w.write_scan("/scan_rear", dataclasses.replace(msg, frame_id=msg.frame_id, ranges=blind))
            elif ty == ODOM:
                w.write_odometry(topic, msg)
                w.write_odometry("/odometry/filtered", msg)
            elif ty == TF:
                w.write_tf(list(msg), static=topic.endswith("static"), topic=topic, t_ns=_t)
            else:
                w.write_image(topic, msg, compressed=True)


def test_a_second_odometry_and_scan_topic_give_the_same_answer_with_the_flags(
    lab: Path, lab_db: Path, tmp_path: Path
) -> None:
    """Issue 12's bar: a bag rewritten with rival topics relocalizes, with the flags that pick
    them, to the original's answer (within 0.1 m and 5 degrees); without them it says which
    flag to give."""
    from vprtool.errors import BagError
    from vprtool.pipeline.relocalize import relocalize

    src = lab / "bags" / "trial_01_static"
    both = tmp_path / "trial_01_static"
    _with_rival_topics(src, both)
    cfg = small_cfg()
    a = relocalize([src], lab / "map.yaml", tmp_path / "a", lab_db, "vpr", cfg, plots=False)[0]
    with pytest.raises(BagError, match="choose one with --scan-topic /scan"):
        relocalize([both], lab / "map.yaml", tmp_path / "x", lab_db, "vpr", cfg, plots=False)
    only_scan = small_cfg(**{"topics.scan": "/scan"})
    with pytest.raises(BagError, match="--odom-topic /odom"):
        relocalize([both], lab / "map.yaml", tmp_path / "y", lab_db, "vpr", only_scan, plots=False)
    picked = small_cfg(**{"topics.odom": "/odom", "topics.scan": "/scan"})
    b = relocalize([both], lab / "map.yaml", tmp_path / "b", lab_db, "vpr", picked, plots=False)[0]
    assert a.status == b.status == "converged"
    assert a.final_pose is not None and b.final_pose is not None
    assert math.hypot(a.final_pose.x - b.final_pose.x, a.final_pose.y - b.final_pose.y) < 0.1
    assert abs(math.remainder(a.final_pose.yaw - b.final_pose.yaw, 2 * math.pi)) < math.radians(5)
