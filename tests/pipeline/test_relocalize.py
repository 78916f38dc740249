"""relocalize end to end on a simulated lab: VPR seeds, the filter converges, results are
reproducible, and global mode runs the same filter from a uniform cloud."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.pipeline.conftest import other_building_map, small_cfg
from vprtool.errors import ConfigError, RunError
from vprtool.pipeline.relocalize import expand_jobs, relocalize


def _truth_at(lab: Path, name: str, t_s: float, bag_start_ns: int) -> np.ndarray:
    """True map-frame pose from the simulator's hidden truth (tests only)."""
    from vprtool.io.groundtruth import read_trajectory

    manifest = json.loads((lab / "manifest.json").read_text())
    trial = next(t for t in manifest["trials"] if t["name"] == name)
    off = json.loads((lab / "truth" / "vicon_to_map.json").read_text())
    traj = read_trajectory(lab / trial["gt"])
    from vprtool.core.calibration import apply_se2

    p = traj.interpolate([bag_start_ns + int(round(t_s * 1e9))], tolerance_ns=int(5e7))
    return apply_se2([off["x"], off["y"], off["yaw"]], p)[0]


@pytest.fixture(scope="module")
def vpr_runs(lab: Path, lab_db: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    out = tmp_path_factory.mktemp("runs") / "vpr"
    res = relocalize([lab / "manifest.json"], lab / "map.yaml", out, lab_db, "vpr", small_cfg(), plots=True)
    return out, res


def test_vpr_mode_converges_close_to_the_truth(lab: Path, vpr_runs: tuple[Path, list]) -> None:
    out, results = vpr_runs
    assert len(results) == 4
    good = 0
    for r in results:
        assert (out / r.name / "result.json").exists() and (out / r.name / "trace.csv").exists()
        if r.converged:
            t = _truth_at(lab, r.name, r.final_pose.t_s, r.bag_start_ns)
            err = math.hypot(r.final_pose.x - t[0], r.final_pose.y - t[1])
            yaw = abs(math.remainder(r.final_pose.yaw - t[2], 2 * math.pi))
            good += err < 0.3 and yaw < math.radians(15)
    assert good == 4, [(r.name, r.converged, r.final_pose) for r in results]


def test_result_json_has_the_contract_keys(vpr_runs: tuple[Path, list]) -> None:
    out, results = vpr_runs
    r = json.loads((out / results[0].name / "result.json").read_text())
    for key in (
        "name",
        "bag",
        "mode",
        "initial_pose",
        "final_pose",
        "converged",
        "time_to_converge_s",
        "clusters",
        "hypotheses",
        "timings",
        "bag_start_ns",
        "trigger_t_s",
        "recoveries",
    ):
        assert key in r
    assert isinstance(r["recoveries"], int) and r["recoveries"] >= 0
    assert set(r["initial_pose"]) == {"x", "y", "yaw", "t_s"}
    assert r["mode"] == "vpr" and r["clusters"] and r["hypotheses"]
    stages = ("read_s", "query_images_s", "embed_s", "retrieval_s", "cluster_s", "scan_check_s", "filter_s")
    for key in (*stages, "vpr_s", "write_s", "total_s"):
        assert r["timings"][key] >= 0.0, key
    assert sum(r["timings"][k] for k in stages) <= r["timings"]["total_s"]
    header = (out / results[0].name / "trace.csv").read_text().splitlines()[0]
    assert header == "t_s,x,y,yaw,score,spread,particles"
    assert (out / "config.yaml").exists()
    for png in ("matches.png", "clusters.png", "particles_init.png", "particles_final.png"):
        assert (out / results[0].name / png).stat().st_size > 1000


def test_initial_pose_from_vpr_and_the_scan_check_is_close(lab: Path, vpr_runs: tuple[Path, list]) -> None:
    """Default mode: yaw from the rotation, then the scan check moves the best cluster onto
    the scan, so the seed is centimetres, not metres, off (the thesis reported 0.67 m)."""
    _, results = vpr_runs
    errs, yaws, centre = [], [], []
    for r in results:
        t = _truth_at(lab, r.name, r.initial_pose.t_s, r.bag_start_ns)
        errs.append(math.hypot(r.initial_pose.x - t[0], r.initial_pose.y - t[1]))
        yaws.append(abs(math.degrees(math.remainder(r.initial_pose.yaw - t[2], 2 * math.pi))))
        best = max(r.hypotheses, key=lambda h: h["scan_score"])
        assert best["kept"] and best["vpr_x"] is not None
        centre.append(math.hypot(best["vpr_x"] - t[0], best["vpr_y"] - t[1]))
    assert float(np.median(errs)) < 0.15, errs
    assert float(np.median(yaws)) < 5.0, yaws
    assert float(np.median(errs)) < float(np.median(centre)), (errs, centre)


def test_same_seed_same_numbers(lab: Path, lab_db: Path, tmp_path: Path) -> None:
    bag = [lab / "bags" / "trial_01_static"]
    a = relocalize(bag, lab / "map.yaml", tmp_path / "a", lab_db, "vpr", small_cfg(seed=3), plots=False)[0]
    b = relocalize(bag, lab / "map.yaml", tmp_path / "b", lab_db, "vpr", small_cfg(seed=3), plots=False)[0]
    assert a.final_pose == b.final_pose and a.initial_pose == b.initial_pose
    assert (tmp_path / "a" / a.name / "trace.csv").read_text() == (
        tmp_path / "b" / b.name / "trace.csv"
    ).read_text()


def test_global_mode_needs_no_database(lab: Path, tmp_path: Path) -> None:
    cfg = small_cfg(**{"filter.particles": 3000, "filter.time_limit_s": 15})
    res = relocalize(
        [lab / "bags" / "trial_01_static"], lab / "map.yaml", tmp_path / "g", None, "global", cfg, plots=False
    )
    r = res[0]
    assert r.mode == "global" and r.initial_pose is None
    trace = (tmp_path / "g" / r.name / "trace.csv").read_text().splitlines()
    assert len(trace) >= 2
    rows = [[float(v) for v in line.split(",")] for line in trace[1:]]
    # the filter narrows the cloud from map scale, and its verdict matches its own last row
    assert rows[-1][5] < rows[0][5]
    last_ok = rows[-1][4] >= cfg.filter.converge_score and rows[-1][5] <= cfg.filter.converge_spread
    assert r.converged == last_ok
    assert all(int(row[6]) == 3000 for row in rows)


def test_bad_input(lab: Path, lab_db: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--db"):
        relocalize(
            [lab / "bags" / "trial_01_static"], lab / "map.yaml", tmp_path / "x", None, "vpr", small_cfg()
        )
    with pytest.raises(ConfigError, match="mode"):
        relocalize(
            [lab / "bags" / "trial_01_static"], lab / "map.yaml", tmp_path / "x", lab_db, "magic", small_cfg()
        )
    with pytest.raises(RunError, match="share the run name"):
        expand_jobs([lab / "bags" / "trial_01_static", lab / "bags" / "trial_01_static"])
    # the mapping run drives around: --start/--end after the end of the bag finds no images
    with pytest.raises(RunError):
        relocalize(
            [lab / "bags" / "trial_01_static"],
            lab / "map.yaml",
            tmp_path / "y",
            lab_db,
            "vpr",
            small_cfg(**{"query.start_s": 1000.0, "query.end_s": 1001.0}),
        )
    assert not (tmp_path / "y" / "trial_01_static").exists()


def test_deskew_undoes_the_rotation_during_a_sweep() -> None:
    from vprtool.core.grid import OccupancyGrid
    from vprtool.core.raycast import raycast
    from vprtool.core.scan import deskew
    from vprtool.core.types import LaserScan
    from vprtool.io.odometry import OdomTrack

    d = np.zeros((100, 100), dtype=np.int16)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    d[30:40, 20:35] = 100
    grid = OccupancyGrid(d, 0.05)
    w, t0, ti = 1.0, 1_000_000_000, 0.0005  # rad/s, stamp (ns), s per beam
    odom_t = np.arange(0, 2_000_000_000, 10_000_000, dtype=np.int64) + 500_000_000
    odom = OdomTrack(
        odom_t,
        np.column_stack([np.zeros(odom_t.size), np.zeros(odom_t.size), (odom_t - t0) * 1e-9 * w]),
        "test",
        "odom",
        "base_link",
    )
    centre, laser = np.array([2.5, 2.5]), np.array([0.1, 0.0, 0.0])
    angles = -np.pi + np.arange(360) * np.pi / 180
    ranges = np.empty(360)
    for i, a in enumerate(angles):  # each beam cast from the pose at its own time
        yaw = w * i * ti
        lp = np.array([centre[0] + 0.1 * np.cos(yaw), centre[1] + 0.1 * np.sin(yaw), yaw])
        ranges[i] = raycast(grid, lp, np.array([a]), 12.0)[0]
    scan = LaserScan(
        t0, "laser", -np.pi, np.pi / 180, 0.1, 12.0, ranges.astype(np.float32), time_increment=ti
    )
    r, a = deskew(scan, odom.at, laser)
    truth = raycast(grid, np.array([centre[0] + 0.1, centre[1], 0.0]), a, 12.0)
    ok = np.isfinite(truth) & np.isfinite(r)
    assert np.median(np.abs(r[ok] - truth[ok])) < 0.01
    # without deskewing the late beams are off by the 10 degrees turned during the sweep
    assert abs(a[-1] - angles[-1]) > np.radians(9.0)


def test_respread_keeps_the_heaviest_and_covers_the_map() -> None:
    from vprtool.core.grid import OccupancyGrid
    from vprtool.core.particle_filter import ParticleFilter
    from vprtool.core.sensor import LikelihoodField

    grid = OccupancyGrid(np.zeros((200, 200), dtype=np.int16), 0.05)
    pf = ParticleFilter(LikelihoodField(grid))
    rng = np.random.default_rng(0)
    parts = np.column_stack([np.full(100, 5.0), np.full(100, 5.0), np.zeros(100)])
    lw = np.linspace(-10, 0, 100)
    pf.set_particles(parts + np.column_stack([np.arange(100) * 1e-3, np.zeros(100), np.zeros(100)]), lw)
    heaviest = pf.particles[np.argsort(pf.log_weights)[50:]].copy()
    pf.respread(0.5, rng)
    assert pf.n == 100
    assert np.allclose(pf.particles[:50], heaviest)
    spread = pf.particles[50:, :2]
    assert spread.std(axis=0).min() > 2.0  # uniform over a 10 m square


def test_relocalize_after_a_detected_kidnap(
    lab: Path, lab_db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The thesis chain detect → spin → VPR → PF: the start comes from detect's events.json."""
    from tests.test_cli import run
    from vprtool.pipeline.relocalize import event_start_s

    events = tmp_path / "events.json"
    events.write_text(json.dumps({"events": [{"t_s": 0.4, "score": 0.1}]}))
    assert event_start_s(events) == 0.4
    bag = lab / "bags" / "trial_02_static"
    code, out, err = run(
        [
            "relocalize",
            str(bag),
            "--db",
            str(lab_db),
            "--map",
            str(lab / "map.yaml"),
            "--out",
            str(tmp_path / "r"),
            "--after-event",
            str(events),
            "--no-plots",
            "--set",
            "filter.time_limit_s=12",
        ],
        capsys,
    )
    assert code == 0, err
    r = json.loads((tmp_path / "r" / "trial_02_static" / "result.json").read_text())
    # the query window is the spin after the event (the robot stands still for 1 s first)
    assert r["trigger_t_s"] >= 0.9 and r["spin"]["start_s"] == pytest.approx(r["trigger_t_s"])
    assert not list((tmp_path / "r" / "trial_02_static").glob("*.png"))
    events.write_text(json.dumps({"events": []}))
    code, _, err = run(
        [
            "relocalize",
            str(bag),
            "--db",
            str(lab_db),
            "--map",
            str(lab / "map.yaml"),
            "--out",
            str(tmp_path / "r2"),
            "--after-event",
            str(events),
        ],
        capsys,
    )
    assert code == 1 and "no kidnap event" in err


def test_every_run_says_converged_ambiguous_or_failed_with_its_candidates(
    vpr_runs: tuple[Path, list],
) -> None:
    out, results = vpr_runs
    for r in results:
        doc = json.loads((out / r.name / "result.json").read_text())
        assert doc["status"] in ("converged", "ambiguous", "failed")
        assert doc["converged"] == (doc["status"] == "converged")
        assert doc["candidates"], doc
        first = doc["candidates"][0]
        assert set(first) >= {"x", "y", "yaw", "weight", "appearance_score", "scan_score", "source"}
        assert math.isclose(sum(c["weight"] for c in doc["candidates"]), 1.0, rel_tol=1e-6)
        if doc["status"] == "converged":
            assert doc["final_fit"] >= 0.85
        # the final pose is the answer only when converged; then it is the first candidate
        if doc["status"] == "converged":
            assert (doc["final_pose"]["x"], doc["final_pose"]["y"]) == pytest.approx((first["x"], first["y"]))


def test_scan_mode_finds_the_robot_without_camera_or_database(lab: Path, tmp_path: Path) -> None:
    cfg = small_cfg()
    res = relocalize([lab / "bags" / "trial_01_static"], lab / "map.yaml", tmp_path / "s", None, "scan", cfg)
    r = res[0]
    assert r.mode == "scan" and r.status in ("converged", "ambiguous")
    if r.status == "converged":
        assert r.final_pose is not None
        t = _truth_at(lab, r.name, r.final_pose.t_s, r.bag_start_ns)
        assert math.hypot(r.final_pose.x - t[0], r.final_pose.y - t[1]) < 0.5
    doc = json.loads((tmp_path / "s" / r.name / "result.json").read_text())
    assert doc["mode"] == "scan" and doc["candidates"][0]["source"].startswith("scan")
    assert all(c["mapped_fit"] is not None for c in doc["candidates"])
    png = tmp_path / "s" / r.name / "candidates.png"
    assert png.exists() and png.stat().st_size > 10_000  # the scan match's figure


def test_a_database_from_another_building_is_refused(lab: Path, lab_db: Path, tmp_path: Path) -> None:
    """The lab database against a map of somewhere else: one line, nothing written."""
    other = other_building_map(tmp_path)
    with pytest.raises(ConfigError, match="does not belong to map"):
        relocalize([lab / "bags" / "trial_01_static"], other, tmp_path / "x", lab_db, "vpr", small_cfg())
    assert not (tmp_path / "x").exists()


def test_a_bad_bag_among_several_is_listed_and_the_others_are_kept(lab: Path, tmp_path: Path) -> None:
    bad = tmp_path / "broken"
    bad.mkdir()
    (bad / "metadata.yaml").write_text("not: [a bag")
    cfg = small_cfg(**{"filter.time_limit_s": 3})
    res = relocalize(
        [lab / "bags" / "trial_01_static", bad], lab / "map.yaml", tmp_path / "g", None, "global", cfg
    )
    assert [r.name for r in res] == ["trial_01_static"]
    assert [f[0] for f in res.failures] == ["broken"]
    doc = json.loads((tmp_path / "g" / "failures.json").read_text())
    assert doc["failures"][0]["name"] == "broken" and doc["failures"][0]["error"]
    assert (tmp_path / "g" / "trial_01_static" / "result.json").exists()
    assert not (tmp_path / "g" / "broken").exists()
    # a second run into the same folder is refused unless --force
    with pytest.raises(RunError, match="--force"):
        relocalize([lab / "bags" / "trial_01_static"], lab / "map.yaml", tmp_path / "g", None, "global", cfg)


def test_lookalikes_and_verified_appearance_feed_the_outcome(lab: Path, lab_db: Path, tmp_path: Path) -> None:
    """outcome.lookalikes bounds the global matcher's places handed to the outcome, and
    outcome.verify blends ORB-verified views into the appearance of the tied places."""
    job = [lab / "bags" / "trial_01_static"]
    # margin 1: every place is tied, so the verification runs (it is skipped when one place fits best)
    plain = small_cfg(**{"outcome.verify": "none", "outcome.lookalikes": 1, "outcome.margin": 1.0})
    checked = small_cfg(
        **{
            "outcome.verify": "orb",
            "outcome.lookalikes": 10,
            "outcome.verify_weight": 1.0,
            "outcome.margin": 1.0,
        }
    )
    (a,) = relocalize(job, lab / "map.yaml", tmp_path / "a", lab_db, "vpr", plain, plots=False)
    (b,) = relocalize(job, lab / "map.yaml", tmp_path / "b", lab_db, "vpr", checked, plots=False)
    n_scan = [sum(c.source == "scan" for c in r.candidates) for r in (a, b)]
    assert n_scan[0] <= 1 and n_scan[1] >= n_scan[0]
    for r in (a, b):
        assert all(
            c.appearance_coverage is not None and 0.0 <= c.appearance_coverage <= 1.0 for c in r.candidates
        )
    # the same place; its appearance is now the verified score, not the global one
    pa = a.candidates[0]
    pb = min(b.candidates, key=lambda c: math.hypot(c.x - pa.x, c.y - pa.y))
    assert math.hypot(pa.x - pb.x, pa.y - pb.y) < 0.3
    assert pb.appearance_score is not None and pa.appearance_score is not None
    assert pb.appearance_score != pytest.approx(pa.appearance_score, abs=1e-6)
    doc = json.loads((tmp_path / "b" / "trial_01_static" / "result.json").read_text())
    assert [c["appearance_coverage"] for c in doc["candidates"]] == pytest.approx(
        [c.appearance_coverage for c in b.candidates]
    )
    # per spin image, one view score per candidate (null: no database view in sight); the seen
    # share is the coverage and, without verification, their mean over the spin the score
    for run, verified in (("a", False), ("b", True)):
        doc = json.loads((tmp_path / run / "trial_01_static" / "result.json").read_text())
        for c in doc["candidates"]:
            v = c["view_scores"]
            assert isinstance(v, list) and len(v) == doc["queries"]
            seen = [x for x in v if x is not None]
            assert c["appearance_coverage"] == pytest.approx(len(seen) / len(v))
            if not verified:
                assert c["appearance_score"] == pytest.approx(sum(seen) / len(v))
        # the beam model's score over the last scans, for the places tied on the fit (null for
        # the others): the answer explains its beams best
        lls = [c["scan_ll"] for c in doc["candidates"]]
        assert isinstance(lls[0], float) and math.isfinite(lls[0])
        assert all(x is None or (isinstance(x, float) and x <= lls[0]) for x in lls)


def test_weak_beams_widen_the_tie_in_the_judge(lab: Path, lab_db: Path, tmp_path: Path) -> None:
    """outcome.weak_beams / weak_margin: when the best place explains its beams worse than
    weak_beams, every place within weak_margin of its fit is tied, and the judge weighs the
    beams of all of them (not only of those within margin)."""
    job = [lab / "bags" / "trial_01_static"]
    base = {
        "outcome.verify": "none",
        "outcome.lookalikes": 10,
        "outcome.margin": 0.0,
        "scanmatch.window": 0.5,
        "outcome.map_twins": False,  # the same candidates in both runs: only the tie differs
    }
    (a,) = relocalize(job, lab / "map.yaml", tmp_path / "a", lab_db, "vpr", small_cfg(**base), plots=False)
    # +10 per beam is more than any scan reaches: this scan counts as poorly explained
    wide = small_cfg(**base, **{"outcome.weak_beams": 10.0, "outcome.weak_margin": 1.0})
    (b,) = relocalize(job, lab / "map.yaml", tmp_path / "b", lab_db, "vpr", wide, plots=False)
    assert len(a.candidates) >= 2 and len(b.candidates) == len(a.candidates)
    assert sum(c.scan_ll is not None for c in a.candidates) < len(a.candidates)
    assert all(c.scan_ll is not None for c in b.candidates)
    # all of them tied: the beams (or the images) have to pick one, the fit alone does not
    assert f"{len(b.candidates)} places fit alike" in b.reason, b.reason
    assert "places fit alike" not in a.reason, a.reason


def test_a_clear_candidate_answers_even_when_the_filter_did_not_converge(
    lab: Path, lab_db: Path, tmp_path: Path
) -> None:
    """The filter cannot converge under an impossible rule; the refined candidates still name
    the place when their fit is above outcome.unconverged_min_fit, and never below it."""
    job = [lab / "bags" / "trial_01_static"]
    never = {"filter.converge_score": 1.0, "filter.time_limit_s": 4}
    (a,) = relocalize(job, lab / "map.yaml", tmp_path / "a", lab_db, "vpr", small_cfg(**never), plots=False)
    strict = small_cfg(**never, **{"outcome.unconverged_min_fit": 1.0, "outcome.settled_answers": False})
    (b,) = relocalize(job, lab / "map.yaml", tmp_path / "b", lab_db, "vpr", strict, plots=False)
    assert b.status == "failed" and "no convergence within 4 s" in b.reason
    # not converged 1.5 s after seeding, twice in 4 s: half the cloud respread each time
    assert json.loads((tmp_path / "b" / b.name / "result.json").read_text())["recoveries"] >= 2
    assert a.status in ("converged", "ambiguous")
    if a.status == "converged":
        assert "the filter did not converge" in a.reason and a.final_fit is not None and a.final_fit >= 0.93
        t = _truth_at(lab, a.name, a.final_pose.t_s, a.bag_start_ns)
        assert math.hypot(a.final_pose.x - t[0], a.final_pose.y - t[1]) < 0.3


def test_lidar_only_answers_need_outcome_lidar_min_fit_and_images_are_exempt(
    lab: Path, lab_db: Path, tmp_path: Path
) -> None:
    """outcome.lidar_min_fit / lidar_see_through: with no images (--mode global) an answer
    fitting under the one with more of its beams through the map's walls than the other fails,
    its candidates still listed (a bag on another building's map does both there:
    benchmarks/wrong_map.py). A true answer, its beams short of the walls, stands; vpr mode,
    whose images tie the bag to the map, is not held to it."""
    job = [lab / "bags" / "trial_01_static"]
    glob = {"filter.particles": 3000, "filter.time_limit_s": 15}
    (a,) = relocalize(job, lab / "map.yaml", tmp_path / "a", None, "global", small_cfg(**glob), plots=False)
    assert a.status == "converged", a.reason
    assert a.final_fit is not None and a.final_fit >= 0.9
    t = _truth_at(lab, a.name, a.final_pose.t_s, a.bag_start_ns)
    assert math.hypot(a.final_pose.x - t[0], a.final_pose.y - t[1]) < 0.3
    # A true answer sends few beams through the walls: it stands unless that is ruled out too.
    high = {**glob, "outcome.lidar_min_fit": 0.9999}
    (h,) = relocalize(job, lab / "map.yaml", tmp_path / "h", None, "global", small_cfg(**high), plots=False)
    assert h.status == "converged", h.reason
    assert h.candidates[0].see_through is not None and h.candidates[0].see_through <= 0.15
    strict = {**high, "outcome.lidar_see_through": 0.0}
    (b,) = relocalize(job, lab / "map.yaml", tmp_path / "b", None, "global", small_cfg(**strict), plots=False)
    # (a real scan: some beam of it ends a little beyond some mapped wall)
    assert (a.candidates[0].see_through or 0.0) > 0.0
    assert b.status == "failed" and not b.converged
    assert f"best scan fit {a.final_fit:.3f} is below outcome.lidar_min_fit 1.00 and" in b.reason
    assert "outcome.lidar_see_through 0 %" in b.reason and "another building" in b.reason
    best = b.candidates[0]
    assert math.hypot(best.x - a.final_pose.x, best.y - a.final_pose.y) < 0.3
    result = json.loads((tmp_path / "b" / b.name / "result.json").read_text())
    assert result["status"] == "failed" and result["candidates"]
    (c,) = relocalize(job, lab / "map.yaml", tmp_path / "c", lab_db, "vpr", small_cfg(**strict), plots=False)
    assert c.status == "converged", c.reason


def test_a_settled_filter_answers_with_the_candidates_when_its_score_stays_low(
    lab: Path, lab_db: Path, tmp_path: Path
) -> None:
    """outcome.settled_answers: a filter that settled on one tight mode, its score under an
    impossible converge_score (people and moved furniture pull a true fit down), answers
    where the candidates' evidence names that same place; off, the run fails. A bag that
    ends before filter.time_limit_s says so."""
    job = [lab / "bags" / "trial_01_static"]
    low = {"filter.converge_score": 1.0, "filter.time_limit_s": 1000, "outcome.unconverged_min_fit": 1.0}
    (a,) = relocalize(job, lab / "map.yaml", tmp_path / "a", lab_db, "vpr", small_cfg(**low), plots=False)
    off = small_cfg(**low, **{"outcome.settled_answers": False})
    (b,) = relocalize(job, lab / "map.yaml", tmp_path / "b", lab_db, "vpr", off, plots=False)
    assert a.status == "converged", a.reason
    assert "the filter settled here, its score under filter.converge_score 1.00" in a.reason
    t = _truth_at(lab, a.name, a.final_pose.t_s, a.bag_start_ns)
    assert math.hypot(a.final_pose.x - t[0], a.final_pose.y - t[1]) < 0.3
    assert b.status == "failed" and b.final_pose is not None
    assert "the bag ended" in b.reason and "before it converged (filter.time_limit_s 1000 s)" in b.reason
    assert "no convergence within" not in b.reason


def test_map_twins_put_the_places_the_map_cannot_tell_apart_before_the_judge(
    lab: Path, lab_db: Path, tmp_path: Path
) -> None:
    """outcome.map_twins: the places where the map looks as it does at the best-fitting
    candidate join the candidates (source "twin"), each refined and scored on the robot's
    scan like the others; off, none does. The lab has no real twin: the answer stays."""
    job = [lab / "bags" / "trial_01_static"]
    # a wide matcher window and a wide tie: the lab's half-alike places count as twins here
    wide = {"outcome.twin_window": 0.5, "outcome.weak_margin": 1.0, "outcome.weak_beams": 10.0}
    on = small_cfg(**wide)
    (a,) = relocalize(job, lab / "map.yaml", tmp_path / "a", lab_db, "vpr", on, plots=False)
    off = small_cfg(**wide, **{"outcome.map_twins": False})
    (b,) = relocalize(job, lab / "map.yaml", tmp_path / "b", lab_db, "vpr", off, plots=False)
    twins = [c for c in a.candidates if c.source == "twin"]
    assert twins and not any(c.source == "twin" for c in b.candidates)
    assert all(0.0 <= c.scan_score <= 1.0 and c.scan_score < a.candidates[0].scan_score + 0.05 for c in twins)
    assert a.status == b.status


def test_each_bag_is_opened_and_its_odometry_read_once(
    lab: Path, lab_db: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the VPR stage, the look-alike search and the filter share one reader and one odometry
    import vprtool.io.odometry as odometry_io
    import vprtool.pipeline.relocalize as reloc

    opened: list[str] = []
    reads: list[str] = []
    real_open, real_read = reloc.open_bag, odometry_io.read_odometry

    def counting_open(path: object) -> object:
        opened.append(str(path))
        return real_open(path)  # type: ignore[arg-type]

    def counting_read(*args: object, **kw: object) -> object:
        reads.append("odom")
        return real_read(*args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(reloc, "open_bag", counting_open)
    monkeypatch.setattr(odometry_io, "read_odometry", counting_read)
    cfg = small_cfg(**{"filter.time_limit_s": 2})
    assert cfg.outcome.enabled and cfg.outcome.global_candidates  # the look-alike search runs
    bag = lab / "bags" / "trial_01_static"
    res = relocalize([bag], lab / "map.yaml", tmp_path / "v", lab_db, "vpr", cfg, plots=False)
    assert res[0].timings.get("lookalikes_s", 0.0) > 0.0
    assert opened == [str(bag)] and reads == ["odom"]
    opened.clear()
    reads.clear()
    relocalize([bag], lab / "map.yaml", tmp_path / "s", None, "scan", cfg, plots=False)
    assert opened == [str(bag)] and reads == ["odom"]
