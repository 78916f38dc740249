"""Ground-truth readers and writers: Vicon Tracker CSV, timestamped CSV, TUM."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vprtool.core.trajectory import Trajectory
from vprtool.errors import GroundTruthError
from vprtool.io.groundtruth import (
    detect_format,
    read_trajectory,
    sidecar_path,
    write_timestamped_csv,
    write_tum,
    write_vicon_tracker_csv,
)

T0 = 1_700_000_123_000_000_000

VICON = """Objects
100
,,Global Angle robot:robot,,,Global Translation robot:robot,,
Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ
,,deg,deg,deg,mm,mm,mm
1,0,0,0,90,1000,-2000,420
2,0,0,0,91,1010,-2000,420
3,0,,,,,,
4,0,0,0,-179.5,1030.5,-1990.25,421
"""


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_vicon_tracker_sample_mm_deg_and_sidecar(tmp_path: Path) -> None:
    p = _write(tmp_path / "run.csv", VICON)
    sidecar_path(p).write_text(json.dumps({"start_time_ns": T0}))
    assert detect_format(p) == "vicon-tracker"
    tr = read_trajectory(p)
    # Frame 3 (object not tracked) is skipped; frames are 10 ms apart from the start time.
    assert tr.t_ns.tolist() == [T0, T0 + 10_000_000, T0 + 30_000_000]
    np.testing.assert_allclose(tr.poses[:, :2], [[1.0, -2.0], [1.01, -2.0], [1.0305, -1.99025]], atol=1e-12)
    np.testing.assert_allclose(tr.poses[:, 2], np.radians([90.0, 91.0, -179.5]), atol=1e-12)
    assert tr.frame_id == "vicon"


def test_vicon_start_time_from_caller_or_error(tmp_path: Path) -> None:
    p = _write(tmp_path / "run.csv", VICON)
    with pytest.raises(GroundTruthError, match="start time"):
        read_trajectory(p)
    tr = read_trajectory(p, gt_start_ns=5_000_000_000)
    assert tr.start_ns == 5_000_000_000
    # gt_start_ns wins over a sidecar.
    sidecar_path(p).write_text(json.dumps({"start_time_ns": T0}))
    assert read_trajectory(p, gt_start_ns=7).start_ns == 7


def test_vicon_euler_xyz_with_tilt_and_helical(tmp_path: Path) -> None:
    # Euler XYZ (R = Rx Ry Rz) with a small tilt: yaw is the heading of the body x axis.
    rx, ry, rz = 2.0, -3.0, 30.0
    text = VICON.splitlines()[:5] + [f"1,0,{rx},{ry},{rz},0,0,0"]
    p = _write(tmp_path / "e.csv", "\n".join(text) + "\n")
    yaw = read_trajectory(p, gt_start_ns=0).poses[0, 2]
    a, b, c = np.radians([rx, ry, rz])
    rxm = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    rym = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rzm = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    r = rxm @ rym @ rzm
    assert yaw == pytest.approx(math.atan2(r[1, 0], r[0, 0]), abs=1e-12)
    # Helical: rotation vector (degrees) about z only is a plain yaw.
    text = VICON.splitlines()[:5] + ["1,0,0,0,45,0,0,0"]
    p = _write(tmp_path / "h.csv", "\n".join(text) + "\n")
    assert read_trajectory(p, rotation="helical", gt_start_ns=0).poses[0, 2] == pytest.approx(np.pi / 4)
    # A rotation vector tilted out of the plane: compare with Rodrigues by hand.
    text = VICON.splitlines()[:5] + ["1,0,10,0,80,0,0,0"]
    p = _write(tmp_path / "h2.csv", "\n".join(text) + "\n")
    v = np.radians([10.0, 0.0, 80.0])
    th = np.linalg.norm(v)
    k = v / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rr = np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx
    got = read_trajectory(p, rotation="helical", gt_start_ns=0).poses[0, 2]
    assert got == pytest.approx(math.atan2(rr[1, 0], rr[0, 0]), abs=1e-12)


def test_vicon_second_object_by_name(tmp_path: Path) -> None:
    text = """Objects
