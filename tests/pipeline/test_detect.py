"""Kidnap detection on simulator runs: every kidnap found within 2 s, no false alarm without one."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from vprtool.config import Config
from vprtool.core.detectors import Event
from vprtool.core.types import LaserScan, Odometry
from vprtool.errors import ConfigError, RunError
from vprtool.io.bags import BagWriter, open_bag
from vprtool.pipeline.detect import (
    CSV_HEADER,
    TrackTrace,
    detect,
    events_from_trace,
    score_detection,
    track,
)
from vprtool.sim.kidnap_nav import KidnapSet, make_kidnap_set


def _cfg(particles: int = 300) -> Config:
    cfg = Config()
    cfg.filter.particles = particles
    cfg.filter.beams = 60
    return cfg


@pytest.fixture(scope="module")
def kset(tmp_path_factory: pytest.TempPathFactory) -> KidnapSet:
    # 4 runs of 20 s (kidnap at 8 s): static and dynamic, with and without a kidnap.
    return make_kidnap_set(tmp_path_factory.mktemp("kidnap") / "set", world="lab", seed=0)


@pytest.fixture(scope="module")
def traces(kset: KidnapSet) -> dict[str, TrackTrace]:
    return {r.name: track(r.bag, kset.map_yaml, _cfg())[0] for r in kset.runs}


def test_scenario_manifest(kset: KidnapSet) -> None:
    man = json.loads(kset.manifest.read_text())
    assert [r["name"] for r in man["runs"]] == [
        "kidnap-static",
        "kidnap-dynamic",
        "nokidnap-static",
        "nokidnap-dynamic",
    ]
    k = kset.run("kidnap-static")
    assert k.kidnap_times_s == [8.0] and k.kidnap_from is not None and k.kidnap_to is not None
    assert np.hypot(k.kidnap_to[0] - k.kidnap_from[0], k.kidnap_to[1] - k.kidnap_from[1]) >= 3.0
    assert kset.run("nokidnap-dynamic").kidnap_times_s == []
    with open_bag(k.bag) as bag:
        # 5.5 Hz over 20 s; the last scan would end after the run.
        assert bag.topics["/scan"].count == 109 and bag.duration_s == pytest.approx(20.0, abs=0.01)
        # The truth jumps at the kidnap; the odometry does not.
        gt = [(t, m.pose) for _, t, m in bag.messages("/ground_truth")]
        od = [m.pose for _, _, m in bag.messages("/odom")]
    steps_gt = np.array([np.hypot(*(b[1][:2] - a[1][:2])) for a, b in zip(gt, gt[1:], strict=False)])
    steps_od = np.array([np.hypot(*(b[:2] - a[:2])) for a, b in zip(od, od[1:], strict=False)])
    assert steps_gt.max() >= 3.0 and steps_od.max() < 0.1


@pytest.mark.parametrize("env", ["static", "dynamic"])
def test_scan_fit_detects_every_kidnap_without_false_alarms(
    kset: KidnapSet, traces: dict[str, TrackTrace], env: str
) -> None:
    for kidnapped in (True, False):
        run = kset.run(f"{'kidnap' if kidnapped else 'nokidnap'}-{env}")
        tr = traces[run.name]
        ev, thr, rel, below, armed = events_from_trace(tr, "scan-fit", None, None, 0.5)
        assert (thr, rel, below, armed) == (0.5, 0.6, True, 0.0)
        sc = score_detection(ev, run.kidnap_times_s, run.duration_s, tolerance_s=2.0)
        assert sc["false_alarms"] == 0 and sc["repeats"] == 0
        if kidnapped:
            # One kidnap, one event, within 2 s.
            assert len(ev) == 1 and sc["detected"] == 1
            assert 0.0 <= sc["delays_s"][0] <= 2.0
        else:
            assert ev == []


def test_scores_separate_tracking_from_lost(kset: KidnapSet, traces: dict[str, TrackTrace]) -> None:
    for env in ("static", "dynamic"):
        tr = traces[f"kidnap-{env}"]
        before = tr.t_s < 8.0
        after = tr.t_s > 9.0
        assert np.median(tr.fit[before]) > 0.7
        # below the scan-fit threshold (0.5); the occlusion-aware score excuses up to 35 % of a
        # lost robot's beams as well (those ending short of the map), which lifts it to ~0.46
        assert np.median(tr.fit[after]) < 0.5
        assert np.median(tr.max_weight[before]) > np.median(tr.max_weight[after]) + 0.3
    # In the static world every detector's default setting works too.
    for det in ("max-weight", "wfast-wslow"):
        ev, *_ = events_from_trace(traces["kidnap-static"], det, None, None, 0.5)
        sc = score_detection(ev, [8.0], 20.0)
        assert sc["detected"] == 1 and sc["delays_s"][0] <= 2.0
        ev0, *_ = events_from_trace(traces["nokidnap-static"], det, None, None, 0.5)
        assert ev0 == []


def test_scores_do_not_depend_on_particle_count(kset: KidnapSet) -> None:
    run = kset.run("nokidnap-static")
    few, _ = track(run.bag, kset.map_yaml, _cfg(100))
    many, _ = track(run.bag, kset.map_yaml, _cfg(600))
    assert abs(np.median(few.fit) - np.median(many.fit)) < 0.05
    assert abs(np.median(few.max_weight) - np.median(many.max_weight)) < 0.05
    assert np.median(few.max_weight) > 0.85


def test_detect_writes_outputs(kset: KidnapSet, tmp_path: Path) -> None:
    run = kset.run("kidnap-dynamic")
    cfg = _cfg()
    cfg.detect.detector = "scan-fit"
    res = detect(run.bag, kset.map_yaml, tmp_path / "det", cfg, true_kidnap_times_s=run.kidnap_times_s)
    # Initial pose from the bag's map -> odom TF at the first scan.
    np.testing.assert_allclose(res.initial_pose, run.start_pose, atol=1e-9)
    assert len(res.events) == 1 and res.evaluation is not None and res.evaluation["detected"] == 1
    lines = res.score_csv.read_text().splitlines()
    assert lines[0] == CSV_HEADER and len(lines) == res.trace.t_s.size + 1
    first = lines[1].split(",")
    assert float(first[1]) == pytest.approx(float(first[5]), abs=1e-6)  # score column = scan_fit
    js = json.loads(res.events_json.read_text())
    assert js["detector"] == "scan-fit" and js["threshold"] == 0.5 and js["armed_at_s"] == 0.0
    assert js["events"][0]["t_s"] == pytest.approx(res.events[0].t_detect)
    assert js["evaluation"]["delays_s"][0] <= 2.0
    img = cv2.imread(str(res.plot))
    assert img is not None and img.shape[1] > 600
    assert (res.out_dir / "config.yaml").exists()
    with pytest.raises(RunError, match="already holds files"):
        detect(run.bag, kset.map_yaml, tmp_path / "det", cfg)
    cfg.detect.detector = "nope"
    with pytest.raises(ConfigError, match="unknown detector"):
        detect(run.bag, kset.map_yaml, tmp_path / "det2", cfg)


def test_wrong_initial_pose_is_never_armed(kset: KidnapSet, tmp_path: Path) -> None:
    run = kset.run("nokidnap-static")
    cfg = _cfg(200)
    from vprtool.io.maps import load_map

    free = load_map(kset.map_yaml).free_cells_world()
    d = np.hypot(free[:, 0] - run.start_pose[0], free[:, 1] - run.start_pose[1])
    x, y = free[int(np.argmin(np.abs(d - 3.0)))]  # a free place 3 m from the truth
    far = (float(x), float(y), run.start_pose[2] + 2.0)
    tr, info = track(run.bag, kset.map_yaml, cfg, initial_pose=far)
    assert info["initial_pose"] == far
    ev, _, _, _, armed = events_from_trace(tr, "scan-fit")
    # Never localised: nothing was lost, so no kidnap event.
    if armed is None:
        assert ev == []
    else:
        assert armed > 0.0


def test_an_initial_pose_off_the_map_is_an_error(kset: KidnapSet) -> None:
    run = kset.run("nokidnap-static")
    with pytest.raises(RunError, match="--initial-pose 500,500,0 is not in the map's free space"):
        track(run.bag, kset.map_yaml, _cfg(50), initial_pose=(500.0, 500.0, 0.0))


def test_threshold_override_keeps_hysteresis() -> None:
    t = np.arange(0.0, 10.0, 0.2)
    s = np.where((t >= 4.0) & (t < 6.0), 0.35, 0.9)
    s[(t > 4.6) & (t < 4.8)] = 0.44  # a wobble above the threshold but below the release
    tr = TrackTrace(t, s, s, s, s, s, np.zeros(t.size, dtype=np.int64), np.zeros((t.size, 3)), s, fit=s)
    ev, thr, rel, below, armed = events_from_trace(tr, "scan-fit", threshold=0.4, min_duration_s=0.5)
    assert (thr, rel) == (0.4, pytest.approx(0.5)) and len(ev) == 1
    assert ev[0].t_start == pytest.approx(4.0) and ev[0].t_detect == pytest.approx(4.6)
    assert ev[0].t_end == pytest.approx(6.0)


def test_score_detection() -> None:
    events = [
        Event(1.0, 1.5, 2.0, 0.2),  # before any kidnap: false alarm
        Event(10.2, 10.8, None, 0.1),  # detects the kidnap at 10 s after 0.8 s
        Event(14.0, 14.5, 15.0, 0.3),  # still lost after that kidnap: a repeat
        Event(30.0, 33.0, None, 0.2),  # 3 s after the kidnap at 30 s: too late
    ]
    sc = score_detection(events, [10.0, 30.0], duration_s=3600.0, tolerance_s=2.0)
    assert sc["kidnaps"] == 2 and sc["detected"] == 1 and sc["missed"] == 1
    assert sc["delays_s"][0] == pytest.approx(0.8) and sc["delays_s"][1] is None
    assert sc["late_s"][1] == pytest.approx(3.0)
    assert sc["false_alarms"] == 1 and sc["false_alarms_per_hour"] == pytest.approx(1.0)
    assert sc["false_alarm_times_s"] == [1.5] and sc["repeats"] == 1
    none = score_detection([{"t_s": 5.0}], [], duration_s=1800.0)
    assert none["false_alarms"] == 1 and none["false_alarms_per_hour"] == pytest.approx(2.0)


def test_scan_odometry_interpolation(tmp_path: Path) -> None:
    bag = tmp_path / "b"
    with BagWriter(bag) as bw:
        for k in range(5):
            t = 1_000_000_000 + k * 100_000_000
            bw.write_odometry("/odom", Odometry(t, "odom", "base_link", 0.1 * k, 0.0, 0.0))
            scan = LaserScan(t + 50_000_000, "laser", 0.0, 0.1, 0.1, 10.0, np.ones(3, dtype=np.float32))
            bw.write_scan("/scan", scan)
    from vprtool.io.odometry import read_odometry, scans_with_odometry

    with open_bag(bag) as b:
        track = read_odometry(b, "/odom", "odom", "base_link")
        out = list(scans_with_odometry(b, "/scan", track))
    assert len(out) == 5
    for k, (t, odom, _) in enumerate(out[:4]):
        assert t == 1_050_000_000 + k * 100_000_000
        assert odom is not None and odom[0] == pytest.approx(0.1 * k + 0.05)
    # The last scan lies after the last odometry sample, within the tolerance: held.
    assert out[4][1] is not None and out[4][1][0] == pytest.approx(0.4)
