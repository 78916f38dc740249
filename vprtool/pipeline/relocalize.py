"""``vprtool relocalize``: query spin → top-N retrieval → DBSCAN → initial pose → particle filter.

Thesis chapter 3.2–3.5. One call handles several bags (or a simulator ``manifest.json``) and
writes, per bag, ``RUN_DIR/<name>/result.json``, ``trace.csv`` and plots (atomically).

Times: ``t_s`` values are seconds from the bag's first message; ``bag_start_ns`` in
result.json turns them back into bag time (ns).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vprtool.config import Config, write_effective_config
from vprtool.core.clustering import cluster_matches, hypotheses_default, initial_pose_thesis
from vprtool.core.geometry import angle_diff, se2_between, se2_compose
from vprtool.core.grid import OccupancyGrid
from vprtool.core.particle_filter import ParticleFilter
from vprtool.core.retrieval import Index, make_index
from vprtool.core.spin import find_spins
from vprtool.core.trajectory import Trajectory
from vprtool.errors import BagError, ConfigError, RunError, TfError
from vprtool.io.bag_types import IMAGE_TYPES, ODOM, SCAN
from vprtool.io.bags import open_bag
from vprtool.io.files import atomic_dir, atomic_write_json
from vprtool.io.maps import load_map
from vprtool.pipeline.filtering import make_filter

Progress = Callable[[str, int, "int | None"], None]
MODES = ("vpr", "global")


@dataclass
class BagJob:
    """One bag to relocalize and the name its results go under."""

    name: str
    bag: Path


@dataclass
class RelocResult:
    """What one relocalization produced (also written as result.json)."""

    name: str
    bag: str
    mode: str
    bag_start_ns: int
    initial_pose: dict[str, float] | None
    final_pose: dict[str, float]
    converged: bool
    time_to_converge_s: float | None
    trigger_t_s: float
    converged_t_s: float | None
    spin: dict[str, float] | None
    clusters: list[dict[str, Any]] = field(default_factory=list)
    hypotheses: list[dict[str, Any]] = field(default_factory=list)
    queries: int = 0
    matches: int = 0
    timings: dict[str, float] = field(default_factory=dict)
    run_dir: str = ""
    reason: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "bag": self.bag,
            "mode": self.mode,
            "bag_start_ns": self.bag_start_ns,
            "initial_pose": self.initial_pose,
            "final_pose": self.final_pose,
            "converged": self.converged,
            "time_to_converge_s": self.time_to_converge_s,
            "trigger_t_s": self.trigger_t_s,
            "converged_t_s": self.converged_t_s,
            "reason": self.reason,
            "spin": self.spin,
            "queries": self.queries,
            "matches": self.matches,
            "clusters": self.clusters,
            "hypotheses": self.hypotheses,
            "timings": self.timings,
        }


# --- inputs -----------------------------------------------------------------------------------
def expand_jobs(inputs: list[Path]) -> list[BagJob]:
    """Bags as given, or the trials of a simulator manifest.json (named by trial)."""
    jobs: list[BagJob] = []
    for p in inputs:
        p = Path(p)
        if p.suffix == ".json" and p.is_file():
            try:
                manifest = json.loads(p.read_text())
                trials = manifest["trials"]
                jobs += [BagJob(str(t["name"]), (p.parent / t["bag"]).resolve()) for t in trials]
            except (json.JSONDecodeError, KeyError, TypeError) as e:
                raise RunError(f"{p} is not a simulator manifest.json (trials[].name/bag): {e}") from None
        else:
            name = p.name[:-4] if p.name.endswith(".bag") else p.stem if p.suffix == ".mcap" else p.name
            jobs.append(BagJob(name, p))
    names = [j.name for j in jobs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise RunError(
            f"several bags share the run name(s) {', '.join(dup)}: rename them or run them separately"
        )
    if not jobs:
        raise RunError("no bags given")
    return jobs


@dataclass
class _Odom:
    t_ns: np.ndarray
    poses: np.ndarray  # (n, 3) odom frame, yaw wrapped

    def __post_init__(self) -> None:
        self.traj = Trajectory(self.t_ns, self.poses, "odom")

    def at(self, t_ns: np.ndarray | int) -> np.ndarray:
        return self.traj.interpolate(np.atleast_1d(t_ns), tolerance_ns=int(0.2e9))


def deskew(scan: Any, odom: _Odom, laser_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ranges and angles of a scan as if every beam had been taken at the scan's stamp.

    A spinning lidar takes its beams over ``scan_time`` (0.18 s for an RPLidar at 5.5 Hz):
    at 1 rad/s the last beam is 10 degrees late. Each endpoint is moved with the odometry
    between its own time (stamp + i * time_increment) and the stamp.
    """
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    angles = scan.angles()
    if not scan.time_increment or scan.time_increment <= 0 or ranges.size == 0:
        return ranges, angles
    t_beam = scan.t_ns + np.rint(np.arange(ranges.size) * scan.time_increment * 1e9).astype(np.int64)
    try:
        poses = odom.at(np.concatenate([[scan.t_ns], t_beam]))
    except ValueError:
        return ranges, angles
    rel = se2_between(poses[0], poses[1:])  # base at beam time, seen from base at the stamp
    ok = np.isfinite(ranges)
    r = np.where(ok, ranges, 0.0)
    local = np.column_stack([r * np.cos(angles), r * np.sin(angles)])
    lp = np.asarray(laser_pose, dtype=np.float64)
    c, s_ = np.cos(lp[2]), np.sin(lp[2])
    base = np.column_stack(
        [lp[0] + c * local[:, 0] - s_ * local[:, 1], lp[1] + s_ * local[:, 0] + c * local[:, 1]]
    )
    cr, sr = np.cos(rel[:, 2]), np.sin(rel[:, 2])
    moved = np.column_stack(
        [rel[:, 0] + cr * base[:, 0] - sr * base[:, 1], rel[:, 1] + sr * base[:, 0] + cr * base[:, 1]]
    )
    back = moved - lp[:2]
    lx = c * back[:, 0] + s_ * back[:, 1]
    ly = -s_ * back[:, 0] + c * back[:, 1]
    new_r = np.where(ok, np.hypot(lx, ly), ranges)
    new_a = np.where(ok, np.arctan2(ly, lx), angles)
    return new_r, new_a


