"""``--mode scan``: lidar-only global relocalization from one window of a bag.

The window's scans (the query spin, or ``--start``/``--end``) are deskewed, placed by odometry
and fused into a submap in the frame of the window's last scan (:mod:`vprtool.core.submap`);
the submap is matched against the whole map by exact branch and bound
(:mod:`vprtool.core.globalmatch`); the distinct best poses go through the same decision as
VPR's (:func:`vprtool.core.outcome.decide`): ``converged`` names a pose, ``ambiguous`` (two
places fit alike) and ``failed`` (nothing fits) do not.

When the robot drove more than ``scanmatch.max_travel_m`` in the window, the submap is made
of the first ``max_travel_m`` and the rest of the window tracks every candidate (moved by
odometry, re-fitted to each later scan): a look-alike place fits the submap but falls off the
map as the robot drives on, and the decision is taken again on the tracked fits.

The answer is the pose of ``base_link`` in ``map`` at the submap's reference scan,
``details["ref_t_s"]`` (seconds from the bag's first message).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from vprtool.config import Config, ScanMatchConfig, section_kwargs
from vprtool.core.evidence import beam_evidence
from vprtool.core.geometry import se2_between
from vprtool.core.globalmatch import MatchPyramid, SearchStats, build_pyramid, match, track_candidates
from vprtool.core.grid import OccupancyGrid
from vprtool.core.outcome import Candidate, Outcome, decide
from vprtool.core.scan import deskew
from vprtool.core.sensor import LikelihoodField
from vprtool.core.spin import find_spins
from vprtool.core.submap import Submap, build_submap, split_window
from vprtool.core.vetoes import beam_veto, mapped_veto
from vprtool.errors import ConfigError, RunError
from vprtool.io.bags import open_bag
from vprtool.io.maps import load_map
from vprtool.io.mounts import prepare_scan
from vprtool.io.odometry import scans
from vprtool.io.roles import RobotBag, open_robot

__all__ = ["ScanDetails", "locate", "make_pyramid", "scan_relocalize", "scan_relocalize_in"]


class WindowInfo(TypedDict):
    """The query window in seconds from the bag's first message, and how it was chosen
    (``given``, ``spin``, ``start + scanmatch.window_s``)."""

    start_s: float
    end_s: float
    chosen_by: str


class TrackInfo(TypedDict, total=False):
    """Fits of the candidates in the submap window and along the tracked scans (same order),
    their tracked poses (``map``, m/rad) and the tracked scans' times (s)."""

    window_scores: list[float | None]
    track_scores: list[float]
    tracked_poses: list[list[float]]
    scans_t_s: list[float]


class ScanDetails(TypedDict, total=False):
    """What :func:`scan_relocalize` did besides the outcome (all times in seconds from the
    bag's first message): the window, the reference scan's time ``ref_t_s`` the poses refer
    to, the scans read and ``used`` for the submap, the fused path's travel/rotation, the
    submap's points, the search's ``lattice`` and ``search`` statistics, the tracking, timings."""

    match_s: float
    points: int
    lattice: list[dict[str, float]]
    search: SearchStats
    track: TrackInfo
    window: WindowInfo
    ref_t_s: float
    scans: int
    used: list[dict[str, float]]
    travel_m: float
    rotation_rad: float
    raw_points: int
    timings: dict[str, float]


def _decide(cands: list[Candidate], s: ScanMatchConfig) -> Outcome:
    sep = math.radians(s.min_separation_deg)
    return decide(cands, **section_kwargs(decide, s), min_separation_rad=sep)


def make_pyramid(grid: OccupancyGrid, cfg: Config) -> MatchPyramid:
    """The search tables of ``grid`` for ``cfg`` (build once per map, reuse across windows)."""
    s = cfg.scanmatch
    f = cfg.filter
    return build_pyramid(
        grid,
        s.resolution,
        f.sigma_hit,
        f.likelihood_max_dist,
        reach=s.max_range + s.max_travel_m + 1.0,
        depth=s.depth,
    )


