"""import_carmen: log → bag + map + ground truth; the real intel log gives a crisp map."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vprtool.core.geometry import se2_compose, se2_inverse, wrap_angle
from vprtool.core.grid import FREE, OCCUPIED
from vprtool.core.mapping import build_map, crispness, scan_endpoints
from vprtool.errors import BagError, RunError
from vprtool.io.bags import open_bag
from vprtool.io.carmen import CarmenLaser, flaser_geometry, iter_carmen
from vprtool.io.groundtruth import read_trajectory
from vprtool.io.maps import load_map
from vprtool.pipeline.carmen import import_carmen

# A 6 m x 4 m room with walls through 0.05 m cell centres (see tests/core/test_mapping.py).
ROOM = (0.025, 0.025, 6.025, 4.025)


def _box_ranges(pose: np.ndarray, angles: np.ndarray) -> np.ndarray:
    x, y, yaw = pose
    th = yaw + angles
    c, s = np.cos(th), np.sin(th)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (ROOM[2] - x) / c, np.where(c < 0, (ROOM[0] - x) / c, np.inf))
        ty = np.where(s > 0, (ROOM[3] - y) / s, np.where(s < 0, (ROOM[1] - y) / s, np.inf))
    return np.minimum(tx, ty)


def _poses(n: int) -> np.ndarray:
    # Drive a loop inside the room, turning as it goes.
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.column_stack([3.0 + 1.5 * np.cos(t), 2.0 + 0.8 * np.sin(t), wrap_angle(t + math.pi / 2)])


def _write_log(path: Path, n: int = 12, bad_line: int | None = None) -> np.ndarray:
    poses = _poses(n)
    a0, inc = flaser_geometry(180)
    angles = a0 + inc * np.arange(180)
    lines = [
        "# message formats defined: PARAM SYNC ODOM FLASER RLASER TRUEPOS",
        "PARAM robot_frontlaser_offset 0.0 nohost 0",
    ]
    for k, p in enumerate(poses):
        r = _box_ranges(p, angles)
        r[5] = 81.83  # a no-return marker
        t = 10.0 + 0.5 * k
        if k == 4:
            t = 10.0 + 0.5 * 3 - 0.1  # the log's clock steps back once, like intel's
        rs = " ".join(f"{v:.3f}" for v in r)
        pose = f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f}"
        lines.append(f"ODOM 0 0 0 0 0 0 {t - 0.01:.3f} pippo {t - 0.01:.3f}")
        if bad_line is not None and k == bad_line:
            rs = rs.replace(rs.split()[7], "oops", 1)
        lines.append(f"FLASER 180 {rs} {pose} {pose} {t:.3f} pippo {t:.3f}")
        lines.append("NEFF 12.5")
    path.write_text("\n".join(lines) + "\n")
    return poses


def test_import_small_log(tmp_path: Path) -> None:
    log = tmp_path / "room.log"
    poses = _write_log(log)
    out = tmp_path / "out"
    res = import_carmen(log, out, odom_noise=(0.0, 0.0, 0.0, 0.0), seed=3)
    assert res.scans == 12 and res.beams == 180 and res.retimed_scans == 1
    assert res.fov_deg == pytest.approx(180.0) and res.first_beam_deg == pytest.approx(-90.0)
    assert res.no_return_beams == 12
    assert res.bag == (out / "room").resolve() and res.map_yaml.exists() and res.summary.exists()
    summary = json.loads(res.summary.read_text())
    assert summary["scans"] == 12 and summary["files"]["bag"] == "room"

    with open_bag(res.bag) as bag:
        counts = {k: v.count for k, v in bag.topics.items()}
        assert counts == {"/scan": 12, "/odom": 12, "/tf": 12, "/tf_static": 1, "/ground_truth": 12}
        tf = bag.read_tf()
        stamps = []
        for _, t, s in bag.messages("/scan"):
            stamps.append(t)
            assert s.frame_id == "laser" and s.ranges.size == 180
            assert np.isinf(s.ranges[5]) and s.angle_min == pytest.approx(-math.pi / 2)
        assert np.all(np.diff(stamps) > 0)
        odoms = [m for _, _, m in bag.messages("/odom")]
        gts = [m for _, _, m in bag.messages("/ground_truth")]
        for k, (o, g) in enumerate(zip(odoms, gts, strict=True)):
            np.testing.assert_allclose(g.pose[:2], poses[k, :2], atol=1e-6)
            # map -> base_link through the TF tree is the corrected pose.
            np.testing.assert_allclose(tf.lookup("map", "laser", o.t_ns), g.pose, atol=1e-9)
            # Without noise the odometry is the corrected motion relative to the first pose.
            rel = se2_compose(se2_inverse(poses[0]), poses[k])
            np.testing.assert_allclose(o.pose[:2], rel[:2], atol=1e-6)
            assert abs(float(wrap_angle(o.yaw - rel[2]))) < 1e-6

    grid = load_map(res.map_yaml)
    assert grid.value_at([[3.0, 2.0]])[0] == FREE
    assert np.all(grid.value_at([[0.025, 2.0], [6.025, 2.0], [3.0, 0.025], [3.0, 4.025]]) == OCCUPIED)
    assert res.crispness > 0.98
    gt = read_trajectory(res.ground_truth, frame_id="map")
    assert len(gt) == 12
    np.testing.assert_allclose(gt.poses[:, :2], poses[:, :2], atol=1e-5)


def test_seeded_drift(tmp_path: Path) -> None:
    log = tmp_path / "room.log"
    _write_log(log)

    def odom(out: str, seed: int) -> np.ndarray:
        r = import_carmen(log, tmp_path / out, odom_noise=(0.05, 0.05, 0.05, 0.05), seed=seed)
        with open_bag(r.bag) as bag:
            return np.array([m.pose for _, _, m in bag.messages("/odom")])

    a, b, c = odom("a", 1), odom("b", 1), odom("c", 2)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    # Drift grows along the run but stays plausible for wheel odometry (metres, not tens).
    assert 0 < np.abs(a[-1, :2] - c[-1, :2]).max() < 1.5


def test_refusals_leave_nothing(tmp_path: Path) -> None:
    log = tmp_path / "room.log"
    _write_log(log, bad_line=6)
    out = tmp_path / "out"
    with pytest.raises(BagError, match="not a number"):
        import_carmen(log, out)
    assert not out.exists()
    full = tmp_path / "full"
    full.mkdir()
    (full / "x").write_text("keep")
    _write_log(log)
    with pytest.raises(RunError, match="not empty"):
        import_carmen(log, full)
    assert (full / "x").read_text() == "keep"
    with pytest.raises(RunError, match="odometry noise"):
        import_carmen(log, tmp_path / "o2", odom_noise=(0.1, -1.0, 0.0, 0.0))
    empty = tmp_path / "empty.log"
    empty.write_text("PARAM a b\n")
    with pytest.raises(BagError, match="no FLASER"):
        import_carmen(empty, tmp_path / "o3")


# ------------------------------------------------------------------------------ real data


@pytest.fixture(scope="module")
def intel_log(datasets: Path) -> Path:
    p = datasets / "carmen" / "intel-corrected.log.gz"
    if not p.exists():
        pytest.skip(f"{p} not found")
    return p


def test_intel_import_is_crisp_and_reads_back(intel_log: Path, tmp_path: Path) -> None:
    res = import_carmen(intel_log, tmp_path / "intel", seed=0)
    assert res.scans == 910 and res.beams == 180
    # Measured 0.966 with 180° / first beam at -90°; wrong geometries give <= 0.70.
    assert res.crispness >= 0.93
    grid = load_map(res.map_yaml)
    assert grid.resolution == 0.05 and 0.015 < grid.fractions()["occupied"] < 0.04
    with open_bag(res.bag) as bag:
        assert bag.topics["/scan"].count == 910
        _, _, s = next(bag.messages("/scan"))
        assert s.angle_increment == pytest.approx(math.radians(1.0), rel=1e-6)


def test_intel_beam_geometry(intel_log: Path) -> None:
    P, R = [], []
    for rec in iter_carmen(intel_log, kinds=("FLASER",)):
        assert isinstance(rec, CarmenLaser)
        P.append(rec.pose)
        R.append(rec.ranges)
    poses, ranges = np.asarray(P), np.asarray(R, dtype=np.float64)

    def crisp(angles: np.ndarray) -> float:
        g = build_map(poses, angles, ranges)
        return crispness(g, scan_endpoints(poses, angles, ranges, 30.0))

    a0, inc = flaser_geometry(180)
    right = a0 + inc * np.arange(180)
    c_right = crisp(right)
    c_mirror = crisp(right[::-1].copy())
    c_shift = crisp(right + math.radians(5.0))
    assert c_right > 0.95
    assert c_mirror < 0.1
    assert c_shift < 0.6
