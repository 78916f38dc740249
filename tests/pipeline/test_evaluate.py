"""vprtool.pipeline.evaluate end to end on synthetic runs, ground truth and calibration.

The synthetic robot moves linearly in the Vicon frame, so ground-truth interpolation is exact
and every error equals the offset the test put on the estimate: the tables can be checked
against hand-computed numbers to the digit.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from vprtool.config import EvalConfig
from vprtool.core.geometry import se2_compose, se2_inverse
from vprtool.core.trajectory import Trajectory
from vprtool.core.types import Transform
from vprtool.errors import GroundTruthError, RunError
from vprtool.io.groundtruth import sidecar_path, write_timestamped_csv, write_vicon_tracker_csv
from vprtool.io.runs import read_calibration
from vprtool.pipeline import evaluate as ev

T_VICON_IN_MAP = np.array([2.0, -1.0, 0.5])
T0 = 1_700_000_000_000_000_000  # ns
HZ = 20


# ----------------------------------------------------------------------------- builders


def true_map_pose(start_ns: int, t_s: float | np.ndarray) -> np.ndarray:
    """The robot's true pose in the map: a straight line with a steady turn (linear in t)."""
    t = np.asarray(t_s, dtype=np.float64)
    return np.stack([0.5 + 0.1 * t, 1.0 + 0.05 * t, -1.0 + 0.2 * t], axis=-1)


def gt_trajectory(start_ns: int, t0_s: float, t1_s: float, hz: int = HZ) -> Trajectory:
    """Vicon-frame ground truth from t0_s to t1_s (seconds from start_ns) at ``hz``."""
    ts = np.arange(t0_s, t1_s + 1e-9, 1.0 / hz)
    vicon = se2_compose(
        np.broadcast_to(se2_inverse(T_VICON_IN_MAP), (ts.size, 3)), true_map_pose(start_ns, ts)
    )
    return Trajectory(start_ns + np.round(ts * 1e9).astype(np.int64), vicon, frame_id="vicon")