def locate(sub: Submap, grid: OccupancyGrid, pyr: MatchPyramid, cfg: Config) -> tuple[Outcome, ScanDetails]:
    """Match a submap against the map and decide. Returns the outcome and match details."""
    s = cfg.scanmatch
    f = cfg.filter
    lf = LikelihoodField(grid, sigma_hit=f.sigma_hit, max_range=pyr.reach, max_dist=f.likelihood_max_dist)
    pts = sub.points

    def score(p: np.ndarray) -> np.ndarray:
        return lf.score(p, pts)

    t = time.perf_counter()
    res = match(
        pyr,
        pts,
        math.radians(s.yaw_step_deg),
        keep=s.keep,
        window=s.window,
        min_separation_m=s.min_separation_m,
        min_separation_rad=math.radians(s.min_separation_deg),
        refine_score=score,
        refine_free=grid.is_free,
    )
    dt = time.perf_counter() - t
    mapped = lf.score_mapped(res.poses, pts)
    cands = [
        Candidate(
            float(p[0]),
            float(p[1]),
            float(p[2]),
            max(float(sc), 0.0),
            None,
            float(sc),
            "scan",
            mapped_fit=float(m) if np.isfinite(m) else None,
        )
        for p, sc, m in zip(res.poses, res.scores, mapped, strict=True)
    ]
    out = _decide(cands, s)
    details: ScanDetails = {
        "match_s": dt,
        "points": int(pts.shape[0]),
        "lattice": [
            {"x": float(p[0]), "y": float(p[1]), "yaw": float(p[2]), "score": float(sc)}
            for p, sc in zip(res.lattice_poses, res.lattice_scores, strict=True)
        ],
        "search": res.stats,
    }
    return out, details


def _track(
    out: Outcome,
    ref: int,
    track: list[int],
    ranges: list[np.ndarray],
    angles: list[np.ndarray],
    od: np.ndarray,
    grid: OccupancyGrid,
    laser: np.ndarray,
    rmin: float,
    cfg: Config,
) -> tuple[Outcome, TrackInfo]:
    """Follow the candidates through the tracked scans and decide again on their mean fit
    there (:func:`vprtool.core.globalmatch.track_candidates`)."""
    s, f = cfg.scanmatch, cfg.filter
    lf = LikelihoodField(
        grid,
        sigma_hit=f.sigma_hit,
        max_range=s.max_range,
        max_dist=f.likelihood_max_dist,
        beams=f.beams,
        laser_pose=laser,
    )
    beams = [lf.select_beams(ranges[i], angles[i], rmin, s.max_range) for i in track]
    scorers = [partial(lf.score, beams=b) for b in beams]
    chain = [ref, *track]  # the candidates are poses at the submap's reference scan
    motions = np.array([se2_between(od[a], od[b]) for a, b in zip(chain[:-1], chain[1:], strict=True)])
    start = np.array([[c.x, c.y, c.yaw] for c in out.candidates])
    poses, scores = track_candidates(start, motions, scorers)
    # The tracked fit decides; the pose stays the one matched at the submap's reference scan
    # (tracking through many scans can lag by a metre in a long corridor; the match does not).
    # The tracked fit decides: the fused submap's fit on mapped cells does not compare with it
    # (blurrier over metres of drift; on the real Freiburg log it made rivals look as good).
    cands = [
        replace(c, weight=max(float(sc), 0.0), scan_score=float(sc), source="scan+track", mapped_fit=None)
        for c, sc in zip(out.candidates, scores, strict=True)
    ]
    new = _decide(cands, s)
    info: TrackInfo = {
        "window_scores": [c.scan_score for c in out.candidates],
        "track_scores": [float(v) for v in scores],
        "tracked_poses": poses.tolist(),
    }
    return new, info


