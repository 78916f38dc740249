"""``vprtool check BAG [--map MAP] [--db DB]``: a preflight before build-db, relocalize, detect.

It resolves what every command would use — topics, frames, sensor mounts, odometry — and
reports, for each of build-db, relocalize and detect, whether the bag can serve it. Each
problem is one line that says what is wrong and how to fix it. With ``--map`` and ``--db`` it
also checks that the database's poses lie in the map's free space (a database built in another
building, or in another map frame, is an error).
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vprtool.config import Config
from vprtool.core.coverage import Coverage, database_coverage
from vprtool.core.grid import OccupancyGrid
from vprtool.core.spin import find_spins
from vprtool.errors import BagError, ConfigError, DatabaseError, MapError, TfError
from vprtool.io.bags import open_bag
from vprtool.io.mounts import Mount, camera_yaw, laser_mount, mount_tf_from_bag
from vprtool.io.odometry import OdomTrack, read_odometry
from vprtool.io.roles import AmbiguousTopicError, Frames, Topics, resolve_frames, resolve_topics, tf_tree

COMMANDS = ("build-db", "relocalize", "detect")
#: Below this share of the free space with spin coverage, ``check``/``db info`` add a hint
#: (the simulated lab and procedural floors: 92–96 %; the office, where it costs answers: 80 %).
READY_SHARE = 0.9


@dataclass
class CheckResult:
    """What ``check`` found. ``info``: ``(label, value)`` rows; ``problems``: one line each,
    with the fix; ``serves``: command → whether the bag can serve it."""

    bag: Path
    info: list[tuple[str, str]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    serves: dict[str, bool] = field(default_factory=dict)
    needs_choice: bool = False  # several topics fit a role: a flag must pick one

    @property
    def usable(self) -> bool:
        """The bag serves at least one command as it stands (no choice left to a flag) and
        nothing given alongside it (map, database) is wrong."""
        bad_inputs = any(p.startswith(("map:", "database:")) for p in self.problems)
        return any(self.serves.values()) and not self.needs_choice and not bad_inputs

    def to_dict(self) -> dict[str, Any]:
        return {
            "bag": str(self.bag),
            "usable": self.usable,
            "needs_choice": self.needs_choice,
            "serves": dict(self.serves),
            "info": [list(r) for r in self.info],
            "problems": list(self.problems),
        }


def _role(bag: Any, cfg: Config, role: str, res: CheckResult) -> Topics | None:
    try:
        return resolve_topics(bag, cfg.topics, need=(role,))
    except AmbiguousTopicError as e:
        # Go on with the first candidate so the rest of the bag is checked too; the problem
        # line says which flag makes the choice for real.
        res.problems.append(f"{role}: {e}")
        res.needs_choice = True
        return resolve_topics(bag, dataclasses.replace(cfg.topics, **{role: e.candidates[0]}), need=(role,))
    except BagError as e:
        res.problems.append(f"{role}: {e}")
        return None


def check(
    bag_path: str | os.PathLike[str],
    cfg: Config,
    map_yaml: str | os.PathLike[str] | None = None,
    db_dir: str | os.PathLike[str] | None = None,
) -> CheckResult:
    """Preflight one bag (and optionally a map and a database); never raises for a problem in
    the bag's content, only for a bag that cannot be opened at all (BagError)."""
    res = CheckResult(Path(bag_path))
    with open_bag(bag_path) as bag:
        res.info.append(("bag", f"{bag.path} ({bag.storage}, {bag.duration_s:.1f} s)"))
        scan_t, odom_t, image_t = (_role(bag, cfg, r, res) for r in ("scan", "odom", "image"))
        topics = Topics(
            scan_t.scan if scan_t else None,
            odom_t.odom if odom_t else None,
            image_t.image if image_t else None,
            bool(odom_t and odom_t.odom_from_tf),
        )
        res.info.append(("scan topic", topics.scan or "-"))
        res.info.append(("odometry", (odom_t.odom or "TF odom→base") if odom_t else "-"))
        res.info.append(("image topic", topics.image or "-"))
        mtf = mount_tf_from_bag(bag)
        frames: Frames | None = None
        try:
            frames = resolve_frames(bag, cfg.frames, topics, mtf.buf)
        except (BagError, ConfigError) as e:
            res.problems.append(f"frames: {e}")
        for row in tf_tree(bag, mtf.buf):
            res.info.append(("tf", row))
        track: OdomTrack | None = None
        mount: Mount | None = None
        if frames is not None:
            for role in ("map", "odom", "base", "laser", "camera"):
                res.info.append((f"{role} frame", getattr(frames, role) or "-"))
            if odom_t is not None:
                try:
                    track = read_odometry(
                        bag, topics.odom, frames.odom, frames.base, cfg.frames.time_source, mtf.buf
                    )
                    res.info.append(("odometry samples", f"{len(track)} ({track.source})"))
                    if track.report():
                        res.problems.append(f"odometry: {track.report()}")
                except (BagError, ConfigError) as e:
                    res.problems.append(f"odometry: {e}")
            if topics.scan is not None:
                first = next(iter(bag.messages([topics.scan])), None)
                if first is None:
                    res.problems.append(f"scan: topic {topics.scan} has no messages; record the lidar")
                else:
                    try:
                        mount = laser_mount(
                            mtf, frames.base, frames.laser, first[2].t_ns, cfg.frames.laser_pose
                        )
                        res.info.append(("laser mount", mount.describe()))
                    except (TfError, ConfigError) as e:
                        res.problems.append(f"laser mount: {e}")
            if topics.image is not None:
                first_img = next(iter(bag.messages([topics.image], decode_images=False)), None)
                if first_img is not None:
                    try:
                        yaw = camera_yaw(
                            mtf, frames.base, frames.camera, first_img[2].t_ns, cfg.frames.camera_pose
                        )
                        res.info.append(("camera yaw", f"{math.degrees(yaw):+.1f}°"))
                    except (TfError, ConfigError) as e:
                        res.problems.append(f"camera mount: {e}")
        spin_ok = False
        if track is not None:
            q = cfg.query
            p = track.poses
            spins = find_spins(track.t_ns, p[:, 0], p[:, 1], p[:, 2], q.spin_min_rate, q.spin_max_speed)
            if spins:
                s0 = spins[0]
                t0 = (s0.start_ns - bag.start_ns) * 1e-9
                t1 = (s0.end_ns - bag.start_ns) * 1e-9
                res.info.append(("spin", f"{len(spins)} found; first {t0:.1f}…{t1:.1f} s"))
                spin_ok = True
            else:
                res.info.append(("spin", "none"))
                res.problems.append(
                    "spin: no in-place turn found in the odometry; relocalize --mode vpr needs one, or give "
                    "the query window with --start and --end"
                )
        # build-db needs the pose of the base in the map at the images
        pose_ok = False
        if cfg.database.pose_source != "tf":
            pose_ok = cfg.database.pose_source in bag.topics
            if not pose_ok:
                res.problems.append(
                    f"build-db poses: pose topic {cfg.database.pose_source} is not in the bag; "
                    "use --pose-source tf or a pose topic of this bag"
                )
        elif frames is not None and topics.image is not None:
            first_img = next(iter(bag.messages([topics.image], decode_images=False)), None)
            if first_img is not None:
                try:
                    mtf.buf.tolerance_ns = int(cfg.database.pose_tolerance_s * 1e9)
                    mtf.buf.lookup(frames.map, frames.base, first_img[2].t_ns or first_img[1])
                    pose_ok = True
                except TfError as e:
                    res.problems.append(
                        f"build-db poses: {e}; record map→odom (SLAM/AMCL), or use --pose-source TOPIC"
                    )
        moving = track is not None and mount is not None
        res.serves["build-db"] = topics.image is not None and pose_ok
        res.serves["relocalize"] = moving  # --mode global needs only scans, odometry and the mount
        res.serves["detect"] = moving
        if res.serves["relocalize"] and not (topics.image is not None and spin_ok):
            res.info.append(("relocalize", "--mode global only (no images or no spin for --mode vpr)"))
    if map_yaml is not None:
        _check_map_db(res, Path(map_yaml), Path(db_dir) if db_dir is not None else None, cfg)
    elif db_dir is not None:
        res.problems.append("database: --db needs --map to check where its poses lie; add --map MAP")
    return res


