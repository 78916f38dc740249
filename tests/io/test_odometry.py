"""The one odometry track: topic or TF, the alignment rule, clocks going backwards."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vprtool.core.types import LaserScan, Odometry, Transform
from vprtool.errors import BagError
from vprtool.io.bags import BagWriter, open_bag
from vprtool.io.odometry import ODOM_TOLERANCE_NS, OdomTrack, read_odometry, scans, scans_with_odometry

S = 1_000_000_000
T0 = 1_700_000_000 * S


def _odom_bag(path: Path, stamps: list[int], records: list[int] | None = None, tf: bool = False) -> Path:
    with BagWriter(path, "mcap") as bag:
        for i, t in enumerate(stamps):
            rec = records[i] if records else t
            o = Odometry(t, "odom", "base_footprint", 0.1 * i, 0.0, 0.05 * i)
            bag.write_message("/odom", "nav_msgs/msg/Odometry", rec, bag.ros.odometry("/odom", o))
            if tf:
                bag.write_tf([Transform(t, "odom", "base_footprint", 0.1 * i, 0.0, 0.05 * i)], t_ns=rec)
    return path


def test_interpolates_and_refuses_gaps_and_ends() -> None:
    t = np.array([0, 100, 200, 1000, 1100], np.int64) * 1_000_000  # ms → ns, a 0.8 s dropout
    p = np.array([[0, 0, 0], [1, 0, 0.1], [2, 0, 0.2], [3, 0, 3.1], [4, 0, -3.1]], float)
    tr = OdomTrack(t, p, "test", "odom", "base")
    np.testing.assert_allclose(tr.at(150_000_000)[0], [1.5, 0, 0.15])
    # shortest arc across +-pi
    assert abs(tr.at(1_050_000_000)[0, 2]) == pytest.approx(math.pi, abs=1e-9)
    # the dropout: 0.2 s after the last sample before it is still covered, the middle is not
    assert tr.at_or_none(400_000_000) is not None
    assert tr.at_or_none(600_000_000) is None
    assert tr.at_or_none(-ODOM_TOLERANCE_NS - 1) is None
    np.testing.assert_allclose(tr.at_or_none(1_100_000_000 + ODOM_TOLERANCE_NS), [4, 0, -3.1])
    with pytest.raises(BagError, match="no odometry .*within 0.2 s"):
        tr.at([100_000_000, 600_000_000])
    with pytest.raises(ValueError):  # what deskew catches
        tr.at(600_000_000)


def test_topic_and_tf_give_the_same_track(tmp_path: Path) -> None:
    stamps = [T0 + k * S // 20 for k in range(20)]
    path = _odom_bag(tmp_path / "b", stamps, tf=True)
    with open_bag(path) as bag:
        a = read_odometry(bag, "/odom", "odom", "base_footprint")
        b = read_odometry(bag, None, "odom", "/base_footprint")
    assert a.source == "topic /odom" and b.source == "TF odom→base_footprint"
    np.testing.assert_array_equal(a.t_ns, b.t_ns)
    np.testing.assert_allclose(a.poses, b.poses, atol=1e-12)
    with open_bag(path) as bag, pytest.raises(BagError, match="--base-frame"):
        read_odometry(bag, None, "odom", "base_link")


def test_backward_stamps_are_counted_and_receive_time_avoids_them(tmp_path: Path) -> None:
    # the driver's clock jumps back 1 s halfway; the recorder's clock does not
    rec = [T0 + k * S // 10 for k in range(20)]
    stamps = [t if k < 10 else t - S for k, t in enumerate(rec)]
    with open_bag(_odom_bag(tmp_path / "b", stamps, rec)) as bag:
        hdr = read_odometry(bag, "/odom", "odom", "base_footprint", "header")
        rcv = read_odometry(bag, "/odom", "odom", "base_footprint", "receive")
    assert hdr.out_of_order == 9  # after the jump: 9 behind the latest stamp, the 10th equal to it
    assert hdr.duplicates == 10  # and lands on the stamp of one before the jump
    assert "went backwards" in hdr.report() and "frames.time_source=receive" in hdr.report()
    assert rcv.out_of_order == 0 and rcv.report() == "" and len(rcv) == 20


def test_scans_get_their_timing_and_odometry(tmp_path: Path) -> None:
    path = tmp_path / "b"
    with BagWriter(path, "mcap") as bag:
        for k in range(40):
            t = T0 + k * S // 20
            bag.write_odometry("/odom", Odometry(t, "odom", "base_link", 0.0, 0.0, 0.02 * k))
            if k % 4 == 0:
                bag.write_scan(
                    "/scan", LaserScan(t + 1000, "laser", -3.0, 0.1, 0.1, 8, np.ones(60, np.float32))
                )
    with open_bag(path) as bag:
        tr = read_odometry(bag, "/odom", "odom", "base_link")
        out = list(scans_with_odometry(bag, "/scan", tr))
        rec = list(scans(bag, "/scan", "receive"))
    assert len(out) == 10
    for t, pose, s in out:
        assert pose is not None and s.t_ns == t
        assert s.scan_time == pytest.approx(0.2) and s.time_increment == pytest.approx(
            0.1 / (2 * math.pi) * 0.2
        )
    k = 4
    assert out[1][1][2] == pytest.approx(0.02 * k + 0.02 * 1000 / (S / 20), rel=1e-6)
    assert rec[0][0] == T0 + 1000
