"""``--mode scan`` end to end on bags written for the purpose: a spin in a room with one
answer, a spin in a corridor with two."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tests.core.test_globalmatch import room
from vprtool.config import load_config
from vprtool.core.geometry import angle_diff
from vprtool.core.grid import OccupancyGrid
from vprtool.core.raycast import raycast
from vprtool.core.types import LaserScan, Odometry
from vprtool.errors import ConfigError, RunError
from vprtool.io.bags import BagWriter
from vprtool.io.maps import save_map
from vprtool.pipeline.scanmode import scan_relocalize

T0 = 1_000_000_000_000


def corridor() -> OccupancyGrid:
    """A closed 16 m x 2 m corridor (x 1..17, y 1..3): a half turn about its centre maps it onto itself."""
    res = 0.05
    d = np.full((80, 360), -1, dtype=np.int16)
    d[20:60, 20:340] = 0
    d[20, 20:340] = d[59, 20:340] = 100
    d[20:60, 20] = d[20:60, 339] = 100
    return OccupancyGrid(d, res)


def spin_bag(path: Path, grid: OccupancyGrid, at: np.ndarray, seconds: float = 6.5) -> float:
    """A robot spinning at 1 rad/s at ``at`` (map), odometry from (0, 0, 0) at 20 Hz, a 360-beam
    180-degree laser at 5 Hz, a static second before and after. Returns the true yaw (map) at
    the last scan of the spin."""
    ang = np.linspace(-math.pi / 2, math.pi / 2, 360, endpoint=False)
    last_yaw = at[2]
    with BagWriter(path, fmt="mcap") as bw:
        for k in range(int((seconds + 2) * 20)):
            t = k / 20.0
            turn = min(max(t - 1.0, 0.0), seconds)  # rad turned at t
            t_ns = T0 + int(round(t * 1e9))
            yaw_odom = float(angle_diff(turn, 0.0))
            bw.write_odometry("/odom", Odometry(t_ns, "odom", "base_link", 0.0, 0.0, yaw_odom, 0, 0, 1.0))
            if k % 4 == 0:
                pose = np.array([at[0], at[1], at[2] + turn])
                r = raycast(grid, pose, ang, 12.0)
                # every beam cast from one pose: an instantaneous sweep, said so in the timing
                # (without it, the driver rule takes the sweep period from the stamps)
                scan = LaserScan(
                    t_ns,
                    "base_link",
                    float(ang[0]),
                    float(ang[1] - ang[0]),
                    0.05,
                    12.0,
                    r.astype(np.float32),
                    scan_time=1e-6,
                    time_increment=1e-6 / len(ang),
                )
                bw.write_scan("/scan", scan)
                if 1.0 < t <= 1.0 + seconds:
                    last_yaw = float(angle_diff(pose[2], 0.0))
    return last_yaw


def test_a_spin_in_a_unique_room_converges_on_the_true_pose(tmp_path: Path) -> None:
    grid = room(8.0, 6.0, features=True)
    save_map(grid, tmp_path / "map.yaml")
    at = np.array([3.37, 4.21, 0.5])
    spin_bag(tmp_path / "bag", grid, at)
    cfg = load_config("default")
    out, det = scan_relocalize(tmp_path / "bag", tmp_path / "map.yaml", cfg)
    assert out.status == "converged", out.reason
    assert det["window"]["chosen_by"] == "spin" and det["scans"] >= 30
    assert out.best is not None
    # the answer is the pose at the reference (last) scan of the window
    k = int(round((det["ref_t_s"] - 1.0) * 1e9)) * 1e-9
    true_yaw = at[2] + min(max(k, 0.0), 6.5)
    assert math.hypot(out.best.x - at[0], out.best.y - at[1]) <= 0.1
    assert abs(float(angle_diff(out.best.yaw, true_yaw))) <= math.radians(2.0)
    assert len(det["used"]) == det["scans"]  # in-place: no scan is over the drift cap


def test_a_spin_in_a_symmetric_corridor_is_ambiguous(tmp_path: Path) -> None:
    grid = corridor()
    save_map(grid, tmp_path / "map.yaml")
    at = np.array([5.0, 2.0, 0.2])
    spin_bag(tmp_path / "bag", grid, at)
    out, _ = scan_relocalize(tmp_path / "bag", tmp_path / "map.yaml", load_config("default"))
    assert out.status == "ambiguous", out.reason
    xs = sorted(round(c.x) for c in out.candidates[:2])
    assert xs == [5, 13]  # the true place and its mirror image about the centre, x = 9


def test_given_window_and_errors(tmp_path: Path) -> None:
    grid = room(8.0, 6.0, features=True)
    save_map(grid, tmp_path / "map.yaml")
    spin_bag(tmp_path / "bag", grid, np.array([3.37, 4.21, 0.5]))
    cfg = load_config("default", ["scanmatch.max_travel_m=1.0"])
    out, det = scan_relocalize(tmp_path / "bag", tmp_path / "map.yaml", cfg, 0.0, 0.5)
    # half a second standing still: 180 degrees of one room, fewer scans than the spin
    assert det["window"]["chosen_by"] == "given" and det["scans"] <= 4
    assert det["rotation_rad"] == 0.0 and len(det["used"]) == det["scans"]
    assert det["ref_t_s"] <= 0.5 and out.best is not None
    with pytest.raises(ConfigError, match="--end"):
        scan_relocalize(tmp_path / "bag", tmp_path / "map.yaml", cfg, 3.0, 1.0)
    with pytest.raises(ConfigError, match="scanmatch.resolution"):
        scan_relocalize(
            tmp_path / "bag", tmp_path / "map.yaml", load_config("default", ["scanmatch.resolution=0"])
        )
    with pytest.raises(RunError, match="--start 100 s is past the end"):
        scan_relocalize(tmp_path / "bag", tmp_path / "map.yaml", cfg, 100.0, 101.0)


def test_candidates_carry_the_beam_evidence_and_the_veto_can_be_turned_off(tmp_path: Path) -> None:
    """Every scan-mode candidate is scored by the ray-cast beam model on the reference scan:
    at the true pose no beam passes through a wall; turned off, the fields stay unknown."""
    grid = room(8.0, 6.0, features=True)
    save_map(grid, tmp_path / "map.yaml")
    at = np.array([3.37, 4.21, 0.5])
    spin_bag(tmp_path / "bag", grid, at)
    out, det = scan_relocalize(tmp_path / "bag", tmp_path / "map.yaml", load_config("default"))
    assert out.status == "converged" and out.best is not None
    assert all(c.scan_ll is not None and c.see_through is not None for c in out.candidates)
    assert out.best.see_through == 0.0
    assert out.best.scan_ll == max(float(c.scan_ll or 0.0) for c in out.candidates)
    assert "beams_s" in det["timings"] and out.reason.startswith("best scan fit")
    off, det_off = scan_relocalize(
        tmp_path / "bag", tmp_path / "map.yaml", load_config("default", ["scanmatch.beam_veto=false"])
    )
    assert off.status == "converged" and all(c.scan_ll is None for c in off.candidates)
    assert "beams_s" not in det_off["timings"]


def two_rooms() -> OccupancyGrid:
    """Two equal closed 4 m x 3 m rooms side by side (x 1..5 and 6..10, y 1..4), each with a
    0.5 m block in the same corner: a shift of 5 m maps one onto the other."""
    res = 0.05
    d = np.full((100, 220), -1, dtype=np.int16)
    for c0 in (20, 120):
        d[20:80, c0 : c0 + 80] = 0
        d[20, c0 : c0 + 80] = d[79, c0 : c0 + 80] = 100
        d[20:80, c0] = d[20:80, c0 + 79] = 100
        d[60:70, c0 + 60 : c0 + 70] = 100
    return OccupancyGrid(d, res)


def test_a_lead_that_rests_on_unmapped_cells_is_no_answer(tmp_path: Path) -> None:
    """Held-out procedural 931 pos. 5 (static), --mode scan: the mapping run never saw part of
    the true room's wall, so the scan's points on it fell on unknown cells and a look-alike
    room mapped whole fitted better (0.958 against 0.917), 6.7 m off. Over the points on
    mapped cells the two fitted alike (0.960, 0.957): the lead was only where the map is blank.
    Here: two equal rooms, the robot spins in the left one; the map lacks 1.5 m of its north
    wall and the floor before it (unknown cells, as a mapping run that never looked there)."""
    world = two_rooms()
    at = np.array([2.6, 2.2, 0.3])
    spin_bag(tmp_path / "bag", world, at)
    data = world.data.copy()
    data[72:80, 40:70] = -1  # part of the left room's north wall was never mapped
    save_map(OccupancyGrid(data, world.resolution), tmp_path / "map.yaml")
    out, _ = scan_relocalize(tmp_path / "bag", tmp_path / "map.yaml", load_config("default"))
    assert out.status == "ambiguous" and "leads only where the map is blank" in out.reason
    true = [c for c in out.candidates if math.hypot(c.x - at[0], c.y - at[1]) < 0.3]
    assert (
        true and true[0].mapped_fit is not None and out.best is not None and out.best.mapped_fit is not None
    )
    assert true[0].scan_score < out.best.scan_score - 0.05  # the unmapped wall costs it the full fit
    assert true[0].mapped_fit >= out.best.mapped_fit - 0.03  # not the fit on what the map knows
    # Without the check the look-alike room is the answer, 5 m off.
    off, _ = scan_relocalize(
        tmp_path / "bag", tmp_path / "map.yaml", load_config("default", ["scanmatch.mapped_veto=false"])
    )
    assert off.status == "converged" and off.best is not None and abs(off.best.x - at[0] - 5.0) < 0.3
    # The whole map: the two rooms tie, ambiguous on the fit itself.
    save_map(world, tmp_path / "whole.yaml")
    whole, _ = scan_relocalize(tmp_path / "bag", tmp_path / "whole.yaml", load_config("default"))
    assert whole.status == "ambiguous" and "leads only where the map is blank" not in whole.reason


def test_a_tracked_window_of_a_real_log_is_decided_on_the_tracked_fit(datasets: Path, tmp_path: Path) -> None:
    """Real Freiburg-079 laser log, a 60 s window that drives: the submap is matched, then the
    candidates are followed through later scans and the tracked fit decides. The submap's fit
    on mapped cells does not compare with that fit (fused over metres of drifting odometry it
    is blurrier), so it takes no part: with it, rivals 0.1-0.2 behind on the tracked fit
    looked "as good" on mapped cells and 6 of 20 right answers of the benchmark's windows were
    withheld."""
    from vprtool.io.bags import open_bag
    from vprtool.pipeline.carmen import import_carmen

    log = datasets / "carmen" / "freiburg-079-corrected.log.gz"
    if not log.exists():
        pytest.skip(f"{log} not found")
    res = import_carmen(log, tmp_path / "fr", seed=0)
    out, det = scan_relocalize(res.bag, res.map_yaml, load_config("default"), 423.406377, 483.406377)
    assert det["track"]["track_scores"] and out.status == "converged", out.reason
    assert all(c.mapped_fit is None for c in out.candidates) and out.best is not None
    with open_bag(res.bag) as bag:
        t_ref = bag.start_ns + int(det["ref_t_s"] * 1e9)
        gt = min(((abs(t - t_ref), m.pose) for _, t, m in bag.messages("/ground_truth")), key=lambda r: r[0])[
            1
        ]
    assert math.hypot(out.best.x - gt[0], out.best.y - gt[1]) < 0.5