def _check_map_db(res: CheckResult, map_yaml: Path, db_dir: Path | None, cfg: Config) -> None:
    from vprtool.io.database import load_database
    from vprtool.io.maps import load_map

    try:
        grid = load_map(map_yaml)
    except MapError as e:
        res.problems.append(f"map: {e}")
        return
    w, h = grid.size_m
    res.info.append(("map", f"{map_yaml} ({w:.1f} x {h:.1f} m, {grid.resolution:g} m/cell)"))
    if db_dir is None:
        return
    try:
        db = load_database(db_dir, mmap=True)
    except DatabaseError as e:
        res.problems.append(f"database: {e}")
        return
    from vprtool.pipeline.reloc_jobs import DB_ON_MAP_M, DB_ON_MAP_SHARE, db_share_on_map

    poses = np.asarray(db.poses, dtype=np.float64)
    free = db_share_on_map(poses, grid) if db.n else 0.0  # an empty database serves nothing
    res.info.append(
        (
            "database",
            f"{db_dir} ({db.n} images, {100 * free:.0f} % within {DB_ON_MAP_M:g} m of free map cells)",
        )
    )
    if free < DB_ON_MAP_SHARE:
        res.problems.append(
            f"database: only {100 * free:.0f} % of the {db.n} poses of {db_dir} lie in the free space of "
            f"{map_yaml} (need {100 * DB_ON_MAP_SHARE:.0f} %): the database was built in another building or "
            "another map frame; rebuild it with build-db from a mapping bag of this map"
        )
        return
    res.info.extend(coverage_rows(spin_coverage(grid, poses, cfg), cfg))