def _ranges_angles(
    scan: Any, odom: _Odom, laser_pose: np.ndarray, deskew_on: bool
) -> tuple[np.ndarray, np.ndarray]:
    """A scan's ranges and angles as the filter weighs them: deskewed when ``deskew_on``."""
    if deskew_on:
        return deskew(scan, odom, laser_pose)
    return np.asarray(scan.ranges, dtype=np.float64), scan.angles()


def _read_odom(bag: Any, topic: str) -> _Odom:
    ts, ps = [], []
    last = None
    for _, t, msg in bag.messages([topic]):
        if last is not None and t <= last:
            continue
        ts.append(t)
        ps.append((msg.x, msg.y, msg.yaw))
        last = t
    if len(ts) < 2:
        raise BagError(
            f"{bag.path}: odometry topic {topic} has fewer than 2 messages; the filter needs odometry"
        )
    return _Odom(np.asarray(ts, dtype=np.int64), np.asarray(ps, dtype=np.float64))


def _laser_offset(bag: Any, base_frame: str, laser_frame: str, t_ns: int) -> np.ndarray:
    """Pose of the laser in base_link from TF (static or not); zero when the bag has no TF for it."""
    if not laser_frame or laser_frame == base_frame:
        return np.zeros(3)
    try:
        tf = bag.read_tf(tolerance_ns=int(1e9))
        return np.asarray(tf.lookup(base_frame, laser_frame, t_ns), dtype=np.float64)
    except (TfError, BagError):
        return np.zeros(3)


# --- the filter loop --------------------------------------------------------------------------
def _scan_stream(bag: Any, topic: str, start_ns: int, end_ns: int) -> Any:
    for _, t, scan in bag.messages([topic], start_ns=start_ns, end_ns=end_ns):
        yield t, scan


