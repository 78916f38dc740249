"""What ``vprtool relocalize`` works on: the bag jobs (bags as given, or a simulator
manifest's trials), each bag's query window (``--start/--end`` or its first in-place spin),
and the check that the image database belongs to the map.

Times: ``*_ns`` are bag time in nanoseconds; ``*_s`` seconds from the bag's first message.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vprtool.config import QueryConfig
from vprtool.core.grid import OccupancyGrid
from vprtool.core.spin import find_spins
from vprtool.errors import ConfigError, RunError
from vprtool.io.odometry import OdomTrack
from vprtool.io.runs import Spin, read_events, read_manifest

__all__ = [
    "DB_ON_MAP_M", "DB_ON_MAP_SHARE", "BagJob", "check_db_on_map", "db_share_on_map", "event_start_s",
    "expand_jobs", "query_window",
]  # fmt: skip


@dataclass
class BagJob:
    """One bag to relocalize and the name its results go under."""

    name: str
    bag: Path


def expand_jobs(inputs: list[Path]) -> list[BagJob]:
    """Bags as given, or the trials of a simulator manifest.json (named by trial)."""
    jobs: list[BagJob] = []
    for p in inputs:
        p = Path(p)
        if p.suffix == ".json" and p.is_file():
            m = read_manifest(p, require=("bag",))
            jobs += [BagJob(t.name, m.resolve(str(t.bag)).resolve()) for t in m.trials]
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


def query_window(
    odom: OdomTrack, bag_start: int, q: QueryConfig, mode: str, bag_path: Path
) -> tuple[int, int, Spin | None]:
    """The query window (ns) and the spin in it: ``--start/--end`` when both are given, else
    the first in-place spin (after ``--start`` when given)."""
    win_start = bag_start + int(q.start_s * 1e9) if q.start_s is not None else None
    win_end = bag_start + int(q.end_s * 1e9) if q.end_s is not None else None
    from vprtool.pipeline.scanmode import past_end

    past_end(win_start, q.start_s, int(odom.t_ns[-1]), bag_start, bag_path)
    spin_info: Spin | None = None
    if win_start is None or win_end is None:
        p = odom.poses
        spins = find_spins(odom.t_ns, p[:, 0], p[:, 1], p[:, 2], q.spin_min_rate, q.spin_max_speed)
        if win_start is not None:
            spins = [s for s in spins if s.end_ns >= win_start]
        if spins:
            s0 = spins[0]
            # a given start (e.g. a detected kidnap) is only a lower bound: the query
            # images are those of the spin that follows it
            win_start = s0.start_ns if win_start is None else max(win_start, s0.start_ns)
            if win_end is None:
                win_end = s0.turn_ns if s0.turn_ns is not None else s0.end_ns
            spin_info = Spin(
                (s0.start_ns - bag_start) * 1e-9, (s0.end_ns - bag_start) * 1e-9, s0.total_rotation
            )
        elif mode == "vpr":
            raise RunError(
                f"{bag_path}: found no in-place spin in the odometry; give the query window with --start/--end (s)"
            )
        else:
            win_start = win_start if win_start is not None else int(odom.t_ns[0])
            win_end = win_end if win_end is not None else win_start
    if win_end < win_start:
        raise ConfigError(f"--end ({q.end_s}) is before --start ({q.start_s})")
    return win_start, win_end, spin_info


#: A database belongs to a map when this share of its image poses lies within ``DB_ON_MAP_M``
#: of the map's free cells (a SLAM map leaves some poses on unknown or inflated cells near
#: walls; a database of another building, or in another map frame, has almost none there).
DB_ON_MAP_SHARE = 0.8
DB_ON_MAP_M = 0.5


def db_share_on_map(db_poses: np.ndarray, grid: OccupancyGrid) -> float:
    """Share of the database's image poses within ``DB_ON_MAP_M`` of the map's free cells (1.0
    for an empty database): the one test ``relocalize`` and ``check`` both apply."""
    if db_poses.shape[0] == 0:
        return 1.0
    return float(np.mean(grid.near_free(db_poses[:, :2], DB_ON_MAP_M)))


def check_db_on_map(db_poses: np.ndarray, grid: OccupancyGrid, db_dir: Path, map_yaml: Path) -> None:
    """A database whose images were taken outside the map's free space was built in another
    building (or the map is another one): refuse it rather than relocalize on it."""
    inside = db_share_on_map(db_poses, grid)
    if inside < DB_ON_MAP_SHARE:
        raise ConfigError(
            f"database {db_dir} does not belong to map {map_yaml}: only {100 * inside:.0f} % of its "
            "image poses lie in the map's free space; build the database from a mapping bag of this "
            "building (vprtool check BAG --map MAP --db DB shows the mismatch)"
        )


def event_start_s(events_json: Path, index: int = 0) -> float:
    """Bag time (s from the first message) of a kidnap detected by ``vprtool detect``: the
    thesis chain detect → spin → VPR → filter. ``index`` picks the event."""
    return read_events(Path(events_json)).start_s(index)