100
,,Global Angle a:a,,,Global Translation a:a,,,Global Angle robot:robot,,,Global Translation robot:robot,,
Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ,RX,RY,RZ,TX,TY,TZ
,,deg,deg,deg,mm,mm,mm,deg,deg,deg,mm,mm,mm
1,0,0,0,0,1,2,3,0,0,10,500,600,0
"""
    p = _write(tmp_path / "two.csv", text)
    assert read_trajectory(p, gt_start_ns=0).poses[0, 0] == pytest.approx(0.001)
    tr = read_trajectory(p, gt_start_ns=0, object_name="robot")
    np.testing.assert_allclose(tr.poses[0], [0.5, 0.6, np.radians(10.0)])
    with pytest.raises(GroundTruthError, match="no object 'nope'"):
        read_trajectory(p, gt_start_ns=0, object_name="nope")


def test_timestamped_quaternion_ns(tmp_path: Path) -> None:
    p = _write(
        tmp_path / "ts.csv",
        "time_ns,x,y,z,qx,qy,qz,qw\n"
        f"{T0},1.0,2.0,0.4,0,0,0.7071067811865476,0.7071067811865476\n"
        f"{T0 + 1},1.5,2.5,0.4,0,0,0,1\n",
    )
    assert detect_format(p) == "timestamped"
    tr = read_trajectory(p)
    assert tr.t_ns.tolist() == [T0, T0 + 1]
    np.testing.assert_allclose(tr.poses, [[1.0, 2.0, np.pi / 2], [1.5, 2.5, 0.0]], atol=1e-12)


def test_timestamped_seconds_yaw_and_name_detection(tmp_path: Path) -> None:
    # 'time' in seconds (epoch magnitude), exact decimal parsing to the nanosecond.
    p = _write(tmp_path / "s.csv", "time,x,y,yaw\n1700000000.123456789,0,0,0.5\n1700000000.2,1,0,-0.5\n")
    tr = read_trajectory(p)
    assert tr.t_ns.tolist() == [1_700_000_000_123_456_789, 1_700_000_000_200_000_000]
    np.testing.assert_allclose(tr.poses[:, 2], [0.5, -0.5])
    # 'timestamp' holding nanoseconds is recognised by magnitude; 't' relative seconds too.
    p = _write(tmp_path / "n.csv", f"timestamp,x,y,yaw\n{T0},0,0,0\n")
    assert read_trajectory(p).start_ns == T0
    p = _write(tmp_path / "r.csv", "t,x,y,yaw\n0.5,0,0,0\n1.25,0,0,0\n")
    assert read_trajectory(p).t_ns.tolist() == [500_000_000, 1_250_000_000]
    p = _write(tmp_path / "ms.csv", "time_ms,x,y,yaw\n1500,0,0,0\n")
    assert read_trajectory(p).start_ns == 1_500_000_000


def test_tum(tmp_path: Path) -> None:
    p = _write(
        tmp_path / "t.txt",
        "# timestamp tx ty tz qx qy qz qw\n1700000000.5 1 2 0 0 0 1 0\n1700000001.000000001 2 3 0 0 0 0 1\n",
    )
    assert detect_format(p) == "tum"
    tr = read_trajectory(p)
    assert tr.t_ns.tolist() == [1_700_000_000_500_000_000, 1_700_000_001_000_000_001]
    np.testing.assert_allclose(tr.poses, [[1, 2, np.pi], [2, 3, 0]], atol=1e-12)


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("cols.csv", "time_ns,x,y,yaw\n1,0,0,0\n2,0,0\n", "line 3: has 3 columns"),
        ("num.csv", "time_ns,x,y,yaw\n1,0,0,0\n2,abc,0,0\n", "line 3: column 'x' holds 'abc'"),
        ("dec.csv", "time_ns,x,y,yaw\n5,0,0,0\n4,0,0,0\n", "line 3: .*strictly increasing"),
        ("empty.csv", "", "is empty"),
        ("hdr.csv", "1,2,3,4\n", "no header row"),
        ("notime.csv", "a,x,y,yaw\n1,0,0,0\n", "no time column"),
        ("tum.txt", "1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 1\n", "line 2: has 6 values"),
        ("vic.csv", VICON.replace("1010", "1o10"), "line 7: column 'TX'"),
        ("vicdec.csv", VICON.replace("\n4,0,", "\n1,0,"), "line 9: frame 1 does not come after"),
    ],
)
def test_malformed_files_name_the_line(tmp_path: Path, name: str, text: str, match: str) -> None:
    p = _write(tmp_path / name, text)
    with pytest.raises(GroundTruthError, match=match):
        read_trajectory(p, gt_start_ns=0)


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(GroundTruthError, match="does not exist"):
        read_trajectory(tmp_path / "nope.csv")
    with pytest.raises(GroundTruthError, match="is a folder"):
        read_trajectory(tmp_path)


def _traj(n: int = 50) -> Trajectory:
    t = T0 + 10_000_000 * np.arange(n, dtype=np.int64)
    s = np.linspace(0.0, 1.0, n)
    return Trajectory(t, np.stack([3 * s - 1.2345678, np.sin(4 * s), np.pi * np.sin(7 * s)], axis=1))


def test_writers_round_trip(tmp_path: Path) -> None:
    tr = _traj()
    for path, kw in (
        (write_timestamped_csv(tmp_path / "a.csv", tr, z=0.42), {}),
        (write_tum(tmp_path / "a.tum", tr), {}),
        (write_vicon_tracker_csv(tmp_path / "v.csv", tr, object_name="kobuki", z=0.42), {}),
    ):
        back = read_trajectory(path, **kw)
        assert back.t_ns.tolist() == tr.t_ns.tolist()
        # Files keep 10 µm (CSV, TUM: 1 µm; Vicon: 1 µm in mm) and about 1e-7 rad.
        np.testing.assert_allclose(back.poses[:, :2], tr.poses[:, :2], atol=6e-6)
        d = np.angle(np.exp(1j * (back.poses[:, 2] - tr.poses[:, 2])))
        assert np.max(np.abs(d)) < 1e-6
    meta = json.loads(sidecar_path(tmp_path / "v.csv").read_text())
    assert meta == {"start_time_ns": T0, "frame_rate": 100, "object": "kobuki"}
    head = (tmp_path / "v.csv").read_text().splitlines()[:5]
    assert head[0] == "Objects" and head[1] == "100"
    assert head[3] == "Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ" and head[4] == ",,deg,deg,deg,mm,mm,mm"


def test_vicon_writer_needs_the_frame_grid(tmp_path: Path) -> None:
    tr = Trajectory(np.array([0, 3_000_000], dtype=np.int64), np.zeros((2, 3)))
    with pytest.raises(GroundTruthError, match="100 Hz"):
        write_vicon_tracker_csv(tmp_path / "v.csv", tr)
