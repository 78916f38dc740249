"""Kidnap scenario generator: a navigating robot, teleported once; odometry does not jump."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vprtool.core.geometry import angle_diff
from vprtool.errors import SimError
from vprtool.io.bags import open_bag
from vprtool.io.groundtruth import read_trajectory
from vprtool.io.maps import load_map
from vprtool.sim.kidnap_nav import RunSpec, make_kidnap_set, navigation_motion, random_free_pose
from vprtool.sim.robot import PlanningGrid, TrialSpin
from vprtool.sim.worlds import make_world

RUNS = (RunSpec("k", "static", True), RunSpec("d", "dynamic", False))


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("kn") / "set"
    make_kidnap_set(out, seed=5, runs=RUNS, duration_s=6.0, kidnap_time_s=3.0, map_source="truth")
    return out


def test_kidnap_run_contents(small: Path) -> None:
    man = json.loads((small / "manifest.json").read_text())
    assert man["kind"] == "kidnap-nav" and man["map"] == "map.yaml" and man["seed"] == 5
    k, d = man["runs"]
    assert k["kidnap_time_s"] == 3.0 and k["kidnap_pose"] is not None and d["kidnap_time_s"] is None
    grid = load_map(small / man["map"])
    gt = read_trajectory(small / k["ground_truth"], frame_id="map")
    t_rel = (gt.t_ns - gt.t_ns[0]) * 1e-9
    # The truth drives, jumps >= 3 m at the kidnap, drives on; it stays in free space.
    steps = np.hypot(*np.diff(gt.poses[:, :2], axis=0).T)
    jump = int(np.argmax(steps))
    assert steps[jump] >= 3.0 and t_rel[jump + 1] == pytest.approx(3.0)
    assert np.delete(steps, jump).max() < 0.05  # <= 0.35 m/s at 20 Hz
    assert np.all(grid.is_free(gt.poses[:, :2]))
    assert abs(float(angle_diff(gt.poses[jump + 1, 2], gt.poses[jump, 2]))) >= 0.7
    np.testing.assert_allclose(
        gt.poses[jump + 1], [k["kidnap_pose"][a] for a in ("x", "y", "yaw")], atol=1e-6
    )
    with open_bag(small / k["bag"]) as bag:
        assert set(bag.topics) == {"/scan", "/odom", "/tf", "/tf_static", "/ground_truth"}
        od = np.array([m.pose for _, _, m in bag.messages("/odom")])
        tf = bag.read_tf()
        # The robot starts localised: map -> base_link from TF equals the truth at t0.
        np.testing.assert_allclose(tf.lookup("map", "base_link", int(gt.t_ns[0])), gt.poses[0], atol=1e-9)
        scans = [s for _, _, s in bag.messages("/scan")]
    osteps = np.hypot(*np.diff(od[:, :2], axis=0).T)
    assert osteps.max() < 0.05 and osteps.sum() > 0.5  # drives, no jump in odometry
    assert scans[0].ranges.size == 360 and scans[0].frame_id == "laser"
    assert np.isfinite(scans[0].ranges).mean() > 0.8


def test_same_seed_same_runs(small: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    make_kidnap_set(again, seed=5, runs=RUNS, duration_s=6.0, kidnap_time_s=3.0, map_source="truth")
    a = (small / "truth" / "k.csv").read_text()
    b = (again / "truth" / "k.csv").read_text()
    assert a == b
    with open_bag(small / "bags" / "d") as x, open_bag(again / "bags" / "d") as y:
        rx = [s.ranges for _, _, s in x.messages("/scan")]
        ry = [s.ranges for _, _, s in y.messages("/scan")]
    assert all(np.array_equal(p, q, equal_nan=True) for p, q in zip(rx, ry, strict=True))


def test_planning_helpers() -> None:
    w = make_world("lab", np.random.default_rng(0))
    pg = PlanningGrid.from_grid(w.truth_grid(0.05), 0.1)
    rng = np.random.default_rng(1)
    p = random_free_pose(pg, rng, clearance=0.5)
    q = random_free_pose(pg, rng, away_from=np.array(p[:2]), min_dist=4.0)
    assert np.hypot(q[0] - p[0], q[1] - p[1]) >= 4.0
    m = navigation_motion(pg, 0, p, 15.0, rng)
    assert m.duration_s >= 15.0 and not m.spins
    with pytest.raises(SimError, match="away"):
        random_free_pose(pg, rng, away_from=np.array(p[:2]), min_dist=100.0)


def test_kidnap_spin_motion_truth_jumps_wheels_do_not() -> None:
    from vprtool.sim.kidnap_nav import kidnap_spin_motion

    w = make_world("lab", np.random.default_rng(0))
    pg = PlanningGrid.from_grid(w.truth_grid(0.05), 0.1)
    put = (2.0, 1.0, 0.5)
    t0 = 1_000_000_000
    m = kidnap_spin_motion(
        pg, t0, put, np.random.default_rng(3), drive_s=6.0, notice_s=2.0, spin=TrialSpin(extra_s=1.0)
    )
    assert m.kidnap_time_s == pytest.approx(6.0)
    t = t0 + np.arange(0, int(m.duration_s * 1e9), 50_000_000, dtype=np.int64)
    truth, felt = m.poses(t), m.felt(t)
    k = int(np.searchsorted(t, m.kidnap_ns))
    # before: the same; at the kidnap the truth jumps >= 3 m to the put-down pose, the wheels do not
    np.testing.assert_allclose(truth[:k], felt[:k])
    assert np.hypot(*(truth[k, :2] - truth[k - 1, :2])) >= 3.0
    np.testing.assert_allclose(truth[k], put, atol=1e-9)
    assert np.hypot(*(felt[k, :2] - felt[k - 1, :2])) < 0.05
    # after the kidnap it only turns in place: the truth stays at the put-down point
    assert np.abs(truth[k:, :2] - np.asarray(put[:2])).max() < 1e-9
    # one spin of 360 deg + 1 s at 1 rad/s, after the turn and the 2 s pause
    ((s0, s1),) = m.spins
    assert s0 > 6.0 + 2.0 and s1 > s0 + 2 * np.pi
    _, _, wz = m.state(t)
    spinning = (t - t0) * 1e-9 > s0 + 1.0
    spinning &= (t - t0) * 1e-9 < s1 - 1.0
    np.testing.assert_allclose(np.abs(wz[spinning]), 1.0, atol=1e-6)
    assert np.all(pg.clearance_at(truth[:, :2]) > 0.2)
