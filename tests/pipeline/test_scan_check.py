"""The default-mode scan check: a VPR cluster a metre or two off becomes the true pose, a
look-alike cluster is not kept, and the fallback searches around every match when no
cluster fits."""

from __future__ import annotations

import math

import numpy as np

from tests.core.test_sensor import ANGLES, room
from vprtool.config import load_config
from vprtool.core.clustering import Hypothesis
from vprtool.core.geometry import angle_diff, se2_between
from vprtool.core.raycast import raycast
from vprtool.core.scan import scan_beams
from vprtool.core.scanmatch import refine_hypotheses
from vprtool.core.types import LaserScan
from vprtool.io.odometry import OdomTrack
from vprtool.pipeline.filtering import make_filter
from vprtool.pipeline.relocalize import scan_check_params

T_REF = 10_000_000_000
SPIN = 1.0  # rad/s in place


def _setup(truth_at_scan: np.ndarray, scan_delay_s: float = 0.1):
    grid = room()
    cfg = load_config("default", ["filter.deskew=false"])
    pf = make_filter(grid, cfg.filter, (0.0, 0.0, 0.0))
    t = np.arange(0, 20_000_000_001, 50_000_000, dtype=np.int64)
    odom = OdomTrack(
        t,
        np.column_stack([np.zeros(t.size), np.zeros(t.size), np.asarray(angle_diff(SPIN * t * 1e-9, 0.0))]),
        "test",
        "odom",
        "base_link",
    )
    ranges = raycast(grid, truth_at_scan, ANGLES, 10.0) + np.random.default_rng(0).normal(
        0, 0.01, ANGLES.size
    )
    scan = LaserScan(
        t_ns=T_REF + int(scan_delay_s * 1e9),
        frame_id="laser",
        angle_min=float(ANGLES[0]),
        angle_increment=float(ANGLES[1] - ANGLES[0]),
        range_min=0.1,
        range_max=10.0,
        ranges=ranges.astype(np.float32),
    )
    return grid, cfg, pf, odom, scan


def _hyp(x: float, y: float, yaw: float, votes: int, label: int) -> Hypothesis:
    return Hypothesis(x, y, yaw, 0.5, label, votes, votes, 0.1, (x - 0.3, y - 0.3, x + 0.3, y + 0.3))


def _scan_check(pf, hyps, scan, odom, laser, cfg, t_ref, matched=None) -> list[Hypothesis]:
    """What relocalize's check_with_scan does with the scan it reads from the bag."""
    ranges, angles = scan_beams(scan, odom.at, laser, cfg.filter.deskew)
    back = se2_between(*odom.at(np.array([scan.t_ns, t_ref])))
    params = scan_check_params(cfg.cluster)
    return refine_hypotheses(pf, hyps, ranges, angles, scan.range_min, scan.range_max, back, params, matched)


def test_a_cluster_off_by_a_metre_and_a_half_is_moved_onto_the_truth_at_t_ref() -> None:
    truth_scan = np.array([2.2, 0.3, 0.4])  # the pose when the scan was taken, 0.1 s after t_ref
    _, cfg, pf, odom, scan = _setup(truth_scan)
    hyps = [_hyp(3.4, 1.2, 0.0, 30, 0), _hyp(5.5, 3.0, 1.0, 20, 1)]
    out = _scan_check(pf, hyps, scan, odom, np.zeros(3), cfg, T_REF)
    best = max(out, key=lambda h: h.scan_score)
    assert best.label == 0 and best.kept
    assert math.hypot(best.x - 2.2, best.y - 0.3) < 0.05
    # the pose refers to t_ref: 0.1 s earlier the spinning robot faced 0.1 rad less
    assert abs(angle_diff(best.yaw, 0.4 - SPIN * 0.1)) < math.radians(1.0)
    assert (best.vpr_x, best.vpr_y) == (3.4, 1.2)
    assert best.scan_score > 0.9
    other = next(h for h in out if h.label == 1)
    assert other.scan_score < best.scan_score


def test_when_no_cluster_fits_the_matches_around_the_truth_are_searched() -> None:
    truth_scan = np.array([0.5, 2.5, 1.7])
    _, cfg, pf, odom, scan = _setup(truth_scan)
    cfg.cluster.scan_margin = 0.5  # a small search area, so the wrong cluster finds no good fit
    wrong = [_hyp(3.0, -1.2, 0.0, 40, 0)]  # a look-alike place won the vote, 4 m away
    matched = np.array([[2.9, -1.1], [3.1, -1.3], [3.0, -1.0], [0.8, 2.7], [0.3, 2.3]])
    without = _scan_check(pf, wrong, scan, odom, np.zeros(3), cfg, T_REF, None)
    assert len(without) == 1 and without[0].scan_score < cfg.cluster.scan_accept
    out = _scan_check(pf, wrong, scan, odom, np.zeros(3), cfg, T_REF, matched)
    assert len(out) == 2
    extra = out[1]
    assert extra.label == -1 and extra.source == "matches" and extra.kept
    assert math.hypot(extra.x - 0.5, extra.y - 2.5) < 0.05
    assert extra.votes == 2
    assert out[0].scan_score < extra.scan_score
    assert out[0].kept == (out[0].scan_score >= cfg.cluster.scan_keep * extra.scan_score)
    # switched off, the fallback does nothing
    cfg.cluster.scan_fallback = False
    assert len(_scan_check(pf, wrong, scan, odom, np.zeros(3), cfg, T_REF, matched)) == 1