def _beam_checked(
    out: Outcome,
    ranges: np.ndarray,
    angles: np.ndarray,
    rmin: float,
    laser: np.ndarray,
    grid: OccupancyGrid,
    cfg: Config,
) -> Outcome:
    """The candidates with the reference scan's ray-cast beam evidence (``see_through``,
    ``scan_ll``: :func:`vprtool.core.evidence.beam_evidence`), and the answer withheld when the
    beams prefer a rival (:func:`vprtool.core.vetoes.beam_veto`, with the judge's
    ``outcome.scan_lead`` and ``outcome.fit_trade``): the submap's fit looks only at where
    beams end, and in a crowd a wrong place's walls can catch them."""
    o = cfg.outcome
    poses = np.array([[c.x, c.y, c.yaw] for c in out.candidates], dtype=np.float64)
    ev = beam_evidence(
        grid,
        poses,
        laser,
        ranges,
        angles,
        rmin,
        cfg.scanmatch.max_range,
        o.see_through_tol,
        o.beam_sigma,
        max_dist=cfg.filter.likelihood_max_dist,
    )
    cands = tuple(
        replace(c, see_through=float(t), scan_ll=float(v))
        for c, t, v in zip(out.candidates, ev.through, ev.ll, strict=True)
    )
    best = next((cands[i] for i, c in enumerate(out.candidates) if c is out.best), None)
    return beam_veto(Outcome(out.status, best, cands, out.reason), o.scan_lead, o.fit_trade)


def past_end(lo_ns: int | None, start_s: float | None, last_ns: int, bag_start_ns: int, bag: Path) -> None:
    """RunError when the query window starts after the bag's last odometry message (``lo_ns``,
    ``last_ns``, ``bag_start_ns``: bag time in ns; ``start_s``: the user's --start, s)."""
    if lo_ns is not None and lo_ns > last_ns:
        raise RunError(
            f"--start {start_s:g} s is past the end of {bag} (its odometry ends at "
            f"{(last_ns - bag_start_ns) * 1e-9:.2f} s); give a --start inside the bag"
        )


def _window(
    bag: Any, odom: Any, cfg: Config, start_s: float | None, end_s: float | None
) -> tuple[int, int, str]:
    """The query window (ns, bag time) and how it was chosen."""
    t0 = int(bag.start_ns)
    lo = t0 + int(start_s * 1e9) if start_s is not None else None
    hi = t0 + int(end_s * 1e9) if end_s is not None else None
    past_end(lo, start_s, int(odom.t_ns[-1]), t0, Path(bag.path))
    if lo is not None and hi is not None:
        if hi < lo:
            raise ConfigError(f"--end ({end_s}) is before --start ({start_s})")
        return lo, hi, "given"
    q = cfg.query
    spins = find_spins(
        odom.t_ns, odom.poses[:, 0], odom.poses[:, 1], odom.poses[:, 2], q.spin_min_rate, q.spin_max_speed
    )
    if lo is not None:
        spins = [sp for sp in spins if sp.end_ns >= lo]
    if spins:
        sp = spins[0]
        a = sp.start_ns if lo is None else max(lo, sp.start_ns)
        return a, (sp.end_ns if hi is None else hi), "spin"
    if lo is not None:
        return lo, lo + int(cfg.scanmatch.window_s * 1e9), "start + scanmatch.window_s"
    raise RunError(
        "found no in-place spin in the odometry; give the query window with --start/--end (s) "
        "or --start and the length with --set scanmatch.window_s=SECONDS"
    )


def scan_relocalize(
    bag_path: str | Path,
    map_path: str | Path | OccupancyGrid,
    cfg: Config,
    start_s: float | None = None,
    end_s: float | None = None,
    *,
    pyramid: MatchPyramid | None = None,
) -> tuple[Outcome, ScanDetails]:
    """Globally relocalize the robot at the end of one window of ``bag_path`` by scan matching.

    ``map_path``: a map_server YAML (or an already loaded grid). ``start_s``/``end_s``:
    seconds from the bag's first message; without both, the first in-place spin (after
    ``start_s``) is the window, else ``start_s + scanmatch.window_s``. ``pyramid``: the
    search tables from :func:`make_pyramid` when several windows share one map.
    Returns the outcome (candidates in ``map``, metres/radians, at the reference scan's stamp)
    and details (:class:`ScanDetails`).
    """
    t_all = time.perf_counter()
    grid = map_path if isinstance(map_path, OccupancyGrid) else load_map(map_path)
    with open_bag(bag_path) as bag:
        robot = open_robot(bag, cfg, ("scan", "odom"))
        return scan_relocalize_in(bag, robot, grid, cfg, start_s, end_s, pyramid=pyramid, t_all=t_all)