def _pose_dict(p: np.ndarray, t_s: float) -> dict[str, float]:
    return {"x": float(p[0]), "y": float(p[1]), "yaw": float(p[2]), "t_s": float(t_s)}


def _respread(pf: ParticleFilter, fraction: float, rng: np.random.Generator) -> None:
    """AMCL-style recovery: replace the lightest ``fraction`` of the particles by uniform ones."""
    n = pf.n
    k = int(round(min(max(fraction, 0.0), 1.0) * n))
    if k == 0:
        return
    keep = pf.particles[np.argsort(pf.log_weights)[k:]]
    pf.init_uniform(k, rng)
    pf.set_particles(np.vstack([keep, pf.particles]))


def _run_filter(
    pf: ParticleFilter,
    bag: Any,
    scan_topic: str,
    odom: _Odom,
    t0_ns: int,
    bag_start_ns: int,
    cfg: Config,
    rng: np.random.Generator,
    laser_pose: np.ndarray,
) -> tuple[list[tuple[float, ...]], np.ndarray, bool, int, np.ndarray | None]:
    """Feed scans after ``t0_ns`` with odometry until convergence or the time limit.

    Returns trace rows, final pose, converged flag, time of the final pose (ns), and the
    map-frame scan endpoints at the final pose (for the plot).
    """
    f = cfg.filter
    limit_ns = t0_ns + int(f.time_limit_s * 1e9)
    end_ns = min(limit_ns, int(odom.t_ns[-1]))
    trace: list[tuple[float, ...]] = []
    final = pf.estimate().pose
    t_final = t0_ns
    converged = False
    last_scan: tuple[Any, Any, float, float] | None = None  # as weighed (deskewed), for the plot
    streak = 0
    seeded_ns = t0_ns
    recoveries = 0
    # The particles describe the robot at t0, so the odometry is anchored there; like AMCL the
    # whole motion since the last update goes into one motion-model step once it exceeds
    # update_min_d / update_min_a (the first scan is always weighed).
    last = odom.at(t0_ns)[0]
    for t, scan in _scan_stream(bag, scan_topic, t0_ns + 1, end_ns):
        cur = odom.at(t)[0]
        moved_d = float(np.hypot(cur[0] - last[0], cur[1] - last[1]))
        moved_a = abs(float(angle_diff(cur[2], last[2])))
        if trace and moved_d <= f.update_min_d and moved_a <= f.update_min_a:
            continue
        pf.predict(last, cur, rng)
        last = cur
        ranges, angles = _ranges_angles(scan, odom, laser_pose, f.deskew)
        pf.update(ranges, angles, rng, scan.range_min, scan.range_max, force=True)
        est = pf.estimate()
        trace.append(
            (
                (t - bag_start_ns) * 1e-9,
                float(est.pose[0]),
                float(est.pose[1]),
                float(est.pose[2]),
                float(est.score),
                float(est.spread),
                float(pf.n),
            )
        )
        final = est.pose
        t_final = t
        last_scan = (ranges, angles, scan.range_min, scan.range_max)
        streak = streak + 1 if (est.score >= f.converge_score and est.spread <= f.converge_spread) else 0
        if streak >= max(1, f.converge_updates):
            converged = True
            break
        if f.recovery_after_s > 0 and streak == 0 and t - seeded_ns >= f.recovery_after_s * 1e9:
            _respread(pf, f.recovery_fraction, rng)
            seeded_ns = t
            recoveries += 1
    scan_xy = None
    if last_scan is not None:
        scan_xy = pf.scan_points(final, *last_scan)
    return trace, np.asarray(final), converged, t_final, scan_xy


# --- VPR --------------------------------------------------------------------------------------
@dataclass
class VprContext:
    """What is loaded once per call in vpr mode: the database, its index and backbone."""

    db: Any
    index: Index
    backbone: Any


