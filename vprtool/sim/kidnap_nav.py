"""Kidnap scenarios for the detectors: the robot navigates, is teleported at a known time and
drives on — and runs without any kidnap, in the static and the dynamic world, to count false
alarms.

Built from the simulator's public pieces: the worlds (:mod:`vprtool.sim.worlds`), the RPLidar
model (:class:`vprtool.sim.lidar.LidarModel`), wheel odometry with drift
(:func:`vprtool.sim.odometry.simulate_odometry`), route planning and motion primitives
(:mod:`vprtool.sim.robot`), the dynamic environment (moved furniture, walking people;
:mod:`vprtool.sim.dynamic`) and the SLAM-like map builder (:mod:`vprtool.sim.mapbuild`).

A run: the robot starts at a random free pose and drives to random goals along planned paths.
At ``kidnap_time_s`` it is teleported to a random free pose at least ``min_jump_m`` away with a
random heading and drives on to new goals. The wheels do not turn during the teleport, so the
odometry does not jump. The bag holds ``/scan`` (5.5 Hz, frame ``laser``), ``/odom`` and TF
``odom → base_link`` (20 Hz), ``/tf_static`` ``base_link → laser``, one ``map → odom`` at the
first instant (so the initial pose can be read from TF: the robot starts localised, and no
later ``map → odom`` leaks the truth), and ``/ground_truth`` (``PoseStamped`` in ``map``,
20 Hz, jumping at the kidnap). Times in the manifest are seconds from the bag's first message.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vprtool.core.geometry import se2_compose, se2_inverse, wrap_angle
from vprtool.core.grid import OccupancyGrid
from vprtool.core.mapping import LogOddsMap, MappingParams
from vprtool.core.trajectory import Trajectory
from vprtool.core.types import LaserScan, Odometry, PoseStamped, Progress, Transform
from vprtool.errors import SimError
from vprtool.sim.dynamic import make_walkers, rearrange_furniture
from vprtool.sim.lidar import LidarModel
from vprtool.sim.odometry import simulate_odometry
from vprtool.sim.robot import Motion, MotionLimits, PlanningGrid, TrialSpin, plan_tour
from vprtool.sim.world import Scene, World

F64 = NDArray[np.float64]

__all__ = [
    "DEFAULT_RUNS",
    "KidnapMotion",
    "KidnapRun",
    "KidnapSet",
    "RunSpec",
    "kidnap_spin_motion",
    "make_kidnap_set",
    "navigation_motion",
    "random_free_pose",
    "record_kidnap_run",
    "scan_map",
]

#: Bag time of the first message (ns): an arbitrary, clearly synthetic epoch.
T0_NS = 1_000_000_000_000


@dataclass(frozen=True)
class RunSpec:
    """One run: ``name``, ``env`` (static | dynamic), and whether the robot is kidnapped."""

    name: str
    env: str
    kidnap: bool


DEFAULT_RUNS: tuple[RunSpec, ...] = (
    RunSpec("kidnap-static", "static", True),
    RunSpec("kidnap-dynamic", "dynamic", True),
    RunSpec("nokidnap-static", "static", False),
    RunSpec("nokidnap-dynamic", "dynamic", False),
)


@dataclass
class KidnapRun:
    """A recorded run. Paths absolute; times in seconds from the bag's first message; poses
    ``(x, y, yaw)`` in ``map``."""

    name: str
    env: str
    bag: Path
    ground_truth: Path
    duration_s: float
    start_pose: tuple[float, float, float]
    kidnap_times_s: list[float]
    kidnap_from: tuple[float, float, float] | None
    kidnap_to: tuple[float, float, float] | None

    def to_json(self, base: Path) -> dict[str, Any]:
        d = asdict(self)
        d["bag"] = os.path.relpath(self.bag, base)
        d["ground_truth"] = os.path.relpath(self.ground_truth, base)
        d["kidnap_time_s"] = self.kidnap_times_s[0] if self.kidnap_times_s else None
        d["kidnap_pose"] = (
            None
            if self.kidnap_to is None
            else {"x": self.kidnap_to[0], "y": self.kidnap_to[1], "yaw": self.kidnap_to[2]}
        )
        return d


@dataclass
class KidnapSet:
    """What :func:`make_kidnap_set` wrote."""

    out_dir: Path
    map_yaml: Path
    manifest: Path
    runs: list[KidnapRun]

    def run(self, name: str) -> KidnapRun:
        for r in self.runs:
            if r.name == name:
                return r
        raise KeyError(name)


# ============================================================================ planning


def random_free_pose(
    pg: PlanningGrid,
    rng: np.random.Generator,
    clearance: float = 0.5,
    away_from: F64 | None = None,
    min_dist: float = 0.0,
) -> tuple[float, float, float]:
    """A pose (x, y, yaw) on a planning cell with at least ``clearance`` m to obstacles and at
    least ``min_dist`` m from ``away_from`` (x, y); yaw uniform."""
    rr, cc = np.nonzero(pg.clearance >= clearance)
    if rr.size == 0:
        raise SimError(f"no free space with {clearance} m clearance in this world")
    pts = pg.center(rr, cc)
    if away_from is not None and min_dist > 0:
        d = np.hypot(pts[:, 0] - away_from[0], pts[:, 1] - away_from[1])
        far = pts[d >= min_dist]
        if far.shape[0] == 0:
            raise SimError(f"no free pose {min_dist} m away from {tuple(away_from)}; use a larger world")
        pts = far
    p = pts[int(rng.integers(pts.shape[0]))]
    return (float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi)))


def navigation_motion(
    pg: PlanningGrid,
    t0_ns: int,
    start: tuple[float, float, float],
    duration_s: float,
    rng: np.random.Generator,
    lim: MotionLimits | None = None,
    goal_dist: tuple[float, float] = (2.0, 7.0),
    clearance: float = 0.45,
    path_clear: float = 0.35,
) -> Motion:
    """Drive from ``start`` to random goals (``goal_dist`` m away, ``clearance`` m from
    obstacles) along planned paths until at least ``duration_s`` seconds are covered. The
    robot never stops to spin: it turns towards each path vertex and drives (navigation)."""
    lim = lim or MotionLimits()
    m = Motion(int(t0_ns), start)
    rr, cc = np.nonzero(pg.clearance >= clearance)
    cand = pg.center(rr, cc)
    tries = 0
    while m.duration_s < duration_s:
        tries += 1
        if tries > 200:
            raise SimError("the robot cannot find reachable goals; the world's free space is too small")
        here = np.asarray(m.end_pose[:2])
        d = np.hypot(cand[:, 0] - here[0], cand[:, 1] - here[1])
        ok = np.nonzero((d >= goal_dist[0]) & (d <= goal_dist[1]))[0]
        if ok.size == 0:
            ok = np.nonzero(d >= 1.0)[0]
        goal = cand[int(ok[int(rng.integers(ok.size))])]
        paths = plan_tour(pg, here, goal[None, :], path_clear)
        if not paths:
            continue
        before = m.duration_s
        for p in paths[0][1:]:
            m.go_to(float(p[0]), float(p[1]), lim)
        if m.duration_s <= before:
            continue
    return m


class _Truth:
    """True pose of a run: motion ``a`` until the kidnap, motion ``b`` after it."""

    def __init__(self, a: Motion, b: Motion | None, kidnap_ns: int | None) -> None:
        self.a, self.b, self.k = a, b, kidnap_ns

    def poses(self, t_ns: NDArray[np.int64]) -> F64:
        t = np.asarray(t_ns, dtype=np.int64)
        out = self.a.poses(t)
        if self.b is not None and self.k is not None:
            after = t >= self.k
            if np.any(after):
                out[after] = self.b.poses(t[after])
        return out

    def felt(self, t_ns: NDArray[np.int64]) -> F64:
        """What the wheels feel: the motion after the kidnap continues from where the robot was
        lifted (the teleport itself is not felt)."""
        t = np.asarray(t_ns, dtype=np.int64)
        out = self.a.poses(t)
        if self.b is not None and self.k is not None:
            after = t >= self.k
            if np.any(after):
                lift = self.a.poses(np.array([self.k]))[0]
                put = self.b.poses(np.array([self.k]))[0]
                rel = se2_compose(se2_inverse(put), self.b.poses(t[after]))
                out[after] = se2_compose(lift, rel)
        return out


class KidnapMotion(Motion):
    """The true motion of a kidnap-and-spin run, usable wherever a :class:`Motion` is.

    Motion ``a`` (navigation) until ``kidnap_ns``, then motion ``b``, which starts at the pose
    the robot was put down at. :meth:`poses`/:meth:`state` give the truth (what lidar, camera
    and Vicon see); :meth:`felt` gives what the wheels feel (the carry itself is not felt), to
    be integrated into odometry. ``spins`` are b's spins on this motion's clock (s from
    ``t0_ns``).
    """

    def __init__(self, a: Motion, b: Motion, kidnap_ns: int) -> None:
        super().__init__(a.t0_ns, a.start)
        self.a, self.b, self.kidnap_ns = a, b, int(kidnap_ns)
        off = (self.kidnap_ns - a.t0_ns) * 1e-9
        self.spins = [(s + off, e + off) for s, e in b.spins]

    @property
    def duration_s(self) -> float:
        return (self.b.end_ns - self.t0_ns) * 1e-9

    @property
    def end_ns(self) -> int:
        return self.b.end_ns

    @property
    def kidnap_time_s(self) -> float:
        """Seconds from ``t0_ns`` to the kidnap."""
        return (self.kidnap_ns - self.t0_ns) * 1e-9

    def state(self, t_ns: NDArray[np.int64] | list[int] | int) -> tuple[F64, F64, F64]:
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        p, v, w = self.a.state(t)
        after = t >= self.kidnap_ns
        if np.any(after):
            pb, vb, wb = self.b.state(t[after])
            p[after], v[after], w[after] = pb, vb, wb
        return p, v, w

    def felt(self, t_ns: NDArray[np.int64] | list[int] | int) -> F64:
        """Poses (n, 3) the wheels integrate: b's motion continued from where the robot was
        lifted."""
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        return _Truth(self.a, self.b, self.kidnap_ns).felt(t)


def kidnap_spin_motion(
    pg: PlanningGrid,
    t0_ns: int,
    put_down: tuple[float, float, float],
    rng: np.random.Generator,
    drive_s: float = 8.0,
    notice_s: float = 2.0,
    spin: TrialSpin = TrialSpin(),
    min_jump_m: float = 3.0,
) -> KidnapMotion:
    """The thesis scenario in one run: the robot navigates from a random free pose for
    ``drive_s`` s, is lifted at least ``min_jump_m`` m from ``put_down`` and carried to ``put_down`` (x, y, yaw
    in ``map``) at that instant, turns 30–50° on towards its route (its localisation notices
    the kidnap), stands ``notice_s`` s, then makes the trial ``spin``, and stands 1 s."""
    k_ns = int(t0_ns) + int(round(drive_s * 1e9))
    for _ in range(50):
        start = random_free_pose(pg, rng, away_from=np.asarray(put_down[:2]), min_dist=min_jump_m)
        a = navigation_motion(pg, t0_ns, start, drive_s + 1.0, rng)
        # the carry must be a real kidnap: far from where the robot was lifted
        if np.hypot(*(a.poses(np.array([k_ns]))[0, :2] - np.asarray(put_down[:2]))) >= min_jump_m:
            break
    else:
        raise SimError(
            f"no route ends {min_jump_m} m away from the kidnap pose {put_down}; use a larger world"
        )
    b = Motion(k_ns, put_down)
    # It turns on towards its old route (the wheels move, so a tracking filter updates and
    # sees the scans no longer fit), stops when it notices, then spins.
    b.turn(float(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 0.9)), MotionLimits())
    b.wait(notice_s)
    spin.add_to(b)
    b.wait(1.0)
    return KidnapMotion(a, b, k_ns)


# ============================================================================ map


def scan_map(
    world: World, pg: PlanningGrid, lidar: LidarModel, rng: np.random.Generator, spacing: float = 1.0
) -> OccupancyGrid:
    """A SLAM-like saved map of the static world: lidar scans from a lattice of poses
    (``spacing`` m, four headings) placed with a small pose error (1 cm, 0.2°), integrated with
    the log-odds mapper of :mod:`vprtool.core.mapping`. Imperfect like a real saved map
    (noisy wall edges, corners the lidar never saw stay unknown)."""
    rr, cc = np.nonzero(pg.clearance >= 0.3)
    pts = pg.center(rr, cc)
    keep = np.unique(np.floor(pts / spacing).astype(np.int64), axis=0, return_index=True)[1]
    pts = pts[np.sort(keep)]
    x0, y0, x1, y1 = world.bounds()
    prm = MappingParams(resolution=0.05, max_range=lidar.range_max)
    lo = LogOddsMap.covering((x0, y0, x1, y1), prm, margin=0.5)
    scene = world.scene()
    angles = lidar.beam_angles()
    for x, y in pts:
        for k in range(4):
            pose = np.array([x, y, k * math.pi / 2 + rng.uniform(-0.3, 0.3)])
            tr, cos, _, _ = lidar.true_ranges(scene, np.tile(pose, (lidar.beams, 1)))
            r = lidar.measure(tr, cos, rng)
            err = pose + rng.normal(0.0, [0.01, 0.01, 0.003])
            lo.integrate(err, angles, r)
    return lo.to_grid()


# ============================================================================ recording


def record_kidnap_run(
    bag_path: Path,
    gt_path: Path,
    world: World,
    pg: PlanningGrid,
    spec: RunSpec,
    rng: np.random.Generator,
    duration_s: float = 20.0,
    kidnap_time_s: float = 8.0,
    min_jump_m: float = 3.0,
    lidar: LidarModel | None = None,
    odom_rate_hz: float = 20.0,
    odom_alphas: tuple[float, float, float, float] = (0.02, 0.02, 0.02, 0.02),
    n_people: int = 3,
    fmt: str = "mcap",
) -> KidnapRun:
    """Simulate and write one run (bag at ``bag_path``, ground-truth CSV at ``gt_path``).

    ``spec.env == "dynamic"``: the furniture is rearranged (kept off the robot's path) and
    ``n_people`` walk around; the saved map does not know either.
    """
    from vprtool.io.bags import BagWriter
    from vprtool.io.groundtruth import write_timestamped_csv

    if spec.env not in ("static", "dynamic"):
        raise SimError(f"run {spec.name}: env must be static or dynamic, got {spec.env!r}")
    if spec.kidnap and not 0 < kidnap_time_s < duration_s:
        raise SimError(f"kidnap time {kidnap_time_s} s must lie inside the run (0, {duration_s}) s")
    lidar = lidar or LidarModel()
    t0 = T0_NS
    end_ns = t0 + int(round(duration_s * 1e9))
    start = random_free_pose(pg, rng)
    k_ns: int | None = None
    kid_from: tuple[float, float, float] | None = None
    kid_to: tuple[float, float, float] | None = None
    if spec.kidnap:
        k_ns = t0 + int(round(kidnap_time_s * 1e9))
        a = navigation_motion(pg, t0, start, kidnap_time_s + 1.0, rng)
        p = a.poses(np.array([k_ns]))[0]
        kid_from = (float(p[0]), float(p[1]), float(p[2]))
        kid_to = random_free_pose(pg, rng, away_from=p[:2], min_dist=min_jump_m)
        # A heading that differs by at least 45 degrees from the old one.
        kid_to = (
            kid_to[0],
            kid_to[1],
            float(wrap_angle(p[2] + rng.choice([-1, 1]) * rng.uniform(0.8, math.pi))),
        )
        b: Motion | None = navigation_motion(pg, k_ns, kid_to, duration_s - kidnap_time_s + 1.0, rng)
    else:
        a = navigation_motion(pg, t0, start, duration_s + 1.0, rng)
        b = None
    truth = _Truth(a, b, k_ns)

    # Sensor clocks.
    odt = int(round(1e9 / odom_rate_hz))
    t_odom = np.arange(t0, end_ns + 1, odt, dtype=np.int64)
    sdt = int(round(1e9 / lidar.rate_hz))
    t_scan = np.arange(t0, end_ns - sdt + 1, sdt, dtype=np.int64)
    odo = simulate_odometry(t_odom, truth.felt(t_odom), list(odom_alphas), rng)
    gt = truth.poses(t_odom)

    furniture = list(world.furniture)
    walkers = []
    if spec.env == "dynamic":
        path_xy = truth.poses(np.arange(t0, end_ns + 1, 100_000_000, dtype=np.int64))[:, :2]
        furniture = rearrange_furniture(world, path_xy, rng, keep_gap=0.6).furniture
        walkers = make_walkers(pg, np.asarray(start[:2]), duration_s, rng, list(world.person_tex), n_people)
    scene: Scene = world.scene(furniture=furniture)
    beam_dt = np.arange(lidar.beams, dtype=np.int64) * int(round(lidar.time_increment * 1e9))

    with BagWriter(bag_path, fmt=fmt) as bw:
        bw.write_tf([Transform(t0, "base_link", "laser", 0.0, 0.0, 0.0, z=lidar.z)], static=True)
        m2o = se2_compose(gt[0], se2_inverse(odo.poses[0]))
        bw.write_tf([Transform(t0, "map", "odom", float(m2o[0]), float(m2o[1]), float(m2o[2]))])
        si = 0
        for i, t in enumerate(t_odom.tolist()):
            o = odo.poses[i]
            bw.write_tf([Transform(t, "odom", "base_link", float(o[0]), float(o[1]), float(o[2]))])
            bw.write_odometry(
                "/odom",
                Odometry(
                    t,
                    "odom",
                    "base_link",
                    float(o[0]),
                    float(o[1]),
                    float(o[2]),
                    float(odo.vx[i]),
                    0.0,
                    float(odo.wz[i]),
                ),
            )
            g = gt[i]
            bw.write_pose("/ground_truth", PoseStamped(t, "map", float(g[0]), float(g[1]), float(g[2])))
            # Scans stamped at or before the next odometry sample.
            nxt = t + odt
            while si < t_scan.size and t_scan[si] < nxt:
                ts = int(t_scan[si])
                if walkers:
                    scene.people = [w.at((ts - t0) * 1e-9) for w in walkers]
                beam_poses = truth.poses(ts + beam_dt)
                tr, cos, _, _ = lidar.true_ranges(scene, beam_poses)
                r = lidar.measure(tr, cos, rng)
                bw.write_scan(
                    "/scan",
                    LaserScan(
                        t_ns=ts,
                        frame_id="laser",
                        angle_min=float(lidar.angle_min),
                        angle_increment=float(lidar.angle_increment),
                        range_min=float(lidar.range_min),
                        range_max=float(lidar.range_max),
                        ranges=r,
                        scan_time=float(lidar.scan_time),
                        time_increment=float(lidar.time_increment),
                    ),
                )
                si += 1
    write_timestamped_csv(gt_path, Trajectory(t_odom, gt, frame_id="map"))
    return KidnapRun(
        name=spec.name,
        env=spec.env,
        bag=Path(bag_path).resolve(),
        ground_truth=Path(gt_path).resolve(),
        duration_s=float((t_odom[-1] - t0) * 1e-9),
        start_pose=start,
        kidnap_times_s=[] if k_ns is None else [float((k_ns - t0) * 1e-9)],
        kidnap_from=kid_from,
        kidnap_to=kid_to,
    )


def make_kidnap_set(
    out_dir: str | os.PathLike[str],
    world: str = "lab",
    seed: int = 0,
    runs: tuple[RunSpec, ...] | list[RunSpec] = DEFAULT_RUNS,
    duration_s: float = 20.0,
    kidnap_time_s: float = 8.0,
    fmt: str = "mcap",
    lidar: LidarModel | None = None,
    odom_alphas: tuple[float, float, float, float] = (0.02, 0.02, 0.02, 0.02),
    map_source: str = "scans",
    n_people: int = 3,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> KidnapSet:
    """Write a set of kidnap / no-kidnap runs, the saved map and ``manifest.json`` (atomically).

    ``world``: lab | office | willow | a map_server YAML. ``map_source``: ``scans`` (a
    SLAM-like map built from simulated scans, see :func:`scan_map`) or ``truth`` (the exact
    occupancy of the static world). Same seed, same runs.
    """
    from vprtool.io.files import atomic_dir, atomic_write_json
    from vprtool.io.maps import save_map
    from vprtool.sim.worlds import make_world

    if map_source not in ("scans", "truth"):
        raise SimError(f"map_source must be scans or truth, got {map_source!r}")
    out = Path(out_dir)
    if out.exists() and not overwrite:
        raise SimError(f"{out} already exists; remove it, choose another folder or pass overwrite=True")
    lidar = lidar or LidarModel()
    w = make_world(world, np.random.default_rng([seed, 0]))
    truth_grid = w.truth_grid(0.05)
    pg = PlanningGrid.from_grid(truth_grid, 0.1)
    ext = ".bag" if fmt == "ros1" else ""
    made: list[KidnapRun] = []
    with atomic_dir(out, overwrite=overwrite) as tmp:
        grid = (
            scan_map(w, pg, lidar, np.random.default_rng([seed, 1])) if map_source == "scans" else truth_grid
        )
        save_map(grid, tmp / "map.yaml")
        for i, spec in enumerate(runs):
            if progress is not None:
                progress("kidnap runs", i, len(runs))
            rng = np.random.default_rng([seed, 100 + i])
            run = record_kidnap_run(
                tmp / "bags" / f"{spec.name}{ext}",
                tmp / "truth" / f"{spec.name}.csv",
                w,
                pg,
                spec,
                rng,
                duration_s=duration_s,
                kidnap_time_s=kidnap_time_s,
                lidar=lidar,
                odom_alphas=odom_alphas,
                n_people=n_people,
                fmt=fmt,
            )
            made.append(run)
        manifest = {
            "world": world,
            "seed": seed,
            "map": "map.yaml",
            "map_source": map_source,
            "kind": "kidnap-nav",
            "runs": [r.to_json(tmp) for r in made],
        }
        atomic_write_json(tmp / "manifest.json", manifest)
        if progress is not None:
            progress("kidnap runs", len(runs), len(runs))
    final = out.resolve()
    fixed = []
    for r in made:
        # Re-anchor the paths from the temporary folder to the final one.
        r.bag = final / os.path.relpath(r.bag, Path(tmp).resolve())
        r.ground_truth = final / os.path.relpath(r.ground_truth, Path(tmp).resolve())
        fixed.append(r)
    return KidnapSet(final, final / "map.yaml", final / "manifest.json", fixed)