def spin_coverage(grid: OccupancyGrid, db_poses: np.ndarray, cfg: Config) -> Coverage:
    """Where on ``grid`` a spin finds the database views the judge would compare (its own
    ``outcome.view_radius``, ``view_yaw_deg``, ``view_sight`` and ``coverage_min``):
    :func:`vprtool.core.coverage.database_coverage`."""
    o = cfg.outcome
    return database_coverage(
        grid,
        db_poses,
        radius=o.view_radius,
        yaw_tol=math.radians(o.view_yaw_deg),
        sight=o.view_sight,
        need=o.coverage_min,
    )


def coverage_rows(cov: Coverage, cfg: Config) -> list[tuple[str, str]]:
    """``(label, value)`` rows that say where a spin's images can decide between look-alike
    places (``check --map --db``, ``db info --map``)."""
    o = cfg.outcome
    rows = [
        (
            "spin coverage",
            f"{100 * cov.ready:.0f} % of the free space: a spin there finds database views for at least "
            f"{100 * cov.need:.0f} % of its turn (outcome.coverage_min); mean {100 * cov.mean:.0f} % of a turn",
        ),
        ("any view", f"{100 * cov.any_view:.0f} % of the free space has a database image within {o.view_radius:g} m"
         + (" and in sight" if o.view_sight else "")),
    ]  # fmt: skip
    if cov.ready < READY_SHARE:
        rows.append(
            (
                "coverage hint",
                f"on {100 * (1 - cov.ready):.0f} % of the free space a spin finds fewer views: places there "
                "that the scan cannot tell apart end ambiguous; map those rooms again, turning around in "
                "them (vprtool db plot DB --map MAP --coverage shows where)",
            )
        )
    return rows


def database_on_map(db_dir: Path, map_yaml: Path, cfg: Config) -> tuple[OccupancyGrid, np.ndarray, Coverage]:
    """The map, the database's image poses and their :func:`spin_coverage` (``db info --map``,
    ``db plot --coverage``); ConfigError when the database was not built on this map."""
    from vprtool.io.database import load_database
    from vprtool.io.maps import load_map
    from vprtool.pipeline.reloc_jobs import check_db_on_map

    grid = load_map(map_yaml)
    poses = np.asarray(load_database(db_dir, mmap=True).poses, dtype=np.float64)
    check_db_on_map(poses, grid, db_dir, map_yaml)
    return grid, poses, spin_coverage(grid, poses, cfg)