def scan_relocalize_in(
    bag: Any,
    robot: RobotBag,
    grid: OccupancyGrid,
    cfg: Config,
    start_s: float | None = None,
    end_s: float | None = None,
    *,
    pyramid: MatchPyramid | None = None,
    t_all: float | None = None,
) -> tuple[Outcome, ScanDetails]:
    """:func:`scan_relocalize` on an already opened bag (``bag``: a BagReader; ``robot``: its
    roles from :func:`vprtool.io.roles.open_robot`), so that a caller which reads the same bag
    for other stages opens it, and reads its odometry, once. ``t_all``: the
    ``time.perf_counter()`` the caller's timing of this call started at."""
    timings: dict[str, float] = {}
    t_all = time.perf_counter() if t_all is None else t_all
    s = cfg.scanmatch
    bag_path = bag.path
    odom = robot.odom
    lo, hi, how = _window(bag, odom, cfg, start_s, end_s)
    ranges: list[np.ndarray] = []
    angles: list[np.ndarray] = []
    stamps: list[int] = []
    laser: np.ndarray | None = None
    rmin = 0.0
    for t, raw in scans(bag, str(robot.topics.scan), cfg.frames.time_source, lo, hi):
        scan = prepare_scan(raw, robot.mount)
        if laser is None:
            laser = robot.laser_pose
            rmin = float(scan.range_min)
        if odom.at_or_none(t) is None:
            continue  # no odometry within the tolerance: the scan cannot be placed
        r, a = deskew(scan, odom.at, laser)
        ranges.append(r)
        angles.append(a)
        stamps.append(int(t))
    bag_start = int(bag.start_ns)
    if not stamps or laser is None:
        raise RunError(
            f"{bag_path}: no laser scan with odometry between {(lo - bag_start) * 1e-9:.2f} s and "
            f"{(hi - bag_start) * 1e-9:.2f} s; choose another window with --start/--end"
        )
    timings["read_s"] = time.perf_counter() - t_all
    od = odom.at(np.asarray(stamps, dtype=np.int64))
    ref, track = split_window(od, s.max_travel_m, s.track_min_step_m, s.track_max_scans)
    tic = time.perf_counter()
    sub = build_submap(
        ranges[: ref + 1],
        angles[: ref + 1],
        od[: ref + 1],
        laser,
        range_min=rmin,
        range_max=s.max_range,
        max_travel_m=s.max_travel_m,
        max_rotation_rad=math.radians(s.max_rotation_deg),
        voxel=s.voxel,
        max_points=s.max_points,
    )
    timings["submap_s"] = time.perf_counter() - tic
    if sub.points.shape[0] == 0:
        raise RunError(
            f"{bag_path}: the window's scans have no valid beam below scanmatch.max_range {s.max_range:g} m"
        )
    tic = time.perf_counter()
    pyr = pyramid if pyramid is not None else make_pyramid(grid, cfg)
    timings["pyramid_s"] = time.perf_counter() - tic
    out, details = locate(sub, grid, pyr, cfg)
    timings["match_s"] = float(details.pop("match_s"))
    if track and out.candidates:
        tic = time.perf_counter()
        out, details["track"] = _track(out, sub.ref, track, ranges, angles, od, grid, laser, rmin, cfg)
        timings["track_s"] = time.perf_counter() - tic
        details["track"]["scans_t_s"] = [(stamps[i] - bag_start) * 1e-9 for i in track]
    if s.beam_veto and out.candidates:
        tic = time.perf_counter()
        out = _beam_checked(out, ranges[sub.ref], angles[sub.ref], rmin, laser, grid, cfg)
        timings["beams_s"] = time.perf_counter() - tic
    if s.mapped_veto:
        out = mapped_veto(out, s.margin)
    timings["total_s"] = time.perf_counter() - t_all
    details["window"] = {
        "start_s": (lo - bag_start) * 1e-9,
        "end_s": (hi - bag_start) * 1e-9,
        "chosen_by": how,
    }
    details["ref_t_s"] = (stamps[sub.ref] - bag_start) * 1e-9
    details["scans"] = len(stamps)
    details["used"] = [{"index": i, "t_s": (stamps[i] - bag_start) * 1e-9} for i in sub.used]
    details["travel_m"] = sub.travel_m
    details["rotation_rad"] = sub.rotation_rad
    details["raw_points"] = sub.raw_points
    details["timings"] = timings
    return out, details
