"""Topic and frame resolution: auto-detection, several candidates, wrong types, TF odometry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vprtool.config import FramesConfig, TopicsConfig
from vprtool.core.types import Image, LaserScan, Odometry, Transform
from vprtool.errors import BagError
from vprtool.io.bags import BagWriter, open_bag
from vprtool.io.roles import resolve_frames, resolve_topics

S = 1_000_000_000
T0 = 1_700_000_000 * S


def _write(
    path: Path,
    odom_topics: tuple[str, ...] = ("/odom",),
    scans: tuple[str, ...] = ("/scan",),
    tf: bool = True,
) -> Path:
    rgb = np.zeros((8, 8, 3), np.uint8)
    with BagWriter(path, "mcap") as bag:
        if tf:
            bag.write_tf([Transform(T0, "base_footprint", "laser", -0.1, 0, 3.14159)], static=True)
        for k in range(3):
            t = T0 + k * S // 10
            for topic in odom_topics:
                bag.write_odometry(topic, Odometry(t, "odom", "base_footprint", 0.01 * k, 0, 0))
            if tf:
                bag.write_tf([Transform(t, "odom", "base_footprint", 0.01 * k, 0, 0)])
            for topic in scans:
                bag.write_scan(topic, LaserScan(t, "laser", -1, 0.5, 0.1, 5, np.ones(5, np.float32)))
            bag.write_image("/cam/compressed", Image(t, "cam_link", rgb))
    return path


def test_auto_detects_one_topic_per_role_and_frames_from_headers(tmp_path: Path) -> None:
    with open_bag(_write(tmp_path / "b")) as bag:
        t = resolve_topics(bag, TopicsConfig())
        assert (t.scan, t.odom, t.image, t.odom_from_tf) == ("/scan", "/odom", "/cam/compressed", False)
        f = resolve_frames(bag, FramesConfig(), t)
        assert (f.map, f.odom, f.base, f.laser, f.camera) == (
            "map",
            "odom",
            "base_footprint",
            "laser",
            "cam_link",
        )
        # BagInfo works as well as the reader
        assert resolve_topics(bag.info(), TopicsConfig(), need=("scan",)).scan == "/scan"
        assert f.sources["base"] == "child_frame_id of /odom"


def test_two_odometry_topics_list_both_and_the_flag(tmp_path: Path) -> None:
    with open_bag(_write(tmp_path / "b", odom_topics=("/odom", "/odometry/filtered"))) as bag:
        with pytest.raises(BagError) as e:
            resolve_topics(bag, TopicsConfig())
        msg = str(e.value)
        assert "/odom, /odometry/filtered" in msg and "--odom-topic /odom" in msg
        t = resolve_topics(bag, TopicsConfig(odom="/odometry/filtered"))
        assert t.odom == "/odometry/filtered"


def test_two_scan_topics_and_wrong_or_missing_given_topics(tmp_path: Path) -> None:
    with open_bag(_write(tmp_path / "b", scans=("/scan", "/scan_rear"))) as bag:
        with pytest.raises(
            BagError, match="several laser scan topics .*/scan, /scan_rear.*--scan-topic /scan"
        ):
            resolve_topics(bag, TopicsConfig(), need=("scan",))
        with pytest.raises(
            BagError, match="/odom .* is a nav_msgs/msg/Odometry, not a laser scan topic.*--scan-topic"
        ):
            resolve_topics(bag, TopicsConfig(scan="/odom"), need=("scan",))
        with pytest.raises(BagError, match="topic /nope is not in .*--image-topic"):
            resolve_topics(bag, TopicsConfig(image="/nope"), need=("image",))


def test_no_odometry_topic_falls_back_to_tf_and_says_so(tmp_path: Path) -> None:
    with open_bag(_write(tmp_path / "b", odom_topics=())) as bag:
        t = resolve_topics(bag, TopicsConfig())
        assert t.odom is None and t.odom_from_tf
        assert any("using TF odom→base" in n for n in t.notes)
        f = resolve_frames(bag, FramesConfig(), t, bag.read_tf())
        assert f.base == "base_footprint" and f.sources["base"].startswith("TF odom")
        # a given base frame wins
        assert resolve_frames(bag, FramesConfig(base="/base_link"), t).base == "base_link"
    with open_bag(_write(tmp_path / "c", odom_topics=(), tf=False)) as bag:
        with pytest.raises(BagError, match="needs a nav_msgs/msg/Odometry topic or TF odom→base"):
            resolve_topics(bag, TopicsConfig())
        with pytest.raises(BagError, match="no laser scan topic|no /tf topic"):
            resolve_topics(bag, TopicsConfig(odom="tf"))


def test_bag_info_prints_the_tf_tree_and_roles(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from vprtool.cli import main

    path = _write(tmp_path / "b", odom_topics=("/odom", "/odometry/filtered"))
    assert main(["bag", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "base_footprint → laser  static" in text
    assert "odom → base_footprint  dynamic 10.0 Hz" in text
    assert "choose one with --odom-topic /odom" in text  # the odometry role needs a choice
    assert (
        main(["bag", "info", str(path), "--odom-topic", "/odometry/filtered", "--base-frame", "base_link"])
        == 0
    )
    text = capsys.readouterr().out
    assert "odom   topic  /odometry/filtered" in text
    assert "base   frame  base_link  (given)" in text and "laser  frame  laser  (header of /scan)" in text


def test_initial_pose_from_tf_at_the_first_scan_or_the_first_map_odom_stamp() -> None:
    from vprtool.core.tf import TfBuffer
    from vprtool.core.types import Transform
    from vprtool.errors import RunError
    from vprtool.io.roles import initial_pose_from_tf

    buf = TfBuffer(tolerance_ns=0)
    for t in (0, 10, 20):
        buf.add(Transform(t, "odom", "base_link", 0.1 * t, 0.0, 0.0))
    with pytest.raises(RunError, match="--initial-pose"):
        initial_pose_from_tf(buf, 0, "map", "base_link")  # no map frame at all
    buf.add(Transform(10, "map", "odom", 1.0, 2.0, 0.0))
    buf.add(Transform(20, "map", "odom", 1.0, 2.0, 0.0))
    pose, t = initial_pose_from_tf(buf, 0, "map", "base_link")  # map→odom starts later
    assert t == 10 and pose == pytest.approx((2.0, 2.0, 0.0))
    pose, t = initial_pose_from_tf(buf, 20, "map", "base_link")
    assert t == 20 and pose == pytest.approx((3.0, 2.0, 0.0))
