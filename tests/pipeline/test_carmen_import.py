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


# ------------------------------------------------------------------------------ issue 17 / 18


def _plain_log(path: Path, stamps: list[float], poses: np.ndarray | None = None) -> np.ndarray:
    p = _poses(len(stamps)) if poses is None else poses
    a0, inc = flaser_geometry(180)
    angles = a0 + inc * np.arange(180)
    lines = []
    for t, q in zip(stamps, p, strict=True):
        rs = " ".join(f"{v:.3f}" for v in _box_ranges(q, angles))
        pose = f"{q[0]:.6f} {q[1]:.6f} {q[2]:.6f}"
        lines.append(f"FLASER 180 {rs} {pose} {pose} {t:.6g} pippo {t:.6g}")
    path.write_text("\n".join(lines) + "\n")
    return p


def test_degenerate_stamps_are_retimed_at_the_nominal_rate_with_a_note(tmp_path: Path) -> None:
    # 6 significant digits of a Unix time (1.07108e+09): 12 scans share two stamps 10000 s apart
    stamps = [1071080000.0] * 7 + [1071090000.0] * 5
    log = tmp_path / "deg.log"
    _plain_log(log, stamps)
    res = import_carmen(log, tmp_path / "out", scan_rate_hz=4.0)
    assert res.nominal_rate_hz == 4.0 and res.retimed_scans == 10
    assert math.isclose(res.duration_s, 11 / 4.0)
    assert any("10 of 12 scan stamps repeat" in n and "4 Hz" in n for n in res.notes)
    with open_bag(res.bag) as bag:
        t = [ts for _, ts, _ in bag.messages("/scan")]
    assert np.all(np.diff(t) == 250_000_000)
    # a clean log keeps its own stamps
    clean = tmp_path / "clean.log"
    _plain_log(clean, [10.0 + 0.3 * k for k in range(12)])
    res2 = import_carmen(clean, tmp_path / "out2")
    assert res2.nominal_rate_hz is None and math.isclose(res2.duration_s, 3.3)
    with pytest.raises(RunError, match="--scan-rate"):
        import_carmen(clean, tmp_path / "out3", scan_rate_hz=0.0)


def test_one_huge_jump_is_an_error_naming_the_line_not_a_hang(tmp_path: Path) -> None:
    # issue 17: x = 1e7 made synthesize_odometry build 2e8 sub-steps; within the coordinate
    # range (here 5e4 m) the jump check still stops it at once
    poses = _poses(12)
    poses[6, 0] = 5.0e4
    log = tmp_path / "jump.log"
    _plain_log(log, [10.0 + 0.3 * k for k in range(12)], poses)
    with pytest.raises(
        BagError, match=r"line 7: the FLASER pose jumps 5e\+04 m from line 6.*--skip-malformed"
    ):
        import_carmen(log, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    res = import_carmen(log, tmp_path / "out", skip_malformed=True)
    assert res.scans == 11 and res.skipped_lines == 1
    assert any("1 scan(s) whose pose jumps" in n for n in res.notes)


def test_cli_flags_named_in_the_hints_exist(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from vprtool.cli import main

    poses = _poses(12)
    poses[6, 0] = 5.0e4
    log = tmp_path / "jump.log"
    _plain_log(log, [1071080000.0] * 12, poses)
    assert main(["import", "carmen", str(log), "--out", str(tmp_path / "a")]) == 1
    err = capsys.readouterr()
    assert "--skip-malformed" in err.err + err.out
    code = main(
        ["import", "carmen", str(log), "--out", str(tmp_path / "b"), "--skip-malformed", "--scan-rate", "2"]
    )
    text = " ".join(capsys.readouterr().out.split())  # the console wraps long lines
    assert code == 0 and "retimed at the nominal 2 Hz" in text and "jumps more than 50 m" in text
