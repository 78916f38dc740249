"""io.runs: every file that crosses a stage boundary reads back as it was written, reads what
older versions wrote, and is refused in one line naming the file and the key."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vprtool.errors import GroundTruthError, RunError
from vprtool.io.runs import (
    Calibration,
    Candidate,
    EventsFile,
    KidnapEvent,
    Manifest,
    ManifestRun,
    ManifestTrial,
    RunResult,
    Spin,
    TimedPose,
    Trace,
    find_runs,
    manifest_to_json,
    read_calibration,
    read_events,
    read_manifest,
    read_result,
    read_run,
    read_trace,
    run_labels,
    write_calibration,
    write_events,
    write_manifest,
    write_result,
    write_trace,
)


def _result(**kw: object) -> RunResult:
    base: dict[str, object] = {
        "name": "trial_01_static",
        "mode": "vpr",
        "bag": "/data/bags/trial_01_static",
        "bag_start_ns": 1_700_000_000_123_456_789,
        "initial_pose": TimedPose(1.25, -0.5, 0.75, 12.4),
        "final_pose": TimedPose(1.3, -0.45, 0.7, 19.9),
        "status": "ambiguous",
        "time_to_converge_s": None,
        "trigger_t_s": 5.0,
        "converged_t_s": None,
        "reason": "two places fit the scan",
        "spin": Spin(5.0, 12.4, 6.4),
        "queries": 18,
        "matches": 90,
        "clusters": ({"label": 0, "x": 1.0, "y": -0.4, "members": 40},),
        "hypotheses": ({"x": 1.2, "y": -0.5, "yaw": 0.7, "kept": True, "extent": [0.0, -1.0, 2.0, 0.0]},),
        "candidates": (
            Candidate(1.3, -0.45, 0.7, 0.6, 0.8, 0.9),
            Candidate(
                4.0, 2.0, -3.0, 0.4, None, 0.85, view_scores=(0.5, 0.25), scan_ll=-0.75, mapped_fit=0.83
            ),
        ),
        "timings": {"vpr_s": 1.5, "filter_s": 3.25},
        "env": "static",
        "position": "1",
        "extra": {"note": "kept as it is"},
    }
    base.update(kw)
    return RunResult(**base)  # type: ignore[arg-type]


def _one_line(e: pytest.ExceptionInfo[BaseException]) -> str:
    msg = str(e.value)
    assert "\n" not in msg
    return msg


# ----------------------------------------------------------------------------- result.json


def test_result_round_trip(tmp_path: Path) -> None:
    r = _result()
    (tmp_path / "run").mkdir()
    path = write_result(tmp_path / "run", r)
    assert path == tmp_path / "run" / "result.json"
    back = read_result(tmp_path / "run")
    assert back == r
    assert back.candidates[1].appearance_score is None and not back.converged
    doc = json.loads(path.read_text())
    assert doc["status"] == "ambiguous" and doc["converged"] is False
    assert doc["candidates"][0] == {
        "x": 1.3, "y": -0.45, "yaw": 0.7, "weight": 0.6, "appearance_score": 0.8, "scan_score": 0.9,
        "source": "", "appearance_coverage": None, "see_through": None, "view_scores": None, "scan_ll": None,
        "mapped_fit": None,
    }  # fmt: skip
    assert doc["candidates"][1]["scan_ll"] == -0.75 and doc["candidates"][1]["mapped_fit"] == 0.83
    assert doc["candidates"][1]["view_scores"] == [0.5, 0.25]
    # a view the database lacks is null in the file and NaN in the record
    doc["candidates"][1]["view_scores"] = [None, 0.5]
    path.write_text(json.dumps(doc))
    vs = read_result(tmp_path / "run").candidates[1].view_scores
    assert vs is not None and math.isnan(vs[0]) and vs[1] == 0.5
    doc["candidates"][1]["view_scores"] = "0.5"
    path.write_text(json.dumps(doc))
    with pytest.raises(RunError, match=r"candidates\[1\]\.view_scores must be a list"):
        read_result(tmp_path / "run")
    # a heading that was not estimated is null in the file and NaN in the record
    write_result(tmp_path / "r2.json", _result(final_pose=TimedPose(1.0, 2.0, math.nan, 3.0)))
    assert json.loads((tmp_path / "r2.json").read_text())["final_pose"]["yaw"] is None
    assert math.isnan(read_result(tmp_path / "r2.json").final_pose.yaw)  # type: ignore[union-attr]


def test_result_status_from_old_files_and_contradictions(tmp_path: Path) -> None:
    p = tmp_path / "result.json"
    for converged, status in ((True, "converged"), (False, "failed")):
        p.write_text(json.dumps({"name": "r", "mode": "global", "converged": converged}))
        assert read_result(p).status == status
    p.write_text(json.dumps({"name": "r", "mode": "vpr", "status": "ambiguous"}))
    assert read_result(p).converged is False
    p.write_text(json.dumps({"mode": "vpr", "status": "failed", "converged": True}))
    with pytest.raises(RunError, match="contradicts 'converged'") as e:
        read_result(p)
    _one_line(e)
    with pytest.raises(RunError, match="status must be one of"):
        _result(status="lost")


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ("{not json", "is not valid JSON"),
        ("[1, 2]", "must hold a JSON object"),
        ('{"name": "r"}', "'mode' missing"),
        ('{"mode": "vpr", "final_pose": {"x": 1, "y": 2}}', "'final_pose' lacks 't_s'"),
        ('{"mode": "vpr", "final_pose": {"x": "1", "y": 2, "t_s": 0}}', "final_pose.x must be a number"),
        ('{"mode": "vpr", "status": "lost"}', "'status' must be one of converged, ambiguous, failed"),
        ('{"mode": "vpr", "candidates": [{"x": 1, "y": 2, "yaw": 0}, {"x": 1, "y": 2}]}', r"candidates\[1\] lacks 'yaw'"),
        ('{"mode": "vpr", "bag_start_ns": 1.5}', "'bag_start_ns' must be an integer"),
        ('{"mode": "vpr", "converged": "yes"}', "'converged' must be true or false"),
    ],
)  # fmt: skip
def test_result_corrupt(tmp_path: Path, doc: str, match: str) -> None:
    (tmp_path / "result.json").write_text(doc)
    with pytest.raises(RunError, match=match) as e:
        read_result(tmp_path)
    assert str(tmp_path / "result.json") in _one_line(e)


def test_result_missing_says_how_to_fix(tmp_path: Path) -> None:
    with pytest.raises(RunError) as e:
        read_result(tmp_path / "nope")
    assert _one_line(e) == (
        f"{tmp_path / 'nope' / 'result.json'} does not exist; re-run vprtool relocalize --out DIR and pass that DIR"
    )


# ----------------------------------------------------------------------------- trace.csv


def test_trace_round_trip_and_format(tmp_path: Path) -> None:
    rows = [(0.5, 1.0, 2.0, 0.25, 0.1, 3.0, 1000), (1.0, 1.5, 2.25, -3.0, 0.9, 0.2, 400)]
    path = write_trace(tmp_path, Trace.from_rows(rows))
    assert path.read_text().splitlines() == [
        "t_s,x,y,yaw,score,spread,particles",
        "0.500000,1.000000,2.000000,0.250000,0.100000,3.000000,1000",
        "1.000000,1.500000,2.250000,-3.000000,0.900000,0.200000,400",
    ]
    back = read_trace(path)
    assert len(back) == 2
    np.testing.assert_array_equal(back.t_s, [0.5, 1.0])
    np.testing.assert_array_equal(back.poses, [[1.0, 2.0, 0.25], [1.5, 2.25, -3.0]])
    np.testing.assert_array_equal(back.score, [0.1, 0.9])  # type: ignore[arg-type]
    np.testing.assert_array_equal(back.particles, [1000, 400])  # type: ignore[arg-type]
    # only t_s, x, y are required: no yaw reads as NaN, no particles as -1
    (tmp_path / "t.csv").write_text("t_s,x,y\n1,2,3\n")
    t = read_trace(tmp_path / "t.csv")
    assert math.isnan(t.poses[0, 2]) and t.particles is not None and t.particles[0] == -1


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("", "is empty"),
        ("t,x,y\n1,2,3\n", r"missing column\(s\) t_s"),
        ("t_s,x,y,yaw\n1,2,3\n", "line 2: 3 cells for 4 columns"),
        ("t_s,x,y,yaw\n1,2,3,north\n", "column 'yaw' is not a number"),
        ("t_s,x,y\n2,0,0\n1,0,0\n", "time decreases at data row 2"),
        ("t_s,x,y\n1,inf,0\n", "must be finite"),
    ],
)
def test_trace_corrupt(tmp_path: Path, content: str, match: str) -> None:
    (tmp_path / "trace.csv").write_text(content)
    with pytest.raises(RunError, match=match) as e:
        read_trace(tmp_path / "trace.csv")
    _one_line(e)


def test_run_folders_are_found_by_mode_then_name(tmp_path: Path) -> None:
    for mode, name in (("global", "a"), ("vpr", "b"), ("vpr", "a")):
        d = tmp_path / mode / name
        d.mkdir(parents=True)
        write_result(d, _result(name=name, mode=mode))
    write_trace(tmp_path / "vpr" / "a", Trace.from_rows([(0.0, 1.0, 2.0, 0.0, 0.5, 1.0, 10)]))
    (tmp_path / "vpr" / ".c.partial").mkdir()  # a half-written run is not a run
    (tmp_path / "vpr" / ".c.partial" / "result.json").write_text("{}")
    runs = find_runs([tmp_path / "global", tmp_path / "vpr"])
    assert [(r.mode, r.name) for r in runs] == [("vpr", "a"), ("vpr", "b"), ("global", "a")]
    assert runs[0].trace is not None and runs[1].trace is None
    assert read_run(tmp_path / "vpr" / "b").result == runs[1].result
    with pytest.raises(RunError, match="appears twice"):
        find_runs([tmp_path / "vpr", tmp_path / "vpr" / "a"])


def test_run_labels() -> None:
    assert run_labels("p3_dynamic", None, None, None) == ("dynamic", "p3")
    assert run_labels("odd", None, "static", "7") == ("static", "7")
    assert run_labels("odd", None, None, None) == ("unknown", "odd")


# ----------------------------------------------------------------------------- events.json


def test_events_round_trip_in_detects_key_order(tmp_path: Path) -> None:
    ev = EventsFile(
        events=(KidnapEvent(12.5, 0.05, 12.0, 14.0), KidnapEvent(30.0, 0.1, 29.5, None)),
        bag="b", map="m.yaml", detector="max-weight", threshold=0.2, release=0.4, fires="below",
        min_duration_s=0.5, armed_at_s=1.0, bag_start_ns=10**18, duration_s=60.0,
        initial_pose=(1.0, 2.0, 0.5), updates=300, scans=600, evaluation={"detected": 1}, notes=("n",),
    )  # fmt: skip
    write_events(tmp_path / "events.json", ev)
    doc = json.loads((tmp_path / "events.json").read_text())
    assert list(doc) == [
        "bag", "map", "detector", "threshold", "release", "fires", "min_duration_s", "armed_at_s",
        "bag_start_ns", "duration_s", "initial_pose", "updates", "scans", "events", "evaluation", "notes",
    ]  # fmt: skip
    assert doc["events"][1] == {"t_s": 30.0, "score": 0.1, "t_start_s": 29.5, "t_end_s": None}
    back = read_events(tmp_path / "events.json")
    assert back == ev and back.start_s(1) == 30.0


def test_events_minimal_and_bad(tmp_path: Path) -> None:
    p = tmp_path / "events.json"
    p.write_text(json.dumps({"events": [{"t_s": 0.4, "score": 0.1}]}))
    ev = read_events(p)
    assert ev.start_s() == 0.4 and ev.detector is None
    with pytest.raises(RunError, match=r"has 1 event\(s\); there is no event 2"):
        ev.start_s(1)
    p.write_text(json.dumps({"events": []}))
    with pytest.raises(RunError, match="holds no kidnap event"):
        read_events(p).start_s()
    for doc in ({"evts": []}, {"events": [{"t": 1}]}):
        p.write_text(json.dumps(doc))
        with pytest.raises(RunError, match="is not an events.json written by vprtool detect") as e:
            read_events(p)
        _one_line(e)
    p.write_text(json.dumps({"events": [{"t_s": "soon"}]}))
    with pytest.raises(RunError, match=r"events\[0\].t_s must be a number"):
        read_events(p)


# ----------------------------------------------------------------------------- manifest.json


def _manifest() -> Manifest:
    trial = ManifestTrial(
        name="trial_01_static", env="static", bag="bags/trial_01_static", gt="gt/trial_01_static.csv",
        kidnap_pose=(1.5, -2.0, 0.25), kidnap_time_s=0.0, position=1, spin_start_s=2.0, spin_end_s=8.5,
        duration_s=20.0, people=0, light_gain=1.01,
    )  # fmt: skip
    return Manifest(
        trials=(trial,), world="lab", seed=3, map="map.yaml",
        mapping=ManifestRun("mapping", "bags/mapping", "gt/mapping.csv", 120.0, 5.0), format_version=1,
        bag_format="ros2", gt_format="timestamped", gt_frame="vicon", start_time_ns=10**18,
        topics={"scan": "/scan"}, frames={"map": "map"}, sim={"world": "lab", "trials": 1},
    )  # fmt: skip


def test_manifest_round_trip(tmp_path: Path) -> None:
    m = _manifest()
    path = write_manifest(tmp_path, m)
    assert path == tmp_path / "manifest.json"
    doc = json.loads(path.read_text())
    assert list(doc)[:6] == ["format_version", "world", "seed", "map", "mapping", "trials"]
    assert doc["trials"][0]["kidnap_pose"] == {"x": 1.5, "y": -2.0, "yaw": 0.25}
    back = read_manifest(tmp_path)
    assert back == m and back.path == path
    assert back.resolve(back.trials[0].gt or "") == tmp_path / "gt" / "trial_01_static.csv"


def test_manifest_minimal_writes_back_unchanged(tmp_path: Path) -> None:
    doc = {
        "world": "lab",
        "map": "map.yaml",
        "trials": [{"name": "t0", "env": "static", "gt": "gt/t0.csv", "position": "1", "mine": [1]}],
        "mine": {"a": 1},
    }
    (tmp_path / "manifest.json").write_text(json.dumps(doc))
    m = read_manifest(tmp_path / "manifest.json", require=("gt",))
    assert m.trials[0].bag is None and m.trials[0].position == "1" and m.extra == {"mine": {"a": 1}}
    assert manifest_to_json(m) == doc


def test_manifest_bad(tmp_path: Path) -> None:
    p = tmp_path / "manifest.json"
    p.write_text(json.dumps({"kind": "kidnap-nav", "runs": []}))
    with pytest.raises(RunError, match="no 'trials' list"):
        read_manifest(p)
    p.write_text(json.dumps({"trials": [{"name": "t0", "bag": "b"}]}))
    with pytest.raises(GroundTruthError, match=r"trials\[0\] needs 'name', 'gt'") as e:
        read_manifest(p, require=("gt",), error=GroundTruthError)
    _one_line(e)
    assert read_manifest(p, require=("bag",)).trials[0].bag == "b"
    p.write_text(json.dumps({"trials": [{"name": "t0", "kidnap_pose": {"x": 1, "y": 2}}]}))
    with pytest.raises(RunError, match=r"trials\[0\].kidnap_pose.yaw must be a number"):
        read_manifest(p)


# ----------------------------------------------------------------------------- calibration


def test_calibration_round_trip(tmp_path: Path) -> None:
    cal = Calibration(
        (1.2345678901, -0.5, 0.3), "estimated", bag="m.bag", gt="m.csv", n=200, rms_m=0.002, max_m=0.01
    )
    text = write_calibration(tmp_path / "c.yaml", cal).read_text()
    assert "# residual: rms 0.0020 m, max 0.0100 m over 200 pose pairs" in text
    back = read_calibration(tmp_path / "c.yaml")
    assert back.pose == cal.pose and back.source == "file"
    with pytest.raises(GroundTruthError, match="cannot read calibration") as e:
        read_calibration(tmp_path / "none.yaml")
    _one_line(e)
    (tmp_path / "bad.yaml").write_text("x: [1\n")
    with pytest.raises(GroundTruthError, match="is not valid YAML") as e:
        read_calibration(tmp_path / "bad.yaml")
    _one_line(e)
