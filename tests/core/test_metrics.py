"""Per-run errors and the Table 5.1 / comparison aggregation, against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core.metrics import (
    RunMetrics,
    comparison_table,
    is_success,
    pose_errors,
    run_metrics,
    summarize,
    table51,
)


def _rm(name: str, env: str, ie: float | None, fe: float | None, conv: bool, ttc: float | None = None,
        iy: float | None = None, fy: float | None = 0.0, mode: str = "vpr") -> RunMetrics:  # fmt: skip
    success = is_success(conv, fe, fy, 0.5, 15.0)
    return RunMetrics(name, mode, env, name, ie, iy, fe, fy, conv, ttc, success)


def test_pose_errors_wrap_yaw() -> None:
    d, y = pose_errors([[1.0, 2.0, math.pi - 0.1]], [[4.0, 6.0, -math.pi + 0.1]])
    assert d[0] == pytest.approx(5.0)
    assert y[0] == pytest.approx(0.2)


def test_run_metrics_from_poses() -> None:
    m = run_metrics(
        "p1_static", "vpr", "static", "p1",
        initial_est=[1.0, 1.0, math.nan], initial_gt=[1.3, 1.4, 0.0],
        final_est=[0.1, 0.0, 0.2], final_gt=[0.0, 0.0, 0.0],
        converged=True, time_to_converge_s=4.5, success_dist=0.5, success_yaw_deg=15.0,
    )  # fmt: skip
    assert m.initial_error_m == pytest.approx(0.5)
    assert m.initial_yaw_error_deg is None  # NaN yaw = heading not estimated
    assert m.final_error_m == pytest.approx(0.1)
    assert m.final_yaw_error_deg == pytest.approx(math.degrees(0.2))
    assert m.success and m.time_to_converge_s == 4.5


def test_success_rules() -> None:
    assert is_success(True, 0.5, 15.0, 0.5, 15.0)  # thresholds inclusive
    assert not is_success(False, 0.1, 1.0, 0.5, 15.0)  # not converged
    assert not is_success(True, 0.51, 1.0, 0.5, 15.0)
    assert not is_success(True, 0.1, 15.1, 0.5, 15.0)
    assert not is_success(True, None, None, 0.5, 15.0)
    assert is_success(True, 0.1, None, 0.5, 15.0)  # unknown heading: position only


def test_summarize_skips_none_and_nan() -> None:
    s = summarize([1.0, None, 3.0, math.nan, 2.0])
    assert (s.n, s.mean, s.median, s.min, s.max) == (3, 2.0, 2.0, 1.0, 3.0)
    e = summarize([])
    assert e.n == 0 and e.mean is None


def test_table51_matches_hand_computation() -> None:
    runs = [
        _rm("s1", "static", 0.2, 0.1, True, 3.0, iy=10.0, fy=2.0),
        _rm("s2", "static", 0.8, 0.3, True, 5.0, iy=30.0, fy=4.0),
        _rm("s3", "static", 1.4, 0.9, True, 7.0, iy=50.0, fy=6.0),  # converged, too far: fails
        _rm("s4", "static", 0.6, 0.2, False, None, iy=20.0, fy=1.0),  # not converged: fails
        _rm("d1", "dynamic", 0.5, 0.25, True, 2.0, iy=5.0, fy=3.0),
        _rm("d2", "dynamic", 1.5, 0.45, True, 8.0, iy=None, fy=20.0),  # yaw too large: fails
    ]
    t = table51(runs)
    assert [r.label for r in t.rows[:4]] == ["Success (%)", "Mean (m)", "Min (m)", "Max (m)"]
    assert [c.key for c in t.columns] == [
        "initial_static",
        "initial_dynamic",
        "final_static",
        "final_dynamic",
    ]
    assert [c.group for c in t.columns] == ["Error Initial Pose"] * 2 + ["Error Final Pose"] * 2
    assert [c.label for c in t.columns] == ["Static Env.", "Dynamic Env."] * 2
    # success only under the final pose, as in the thesis
    assert t.get("success_pct", "initial_static") is None
    assert t.get("success_pct", "final_static") == pytest.approx(50.0)
    assert t.get("success_pct", "final_dynamic") == pytest.approx(50.0)
    assert t.get("mean_m", "initial_static") == pytest.approx((0.2 + 0.8 + 1.4 + 0.6) / 4)
    assert t.get("min_m", "initial_static") == pytest.approx(0.2)
    assert t.get("max_m", "initial_static") == pytest.approx(1.4)
    assert t.get("mean_m", "final_static") == pytest.approx((0.1 + 0.3 + 0.9 + 0.2) / 4)
    assert t.get("mean_m", "initial_dynamic") == pytest.approx(1.0)
    assert t.get("max_m", "final_dynamic") == pytest.approx(0.45)
    assert t.get("yaw_mean_deg", "initial_static") == pytest.approx(27.5)
    assert t.get("yaw_median_deg", "initial_static") == pytest.approx(25.0)
    assert t.get("yaw_mean_deg", "initial_dynamic") == pytest.approx(5.0)  # None skipped
    assert t.get("yaw_median_deg", "final_dynamic") == pytest.approx(11.5)
    assert t.get("ttc_mean_s", "final_static") == pytest.approx(5.0)  # converged runs only
    assert t.get("ttc_max_s", "final_dynamic") == pytest.approx(8.0)
    assert t.get("ttc_mean_s", "initial_static") is None
    assert t.get("runs", "final_static") == 4.0


def test_table51_empty_env_is_nan_and_initial_can_be_absent() -> None:
    runs = [_rm("g1", "static", None, 0.2, True, 9.0, mode="global")]
    t = table51(runs)
    assert math.isnan(t.get("mean_m", "initial_static"))  # no initial pose in global mode
    assert math.isnan(t.get("success_pct", "final_dynamic"))  # no dynamic runs
    assert t.get("runs", "initial_static") == 0.0
    assert t.get("success_pct", "final_static") == 100.0


def test_table51_extra_envs_become_columns() -> None:
    t = table51([_rm("x", "unknown", 0.1, 0.1, True, 1.0)])
    assert [c.key for c in t.columns][-1] == "final_unknown"
    assert len(t.columns) == 6


def test_comparison_table() -> None:
    runs = [
        _rm("a", "static", 0.3, 0.1, True, 4.0),
        _rm("b", "dynamic", 0.3, 0.7, True, 6.0),
        _rm("a", "static", None, 0.2, True, 20.0, mode="global"),
        _rm("b", "dynamic", None, 3.0, False, None, mode="global"),
    ]
    c = comparison_table(runs, ["vpr", "global"])
    keys = [col.key for col in c.columns]
    assert keys == ["vpr_static", "vpr_dynamic", "vpr_all", "global_static", "global_dynamic", "global_all"]
    assert c.get("success_pct", "vpr_all") == pytest.approx(50.0)
    assert c.get("success_pct", "global_all") == pytest.approx(50.0)
    assert c.get("converged_pct", "global_all") == pytest.approx(50.0)
    assert c.get("ttc_mean_s", "vpr_all") == pytest.approx(5.0)
    assert c.get("ttc_mean_s", "global_all") == pytest.approx(20.0)
    assert c.get("final_mean_m", "global_all") == pytest.approx(1.6)
    assert c.get("final_median_m", "vpr_all") == pytest.approx(0.4)
    assert c.get("runs", "global_dynamic") == 1.0
    d = c.to_dict()
    assert d["rows"][0]["values"]["vpr_static"] == 100.0  # type: ignore[index]
    assert np.isfinite(c.get("final_mean_m", "vpr_static"))


def test_confident_wrong_ambiguous_precision_and_recall_rows():
    from vprtool.core.metrics import comparison_table, precision, run_metrics, table51

    def run(name, status, err):
        conv = status == "converged"
        est = None if err is None else (err, 0.0, 0.0)
        return run_metrics(
            name, "vpr", "static", name, None, None, est, (0.0, 0.0, 0.0), conv, 1.0, 0.5, 15.0, status=status
        )

    runs = [
        run("right", "converged", 0.1),
        run("wrong", "converged", 12.0),  # a confident wrong answer
        run("twin", "ambiguous", 12.0),  # unsure: no answer, even though its best candidate is wrong
        run("lost", "failed", None),
    ]
    assert [r.confident_wrong for r in runs] == [False, True, False, False]
    assert [r.ambiguous for r in runs] == [False, False, True, False]
    assert precision(runs) == 50.0 and precision(runs[2:]) is None
    t = table51(runs)
    assert t.get("confident_wrong_pct", "final_static") == 25.0
    assert t.get("ambiguous_pct", "final_static") == 25.0
    assert t.get("precision_pct", "final_static") == 50.0
    assert t.get("recall_pct", "final_static") == 25.0 == t.get("success_pct", "final_static")
    assert t.get("confident_wrong_pct", "initial_static") is None  # only under the final pose
    c = comparison_table(runs, ["vpr"])
    assert c.get("confident_wrong_pct", "vpr_static") == 25.0 and c.get("ambiguous_pct", "vpr_static") == 25.0


def test_time_to_converge_splits_into_spin_and_filter() -> None:
    kw = {"success_dist": 0.5, "success_yaw_deg": 15.0}
    pose = [1.0, 2.0, 0.1]
    m = run_metrics("a", "vpr", "static", "1", pose, pose, pose, pose, True, 6.9, spin_time_s=6.4, **kw)
    assert m.spin_time_s == pytest.approx(6.4) and m.filter_time_s == pytest.approx(0.5)
    # global mode: the filter starts at the trigger
    g = run_metrics("a", "global", "static", "1", None, None, pose, pose, True, 2.2, spin_time_s=0.0, **kw)
    assert g.spin_time_s == 0.0 and g.filter_time_s == pytest.approx(2.2)
    # a spin longer than the whole time cannot be: clamped, the filter part never negative
    c = run_metrics("a", "vpr", "static", "1", pose, pose, pose, pose, True, 3.0, spin_time_s=5.0, **kw)
    assert c.spin_time_s == pytest.approx(3.0) and c.filter_time_s == 0.0
    # not converged: no times at all
    f = run_metrics("a", "vpr", "static", "1", pose, pose, pose, pose, False, 6.9, spin_time_s=6.4, **kw)
    assert f.time_to_converge_s is None and f.spin_time_s is None and f.filter_time_s is None
    t = table51([m, g], "Table 5.1")
    assert t.get("spin_mean_s", "final_static") == pytest.approx(3.2)
    assert t.get("filter_mean_s", "final_static") == pytest.approx(1.35)
