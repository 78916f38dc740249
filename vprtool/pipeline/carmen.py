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
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vprtool.core.geometry import se2_compose, se2_inverse, wrap_angle
from vprtool.core.mapping import LogOddsMap, MappingParams, crispness, scan_endpoints
from vprtool.core.motion import MIN_TRANS_FOR_HEADING, odometry_delta
from vprtool.core.trajectory import Trajectory
from vprtool.core.types import Odometry, PoseStamped, Transform
from vprtool.errors import BagError, RunError
from vprtool.io.bags import BagWriter
from vprtool.io.carmen import CarmenLaser, flaser_geometry, iter_carmen, laser_to_scan
from vprtool.io.files import atomic_write_json, staged_output
from vprtool.io.maps import save_map

Progress = Callable[[str, int, "int | None"], None]

__all__ = [
    "CarmenImport",
    "import_carmen",
    "retime",
    "synthesize_odometry",
    "DEFAULT_ODOM_NOISE",
    "DEFAULT_SCAN_RATE_HZ",
]

#: Default drift (alpha1..alpha4 of the odometry model), the simulator's default.
DEFAULT_ODOM_NOISE: tuple[float, float, float, float] = (0.02, 0.02, 0.02, 0.02)
#: Smallest step between two scan stamps after repairing backward jumps (ns).
MIN_DT_NS = 1_000_000
#: Odometry noise is applied per sub-step of at most this (metres / radians): about 20 Hz at 1 m/s.
SUBSTEP_M = 0.05
SUBSTEP_RAD = 0.05
#: Farthest plausible move between two consecutive scans (m). A larger jump is a corrupt
#: number, not motion: it would otherwise be replayed as millions of odometry sub-steps.
MAX_JUMP_M = 50.0
#: Most odometry sub-steps :func:`synthesize_odometry` builds (about 2500 km at 5 cm).
MAX_SUBSTEPS = 50_000_000
#: Largest map the import builds (cells); a 20 km x 20 km log at 5 cm would need 160 GB.
MAX_MAP_CELLS = 4.0e8
#: Nominal laser rate (Hz) for retiming logs whose stamps are degenerate (too few digits).
DEFAULT_SCAN_RATE_HZ = 5.0
#: Stamps are degenerate when at least this share of the scans repeat the stamp before them.
DEGENERATE_SHARE = 0.05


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


def _substeps(a: np.ndarray, b: np.ndarray, max_m: float, max_rad: float) -> list[np.ndarray]:
    """True intermediate poses from ``a`` to ``b`` (ending with ``b``), the way a differential
    drive makes the motion model's step: turn (rot1), drive straight (trans), turn (rot2), each
    cut into pieces of at most ``max_m`` / ``max_rad``. A step whose direction points behind
    the robot is driven backwards, not as a half turn."""
    rot1, trans, rot2 = odometry_delta(a, b)
    sign = 1.0
    if abs(rot1) > math.pi / 2:
        rot1 = float(wrap_angle(rot1 - math.pi))
        rot2 = float(wrap_angle(rot2 - math.pi))
        sign = -1.0
    out: list[np.ndarray] = []
    x, y, th = float(a[0]), float(a[1]), float(a[2])
    n1 = int(math.ceil(abs(rot1) / max_rad))
    for j in range(1, n1 + 1):
        out.append(np.array([x, y, float(wrap_angle(th + rot1 * j / n1))]))
    h = th + rot1
    n2 = int(math.ceil(trans / max_m))
    for j in range(1, n2 + 1):
        d = sign * trans * j / n2
        out.append(np.array([x + d * math.cos(h), y + d * math.sin(h), float(wrap_angle(h))]))
    n3 = int(math.ceil(abs(rot2) / max_rad))
    x2, y2 = (out[-1][0], out[-1][1]) if n2 else (x, y)
    for j in range(1, n3 + 1):
        out.append(np.array([x2, y2, float(wrap_angle(h + rot2 * j / n3))]))
    # Land exactly on b (the decomposition is exact up to rounding).
    if out:
        out[-1] = np.asarray(b, dtype=np.float64).copy()
    else:
        out.append(np.asarray(b, dtype=np.float64).copy())
    return out


def _increments(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rot1, trans, rot2) between consecutive poses (vectorised :func:`odometry_delta`)."""
    dx = np.diff(p[:, 0])
    dy = np.diff(p[:, 1])
    trans = np.hypot(dx, dy)
    th = p[:-1, 2]
    rot1 = np.where(trans < MIN_TRANS_FOR_HEADING, 0.0, wrap_angle(np.arctan2(dy, dx) - th))
    rot2 = wrap_angle(wrap_angle(np.diff(p[:, 2])) - rot1)
    return rot1, trans, rot2


def _noise_std(
    rot1: np.ndarray, trans: np.ndarray, rot2: np.ndarray, alphas: tuple[float, float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`vprtool.core.motion.noise_std` (rotations read modulo pi)."""
    a1, a2, a3, a4 = (float(a) for a in alphas)
    r1 = np.minimum(np.abs(wrap_angle(rot1)), np.abs(wrap_angle(rot1 - math.pi)))
    r2 = np.minimum(np.abs(wrap_angle(rot2)), np.abs(wrap_angle(rot2 - math.pi)))
    t2 = trans * trans
    return (
        np.sqrt(a1 * r1 * r1 + a2 * t2),
        np.sqrt(a3 * t2 + a4 * (r1 * r1 + r2 * r2)),
        np.sqrt(a1 * r2 * r2 + a2 * t2),
    )


