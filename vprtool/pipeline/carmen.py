"""``vprtool import carmen``: a CARMEN laser log → ROS 2 (or ROS 1) bag + occupancy map + truth.

The Radish "corrected" logs hold, per scan, the laser ranges and the pose after SLAM and no raw
odometry. The import treats the corrected pose as ground truth and writes:

- ``<log stem>/`` (or ``<log stem>.bag`` for ROS 1): the bag, with
  ``/scan`` (``sensor_msgs/msg/LaserScan``, frame ``laser``),
  ``/odom`` (``nav_msgs/msg/Odometry`` ``odom → base_link``: the corrected motion with drift from
  the standard odometry noise model, seeded), ``/tf`` (``odom → base_link`` and ``map → odom``,
  so that ``map → base_link`` is exactly the corrected pose), ``/tf_static``
  (``base_link → laser``, identity: the logged pose is the laser's) and ``/ground_truth``
  (``geometry_msgs/msg/PoseStamped`` in ``map``). All at the scan times of the log.
- ``map.yaml`` + ``map.pgm``: the occupancy grid built from the corrected poses and the scans
  (ray-traced free space, log-odds), map_server format, ``map`` frame = the log's frame.
- ``ground_truth.csv``: the corrected poses (``time_ns,x,y,z,qx,qy,qz,qw``, ``map`` frame).
- ``import.json``: what was read and made, including the map's crispness (fraction of scan end
  points within one cell of an occupied cell).

Everything appears at once (a temporary folder renamed into place) or not at all. The log is
streamed three times (poses, then bag + map, then crispness) and never held in memory.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vprtool.core.geometry import se2_compose, se2_inverse, wrap_angle
from vprtool.core.mapping import LogOddsMap, MappingParams, crispness, scan_endpoints
from vprtool.core.odom_synth import (
    DEFAULT_ODOM_NOISE,
    DEFAULT_SCAN_RATE_HZ,
    body_twist,
    retime,
    synthesize_odometry,
)
from vprtool.core.trajectory import Trajectory
from vprtool.core.types import Odometry, PoseStamped, Progress, Transform
from vprtool.errors import BagError, RunError
from vprtool.io.bags import BagWriter
from vprtool.io.carmen import CarmenLaser, flaser_geometry, iter_carmen, laser_to_scan
from vprtool.io.files import atomic_write_json, staged_output
from vprtool.io.maps import save_map

__all__ = [
    "CarmenImport",
    "import_carmen",
    "retime",
    "synthesize_odometry",
    "DEFAULT_ODOM_NOISE",
    "DEFAULT_SCAN_RATE_HZ",
]

#: Farthest plausible move between two consecutive scans (m). A larger jump is a corrupt
#: number, not motion: it would otherwise be replayed as millions of odometry sub-steps.
MAX_JUMP_M = 50.0
#: Largest map the import builds (cells); a 20 km x 20 km log at 5 cm would need 160 GB.
MAX_MAP_CELLS = 4.0e8


@dataclass
class CarmenImport:
    """What :func:`import_carmen` wrote and measured. Paths are absolute; times in seconds."""

    out_dir: Path
    bag: Path
    map_yaml: Path
    ground_truth: Path | None
    summary: Path
    scans: int
    beams: int
    fov_deg: float
    first_beam_deg: float
    angle_increment_deg: float
    start_s: float
    duration_s: float
    retimed_scans: int
    no_return_beams: int
    path_length_m: float
    odom_noise: tuple[float, float, float, float]
    seed: int
    odom_final_error_m: float
    odom_final_error_deg: float
    map_size_cells: tuple[int, int]
    map_resolution: float
    map_fractions: dict[str, float]
    crispness: float
    notes: list[str] = field(default_factory=list)
    nominal_rate_hz: float | None = None  # set when the stamps were degenerate and retimed
    skipped_lines: int = 0  # malformed or implausible lines skipped (skip_malformed)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, Path):
                d[k] = str(v)
        return d


def _stem(log_path: Path) -> str:
    name = log_path.name
    for suf in (".gz", ".log", ".txt"):
        if name.endswith(suf):
            name = name[: -len(suf)]
    return name or "carmen"


def import_carmen(
    log_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    fov_deg: float = 180.0,
    odom_noise: tuple[float, float, float, float] = DEFAULT_ODOM_NOISE,
    seed: int = 0,
    fmt: str = "mcap",
    resolution: float = 0.05,
    progress: Progress | None = None,
    *,
    first_beam_deg: float | None = None,
    laser: str = "FLASER",
    no_return_m: float | None = None,
    max_range: float = 30.0,
    overwrite: bool = False,
    max_scans: int | None = None,
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    gt_topic: str = "/ground_truth",
    scan_rate_hz: float = DEFAULT_SCAN_RATE_HZ,
    skip_malformed: bool = False,
) -> CarmenImport:
    """Convert a CARMEN log (plain or gzip) into a bag, a map_server map and ground truth.

    ``fov_deg``/``first_beam_deg``: the beam geometry of FLASER lines (the log does not say;
    default 180° with the first beam at -fov/2, which the real logs confirm — see
    :func:`vprtool.io.carmen.flaser_geometry`). ``odom_noise``: alpha1..alpha4 of the
    synthesised drift; ``seed`` seeds it. ``fmt``: mcap | sqlite3 | ros1. ``resolution``:
    map cell size (m). ``laser``: which laser lines (FLASER or RLASER). ``no_return_m``: ranges
    at or above it are "no return" (default: the log's laser-max PARAM, capped at 50 m).
    ``max_range``: beams longer than this (m) clear space in the map without marking a wall.
    ``max_scans``: import only the first this many laser scans (a quick look at a long log).
    ``scan_rate_hz``: the nominal laser rate used when the log's stamps are degenerate
    (see :func:`retime`; a note says how many). ``skip_malformed``: skip malformed lines and
    scans whose pose jumps more than :data:`MAX_JUMP_M` from the previous one (a corrupt
    number) instead of refusing the log; the count is in ``skipped_lines``.
    ``out_dir`` must not exist (or be empty) unless ``overwrite``. ``progress(stage, done,
    total)`` is called per scan.
    """
    src = Path(log_path)
    out = Path(out_dir)
    if len(odom_noise) != 4 or any((not math.isfinite(a)) or a < 0 for a in odom_noise):
        raise RunError(f"odometry noise must be four non-negative numbers a1,a2,a3,a4; got {odom_noise}")
    if not resolution > 0:
        raise RunError(f"map resolution must be positive (metres per cell), got {resolution}")
    if not 0 < fov_deg <= 360:
        raise RunError(f"--fov-deg must be in (0, 360], got {fov_deg}")
    if fmt not in ("mcap", "sqlite3", "ros1"):
        raise BagError(f"unknown bag format {fmt!r}; choose mcap, sqlite3 or ros1")
    if out.exists() and not overwrite and (not out.is_dir() or any(out.iterdir())):
        raise RunError(
            f"output folder {out} already exists and is not empty; remove it or choose another --out"
        )

    if max_scans is not None and max_scans < 1:
        raise RunError(f"max_scans must be at least 1, got {max_scans}")

    if not (math.isfinite(scan_rate_hz) and 0 < scan_rate_hz <= 1e4):
        raise RunError(f"--scan-rate must be in (0, 10000] Hz, got {scan_rate_hz}")
    skipped = {"jumps": 0, "malformed": 0}

    def lasers() -> Any:
        # Deterministic for a given file, so every pass sees the same scans.
        stats: dict[str, int] = {}
        prev: CarmenLaser | None = None
        jumps = 0
        i = 0
        for rec in iter_carmen(
            src, no_return_m=no_return_m, kinds=(laser,), strict=not skip_malformed, stats=stats
        ):
            if max_scans is not None and i >= max_scans:
                break
            assert isinstance(rec, CarmenLaser)
            if prev is not None:
                jump = math.hypot(rec.pose[0] - prev.pose[0], rec.pose[1] - prev.pose[1])
                if jump > MAX_JUMP_M:
                    if not skip_malformed:
                        raise BagError(
                            f"CARMEN log {src} line {rec.line}: the {laser} pose jumps {jump:.4g} m from "
                            f"line {prev.line} (at most {MAX_JUMP_M:g} m between scans): a corrupt number? "
                            "fix or delete the line, or skip such lines with --skip-malformed"
                        )
                    jumps += 1
                    continue
            prev = rec
            i += 1
            yield rec
        skipped["jumps"] = jumps
        skipped["malformed"] = stats.get("malformed", 0)

    # ---- pass 1: poses, times, beam count, map extent.
    poses_l: list[tuple[float, float, float]] = []
    times_l: list[float] = []
    beams = 0
    prm = MappingParams(resolution=resolution, max_range=max_range)
    bounds = [math.inf, math.inf, -math.inf, -math.inf]
    geometry: tuple[float, float] | None = None
    for rec in lasers():
        n = int(rec.ranges.size)
        if beams == 0:
            beams = n
            if rec.start_angle is not None and rec.angle_increment is not None:
                geometry = (rec.start_angle, rec.angle_increment)
            else:
                geometry = flaser_geometry(n, fov_deg, first_beam_deg)
        elif n != beams:
            raise BagError(
                f"CARMEN log {src} line {rec.line}: {laser} has {n} beams, earlier lines {beams}; "
                "logs that mix laser configurations are not supported"
            )
        assert geometry is not None
        poses_l.append(rec.pose)
        times_l.append(rec.t_s)
        a = geometry[0] + geometry[1] * np.arange(n)
        r = np.asarray(rec.ranges, dtype=np.float64)[None, :]
        with np.errstate(invalid="ignore"):
            rc = np.where(np.isfinite(r) & (r > 0), np.minimum(r, max_range), 0.0)[0]
        th = rec.pose[2] + a
        xs = np.concatenate([[rec.pose[0]], rec.pose[0] + rc * np.cos(th)])
        ys = np.concatenate([[rec.pose[1]], rec.pose[1] + rc * np.sin(th)])
        bounds = [
            min(bounds[0], xs.min()),
            min(bounds[1], ys.min()),
            max(bounds[2], xs.max()),
            max(bounds[3], ys.max()),
        ]
    if not poses_l or geometry is None:
        raise BagError(f"CARMEN log {src} has no {laser} lines; nothing to import (is it a laser log?)")
    angles = geometry[0] + geometry[1] * np.arange(beams)
    gt = np.asarray(poses_l, dtype=np.float64)
    gt[:, 2] = wrap_angle(gt[:, 2])
    # Repair backward (or repeated) stamps: the log's line order is the true order.
    t_ns, retimed, nominal = retime(np.asarray(times_l), scan_rate_hz)
    if t_ns[0] < 0:
        t_ns -= t_ns[0]
    w_m, h_m = bounds[2] - bounds[0] + 2.0, bounds[3] - bounds[1] + 2.0
    if (w_m / resolution) * (h_m / resolution) > MAX_MAP_CELLS:
        raise RunError(
            f"CARMEN log {src}: the scans span {w_m:.0f} m x {h_m:.0f} m, a map of more than "
            f"{MAX_MAP_CELLS:g} cells at {resolution:g} m; choose a coarser --resolution"
        )
    rng = np.random.default_rng(seed)
    try:
        odom = synthesize_odometry(gt, odom_noise, rng)
    except ValueError as err:
        raise RunError(f"CARMEN log {src}: {err}") from None
    total = int(gt.shape[0])
    notes: list[str] = []
    if nominal:
        notes.append(
            f"{retimed} of {total} scan stamps repeat the one before (the log prints too few digits); "
            f"all {total} scans retimed at the nominal {scan_rate_hz:g} Hz (--scan-rate)"
        )
    elif retimed:
        notes.append(
            f"{retimed} scan stamps went backwards or repeated in the log; moved 1 ms after the previous"
        )
    if skipped["jumps"] or skipped["malformed"]:
        notes.append(
            f"skipped {skipped['malformed']} malformed line(s) and {skipped['jumps']} scan(s) whose pose "
            f"jumps more than {MAX_JUMP_M:g} m (--skip-malformed)"
        )

    stem = _stem(src)
    bag_name = stem + ".bag" if fmt == "ros1" else stem
    lo = LogOddsMap.covering((bounds[0], bounds[1], bounds[2], bounds[3]), prm, margin=1.0)
    no_ret = 0
    with staged_output(out, force=overwrite, what="import", inputs=[src]) as tmp:
        # ---- pass 2: bag and map.
        with BagWriter(tmp / bag_name, fmt=fmt) as bw:
            bw.write_tf([Transform(int(t_ns[0]), "base_link", "laser", 0.0, 0.0, 0.0)], static=True)
            for k, rec in enumerate(lasers()):
                if k >= total:
                    raise BagError(f"CARMEN log {src} changed while it was being imported; try again")
                t = int(t_ns[k])
                g, o = gt[k], odom[k]
                m2o = se2_compose(g, se2_inverse(o))
                bw.write_tf(
                    [
                        Transform(t, "map", "odom", float(m2o[0]), float(m2o[1]), float(m2o[2])),
                        Transform(t, "odom", "base_link", float(o[0]), float(o[1]), float(o[2])),
                    ]
                )
                dt = (t - int(t_ns[k - 1])) * 1e-9 if k else 0.0
                vx, vy, wz = body_twist(odom[k - 1], o, dt) if k else (0.0, 0.0, 0.0)
                bw.write_odometry(
                    odom_topic,
                    Odometry(t, "odom", "base_link", float(o[0]), float(o[1]), float(o[2]), vx, vy, wz),
                )
                scan = laser_to_scan(rec, t_ns=t, fov_deg=fov_deg, first_deg=first_beam_deg)
                bw.write_scan(scan_topic, scan)
                bw.write_pose(gt_topic, PoseStamped(t, "map", float(g[0]), float(g[1]), float(g[2])))
                no_ret += int((~np.isfinite(rec.ranges)).sum())
                lo.integrate(g, angles, rec.ranges)
                if progress is not None:
                    progress("import", k + 1, total)
        grid = lo.to_grid()
        save_map(grid, tmp / "map.yaml")

        # ---- pass 3: crispness of the finished map, in batches of scans.
        near = 0
        count = 0
        batch_p: list[np.ndarray] = []
        batch_r: list[np.ndarray] = []

        def flush() -> None:
            nonlocal near, count
            if not batch_p:
                return
            ep = scan_endpoints(np.asarray(batch_p), angles, np.asarray(batch_r, dtype=np.float64), max_range)
            if ep.shape[0]:
                near += round(crispness(grid, ep) * ep.shape[0])
                count += int(ep.shape[0])
            batch_p.clear()
            batch_r.clear()

        for k, rec in enumerate(lasers()):
            batch_p.append(gt[k])
            batch_r.append(rec.ranges)
            if len(batch_p) >= 256:
                flush()
        flush()
        crisp = near / count if count else math.nan

        traj = Trajectory(t_ns, gt, frame_id="map")
        from vprtool.io.groundtruth import write_timestamped_csv

        write_timestamped_csv(tmp / "ground_truth.csv", traj)

        steps = np.hypot(np.diff(gt[:, 0]), np.diff(gt[:, 1]))
        # Dead-reckoning error at the end: odometry anchored at the first true pose.
        dr = se2_compose(gt[0], odom[-1])
        err_xy = float(np.hypot(dr[0] - gt[-1, 0], dr[1] - gt[-1, 1]))
        err_yaw = float(np.degrees(abs(wrap_angle(dr[2] - gt[-1, 2]))))
        res = CarmenImport(
            out_dir=out.resolve(),
            bag=(out / bag_name).resolve(),
            map_yaml=(out / "map.yaml").resolve(),
            ground_truth=(out / "ground_truth.csv").resolve(),
            summary=(out / "import.json").resolve(),
            scans=total,
            beams=beams,
            fov_deg=float(math.degrees(geometry[1] * (beams if beams % 2 == 0 else beams - 1))),
            first_beam_deg=float(math.degrees(geometry[0])),
            angle_increment_deg=float(math.degrees(geometry[1])),
            start_s=float(t_ns[0] * 1e-9),
            duration_s=float((t_ns[-1] - t_ns[0]) * 1e-9),
            retimed_scans=retimed,
            no_return_beams=no_ret,
            path_length_m=float(steps.sum()),
            odom_noise=(
                float(odom_noise[0]),
                float(odom_noise[1]),
                float(odom_noise[2]),
                float(odom_noise[3]),
            ),
            seed=int(seed),
            odom_final_error_m=err_xy,
            odom_final_error_deg=err_yaw,
            map_size_cells=(grid.width, grid.height),
            map_resolution=float(resolution),
            map_fractions=grid.fractions(),
            crispness=float(crisp),
            notes=notes,
            nominal_rate_hz=float(scan_rate_hz) if nominal else None,
            skipped_lines=int(skipped["jumps"] + skipped["malformed"]),
        )
        summary = res.to_dict()
        summary["source"] = str(src.resolve())
        summary["files"] = {
            "bag": bag_name,
            "map": "map.yaml",
            "ground_truth": "ground_truth.csv",
        }
        summary["topics"] = {"scan": scan_topic, "odom": odom_topic, "ground_truth": gt_topic}
        atomic_write_json(tmp / "import.json", summary)
    return res
