"""Record one simulated run into a bag (scans, odometry, TF, camera) and write its ground truth.

Messages go out in time order: ``/tf_static`` (``base_link→laser``, ``base_link→camera``) at
the start, odometry + ``/tf`` (``odom→base_link``, plus ``map→odom`` from the simulated SLAM on
mapping runs) at the odometry rate, LaserScans at 5.5 Hz (stamped at the start of the scan,
each beam cast from the pose at its own time), JPEG images at the camera rate (stamped at
mid-exposure). Ground truth is written like a Vicon system: 100 Hz, millimetre noise, in a
Vicon world frame offset from ``map``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vprtool.core.geometry import se2_compose, se2_inverse, yaw_gap
from vprtool.core.trajectory import Trajectory
from vprtool.core.types import Image, LaserScan, Odometry, Progress, Transform
from vprtool.io.groundtruth import write_timestamped_csv, write_vicon_tracker_csv
from vprtool.sim.camera import CameraModel, Light
from vprtool.sim.dynamic import Rearrangement, Walker, make_walkers
from vprtool.sim.lidar import LidarModel
from vprtool.sim.mapbuild import OccupancyMapper
from vprtool.sim.odometry import SlamError, map_to_odom, simulate_odometry
from vprtool.sim.robot import Motion, PlanningGrid
from vprtool.sim.world import Prism, World

F64 = NDArray[np.float64]

# SLAM keyframes: a scan joins the map after this much travel (SLAM Toolbox uses 0.5 m / 0.5 rad).
# JPEG quality of the camera stream: typical of image_transport's compressed images, and
# what keeps a sample set small.
JPEG_QUALITY = 85
KEYFRAME_M = 0.3
KEYFRAME_RAD = 0.35


@dataclass
class Rig:
    """Sensor mounting (x, y, yaw, z in ``base_link``), rates, topics and frame names."""

    laser: tuple[float, float, float, float] = (-0.05, 0.0, 0.0, 0.38)
    camera: tuple[float, float, float, float] = (0.12, 0.0, 0.0, 0.30)
    odom_rate_hz: float = 20.0
    scan_topic: str = "/scan"
    odom_topic: str = "/odom"
    image_topic: str = "/camera/color/image_raw/compressed"
    raw_image_topic: str = "/camera/color/image_raw"
    map_frame: str = "map"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    laser_frame: str = "laser"
    camera_frame: str = "camera"
    # More Odometry topics carrying the same poses (an EKF's /odometry/filtered beside /odom).
    extra_odom_topics: tuple[str, ...] = ()
    # Lidar mounted upside down (roll pi): same beams, published with mirrored angles.
    laser_flipped: bool = False
    profile: str = "default"

    def topics(self) -> dict[str, str]:
        out = {
            "scan": self.scan_topic,
            "odom": self.odom_topic,
            "image": self.image_topic,
            "tf": "/tf",
            "tf_static": "/tf_static",
        }
        for i, t in enumerate(self.extra_odom_topics):
            out[f"odom_extra_{i}"] = t
        return out

    def frames(self) -> dict[str, str]:
        return {
            "map": self.map_frame,
            "odom": self.odom_frame,
            "base": self.base_frame,
            "laser": self.laser_frame,
            "camera": self.camera_frame,
        }


#: Robot setups ``vprtool sim --profile`` can record.
PROFILES: tuple[str, ...] = ("default", "nav2", "nav2-flipped")


def rig_for_profile(profile: str) -> Rig:
    """The rig of a profile: ``default`` (our own frames) or ``nav2``.

    ``nav2`` records the way a TurtleBot under Nav2 does: base frame ``base_footprint``, the
    lidar on ``base_scan`` turned by pi (facing backwards) and offset from the base, the camera
    on ``/oak/rgb/image_raw/compressed`` in ``oak_rgb_camera_frame`` yawed 0.35 rad to the
    left, and the odometry on both ``/odom`` and an EKF's ``/odometry/filtered``.
    ``nav2-flipped``: the same, with the lidar hung upside down (roll pi) — the same beams as
    ``nav2``, published mirrored (negative ``angle_increment``).
    """
    if profile == "default":
        return Rig()
    if profile in ("nav2", "nav2-flipped"):
        return Rig(
            laser=(-0.064, 0.012, math.pi, 0.38),
            camera=(0.09, -0.03, 0.35, 0.30),
            image_topic="/oak/rgb/image_raw/compressed",
            raw_image_topic="/oak/rgb/image_raw",
            base_frame="base_footprint",
            laser_frame="base_scan",
            camera_frame="oak_rgb_camera_frame",
            extra_odom_topics=("/odometry/filtered",),
            laser_flipped=profile == "nav2-flipped",
            profile=profile,
        )
    raise ValueError(f"unknown rig profile {profile!r}; choose one of {', '.join(PROFILES)}")


@dataclass
class RunContent:
    """What the world holds during a run: furniture, people walking, the light."""

    furniture: list[Prism]
    walkers: list[Walker] = field(default_factory=list)
    light: Light = field(default_factory=Light)


def trial_content(
    env: str,
    world: World,
    rearr: Rearrangement | None,
    planning_dyn: PlanningGrid | None,
    robot_xy: NDArray[np.float64],
    duration_s: float,
    misc: np.random.Generator,
    people_rng: np.random.Generator,
) -> RunContent:
    """What the world holds during one trial at ``robot_xy`` (``map``, m) lasting
    ``duration_s``: ``static`` — the world's furniture and a light within ±3 % (from ``misc``);
    ``dynamic`` — the rearranged furniture (``rearr``), 2-3 people walking near the robot on
    ``planning_dyn`` and a light 20-38 % darker or brighter, tinted (from ``people_rng``)."""
    if env == "static":
        return RunContent(list(world.furniture), [], Light(float(misc.uniform(0.97, 1.03))))
    assert rearr is not None and planning_dyn is not None
    n_people = int(people_rng.integers(2, 4))
    walkers = make_walkers(planning_dyn, robot_xy, duration_s, people_rng, world.person_tex, n_people)
    gain = (
        float(people_rng.uniform(0.62, 0.78))
        if people_rng.random() < 0.5
        else float(people_rng.uniform(1.2, 1.35))
    )
    tint = tuple(float(v) for v in people_rng.uniform(0.92, 1.08, size=3))
    return RunContent(list(rearr.furniture), walkers, Light(gain, tint))  # type: ignore[arg-type]


@dataclass
class RunStreams:
    """Independent generators of one run's sensor noise and timing.

    Two runs given streams from the same seed sequence draw identical noise, so a static and a
    dynamic trial at one position differ only through the world.
    """

    odom: np.random.Generator
    lidar: np.random.Generator
    camera: np.random.Generator
    timing: np.random.Generator
    vicon: np.random.Generator

    @staticmethod
    def from_seed(ss: np.random.SeedSequence) -> RunStreams:
        a, b, c, d, e = ss.spawn(5)
        return RunStreams(*(np.random.default_rng(s) for s in (a, b, c, d, e)))


@dataclass
class RunRecord:
    """What was written for one run (times in ns, bag clock)."""

    name: str
    bag: Path
    start_ns: int
    end_ns: int
    scans: int = 0
    images: int = 0
    odometry: int = 0
    odom_start: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _times(
    t0: int, t_end: int, rate_hz: float, phase_s: float, jitter_s: float, rng: np.random.Generator
) -> NDArray[np.int64]:
    period = 1e9 / rate_hz
    n = int(np.floor((t_end - t0 - phase_s * 1e9) / period)) + 1
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    # Relative times in float (exact to well below a nanosecond), the epoch added as an
    # integer: absolute nanoseconds (~1.7e18) are not representable in float64.
    rel = phase_s * 1e9 + period * np.arange(n)
    if jitter_s > 0:
        rel = rel + rng.uniform(-jitter_s, jitter_s, size=n) * 1e9
    t = t0 + np.rint(rel).astype(np.int64)
    return np.asarray(t[(t >= t0) & (t <= t_end)], dtype=np.int64)


def record_run(
    bag_path: Path,
    fmt: str,
    name: str,
    world: World,
    motion: Motion,
    content: RunContent,
    rig: Rig,
    lidar: LidarModel,
    camera: CameraModel,
    camera_rate_hz: float,
    alphas: list[float],
    streams: RunStreams,
    odom_start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    slam: SlamError | None = None,
    mapper: OccupancyMapper | None = None,
    raw_images: bool = False,
    jpeg_quality: int = JPEG_QUALITY,
    progress: Progress | None = None,
    map_odom_once: tuple[float, float, float] | None = None,
) -> RunRecord:
    """Simulate and write one run into a new bag at ``bag_path`` (format ``fmt``).

    ``slam``: on mapping runs, the SLAM pose error; ``map→odom`` is then published and, with
    ``mapper``, keyframe scans (at SLAM poses) are added to the map. ``map_odom_once``: one
    ``map→odom`` (x, y, yaw) with the first odometry message (a robot that starts localised).
    A motion with a ``felt(t_ns)`` method (a kidnap) gives the odometry from that, not the truth.
    """
    from vprtool.io.bags import BagWriter

    t0, t_end = motion.t0_ns, motion.end_ns
    laser_off = np.array(rig.laser[:3])
    cam_off = np.array(rig.camera[:3])
    scene = world.scene(furniture=content.furniture)

    # --- timelines
    t_odom = np.arange(t0, t_end + 1, int(round(1e9 / rig.odom_rate_hz)), dtype=np.int64)
    # Sensors only within the odometry/TF coverage, so every scan and image has a pose in TF.
    t_last = int(t_odom[-1])
    scan_phase = float(streams.timing.uniform(0.0, lidar.scan_time))
    t_scan = _times(t0, t_last - int(lidar.scan_time * 1e9), lidar.rate_hz, scan_phase, 0.001, streams.timing)
    cam_phase = float(streams.timing.uniform(0.0, 1.0 / camera_rate_hz))
    t_cam = (
        _times(t0, t_last, camera_rate_hz, cam_phase, 0.002, streams.timing)
        if camera_rate_hz > 0
        else np.zeros(0, np.int64)
    )

    true_odom_t = getattr(motion, "felt", motion.poses)(t_odom)
    odo = simulate_odometry(t_odom, true_odom_t, alphas, streams.odom, odom_start)
    m2o = map_to_odom(slam.apply(t_odom, true_odom_t), odo.poses) if slam is not None else None

    # --- events in time order: 0 = odom, 1 = scan, 2 = image
    ev_t = np.concatenate([t_odom, t_scan, t_cam])
    ev_k = np.concatenate(
        [np.zeros(t_odom.size, np.int64), np.ones(t_scan.size, np.int64), np.full(t_cam.size, 2, np.int64)]
    )
    ev_i = np.concatenate([np.arange(t_odom.size), np.arange(t_scan.size), np.arange(t_cam.size)])
    order = np.lexsort((ev_k, ev_t))
    rec = RunRecord(name, bag_path, int(t0), int(t_end), odom_start=odom_start)
    angles = lidar.beam_angles()
    beam_dt = np.rint(np.arange(lidar.beams) * lidar.time_increment * 1e9).astype(np.int64)
    # Everything but the people is fixed during a run and every pose is known in advance:
    # cast all scans and all camera columns against it in large batches up front.
    beam_t = t_scan[:, None] + beam_dt[None, :]
    beam_base = motion.poses(beam_t.ravel()).reshape(t_scan.size, lidar.beams, 3)
    beam_laser = se2_compose(beam_base, laser_off)
    static_t, static_cos, static_kind = lidar.static_ranges(scene, beam_laser)
    cam_state = motion.state(t_cam)
    cam_poses = se2_compose(cam_state[0], cam_off) if t_cam.size else np.zeros((0, 3))
    cam_walls = camera.cast_walls(scene, cam_poses)
    last_kf: F64 | None = None
    total = int(order.size)
    # An upside-down lidar sees beam angle a where an upright one at the same yaw sees -a.
    sign = -1.0 if rig.laser_flipped else 1.0

    with BagWriter(bag_path, fmt) as bag:
        # the sensor mounts: base → laser (upside down on some robots) and base → camera
        static = [
            Transform(
                int(t0), rig.base_frame, child, float(p[0]), float(p[1]), float(p[2]), float(p[3]), flipped
            )
            for child, p, flipped in (
                (rig.laser_frame, rig.laser, rig.laser_flipped),
                (rig.camera_frame, rig.camera, False),
            )
        ]
        bag.write_tf(static, static=True)
        for n_done, e in enumerate(order):
            kind, i, t = int(ev_k[e]), int(ev_i[e]), int(ev_t[e])
            if kind == 0:
                x, y, yaw = odo.poses[i]
                odom_msg = Odometry(
                    t,
                    rig.odom_frame,
                    rig.base_frame,
                    float(x),
                    float(y),
                    float(yaw),
                    float(odo.vx[i]),
                    0.0,
                    float(odo.wz[i]),
                )
                for odom_topic in (rig.odom_topic, *rig.extra_odom_topics):
                    bag.write_odometry(odom_topic, odom_msg)
                tfs = [Transform(t, rig.odom_frame, rig.base_frame, float(x), float(y), float(yaw))]
                if m2o is not None:
                    mx, my, myaw = m2o[i]
                    tfs.append(Transform(t, rig.map_frame, rig.odom_frame, float(mx), float(my), float(myaw)))
                elif map_odom_once is not None and i == 0:
                    mx, my, myaw = map_odom_once
                    tfs.append(Transform(t, rig.map_frame, rig.odom_frame, float(mx), float(my), float(myaw)))
                bag.write_tf(tfs)
                rec.odometry += 1
            elif kind == 1:
                tb = beam_t[i]
                base = beam_base[i]
                laser = beam_laser[i]
                r_true, cos = static_t[i], static_cos[i]
                if content.walkers:
                    scene.people = [w.at((t - t0) * 1e-9 + 0.5 * lidar.scan_time) for w in content.walkers]
                    r_true, cos, _ = lidar.add_people(scene, laser, r_true, cos, static_kind[i])
                ranges = lidar.measure(r_true, cos, streams.lidar)
                bag.write_scan(
                    rig.scan_topic,
                    LaserScan(
                        t_ns=t,
                        frame_id=rig.laser_frame,
                        angle_min=sign * float(lidar.angle_min),
                        angle_increment=sign * float(lidar.angle_increment),
                        range_min=float(lidar.range_min),
                        range_max=float(lidar.range_max),
                        ranges=ranges,
                        angle_max=sign * float(lidar.angle_min + lidar.angle_increment * (lidar.beams - 1)),
                        scan_time=float(lidar.scan_time),
                        time_increment=float(lidar.time_increment),
                    ),
                )
                rec.scans += 1
                if mapper is not None and slam is not None:
                    est = slam.apply(tb, base)
                    mid = est[lidar.beams // 2]
                    if (
                        last_kf is None
                        or np.hypot(*(mid[:2] - last_kf[:2])) >= KEYFRAME_M
                        or yaw_gap(mid[2], last_kf[2]) >= KEYFRAME_RAD
                    ):
                        mapper.add_scan(se2_compose(est, laser_off), angles, ranges, lidar.range_max)
                        last_kf = mid
            else:
                scene.people = [wk.at((t - t0) * 1e-9) for wk in content.walkers]
                rgb = camera.render(
                    world, scene, cam_poses[i], content.light, streams.camera,
                    blur_px=camera.blur_px(float(cam_state[2][i])), wall_hits=cam_walls[i],
                )  # fmt: skip
                img = Image(t, rig.camera_frame, rgb)
                bag.write_image(rig.image_topic, img, compressed=True, jpeg_quality=jpeg_quality)
                if raw_images:
                    bag.write_image(rig.raw_image_topic, img, compressed=False)
                rec.images += 1
            if progress is not None and (n_done % 200 == 0 or n_done == total - 1):
                progress(name, n_done + 1, total)
    return rec


# ============================================================================ ground truth


@dataclass
class ViconSetup:
    """The motion-capture system: pose of its world frame in ``map`` (x, y, yaw), noise."""

    vicon_to_map: tuple[float, float, float]
    rate_hz: int = 100
    sigma_xy: float = 0.001
    sigma_yaw: float = 0.0015
    sigma_tilt_deg: float = 0.05
    marker_z: float = 0.42
    object_name: str = "robot"


def ground_truth(
    motion: Motion, start_ns: int, end_ns: int, vicon: ViconSetup, rng: np.random.Generator
) -> tuple[Trajectory, Trajectory, F64, F64]:
    """Vicon recording around a run: (measured in the Vicon frame, true in ``map``, z, tilt).

    The capture starts 0.5–1.5 s before ``start_ns`` and stops 0.5–1.5 s after ``end_ns``, on
    a 100 Hz frame grid.
    """
    pre, post = rng.uniform(0.5, 1.5, size=2)
    period = int(round(1e9 / vicon.rate_hz))
    t_a = start_ns - int(round(pre * 1e9 / period)) * period
    n = int((end_ns + post * 1e9 - t_a) // period) + 1
    t = t_a + period * np.arange(n, dtype=np.int64)
    true_map = motion.poses(t)
    vic = se2_compose(se2_inverse(np.asarray(vicon.vicon_to_map)), true_map)
    noise = rng.standard_normal((n, 3)) * np.array([vicon.sigma_xy, vicon.sigma_xy, vicon.sigma_yaw])
    z = vicon.marker_z + rng.standard_normal(n) * vicon.sigma_xy
    tilt = rng.standard_normal((n, 2)) * vicon.sigma_tilt_deg
    measured = Trajectory(t, vic + noise, frame_id="vicon")
    return measured, Trajectory(t, true_map, frame_id="map"), z, tilt


def write_ground_truth(
    path: Path, fmt: str, measured: Trajectory, z: F64, tilt: F64, vicon: ViconSetup
) -> list[Path]:
    """Write the Vicon recording as ``timestamped`` or ``vicon-tracker`` CSV (+ sidecar)."""
    if fmt == "timestamped":
        return [write_timestamped_csv(path, measured, z=z)]
    p = write_vicon_tracker_csv(
        path, measured, vicon.object_name, vicon.rate_hz, measured.start_ns, z=z, tilt_deg=tilt
    )
    return [p, p.with_name(p.name + ".start.json")]


def record_truth(
    root: Path,
    name: str,
    motion: Motion,
    rec: RunRecord,
    vicon: ViconSetup,
    fmt: str,
    rng: np.random.Generator,
) -> Path:
    """The Vicon recording of run ``name`` as ``root/gt/<name>.csv`` (format ``fmt``) and its
    hidden noise-free truth in ``map`` as ``root/truth/trajectories/<name>.csv``; returns the
    first path. ``rng``: the run's Vicon noise stream."""
    measured, true_map, z, tilt = ground_truth(motion, rec.start_ns, rec.end_ns, vicon, rng)
    gt_path = root / "gt" / f"{name}.csv"
    write_ground_truth(gt_path, fmt, measured, z, tilt, vicon)
    # The hidden truth is noise-free and smooth: 20 Hz (every 5th Vicon frame) is plenty.
    sub = Trajectory(true_map.t_ns[::5], true_map.poses[::5], frame_id="map")
    write_timestamped_csv(root / "truth" / "trajectories" / f"{name}.csv", sub)
    return gt_path