def load_vpr(db_dir: Path, cfg: Config) -> VprContext:
    from vprtool.io.database import load_database
    from vprtool.models import load_backbone

    db = load_database(db_dir)
    meta = db.meta
    backbone = load_backbone(
        meta["backbone"], cfg.model.weights or meta.get("weights_path"), cfg.model.device, cfg.model.runtime
    )
    want = meta.get("weights_sha256")
    if want and backbone.weights_sha256 != want:
        raise ConfigError(
            f"database {db_dir} was built with {meta['backbone']} weights {want[:12]}…, "
            f"but the loaded weights are {backbone.weights_sha256[:12]}…: pass the same --set model.weights=FILE "
            "or rebuild the database"
        )
    r = cfg.retrieval
    index = make_index(np.asarray(db.descriptors, dtype=np.float32), r.metric, r.backend, r.faiss_min_rows)
    return VprContext(db=db, index=index, backbone=backbone)


def _query_images(
    bag: Any, topic: str, start_ns: int, end_ns: int, rate_hz: float
) -> tuple[list[int], list[np.ndarray]]:
    """Images on a regular grid of ``rate_hz`` inside the window (camera stamps jitter, so each
    grid slot takes the first image within a quarter period before it or later)."""
    step = int(1e9 / rate_hz) if rate_hz > 0 else 0
    ts: list[int] = []
    imgs: list[np.ndarray] = []
    target = start_ns
    for _, t, img in bag.messages([topic], start_ns=start_ns, end_ns=end_ns):
        if img.rgb is None or t < target - step // 4:
            continue
        ts.append(t)
        imgs.append(img.rgb)
        while target - step // 4 <= t and step > 0:
            target += step
    return ts, imgs