def write_gt(path: Path, start_ns: int, t0_s: float, t1_s: float) -> None:
    """Timestamped CSV ground truth (time_ns, x, y, z, quaternion) via the project's writer."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_timestamped_csv(path, gt_trajectory(start_ns, t0_s, t1_s))


def offset(pose: np.ndarray, d: float, ang: float, dyaw_deg: float = 0.0) -> dict[str, float]:
    return {
        "x": float(pose[0] + d * math.cos(ang)),
        "y": float(pose[1] + d * math.sin(ang)),
        "yaw": float(pose[2] + math.radians(dyaw_deg)),
    }


def write_run(
    root: Path,
    name: str,
    start_ns: int,
    init_err: float | None,
    final_err: float,
    converged: bool,
    ttc: float | None,
    mode: str = "vpr",
    final_yaw_deg: float = 2.0,
    trace: bool = True,
) -> Path:
    d = root / name
    d.mkdir(parents=True)
    ti, tf = 2.0, 12.0
    res = {
        "name": name,
        "bag": f"bags/{name}.mcap",
        "mode": mode,
        "bag_start_ns": start_ns,
        "initial_pose": None
        if init_err is None
        else {**offset(true_map_pose(start_ns, ti), init_err, 0.7), "t_s": ti},
        "final_pose": {**offset(true_map_pose(start_ns, tf), final_err, -2.0, final_yaw_deg), "t_s": tf},
        "converged": converged,
        "time_to_converge_s": ttc,
        "clusters": [],
        "hypotheses": [],
        "timings": {},
    }
    (d / "result.json").write_text(json.dumps(res))
    if trace:
        rows = ["t_s,x,y,yaw,score,spread,particles"]
        for k, t in enumerate(np.linspace(3.0, tf, 19)):
            # error shrinks linearly from 2 m to the final error
            e = 2.0 + (final_err - 2.0) * k / 18
            p = offset(true_map_pose(start_ns, t), e, 1.0)
            rows.append(f"{t:.3f},{p['x']:.9f},{p['y']:.9f},{p['yaw']:.9f},0.5,0.3,1000")
        (d / "trace.csv").write_text("\n".join(rows) + "\n")
    return d


def write_calibration(path: Path) -> Path:
    x, y, yaw = T_VICON_IN_MAP
    path.write_text(f"x: {x}\ny: {y}\nyaw: {yaw}\n")
    return path


# Static: initial 0.3/0.9/1.5, final 0.1/0.2/0.7 (the last converged but too far);
# dynamic: initial 0.4/1.2, final 0.3 (converged) / 0.2 (not converged).
STATIC = [
    ("p1_static", 0.3, 0.1, True, 4.0),
    ("p2_static", 0.9, 0.2, True, 6.0),
    ("p3_static", 1.5, 0.7, True, 8.0),
]
DYNAMIC = [("p1_dynamic", 0.4, 0.3, True, 5.0), ("p2_dynamic", 1.2, 0.2, False, None)]


def build_folder_case(tmp_path: Path) -> tuple[Path, Path, Path]:
    runs = tmp_path / "runs"
    gt = tmp_path / "gt"
    for k, (name, ie, fe, conv, ttc) in enumerate(STATIC + DYNAMIC):
        start = T0 + k * 100_000_000_000
        write_run(runs, name, start, ie, fe, conv, ttc)
        write_gt(gt / f"{name}.csv", start, 0.0, 15.0)
    return runs, gt, write_calibration(tmp_path / "calib.yaml")


def read_csv_table(path: Path) -> dict[str, dict[str, str]]:
    rows = list(csv.DictReader(path.read_text().splitlines()))
    return {r["key"]: r for r in rows}


# ----------------------------------------------------------------------------- tests


def test_table51_equals_hand_computation(tmp_path: Path) -> None:
    runs, gt, cal = build_folder_case(tmp_path)
    out = tmp_path / "report"
    res = ev.evaluate([runs], gt, out, EvalConfig(), calibration=cal)

    t = res.table51
    assert res.primary_mode == "vpr"
    assert t.get("success_pct", "initial_static") is None
    assert t.get("success_pct", "final_static") == pytest.approx(200 / 3)
    assert t.get("success_pct", "final_dynamic") == pytest.approx(50.0)
    assert t.get("mean_m", "initial_static") == pytest.approx(0.9, abs=1e-5)
    assert t.get("min_m", "initial_static") == pytest.approx(0.3, abs=1e-5)
    assert t.get("max_m", "initial_static") == pytest.approx(1.5, abs=1e-5)
    assert t.get("mean_m", "initial_dynamic") == pytest.approx(0.8, abs=1e-5)
    assert t.get("mean_m", "final_static") == pytest.approx(1.0 / 3, abs=1e-5)
    assert t.get("min_m", "final_dynamic") == pytest.approx(0.2, abs=1e-5)
    assert t.get("max_m", "final_dynamic") == pytest.approx(0.3, abs=1e-5)
    assert t.get("yaw_mean_deg", "final_static") == pytest.approx(2.0, abs=1e-5)
    assert t.get("ttc_mean_s", "final_static") == pytest.approx(6.0)
    assert t.get("ttc_mean_s", "final_dynamic") == pytest.approx(5.0)
    assert t.get("runs", "final_static") == 3

    csvt = read_csv_table(out / "table51.csv")
    assert float(csvt["mean_m"]["initial_static"]) == pytest.approx(0.9, abs=1e-5)
    assert float(csvt["success_pct"]["final_static"]) == pytest.approx(66.666667, abs=1e-5)
    assert csvt["success_pct"]["initial_static"] == ""

    md = (out / "table51.md").read_text()
    assert "| Success (%) |  |  | 66.7 | 50.0 |" in md
    assert "| Mean (m) | 0.900 | 0.800 | 0.333 | 0.250 |" in md
    assert "| Min (m) | 0.300 | 0.400 | 0.100 | 0.200 |" in md
    assert "| Max (m) | 1.500 | 1.200 | 0.700 | 0.300 |" in md
    assert "Error Initial Pose" in md and "Dynamic Env." in md

    doc = json.loads((out / "results.json").read_text())
    per = {r["name"]: r for r in doc["runs"]}
    assert per["p3_static"]["final_error_m"] == pytest.approx(0.7, abs=1e-5)
    assert per["p3_static"]["success"] is False and per["p2_dynamic"]["success"] is False
    assert per["p1_static"]["success"] is True
    assert per["p1_static"]["env"] == "static" and per["p1_static"]["position"] == "p1"
    assert per["p1_static"]["trace"]["error_first_m"] == pytest.approx(2.0, abs=1e-5)
    assert per["p1_static"]["trace"]["error_last_m"] == pytest.approx(0.1, abs=1e-5)
    assert doc["tables"]["vpr"]["rows"][1]["values"]["initial_static"] == pytest.approx(0.9, abs=1e-5)
    assert doc["missing"] == []
    assert doc["calibration"]["source"] == "file"

    for f in ("error_p1.png", "error_p2.png", "error_p3.png", "runs.csv", "report.md", "config.yaml"):
        assert (out / f).is_file(), f
    assert not (out / "comparison.png").exists()
    report = (out / "report.md").read_text()
    for target in ("error_p1.png", "table51.md", "runs.csv", "calibration.yaml", "config.yaml"):
        assert f"({target})" in report
    assert yaml.safe_load((out / "config.yaml").read_text())["eval"]["success_dist"] == 0.5
    assert set(res.files) >= {"table51.md", "results.json", "error_p2.png"}
    # the calibration written out reads back to the same transform
    back = read_calibration(out / "calibration.yaml")
    np.testing.assert_allclose(back.pose, T_VICON_IN_MAP)
    assert len(res.renderables()) == 1


def test_without_calibration_errors_include_the_frame_offset(tmp_path: Path) -> None:
    runs, gt, _ = build_folder_case(tmp_path)
    res = ev.evaluate([runs], gt, tmp_path / "out", EvalConfig(), plots=False)
    assert res.calibration.source == "identity"
    assert res.table51.get("min_m", "final_static") > 1.0  # the Vicon frame is 2.2 m away
    assert any("map frame" in n for n in res.notes)


def test_thresholds_come_from_config(tmp_path: Path) -> None:
    runs, gt, cal = build_folder_case(tmp_path)
    res = ev.evaluate(
        [runs], gt, tmp_path / "out", EvalConfig(success_dist=0.15), calibration=cal, plots=False
    )
    assert res.table51.get("success_pct", "final_static") == pytest.approx(100 / 3)
    res = ev.evaluate(
        [runs], gt, tmp_path / "out2", EvalConfig(success_yaw_deg=1.0), calibration=cal, plots=False
    )
    assert res.table51.get("success_pct", "final_static") == 0.0


def build_manifest_case(tmp_path: Path) -> tuple[Path, Path, Path]:
    sim = tmp_path / "sim"
    trials = []
    for k, env in enumerate(["static", "dynamic", "static"]):
        name = f"trial_{k:02d}"
        start = T0 + k * 100_000_000_000
        write_gt(sim / "gt" / f"{name}.csv", start, 0.0, 15.0)
        trials.append(
            {
                "name": name,
                "env": env,
                "bag": f"bags/{name}",
                "gt": f"gt/{name}.csv",
                "position": f"{k % 2 + 1}",
            }
        )
    manifest = {"world": "lab", "seed": 0, "map": "map.yaml", "trials": trials}
    (sim / "manifest.json").write_text(json.dumps(manifest))
    vpr = tmp_path / "vpr"
    glob = tmp_path / "global"
    write_run(vpr, "trial_00", T0, 0.4, 0.1, True, 4.0)
    write_run(vpr, "trial_01", T0 + 100_000_000_000, 0.6, 0.2, True, 6.0)
    write_run(vpr, "stray", T0, 0.4, 0.1, True, 4.0)  # no ground truth for it
    write_run(glob, "trial_00", T0, None, 0.3, True, 20.0, mode="global")
    write_run(glob, "trial_01", T0 + 100_000_000_000, None, 2.5, False, None, mode="global")
    write_run(glob, "trial_02", T0 + 200_000_000_000, None, 0.2, True, 16.0, mode="global", trace=False)
    return sim / "manifest.json", vpr, glob


def test_manifest_pairing_reports_missing_halves_and_compares_modes(tmp_path: Path) -> None:
    manifest, vpr, glob = build_manifest_case(tmp_path)
    out = tmp_path / "out"
    cal = write_calibration(tmp_path / "c.yaml")
    res = ev.evaluate([vpr, glob], manifest, out, EvalConfig(), calibration=cal)
    assert ("ground truth", "vpr", "stray") in res.missing
    assert ("result", "vpr", "trial_02") in res.missing
    assert not any(m[1] == "global" for m in res.missing)
    assert sorted(res.tables) == ["global", "vpr"] and res.primary_mode == "vpr"
    envs = {(r.metrics.mode, r.metrics.name): r.metrics.env for r in res.runs}
    assert envs[("vpr", "trial_01")] == "dynamic" and envs[("global", "trial_02")] == "static"

    c = res.comparison
    assert c is not None
    assert c.get("success_pct", "vpr_all") == 100.0
    assert c.get("success_pct", "global_all") == pytest.approx(200 / 3)
    assert c.get("ttc_mean_s", "global_all") == pytest.approx(18.0)
    assert c.get("final_mean_m", "vpr_all") == pytest.approx(0.15, abs=1e-5)
    assert c.get("final_mean_m", "global_all") == pytest.approx(1.0, abs=1e-5)
    for f in ("comparison.md", "comparison.csv", "comparison.png", "table51.md", "table51_global.md"):
        assert (out / f).is_file(), f
    # positions from the manifest: trial_00 and trial_02 at position 1, trial_01 at 2
    assert (out / "error_1.png").is_file() and (out / "error_2.png").is_file()
    doc = json.loads((out / "results.json").read_text())
    assert {"missing": "ground truth", "mode": "vpr", "name": "stray"} in doc["missing"]
    assert doc["tables"]["global"]["rows"][1]["values"]["initial_static"] is None  # no initial pose
    report = (out / "report.md").read_text()
    assert "stray" in report and "comparison.png" in report
    assert len(res.renderables()) == 4


def test_single_run_folder_and_single_gt_file(tmp_path: Path) -> None:
    d = write_run(tmp_path / "runs", "only", T0, 0.5, 0.25, True, 3.0)
    write_gt(tmp_path / "vicon.csv", T0, 0.0, 15.0)
    res = ev.evaluate(
        [d],
        tmp_path / "vicon.csv",
        tmp_path / "o",
        EvalConfig(),
        calibration=write_calibration(tmp_path / "c.yaml"),
    )
    assert res.runs[0].metrics.final_error_m == pytest.approx(0.25, abs=1e-5)
    assert res.runs[0].metrics.env == "unknown"
    assert res.table51.columns[-1].key == "final_unknown"


def test_vicon_tracker_export_with_sidecar_or_gt_start(tmp_path: Path) -> None:
    d = write_run(tmp_path / "runs", "vic", T0, 0.5, 0.25, True, 3.0)
    vic = tmp_path / "vic.csv"
    write_vicon_tracker_csv(vic, gt_trajectory(T0, 0.0, 15.0, hz=100), frame_rate=100)
    cal = write_calibration(tmp_path / "c.yaml")
    res = ev.evaluate([d], vic, tmp_path / "o1", EvalConfig(), calibration=cal, plots=False)
    # millimetres and degrees in the file: the errors still come out in metres
    assert res.runs[0].metrics.initial_error_m == pytest.approx(0.5, abs=1e-3)
    assert res.runs[0].metrics.final_yaw_error_deg == pytest.approx(2.0, abs=1e-3)
    sidecar_path(vic).unlink()
    with pytest.raises(GroundTruthError):
        ev.evaluate([d], vic, tmp_path / "o2", EvalConfig(), calibration=cal, plots=False)
    res = ev.evaluate([d], vic, tmp_path / "o3", EvalConfig(), calibration=cal, gt_start_ns=T0, plots=False)
    assert res.runs[0].metrics.final_error_m == pytest.approx(0.25, abs=1e-3)
    # a start 20 s late leaves the run uncovered
    with pytest.raises(GroundTruthError, match="does not cover run 'vic'"):
        ev.evaluate([d], vic, tmp_path / "o4", EvalConfig(), calibration=cal, gt_start_ns=T0 + 20 * 10**9)


def test_calibration_yaml_forms(tmp_path: Path) -> None:
    p = tmp_path / "a.yaml"
    p.write_text("vicon_to_map:\n  x: 1\n  y: 2\n  yaw_deg: 90\n")
    c = read_calibration(p)
    assert c.pose == pytest.approx((1.0, 2.0, math.pi / 2))
    p.write_text("x: 1\ny: 2\n")
    with pytest.raises(GroundTruthError, match="lacks 'yaw'"):
        read_calibration(p)
    p.write_text("x: one\ny: 2\nyaw: 0\n")
    with pytest.raises(GroundTruthError, match="must be numbers"):
        read_calibration(p)


# ----------------------------------------------------------------------------- calibration run


def write_mapping_bag(path: Path, start_ns: int, duration_s: float, tf_until_s: float | None = None) -> None:
    from vprtool.io.bags import BagWriter

    with BagWriter(path, fmt="mcap") as w:
        w.write_tf([Transform(start_ns, "map", "odom", 0.0, 0.0, 0.0)], static=True)
        for t in np.arange(0.0, duration_s + 1e-9, 0.1):
            tn = start_ns + int(round(t * 1e9))
            if tf_until_s is None or t <= tf_until_s:
                # a loop so the positions spread out in 2-D
                p = (1.0 + 2.0 * math.cos(0.3 * t), 2.0 + 1.5 * math.sin(0.3 * t), 0.3 * t + math.pi / 2)
                w.write_tf([Transform(tn, "odom", "base_link", *p)])
            else:
                w.write_tf([Transform(tn, "odom", "other", 0.0, 0.0, 0.0)])


def write_mapping_gt(path: Path, start_ns: int, duration_s: float, rng: np.random.Generator) -> None:
    ts = np.arange(0.0, duration_s + 1e-9, 1.0 / HZ)
    mp = np.column_stack([1.0 + 2.0 * np.cos(0.3 * ts), 2.0 + 1.5 * np.sin(0.3 * ts), 0.3 * ts + math.pi / 2])
    vicon = se2_compose(np.broadcast_to(se2_inverse(T_VICON_IN_MAP), mp.shape), mp)
    vicon[:, :2] += rng.normal(0.0, 0.002, (ts.size, 2))
    write_timestamped_csv(path, Trajectory(start_ns + np.round(ts * 1e9).astype(np.int64), vicon))


def test_calibration_estimated_from_mapping_run(tmp_path: Path) -> None:
    runs, gt, _ = build_folder_case(tmp_path)
    start = T0 - 500_000_000_000
    write_mapping_bag(tmp_path / "mapping.mcap", start, 20.0)
    write_mapping_gt(tmp_path / "mapping.csv", start, 20.0, np.random.default_rng(0))
    res = ev.evaluate(
        [runs], gt, tmp_path / "out", EvalConfig(),
        calibrate_gt=tmp_path / "mapping.csv", calibrate_bag=tmp_path / "mapping.mcap", plots=False,
    )  # fmt: skip
    cal = res.calibration
    assert cal.source == "estimated" and cal.n == 200
    np.testing.assert_allclose(cal.pose, T_VICON_IN_MAP, atol=2e-3)
    assert cal.rms_m is not None and 0.001 < cal.rms_m < 0.005
    assert res.table51.get("mean_m", "initial_static") == pytest.approx(0.9, abs=0.01)
    assert "pose pairs" in (tmp_path / "out" / "report.md").read_text()


def test_manifest_mapping_is_used_for_calibration(tmp_path: Path) -> None:
    manifest, vpr, _ = build_manifest_case(tmp_path)
    start = T0 - 500_000_000_000
    write_mapping_bag(manifest.parent / "mapping.mcap", start, 20.0)
    write_mapping_gt(manifest.parent / "mapping.csv", start, 20.0, np.random.default_rng(1))
    man = json.loads(manifest.read_text())
    man["mapping"] = {"name": "mapping", "bag": "mapping.mcap", "gt": "mapping.csv"}
    manifest.write_text(json.dumps(man))
    res = ev.evaluate([vpr], manifest, tmp_path / "out", EvalConfig(), plots=False)
    assert res.calibration.source == "estimated"
    np.testing.assert_allclose(res.calibration.pose, T_VICON_IN_MAP, atol=2e-3)


def test_calibration_with_too_few_usable_poses(tmp_path: Path) -> None:
    runs, gt, _ = build_folder_case(tmp_path)
    start = T0 - 500_000_000_000
    write_mapping_bag(tmp_path / "mapping.mcap", start, 20.0, tf_until_s=0.1)
    write_mapping_gt(tmp_path / "mapping.csv", start, 20.0, np.random.default_rng(0))
    out = tmp_path / "out"
    with pytest.raises(GroundTruthError, match="at least 3 usable poses"):
        ev.evaluate(
            [runs],
            gt,
            out,
            EvalConfig(),
            calibrate_gt=tmp_path / "mapping.csv",
            calibrate_bag=tmp_path / "mapping.mcap",
        )
    assert not out.exists()


# ----------------------------------------------------------------------------- bad input


def _no_partial(tmp_path: Path) -> None:
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]


def test_run_dir_without_results(tmp_path: Path) -> None:
    (tmp_path / "empty" / ".r.partial").mkdir(parents=True)
    (tmp_path / "empty" / ".r.partial" / "result.json").write_text("{}")  # half-written: ignored
    write_gt(tmp_path / "gt.csv", T0, 0, 10)
    with pytest.raises(RunError, match="no results in"):
        ev.evaluate([tmp_path / "empty"], tmp_path / "gt.csv", tmp_path / "out", EvalConfig())
    assert not (tmp_path / "out").exists()


def test_gt_not_covering_the_run_names_run_and_times(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    write_run(runs, "late", T0, 0.3, 0.1, True, 2.0)
    write_gt(tmp_path / "gt" / "late.csv", T0, 0.0, 8.0)  # the run goes on to 12 s
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(GroundTruthError, match=r"run 'late' \(vpr\).*final-pose.*1700000012\.000"):
        ev.evaluate([runs], tmp_path / "gt", out, EvalConfig(), force=True)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]  # nothing half-written, nothing replaced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gt", "out", "runs"]


def test_small_gap_within_tolerance_is_accepted(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    write_run(runs, "r", T0, 0.3, 0.1, True, 2.0)
    write_gt(tmp_path / "gt" / "r.csv", T0, 2.03, 11.98)  # 30 ms / 20 ms short at the ends
    res = ev.evaluate(
        [runs],
        tmp_path / "gt",
        tmp_path / "out",
        EvalConfig(),
        calibration=write_calibration(tmp_path / "c.yaml"),
        plots=False,
    )
    assert res.runs[0].metrics.final_error_m == pytest.approx(0.1, abs=0.01)
    with pytest.raises(GroundTruthError, match="initial-pose"):
        ev.evaluate([runs], tmp_path / "gt", tmp_path / "out2", EvalConfig(gt_tolerance_s=0.01))


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("t,x,y\n1,2,3\n", "missing column"),
        ("t_s,x,y,yaw,score,spread,particles\n1.0,abc,0,0,0,0,0\n", "column 'x' is not a number"),
        ("t_s,x,y,yaw,score,spread,particles\n2.0,0,0,0,0,0,0\n1.0,0,0,0,0,0,0\n", "time decreases"),
    ],
)
def test_malformed_trace(tmp_path: Path, content: str, match: str) -> None:
    runs = tmp_path / "runs"
    d = write_run(runs, "r", T0, 0.3, 0.1, True, 2.0)
    (d / "trace.csv").write_text(content)
    write_gt(tmp_path / "gt" / "r.csv", T0, 0, 15)
    with pytest.raises(RunError, match=match):
        ev.evaluate([runs], tmp_path / "gt", tmp_path / "out", EvalConfig())
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "content",
    [
        "time,a,b\n1,2,3\n2,3,4\n",  # wrong columns
        "time,x,y,yaw\n1700000000000000000,0,zero,0\n1700000000100000000,0,0,0\n",  # non-numeric
        "time,x,y,yaw\n1700000001000000000,0,0,0\n1700000000000000000,0,0,0\n",  # decreasing time
    ],
)
def test_malformed_ground_truth(tmp_path: Path, content: str) -> None:
    runs = tmp_path / "runs"
    write_run(runs, "r", T0, 0.3, 0.1, True, 2.0)
    (tmp_path / "gt").mkdir()
    (tmp_path / "gt" / "r.csv").write_text(content)
    with pytest.raises(GroundTruthError):
        ev.evaluate([runs], tmp_path / "gt", tmp_path / "out", EvalConfig())
    assert not (tmp_path / "out").exists()


def test_result_without_bag_start_and_no_bag(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    d = write_run(runs, "r", T0, 0.3, 0.1, True, 2.0)
    res = json.loads((d / "result.json").read_text())
    del res["bag_start_ns"]
    (d / "result.json").write_text(json.dumps(res))
    write_gt(tmp_path / "gt" / "r.csv", T0, 0, 15)
    with pytest.raises(RunError, match="bag_start_ns"):
        ev.evaluate([runs], tmp_path / "gt", tmp_path / "out", EvalConfig())


def test_duplicate_run_in_one_mode_and_no_pairing_at_all(tmp_path: Path) -> None:
    write_run(tmp_path / "a", "r", T0, 0.3, 0.1, True, 2.0)
    write_run(tmp_path / "b", "r", T0, 0.3, 0.1, True, 2.0)
    write_gt(tmp_path / "gt" / "other.csv", T0, 0, 15)
    with pytest.raises(RunError, match="appears twice"):
        ev.evaluate([tmp_path / "a", tmp_path / "b"], tmp_path / "gt", tmp_path / "out", EvalConfig())
    with pytest.raises(GroundTruthError, match="no run has ground truth"):
        ev.evaluate([tmp_path / "a"], tmp_path / "gt", tmp_path / "out", EvalConfig())


def test_rerun_into_existing_report_needs_force_and_replaces_it(tmp_path: Path) -> None:
    runs, gt, cal = build_folder_case(tmp_path)
    out = tmp_path / "out"
    ev.evaluate([runs], gt, out, EvalConfig(), calibration=cal, plots=False)
    (out / "notes.txt").write_text("user file")
    with pytest.raises(RunError, match="--force"):
        ev.evaluate([runs], gt, out, EvalConfig(success_dist=0.05), calibration=cal, plots=False)
    assert (out / "notes.txt").exists()
    assert read_csv_table(out / "table51.csv")["success_pct"]["final_static"] != "0.000000"
    ev.evaluate([runs], gt, out, EvalConfig(success_dist=0.05), calibration=cal, plots=False, force=True)
    assert not (out / "notes.txt").exists()  # --force replaces the whole folder
    assert read_csv_table(out / "table51.csv")["success_pct"]["final_static"] == "0.000000"
    _no_partial(tmp_path)


def test_error_curve_time_axis(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    d = write_run(runs, "r", T0, 0.3, 0.1, True, 2.0)
    write_gt(tmp_path / "gt" / "r.csv", T0, 0, 15)
    cal = write_calibration(tmp_path / "c.yaml")
    res = ev.evaluate([runs], tmp_path / "gt", tmp_path / "o1", EvalConfig(), calibration=cal, plots=False)
    e = res.runs[0]
    assert e.trace_t_s is not None and e.trace_error_m is not None
    assert e.trace_t_s[0] == 0.0 and e.converge_t_s == pytest.approx(9.0)  # final pose = convergence
    np.testing.assert_allclose(e.trace_error_m[[0, -1]], [2.0, 0.1], atol=1e-5)
    res_json = json.loads((d / "result.json").read_text())
    res_json["trigger_t_s"] = 1.0  # the time time_to_converge_s counts from
    (d / "result.json").write_text(json.dumps(res_json))
    e = ev.evaluate(
        [runs], tmp_path / "gt", tmp_path / "o2", EvalConfig(), calibration=cal, plots=False
    ).runs[0]
    assert e.trace_t_s is not None
    assert e.trace_t_s[0] == pytest.approx(2.0) and e.converge_t_s == pytest.approx(11.0)


def test_cli_evaluate_refuses_a_used_out_then_force_replaces_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tests.test_cli import assert_one_line_error, run

    runs, gt, cal = build_folder_case(tmp_path)
    out = tmp_path / "rep"
    args = ["evaluate", str(runs), "--gt", str(gt), "--calibration", str(cal), "--out", str(out)]
    code, _, err = run(args, capsys)
    assert code == 0, err
    (out / "mine.txt").write_text("x")
    code, _, err = run(args, capsys)
    assert_one_line_error(code, err, f"--out {out} already holds files")
    assert "--force" in err and (out / "mine.txt").exists()
    code, _, err = run([*args, "--force"], capsys)
    assert code == 0, err
    assert not (out / "mine.txt").exists() and (out / "table51.md").is_file()


def test_spin_time_is_trigger_to_the_initial_pose() -> None:
    from types import SimpleNamespace

    from vprtool.pipeline.evaluate import _spin_time_s

    vpr = SimpleNamespace(trigger_t_s=11.25, initial_pose=SimpleNamespace(t_s=17.65))
    assert _spin_time_s(vpr) == pytest.approx(6.4)  # VPR seeds the filter at the end of its spin
    assert _spin_time_s(SimpleNamespace(trigger_t_s=3.0, initial_pose=None)) == 0.0  # global
    assert _spin_time_s(SimpleNamespace(trigger_t_s=None, initial_pose=None)) is None  # old results
