"""Sensor mounts from TF: static, dynamic at the scan stamp, chained, upside down, missing."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vprtool.core.types import LaserScan, Transform
from vprtool.errors import ConfigError, TfError
from vprtool.io.bags import BagWriter, open_bag
from vprtool.io.mounts import (
    Mount,
    apply_laser_mount,
    camera_yaw,
    filter_laser_pose,
    laser_mount,
    mount_tf_from_bag,
    parse_pose,
)

S = 1_000_000_000
T0 = 1_700_000_000 * S


def _bag(
    tmp_path: Path, static: list[Transform], dynamic: list[Transform] | None = None, fmt: str = "mcap"
) -> Path:
    path = tmp_path / ("b.bag" if fmt == "ros1" else "b")
    with BagWriter(path, fmt) as bag:
        bag.write_tf(static, static=True, t_ns=T0)
        for tf in dynamic or []:
            bag.write_tf([tf])
    return path


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_static_mount_chained_through_base_link(tmp_path: Path, fmt: str) -> None:
    path = _bag(
        tmp_path,
        [
            Transform(T0, "base_footprint", "base_link", 0.0, 0.0, 0.0, 0.1),
            Transform(T0, "base_link", "laser", -0.1, 0.05, math.pi, 0.2),
        ],
        fmt=fmt,
    )
    with open_bag(path) as bag:
        tf = mount_tf_from_bag(bag)
    m = laser_mount(tf, "base_footprint", "laser", T0 + 5 * S, None)
    assert (m.x, m.y) == pytest.approx((-0.1, 0.05))
    assert abs(m.yaw) == pytest.approx(math.pi)
    assert not m.flipped and m.source == "tf_static"


def test_dynamic_mount_is_taken_at_the_scan_stamp(tmp_path: Path) -> None:
    # a laser on a turntable: yaw 0 at T0, 1 rad at T0 + 1 s
    dyn = [Transform(T0 + k * S // 10, "base_link", "laser", 0.2, 0.0, 0.1 * k) for k in range(11)]
    path = _bag(tmp_path, [Transform(T0, "base_link", "camera", 0.1, 0.0, 0.5)], dyn)
    with open_bag(path) as bag:
        tf = mount_tf_from_bag(bag)
    m = laser_mount(tf, "base_link", "laser", T0 + S // 2 + S // 20, None)
    assert m.yaw == pytest.approx(0.55)
    assert m.source == "tf"
    assert camera_yaw(tf, "base_link", "camera", T0, None) == pytest.approx(0.5)


def test_upside_down_laser_mirrors_its_beams(tmp_path: Path) -> None:
    path = _bag(tmp_path, [Transform(T0, "base_link", "laser", 0.1, 0.0, 0.3, 0.2, flipped=True)])
    with open_bag(path) as bag:
        tf = mount_tf_from_bag(bag)
    m = laser_mount(tf, "base_link", "laser", T0, None)
    assert m.flipped and m.yaw == pytest.approx(0.3)
    scan = LaserScan(T0, "laser", -0.5, 0.25, 0.1, 10.0, np.ones(5, np.float32), 0.5)
    out = apply_laser_mount(scan, m)
    # beam at +a in an upside-down laser points at yaw - a in the base frame
    np.testing.assert_allclose(out.angles(), 0.3 - scan.angles())
    np.testing.assert_array_equal(filter_laser_pose(m), [0.1, 0.0, 0.0])
    # an upright laser facing backwards: beams rotate by pi, no mirroring
    back = apply_laser_mount(scan, Mount(0, 0, math.pi))
    np.testing.assert_allclose(back.angles(), math.pi + scan.angles())


def test_flipped_compose_and_inverse() -> None:
    a = Mount(1.0, 2.0, 0.7, True)
    b = Mount(0.3, -0.4, 0.2, False)
    ab = a.compose(b)

    # check against 3x3 matrices with the reflection diag(1, -1)
    def mat(m: Mount) -> np.ndarray:
        c, s = math.cos(m.yaw), math.sin(m.yaw)
        r = np.array([[c, -s], [s, c]]) @ np.diag([1.0, -1.0 if m.flipped else 1.0])
        out = np.eye(3)
        out[:2, :2], out[:2, 2] = r, (m.x, m.y)
        return out

    np.testing.assert_allclose(mat(ab), mat(a) @ mat(b), atol=1e-12)
    np.testing.assert_allclose(mat(a.inverse()), np.linalg.inv(mat(a)), atol=1e-12)
    np.testing.assert_allclose(mat(b.inverse()), np.linalg.inv(mat(b)), atol=1e-12)


def test_missing_transform_is_an_error_naming_both_frames_and_the_override(tmp_path: Path) -> None:
    path = _bag(tmp_path, [Transform(T0, "base_link", "camera", 0.1, 0.0, 0.0)])
    with open_bag(path) as bag:
        tf = mount_tf_from_bag(bag)
    with pytest.raises(TfError) as e:
        laser_mount(tf, "base_footprint", "laser", T0, None)
    msg = str(e.value)
    assert "base_footprint→laser" in msg and "--set frames.laser_pose=x,y,yaw" in msg
    # the override wins, with no TF at all
    m = laser_mount(None, "base_footprint", "laser", T0, "0.1,-0.2,3.14159")
    assert m.source == "config" and (m.x, m.y, m.yaw) == pytest.approx((0.1, -0.2, 3.14159))
    assert parse_pose("0,0,0,flipped", "laser_pose").flipped
    with pytest.raises(ConfigError, match="frames.laser_pose"):
        parse_pose("1,2", "laser_pose")
    # a scan in the base frame itself needs no mount
    assert laser_mount(None, "base_link", "/base_link", T0, None).source == "same frame"


def test_prepare_scan_cleans_and_mounts() -> None:
    from vprtool.io.mounts import prepare_scan

    r = np.array([1.0, 0.0, np.inf, 0.05, 2.0], np.float32)
    scan = LaserScan(T0, "laser", 1.0, -0.5, 0.0, 10.0, r, -1.0)  # range_min 0: a 0 is still no return
    out = prepare_scan(scan, Mount(0.2, 0.0, math.pi, True))
    np.testing.assert_array_equal(np.isnan(out.ranges), [False, True, True, False, False])
    np.testing.assert_allclose(out.angles(), math.pi - scan.angles())
    assert out.ranges.dtype == np.float32 and scan.ranges[1] == 0.0  # the input is not changed
