"""``vprtool sim``: write a complete simulated data set — map, mapping bag, trial bags, ground truth.

Output folder layout (paths in ``manifest.json`` are relative to it)::

    manifest.json            world, seed, map, mapping {name, bag, gt}, trials [...]
    map.yaml, map.pgm        the saved map (from the mapping run's scans, SLAM-like)
    bags/mapping[.bag]       mapping run: camera 5 Hz, scans, odom, TF incl. map→odom
    bags/trial_01_static ... trial runs: kidnapped, spin; TF without map→odom. The bag starts
                             right after the kidnap (``kidnap_time_s`` = 0: the robot stands at
                             ``kidnap_pose`` from the first message), stands 1 s, then spins
                             (``spin_start_s`` .. ``spin_end_s``, seconds from the first message)
    bags/kidnap_01_static ... with ``scenario="kidnap"`` instead: the robot starts localised
                             (one ``map→odom``), drives 8 s, is carried to ``kidnap_pose`` at
                             ``kidnap_time_s``, turns, stands 2 s and spins: what ``vprtool detect`` and
                             ``relocalize --after-event`` are for
    gt/<run>.csv             Vicon-like ground truth (Vicon frame ≠ map) [+ .start.json]
    truth/                   hidden truth for tests only: vicon_to_map.json, true map-frame
                             trajectories, the world layout; evaluation must not read it

Everything is drawn from seeded generators; the same seed and config give byte-identical files.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vprtool.config import SimConfig
from vprtool.core.geometry import se2_compose, se2_inverse
from vprtool.core.types import Progress
from vprtool.errors import SimError
from vprtool.io.files import atomic_write_json, staged_output
from vprtool.io.maps import save_map
from vprtool.io.runs import Manifest, ManifestRun, ManifestTrial, write_manifest
from vprtool.sim.camera import CameraModel
from vprtool.sim.dynamic import rearrange_furniture
from vprtool.sim.kidnap_nav import kidnap_spin_motion
from vprtool.sim.layout import mapping_route, route_params, trial_poses
from vprtool.sim.lidar import LidarModel
from vprtool.sim.mapbuild import OccupancyMapper
from vprtool.sim.odometry import SlamError
from vprtool.sim.record import (
    PROFILES,
    RunContent,
    RunStreams,
    ViconSetup,
    record_run,
    record_truth,
    rig_for_profile,
    trial_content,
)
from vprtool.sim.robot import MotionLimits, PlanningGrid, mapping_motion, trial_motion
from vprtool.sim.truth import WalkerTruth, vicon_truth, walker_truth, world_truth
from vprtool.sim.world import RouteParams
from vprtool.sim.worlds import make_world

EPOCH_NS = 1_700_000_000_000_000_000  # bag clock of the first mapping message (2023-11-14)
MAPPING_CAMERA_HZ = 5.0
TRIAL_GAP_S = 30.0
ENVS = ("static", "dynamic", "both")
FORMATS = ("mcap", "sqlite3", "ros1")
GT_FORMATS = ("timestamped", "vicon-tracker")
SCENARIOS = ("trials", "kidnap")


@dataclass
class SimRun:
    """One written run."""

    name: str
    env: str  # "mapping" | "static" | "dynamic"
    bag: Path
    gt: Path
    duration_s: float
    scans: int
    images: int
    kidnap_pose: tuple[float, float, float] | None = None


@dataclass
class SimResult:
    """What ``simulate`` wrote: the manifest, the map, every run, and timings (s)."""

    out_dir: Path
    manifest: Path
    map_yaml: Path
    world: str
    seed: int
    runs: list[SimRun] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def trials(self) -> list[SimRun]:
        return [r for r in self.runs if r.env != "mapping"]

    def summary(self) -> str:
        """One line: world, runs, images, scans, bag time and wall-clock time."""
        images = sum(r.images for r in self.runs)
        scans = sum(r.scans for r in self.runs)
        bag_s = sum(r.duration_s for r in self.runs)
        return (
            f"world {self.world}, seed {self.seed}: mapping + {len(self.trials)} trials, "
            f"{images} images, {scans} scans, {bag_s:.0f} s of bags in {self.timings.get('total_s', 0.0):.1f} s"
        )


def _check(cfg: SimConfig) -> None:
    if cfg.env not in ENVS:
        raise SimError(f"sim.env must be static, dynamic or both, got {cfg.env!r}")
    if cfg.format not in FORMATS:
        raise SimError(f"sim.format must be one of {', '.join(FORMATS)}, got {cfg.format!r}")
    if cfg.gt_format not in GT_FORMATS:
        raise SimError(f"sim.gt_format must be timestamped or vicon-tracker, got {cfg.gt_format!r}")
    if cfg.trials < 0 or cfg.trials > 200:
        raise SimError(f"sim.trials must be between 0 and 200, got {cfg.trials}")
    if not (16 <= cfg.image_width <= 1920 and 12 <= cfg.image_height <= 1080):
        raise SimError(f"image size {cfg.image_width}x{cfg.image_height} is outside 16x12 .. 1920x1080")
    if not 0.1 <= cfg.camera_rate_hz <= 30.0:
        raise SimError(f"sim.camera_rate_hz must be within 0.1 .. 30 Hz, got {cfg.camera_rate_hz}")
    if len(cfg.odom_alphas) != 4 or any(not (0.0 <= a <= 1.0) for a in cfg.odom_alphas):
        raise SimError(f"sim.odom_alphas must be four numbers in [0, 1], got {cfg.odom_alphas}")
    if cfg.profile not in PROFILES:
        raise SimError(f"sim.profile must be one of {', '.join(PROFILES)}, got {cfg.profile!r}")


def _bag_name(name: str, fmt: str) -> str:
    return f"{name}.bag" if fmt == "ros1" else name


def simulate(
    out_dir: Path,
    cfg: SimConfig,
    seed: int,
    progress: Progress | None = None,
    *,
    overwrite: bool = False,
    raw_images: bool | None = None,
    route: RouteParams | None = None,
    scenario: str = "trials",
    full_config: Any = None,
) -> SimResult:
    """Simulate the world of ``cfg`` and write map, bags, ground truth and manifest to ``out_dir``.

    ``progress(stage, done, total)`` is called as work advances (stages: "world", "mapping"
    (messages written), "map", "trials" (runs written), "done"). ``out_dir`` must not exist
    or be empty unless ``overwrite``; the folder appears whole or not at all.
    ``raw_images`` also writes raw ``Image`` messages (default: ``cfg.raw_images`` if the
    config has it, else off); ``route`` replaces the world's mapping-route parameters (e.g. a
    short tour for tests or a small sample set). ``scenario``: ``trials`` (each trial bag starts
    after the kidnap) or ``kidnap`` (each bag drives, is kidnapped, then spins; the same
    mapping run and map as ``trials`` for the same seed). Raises SimError for impossible settings.
    """
    _check(cfg)
    if scenario not in SCENARIOS:
        raise SimError(f"--scenario must be one of {', '.join(SCENARIOS)}, got {scenario!r}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise SimError(f"{out_dir} exists and is not a folder; choose another output folder")
    if out_dir.exists() and any(out_dir.iterdir()) and not overwrite:
        raise SimError(
            f"{out_dir} already exists and is not empty; choose another output folder, or pass --force "
            "to replace the whole folder"
        )
    if out_dir.exists() and not any(out_dir.iterdir()):
        out_dir.rmdir()
    raw = cfg.raw_images if raw_images is None else raw_images
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    def report(stage: str, done: int, total: int | None) -> None:
        if progress is not None:
            progress(stage, done, total)

    # --- seeds: one independent stream per purpose, all from the user's seed
    root = np.random.SeedSequence(int(seed))
    ss_world, ss_layout, ss_vicon, ss_mapping, ss_trials, ss_dynamic = root.spawn(6)
    ss_map_streams, ss_slam = ss_mapping.spawn(2)
    ss_rearrange, ss_people = ss_dynamic.spawn(2)
    report("world", 0, None)
    t = time.perf_counter()
    world = make_world(cfg.world, np.random.default_rng(ss_world))
    truth = world.truth_grid()
    pg = PlanningGrid.from_grid(truth, 0.1)
    layout = np.random.default_rng(ss_layout)
    n_trials = int(cfg.trials)
    positions, yaws = trial_poses(world, pg, n_trials, layout, cfg.world)
    rp = route_params(world, route, cfg.mapping_spacing, cfg.mapping_spin_every)
    paths = mapping_route(world, pg, rp, layout, cfg.world)
    vrng = np.random.default_rng(ss_vicon)
    vicon = ViconSetup(
        (float(vrng.uniform(-3.0, 3.0)), float(vrng.uniform(-3.0, 3.0)), float(vrng.uniform(-np.pi, np.pi)))
    )
    envs = ["static", "dynamic"] if cfg.env == "both" else [cfg.env]
    rearr = None
    if "dynamic" in envs:
        rearr = rearrange_furniture(world, positions, np.random.default_rng(ss_rearrange), n_added=1)
    timings["world_s"] = time.perf_counter() - t
    report("world", 1, 1)

    rig = rig_for_profile(cfg.profile)
    lidar = LidarModel(z=rig.laser[3])
    camera = CameraModel(cfg.image_width, cfg.image_height, z=rig.camera[3])
    alphas = [float(a) for a in cfg.odom_alphas]
    fmt = cfg.format
    runs: list[SimRun] = []
    manifest_trials: list[ManifestTrial] = []
    people_truth: dict[str, list[WalkerTruth]] = {}

    with staged_output(out_dir, force=overwrite, what="simulated data set") as tmp:
        if full_config is not None:
            # the effective config inside the staged folder: the data set appears whole or not at all
            from vprtool.config import write_effective_config

            write_effective_config(full_config, tmp)
        (tmp / "bags").mkdir()
        (tmp / "gt").mkdir()
        (tmp / "truth" / "trajectories").mkdir(parents=True)
        # --- mapping run
        t = time.perf_counter()
        mstreams = RunStreams.from_seed(ss_map_streams)
        motion = mapping_motion(EPOCH_NS, world.start_pose, paths, MotionLimits(), rp.spin_every)
        slam = SlamError.draw(EPOCH_NS, motion.duration_s + 1.0, np.random.default_rng(ss_slam))
        mapper = OccupancyMapper(0.05)
        bag = tmp / "bags" / _bag_name("mapping", fmt)
        rec = record_run(
            bag, fmt, "mapping", world, motion, RunContent(list(world.furniture)), rig, lidar, camera, MAPPING_CAMERA_HZ,
            alphas, mstreams, (0.0, 0.0, 0.0), slam=slam, mapper=mapper, raw_images=raw, progress=progress,
        )  # fmt: skip
        gt_path = record_truth(tmp, "mapping", motion, rec, vicon, cfg.gt_format, mstreams.vicon)
        runs.append(
            SimRun(
                "mapping",
                "mapping",
                out_dir / bag.relative_to(tmp),
                out_dir / gt_path.relative_to(tmp),
                motion.duration_s,
                rec.scans,
                rec.images,
            )
        )
        timings["mapping_s"] = time.perf_counter() - t
        mapping_entry = ManifestRun(
            name="mapping",
            bag=str(bag.relative_to(tmp)),
            gt=str(gt_path.relative_to(tmp)),
            duration_s=round(motion.duration_s, 6),
            camera_rate_hz=MAPPING_CAMERA_HZ,
        )

        # --- the saved map
        report("map", 0, 1)
        t = time.perf_counter()
        grid = mapper.to_grid()
        save_map(grid, tmp / "map.yaml")
        timings["map_s"] = time.perf_counter() - t
        report("map", 1, 1)

        # --- trials
        t = time.perf_counter()
        t_cursor = rec.end_ns + int(TRIAL_GAP_S * 1e9)
        trial_seeds = ss_trials.spawn(max(n_trials, 1))
        people_seeds = ss_people.spawn(max(n_trials, 1))
        planning_dyn = (
            PlanningGrid.from_grid(world.truth_grid(furniture=rearr.furniture), 0.1)
            if rearr is not None
            else None
        )
        for k in range(n_trials):
            pose = (float(positions[k, 0]), float(positions[k, 1]), float(yaws[k]))
            pos_ss = trial_seeds[k]
            ss_streams, ss_misc = pos_ss.spawn(2)
            misc = np.random.default_rng(ss_misc)
            odom_start = (
                float(misc.uniform(-5, 5)),
                float(misc.uniform(-5, 5)),
                float(misc.uniform(-np.pi, np.pi)),
            )
            prng = np.random.default_rng(people_seeds[k])
            # kidnap scenario: the same route seed in both envs (same start where it is free)
            route_ss = ss_misc.spawn(1)[0]
            for env in envs:
                map_odom: tuple[float, float, float] | None = None
                if scenario == "kidnap":
                    name = f"kidnap_{k + 1:02d}_{env}"
                    pg_env = planning_dyn if env == "dynamic" and planning_dyn is not None else pg
                    kmotion = kidnap_spin_motion(pg_env, t_cursor, pose, np.random.default_rng(route_ss))
                    m2o = se2_compose(kmotion.poses(kmotion.t0_ns)[0], se2_inverse(np.asarray(odom_start)))
                    map_odom = (float(m2o[0]), float(m2o[1]), float(m2o[2]))
                    motion = kmotion
                    kidnap_t = kmotion.kidnap_time_s
                else:
                    name = f"trial_{k + 1:02d}_{env}"
                    motion = trial_motion(t_cursor, pose)
                    kidnap_t = 0.0
                content = trial_content(
                    env, world, rearr, planning_dyn, positions[k], motion.duration_s, misc, prng
                )
                if env != "static":
                    people_truth[name] = walker_truth(content.walkers)
                # Same seed for static and dynamic at one position: identical sensor noise.
                streams = RunStreams.from_seed(
                    np.random.SeedSequence(ss_streams.entropy, spawn_key=ss_streams.spawn_key)
                )
                bag = tmp / "bags" / _bag_name(name, fmt)
                rec = record_run(
                    bag, fmt, name, world, motion, content, rig, lidar, camera, cfg.camera_rate_hz, alphas, streams,
                    odom_start, raw_images=raw, map_odom_once=map_odom,
                )  # fmt: skip
                gt_path = record_truth(tmp, name, motion, rec, vicon, cfg.gt_format, streams.vicon)
                spin0, spin1 = motion.spins[0]
                runs.append(
                    SimRun(
                        name,
                        env,
                        out_dir / bag.relative_to(tmp),
                        out_dir / gt_path.relative_to(tmp),
                        motion.duration_s,
                        rec.scans,
                        rec.images,
                        pose,
                    )
                )
                place = world.place_at(np.array(pose[:2])) if world.places else None
                manifest_trials.append(
                    ManifestTrial(
                        name=name,
                        env=env,
                        bag=str(bag.relative_to(tmp)),
                        gt=str(gt_path.relative_to(tmp)),
                        kidnap_pose=(round(pose[0], 6), round(pose[1], 6), round(pose[2], 6)),
                        kidnap_time_s=round(kidnap_t, 6),
                        position=k + 1,
                        spin_start_s=round(spin0, 6),
                        spin_end_s=round(spin1, 6),
                        duration_s=round(motion.duration_s, 6),
                        people=len(content.walkers),
                        light_gain=round(content.light.gain, 6),
                        # which room the robot was kidnapped into, and its twins (benchmarks/honesty.py)
                        extra={"place": place.to_dict() if place is not None else None}
                        if world.places
                        else {},
                    )
                )
                t_cursor = rec.end_ns + int(TRIAL_GAP_S * 1e9)
                report("trials", len(manifest_trials), n_trials * len(envs))
        timings["trials_s"] = time.perf_counter() - t

        # --- manifest and hidden truth
        manifest = Manifest(
            format_version=1,
            world=cfg.world,
            seed=int(seed),
            map="map.yaml",
            mapping=mapping_entry,
            trials=manifest_trials,
            bag_format=fmt,
            gt_format=cfg.gt_format,
            gt_frame="vicon",
            start_time_ns=EPOCH_NS,
            topics=dict(rig.topics()),
            frames=dict(rig.frames()),
            sim=dataclasses.asdict(cfg),
            extra={"profile": rig.profile, **({"scenario": scenario} if scenario != "trials" else {})},
        )
        write_manifest(tmp / "manifest.json", manifest)
        atomic_write_json(tmp / "truth" / "vicon_to_map.json", vicon_truth(vicon))
        world_info = world_truth(world, rig, lidar, camera, rearr, people_truth)
        atomic_write_json(tmp / "truth" / "world.json", world_info)
        save_map(truth, tmp / "truth" / "world_static.yaml")
    if progress is not None:
        progress("done", 1, 1)
    timings["total_s"] = time.perf_counter() - t_all
    return SimResult(
        out_dir, out_dir / "manifest.json", out_dir / "map.yaml", cfg.world, int(seed), runs, timings
    )