def _vpr_hypotheses(
    ctx: VprContext,
    bag: Any,
    image_topic: str,
    spin_start: int,
    t_ref: int,
    odom: _Odom,
    cfg: Config,
    timings: dict[str, float],
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], dict[str, Any]]:
    """Query images of the spin → embeddings → top-N matches → DBSCAN → hypotheses; the
    seconds of each stage go into ``timings`` (query_images_s, embed_s, retrieval_s, cluster_s)."""
    clock = time.perf_counter()

    def lap(key: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[key] = now - clock
        clock = now

    q_t, q_imgs = _query_images(bag, image_topic, spin_start, t_ref, cfg.query.rate_hz)
    if not q_imgs:
        raise RunError(
            f"{bag.path}: no decodable image on {image_topic} during the spin; check --image-topic"
        )
    lap("query_images_s")
    desc = ctx.backbone.embed(q_imgs)
    lap("embed_s")
    matches = ctx.index.search(np.asarray(desc, dtype=np.float32), cfg.retrieval.top_n)
    lap("retrieval_s")
    db_poses = np.asarray(ctx.db.poses, dtype=np.float64)
    matched = db_poses[matches.db_idx]
    c = cfg.cluster
    result = cluster_matches(
        matched[:, :2], matches.query_idx, matches.distance, c.eps, c.min_samples, c.lower_min_samples
    )
    q_t_arr = np.asarray(q_t, dtype=np.int64)
    if c.mode == "thesis":
        h = initial_pose_thesis(result, matched)
        hyps = [h] if h is not None else []
    else:
        odom_q = odom.at(q_t_arr[matches.query_idx])[:, 2]
        odom_ref = float(odom.at(t_ref)[0, 2])
        hyps = hypotheses_default(result, matched, odom_q, odom_ref, c.top_k)
        members = {cl.label: cl.members for cl in result}
        for h in hyps:
            pts = matched[members[h["label"]], :2]
            # where the scan check looks: the box around the cluster's matched positions
            h["extent"] = [float(v) for v in (*pts.min(axis=0), *pts.max(axis=0))]
    if not hyps:
        raise RunError(
            f"{bag.path}: DBSCAN found no cluster among {len(matches)} matches; check the database"
        )
    lap("cluster_s")
    info = {
        "query_t_ns": q_t,
        "matches": matches,
        "matched": matched,
        "labels": result.labels,
        "min_samples_used": result.min_samples_used,
    }
    return [cl.to_dict() for cl in result], hyps, info


def _scan_at(bag: Any, scan_topic: str, t_ref: int) -> Any:
    """The first scan at or after ``t_ref`` (within 0.5 s), else the last one before it."""
    scan = None
    for _, t, s in bag.messages([scan_topic], start_ns=t_ref - int(0.5e9), end_ns=t_ref + int(0.5e9)):
        scan = s
        if t >= t_ref:
            break
    return scan


def _scan_check(
    pf: ParticleFilter,
    hyps: list[dict[str, Any]],
    scan: Any,
    odom: _Odom,
    laser_pose: np.ndarray,
    cfg: Config,
    t_ref: int,
    matched_xy: np.ndarray | None = None,
) -> list[dict[str, Any]]:
    """Check each hypothesis against the scan at ``t_ref`` and move it to where the scan fits.

    The matched database images were taken *near* the robot — often a metre or two off along
    the camera's line of sight — so a cluster only says where to look: every free position in
    the cluster's extent plus ``cluster.scan_margin`` m (0.1 m grid, 30 beams, every yaw in
    4-degree steps) is scored, and the best few are refined by pattern search with all the
    filter's beams (:mod:`vprtool.core.scanmatch`); the refined candidates are ranked by the
    filter's convergence score (``filter.score_model``). The scan is deskewed first when
    ``filter.deskew`` is on (it was taken while spinning).

    When even the best cluster scores under ``cluster.scan_accept`` (the right place got
    too few votes to form a cluster), the neighbourhoods of *all* the matches (DBSCAN noise
    included, ``matched_xy``) not searched yet are searched too, and the best place found
    there becomes one more hypothesis (``label`` -1). Hypotheses scoring under
    ``cluster.scan_keep`` of the best are marked not kept (they seed no particles).
    """
    from vprtool.core.scanmatch import lattice_near, refine, region_search, search_positions

    if scan is None:
        return hyps
    c = cfg.cluster
    ranges, angles = _ranges_angles(scan, odom, laser_pose, cfg.filter.deskew)
    sensor = pf.sensor
    coarse = sensor.select_beams(ranges, angles, scan.range_min, scan.range_max, count=30)
    fine = sensor.select_beams(ranges, angles, scan.range_min, scan.range_max)
    if len(fine) == 0:
        return hyps
    grid = sensor.grid
    yaw_step = math.radians(4.0)

    def score_coarse(p: np.ndarray) -> np.ndarray:
        return sensor.score(p, coarse)

    def score_fine(p: np.ndarray) -> np.ndarray:
        return sensor.score(p, fine)

    def best_of(cands: np.ndarray) -> tuple[np.ndarray, float]:
        refined = [refine(score_fine, q, step=0.05, yaw_step=math.radians(2.0))[0] for q in cands]
        finals = [pf.pose_score(q, fine) for q in refined]
        k = int(np.argmax(finals))
        return refined[k], float(finals[k])

    # The search finds the pose at the scan's stamp; hypotheses refer to t_ref (the filter
    # starts there), so each result is moved back by the odometry in between (at 1 rad/s a
    # scan 0.1 s late is 6 degrees off).
    try:
        o_scan, o_ref = odom.at(np.array([scan.t_ns, t_ref], dtype=np.int64))
        back = se2_between(o_scan, o_ref)
    except ValueError:
        back = np.zeros(3)

    def as_hyp(h: dict[str, Any], at_scan: np.ndarray, sc: float) -> dict[str, Any]:
        pose = se2_compose(at_scan, back)
        return {
            **h,
            "vpr_x": h["x"],
            "vpr_y": h["y"],
            "vpr_yaw": h["yaw"],
            "x": float(pose[0]),
            "y": float(pose[1]),
            "yaw": float(angle_diff(pose[2], 0.0)),
            "scan_score": sc,
        }

    out = []
    boxes = []
    for h in hyps:
        ext = h.get("extent") or [h["x"], h["y"], h["x"], h["y"]]
        lo = np.array(ext[:2]) - c.scan_margin
        hi = np.array(ext[2:]) + c.scan_margin
        boxes.append((lo, hi))
        cands, _ = region_search(
            score_coarse, lo, hi, 0.1, yaw_step, free=grid.is_free, keep=5, min_separation=0.3
        )
        if cands.shape[0] == 0:
            cands = np.array([[h["x"], h["y"], h["yaw"]]])
        out.append(as_hyp(h, *best_of(cands)))
    best = max(o["scan_score"] for o in out)
    if c.scan_fallback and best < c.scan_accept and matched_xy is not None and len(matched_xy):
        xy = lattice_near(matched_xy, c.scan_margin, 0.1)
        for lo, hi in boxes:
            xy = xy[~np.all((xy >= lo) & (xy <= hi), axis=1)]
        xy = xy[grid.is_free(xy)] if xy.shape[0] else xy
        cands, _ = search_positions(score_coarse, xy, yaw_step, keep=5, min_separation=0.3)
        if cands.shape[0]:
            at_scan, sc = best_of(cands)
            near = np.hypot(*(np.asarray(matched_xy) - at_scan[:2]).T) <= c.scan_margin
            votes = int(near.sum())
            h = {
                "x": float(at_scan[0]),
                "y": float(at_scan[1]),
                "yaw": float(at_scan[2]),
                "weight": votes / max(1, len(matched_xy)),
                "label": -1,
                "votes": votes,
                "queries": 0,
                "yaw_std": None,
                "source": "matches",
            }
            out.append({**as_hyp(h, at_scan, sc), "vpr_yaw": None})
            best = max(best, sc)
    for o in out:
        o["kept"] = bool(o["scan_score"] >= c.scan_keep * best)
    return out


def event_start_s(events_json: Path, index: int = 0) -> float:
    """Bag time (s from the first message) of a kidnap detected by ``vprtool detect``.

    This is the thesis chain: detect → spin → VPR → filter. ``index`` picks the event.
    """
    try:
        data = json.loads(Path(events_json).read_text())
        events = data["events"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise RunError(f"{events_json} is not an events.json written by vprtool detect: {e}") from None
    if not events:
        raise RunError(f"{events_json} holds no kidnap event: nothing to relocalize after")
    if not 0 <= index < len(events):
        raise RunError(f"{events_json} has {len(events)} event(s); there is no event {index + 1}")
    return float(events[index]["t_s"])


# --- one bag ----------------------------------------------------------------------------------
def relocalize_bag(
    job: BagJob,
    grid: OccupancyGrid,
    mode: str,
    cfg: Config,
    vpr: VprContext | None,
    run_dir: Path,
    plots: bool = True,
) -> RelocResult:
    """Relocalize one bag and write its folder under ``run_dir`` (atomically)."""
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    with open_bag(job.bag) as bag:
        bag_start = int(bag.start_ns)
        scan_topic = bag.resolve_topic(None, (SCAN,), "laser scan")
        odom_topic = bag.resolve_topic(None, (ODOM,), "odometry")
        odom = _read_odom(bag, odom_topic)
        first_scan = next(iter(bag.messages([scan_topic])), None)
        if first_scan is None:
            raise BagError(f"{job.bag}: scan topic {scan_topic} is empty")
        laser = _laser_offset(bag, "base_link", first_scan[2].frame_id, first_scan[1])
        timings["read_s"] = time.perf_counter() - t_start

        q = cfg.query
        win_start = bag_start + int(q.start_s * 1e9) if q.start_s is not None else None
        win_end = bag_start + int(q.end_s * 1e9) if q.end_s is not None else None
        spin_info: dict[str, float] | None = None
        if win_start is None or win_end is None:
            spins = find_spins(
                odom.t_ns,
                odom.poses[:, 0],
                odom.poses[:, 1],
                odom.poses[:, 2],
                q.spin_min_rate,
                q.spin_max_speed,
            )
            if win_start is not None:
                spins = [s for s in spins if s.end_ns >= win_start]
            if spins:
                s0 = spins[0]
                # a given start (e.g. a detected kidnap) is only a lower bound: the query
                # images are those of the spin that follows it
                win_start = s0.start_ns if win_start is None else max(win_start, s0.start_ns)
                if win_end is None:
                    win_end = s0.turn_ns if s0.turn_ns is not None else s0.end_ns
                spin_info = {
                    "start_s": (s0.start_ns - bag_start) * 1e-9,
                    "end_s": (s0.end_ns - bag_start) * 1e-9,
                    "rotation_rad": s0.total_rotation,
                }
            elif mode == "vpr":
                raise RunError(
                    f"{job.bag}: found no in-place spin in the odometry; give the query window with --start/--end (s)"
                )
            else:
                win_start = win_start if win_start is not None else int(odom.t_ns[0])
                win_end = win_end if win_end is not None else win_start
        assert win_start is not None and win_end is not None
        if win_end < win_start:
            raise ConfigError(f"--end ({q.end_s}) is before --start ({q.start_s})")

        pf = make_filter(grid, cfg.filter, laser)
        clusters: list[dict[str, Any]] = []
        hyps: list[dict[str, Any]] = []
        vinfo: dict[str, Any] = {}
        initial: dict[str, float] | None = None
        f = cfg.filter
        t1 = time.perf_counter()
        if mode == "vpr":
            assert vpr is not None
            image_topic = bag.resolve_topic(cfg.query.image_topic, IMAGE_TYPES, "image")
            clusters, hyps, vinfo = _vpr_hypotheses(
                vpr, bag, image_topic, win_start, win_end, odom, cfg, timings
            )
            timings["vpr_s"] = time.perf_counter() - t1
            t_ref = win_end
            if cfg.cluster.scan_check and hyps:
                t_sc = time.perf_counter()
                scan = _scan_at(bag, scan_topic, t_ref)
                hyps = _scan_check(pf, hyps, scan, odom, laser, cfg, t_ref, vinfo["matched"][:, :2])
                timings["scan_check_s"] = time.perf_counter() - t_sc
            seeds = [h for h in hyps if h.get("kept", True)] or hyps
            # the reported VPR estimate: the best-scoring hypothesis against the scan, else the most voted
            best = max(seeds, key=lambda h: (h.get("scan_score", 0.0), h.get("weight", 1.0)))
            initial = _pose_dict(np.array([best["x"], best["y"], best["yaw"]]), (t_ref - bag_start) * 1e-9)
            n_uniform = int(round(min(max(f.init_uniform_fraction, 0.0), 0.9) * f.particles))
            uniform = None
            if n_uniform > 0:
                # VPR is a prior, not a certainty: a share of the cloud covers the whole map so
                # a look-alike place cannot trap the filter when retrieval picked the wrong one
                pf.init_uniform(n_uniform, rng)
                uniform = pf.particles.copy()
            pf.init_gaussian(
                [(h["x"], h["y"], h["yaw"], h.get("weight", 1.0)) for h in seeds],
                f.init_sigma_xy,
                f.init_sigma_yaw,
                f.particles - n_uniform,
                rng,
            )
            if uniform is not None:
                pf.set_particles(np.vstack([pf.particles, uniform]))
        else:
            t_ref = win_start
            pf.init_uniform(f.particles, rng)
        init_particles = pf.particles.copy()
        t2 = time.perf_counter()
        trace, final, converged, t_final, scan_xy = _run_filter(
            pf, bag, scan_topic, odom, t_ref, bag_start, cfg, rng, laser
        )
        timings["filter_s"] = time.perf_counter() - t2

    trigger = win_start if mode == "vpr" else t_ref
    ttc = (t_final - trigger) * 1e-9 if converged else None
    reason = (
        ""
        if converged
        else (
            f"no convergence within {f.time_limit_s:g} s of bag time"
            if trace
            else "no scans after the query window"
        )
    )
    result = RelocResult(
        name=job.name,
        bag=str(job.bag),
        mode=mode,
        bag_start_ns=bag_start,
        initial_pose=initial,
        final_pose=_pose_dict(final, (t_final - bag_start) * 1e-9),
        converged=converged,
        time_to_converge_s=ttc,
        trigger_t_s=(trigger - bag_start) * 1e-9,
        converged_t_s=(t_final - bag_start) * 1e-9 if converged else None,
        spin=spin_info,
        clusters=clusters,
        hypotheses=hyps,
        queries=len(vinfo.get("query_t_ns", [])),
        matches=len(vinfo["matches"]) if "matches" in vinfo else 0,
        timings=timings,
        reason=reason,
    )
    t3 = time.perf_counter()
    target = run_dir / job.name
    with atomic_dir(target, overwrite=True) as tmp:
        _write_trace(tmp / "trace.csv", trace)
        if plots:
            _plots(tmp, grid, vinfo, init_particles, pf.particles, scan_xy, final, mode)
        result.timings["write_s"] = time.perf_counter() - t3
        result.timings["total_s"] = time.perf_counter() - t_start
        atomic_write_json(tmp / "result.json", result.to_json())
    result.run_dir = str(target)
    return result


def _write_trace(path: Path, rows: list[tuple[float, ...]]) -> None:
    lines = ["t_s,x,y,yaw,score,spread,particles"]
    lines += [f"{r[0]:.6f},{r[1]:.6f},{r[2]:.6f},{r[3]:.6f},{r[4]:.6f},{r[5]:.6f},{int(r[6])}" for r in rows]
    path.write_text("\n".join(lines) + "\n")


def _plots(
    folder: Path,
    grid: OccupancyGrid,
    vinfo: dict[str, Any],
    init_particles: np.ndarray,
    particles: np.ndarray,
    scan_xy: np.ndarray | None,
    final: np.ndarray,
    mode: str,
) -> None:
    from vprtool.report import plots

    if mode == "vpr" and "matched" in vinfo:
        xy = vinfo["matched"][:, :2]
        plots.plot_matches_on_map(grid, xy, np.zeros(len(xy), dtype=np.int64), folder / "matches.png")
        plots.plot_matches_on_map(grid, xy, vinfo["labels"], folder / "clusters.png")
    plots.plot_particles(grid, init_particles, out_png=folder / "particles_init.png")
    plots.plot_particles(grid, particles, scan_xy=scan_xy, out_png=folder / "particles_final.png")


# --- many bags --------------------------------------------------------------------------------
def relocalize(
    bags: list[Path],
    map_yaml: Path,
    out_dir: Path,
    db_dir: Path | None,
    mode: str,
    cfg: Config,
    progress: Progress | None = None,
    plots: bool = True,
) -> list[RelocResult]:
    """Relocalize every bag (or manifest trial); one result folder per bag under ``out_dir``."""
    if mode not in MODES:
        raise ConfigError(f"--mode {mode!r} is not one of {', '.join(MODES)}")
    if mode == "vpr" and db_dir is None:
        raise ConfigError("--mode vpr needs --db DB (an image database from build-db); or use --mode global")
    jobs = expand_jobs(bags)
    for j in jobs:
        if not j.bag.exists():
            raise BagError(f"bag {j.bag} does not exist")
    grid = load_map(map_yaml)
    vpr = load_vpr(Path(db_dir), cfg) if mode == "vpr" and db_dir is not None else None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_effective_config(cfg, out_dir)
    results = []
    for i, job in enumerate(jobs):
        if progress:
            progress(f"relocalize ({mode})", i, len(jobs))
        results.append(relocalize_bag(job, grid, mode, cfg, vpr, out_dir, plots=plots))
    if progress:
        progress(f"relocalize ({mode})", len(jobs), len(jobs))
    return results


def summary_table_rows(results: list[RelocResult]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the per-bag summary: poses as ``x y yaw°`` (map frame)."""
    header = ["run", "initial (x y yaw°)", "final (x y yaw°)", "conv.", "t (s)", "wall (s)"]
    rows = []
    for r in results:
        ip = r.initial_pose
        ini = f"{ip['x']:.2f} {ip['y']:.2f} {math.degrees(ip['yaw']):.0f}" if ip else "—"
        fp = r.final_pose
        fin = f"{fp['x']:.2f} {fp['y']:.2f} {math.degrees(fp['yaw']):.0f}"
        ttc = f"{r.time_to_converge_s:.1f}" if r.time_to_converge_s is not None else "—"
        rows.append(
            [r.name, ini, fin, "yes" if r.converged else "no", ttc, f"{r.timings.get('total_s', 0):.1f}"]
        )
    return header, rows


__all__ = ["relocalize", "relocalize_bag", "RelocResult", "BagJob", "expand_jobs", "summary_table_rows"]