def synthesize_odometry(
    poses: np.ndarray,
    alphas: tuple[float, float, float, float],
    rng: np.random.Generator,
    max_step_m: float = SUBSTEP_M,
    max_step_rad: float = SUBSTEP_RAD,
) -> np.ndarray:
    """Drifting odometry ``(N, 3)`` (``odom`` frame, starting at 0, 0, 0) from true poses.

    The motion between consecutive true poses (metres, radians) is replayed as a
    differential drive would make it (turn, drive straight, turn) in sub-steps of at most
    ``max_step_m`` / ``max_step_rad``; each sub-step's (rot1, trans, rot2) is perturbed with
    the odometry motion model's noise (alphas 1-4, as :mod:`vprtool.core.motion`) and the
    noisy sub-steps are chained, so the error accumulates like wheel odometry read at a high
    rate. The model's noise grows with the size of a step, so without sub-steps the drift
    would depend on the log's scan spacing.
    """
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if P.shape[0] < 2:
        return np.zeros_like(P)
    if not (max_step_m > 0 and max_step_rad > 0) or not np.all(np.isfinite(P)):
        raise ValueError("poses must be finite and the sub-step sizes positive")
    # Count the sub-steps before making them: one corrupt pose must not build a billion.
    r1, tr, r2 = _increments(P)
    need = float(
        np.sum(
            np.ceil(np.abs(r1) / max_step_rad) + np.ceil(tr / max_step_m) + np.ceil(np.abs(r2) / max_step_rad)
        )
    )
    if need > MAX_SUBSTEPS:
        k = int(np.argmax(tr)) + 1
        raise ValueError(
            f"the path needs {need:.3g} odometry sub-steps (at most {MAX_SUBSTEPS:g}); its largest step, "
            f"{float(tr[k - 1]):.4g} m into pose {k}, looks like a corrupt pose"
        )
    chain = [P[0]]
    ends = [0]
    for k in range(1, P.shape[0]):
        chain.extend(_substeps(P[k - 1], P[k], max_step_m, max_step_rad))
        ends.append(len(chain) - 1)
    S = np.asarray(chain)
    rot1, trans, rot2 = _increments(S)
    s1, st, s2 = _noise_std(rot1, trans, rot2, alphas)
    z = rng.standard_normal((3, rot1.size))
    r1 = rot1 - s1 * z[0]
    tr = trans - st * z[1]
    r2 = rot2 - s2 * z[2]
    # Chain the noisy sub-steps from (0, 0, 0): heading before each, then positions.
    turn = r1 + r2
    before = np.concatenate([[0.0], np.cumsum(turn)[:-1]])
    head = before + r1
    x = np.concatenate([[0.0], np.cumsum(tr * np.cos(head))])
    y = np.concatenate([[0.0], np.cumsum(tr * np.sin(head))])
    th = wrap_angle(np.concatenate([[0.0], np.cumsum(turn)]))
    odo = np.stack([x, y, th], axis=1)
    return np.asarray(odo[np.asarray(ends)], dtype=np.float64)


def retime(t_s: np.ndarray, rate_hz: float = DEFAULT_SCAN_RATE_HZ) -> tuple[np.ndarray, int, bool]:
    """Scan stamps (ns) from the log's stamps (s): ``(t_ns, repaired, nominal)``.

    Degenerate stamps — at least :data:`DEGENERATE_SHARE` of the scans repeat the stamp before
    them, as when a log prints 6 significant digits and hundreds of scans share one — say
    nothing about the time between scans: every scan is retimed at the nominal ``rate_hz``
    from the first stamp (``nominal`` True, ``repaired`` = the repeats). Otherwise a stamp that
    goes backwards or repeats now and then is moved 1 ms after the one before (``repaired``).
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    if not (math.isfinite(rate_hz) and 0 < rate_hz <= 1e4):
        raise RunError(f"--scan-rate must be in (0, 10000] Hz, got {rate_hz}")
    t_ns = np.rint(t * 1e9).astype(np.int64)
    if t_ns.size == 0:
        return t_ns, 0, False
    repeats = int(np.count_nonzero(np.diff(t_ns) == 0))
    if t_ns.size > 2 and repeats >= max(2, DEGENERATE_SHARE * (t_ns.size - 1)):
        step = int(round(1e9 / rate_hz))
        return t_ns[0] + step * np.arange(t_ns.size, dtype=np.int64), repeats, True
    repaired = 0
    for k in range(1, t_ns.size):
        if t_ns[k] < t_ns[k - 1] + MIN_DT_NS:
            t_ns[k] = t_ns[k - 1] + MIN_DT_NS
            repaired += 1
    return t_ns, repaired, False


def _body_twist(prev: np.ndarray, now: np.ndarray, dt: float) -> tuple[float, float, float]:
    """Body-frame velocity (m/s, m/s, rad/s) that moves ``prev`` to ``now`` in ``dt`` seconds."""
    if dt <= 0:
        return 0.0, 0.0, 0.0
    d = se2_compose(se2_inverse(prev), now)
    return float(d[0] / dt), float(d[1] / dt), float(d[2] / dt)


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
                vx, vy, wz = _body_twist(odom[k - 1], o, dt) if k else (0.0, 0.0, 0.0)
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
