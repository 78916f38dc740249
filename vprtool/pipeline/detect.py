"""``vprtool detect``: run the tracking particle filter over a bag and report kidnap events.

Thesis section 3.2 (trigger mechanism). The filter starts at the initial pose (given, or
``map → base_link`` from the bag's TF at the first scan), tracks with odometry and scans, and
after every sensor update the chosen detector scores the particle set:

- ``max-weight``: the best particle's per-beam likelihood (geometric mean) normalised between a
  complete miss and a perfect hit (Eq. 3.11 made independent of the particle and beam counts);
- ``scan-fit``: the best particle's convergence score, the mean over beams of
  ``exp(-d²/2σ²)`` (also count-independent; robust to moved furniture and people, see
  :data:`SPECS`);
- ``entropy``: weight entropy over ``log N`` (Eq. 3.9-3.10);
- ``wfast-wslow``: AMCL's ratio of fast and slow averages of the per-beam evidence.

An event needs the score past the threshold for ``min_duration_s`` and ends only when it
recovers past the release level (hysteresis), so one kidnap is one event. Detection is armed
once the score has been on the good side of the release level: a kidnap is the loss of a
localisation the filter had. The filter is not re-initialised after an event (detection only;
``vprtool relocalize`` recovers).

Writes into ``out_dir`` (atomically): ``score.csv`` (header :data:`CSV_HEADER`; ``score`` is
the chosen detector's), ``score.png`` (like thesis Fig. 3.4), ``events.json`` and
``config.yaml``. ``t_s`` is seconds from the bag's first message.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
from numpy.typing import NDArray

from vprtool.config import Config, write_effective_config
from vprtool.core.detectors import (
    SPECS,
    DetectionScore,
    Event,
    TrackTrace,
    events_from_trace,
    max_weight_score,
    score_detection,
    wfast_wslow,
)
from vprtool.core.filter_loop import ScanSample, run_updates
from vprtool.core.types import Progress
from vprtool.errors import ConfigError, RunError
from vprtool.io.bags import open_bag
from vprtool.io.files import atomic_write_text, staged_output
from vprtool.io.maps import load_map
from vprtool.io.mounts import prepare_scan
from vprtool.io.odometry import scans_with_odometry
from vprtool.io.roles import initial_pose_from_tf, open_robot
from vprtool.io.runs import EventsFile, KidnapEvent, write_events
from vprtool.pipeline.filtering import make_filter

__all__ = ["DetectResult", "detect", "score_detection", "track", "TrackTrace"]

CSV_HEADER = (
    "t_s,score,max_weight,entropy,wfast_wslow,scan_fit,thesis_max_weight,ess,particles,x,y,yaw,spread"
)


@dataclass
class DetectResult:
    """What :func:`detect` found and wrote. Times in seconds from the bag's first message."""

    out_dir: Path
    bag: Path
    detector: str
    threshold: float
    release: float
    below: bool
    min_duration_s: float
    events: list[Event]
    trace: TrackTrace
    initial_pose: tuple[float, float, float]
    armed_at_s: float | None
    duration_s: float
    bag_start_ns: int
    score_csv: Path
    plot: Path
    events_json: Path
    evaluation: DetectionScore | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def score(self) -> NDArray[np.float64]:
        return self.trace.series(self.detector)


class TrackInfo(TypedDict):
    """What :func:`track` read besides the trace: the topics, the initial pose (``map``, m/rad)
    and the laser's pose in the base, the bag's start (ns) and length (s), notes, and the
    sensor model's per-beam likelihood bounds."""

    scan_topic: str
    odom_topic: str | None
    initial_pose: tuple[float, float, float]
    laser_pose: tuple[float, ...]
    bag_start_ns: int
    duration_s: float
    notes: list[str]
    p_max: float
    p_min: float


# ============================================================================ tracking


def track(
    bag_path: str | os.PathLike[str],
    map_yaml: str | os.PathLike[str],
    cfg: Config,
    initial_pose: tuple[float, float, float] | None = None,
    progress: Progress | None = None,
    *,
    init_sigma_xy: float | None = None,
    init_sigma_yaw: float | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[TrackTrace, TrackInfo]:
    """Run the tracking filter over a bag; per-update detector inputs and scores.

    Filter settings from ``cfg.filter`` (particles, alphas, sensor model, beams, update
    thresholds, resampling); ``cfg.detect.alpha_fast/alpha_slow`` for w_fast/w_slow.
    ``init_sigma_xy`` (m) / ``init_sigma_yaw`` (rad): spread of the initial particles around
    the initial pose (default ``cfg.detect.init_sigma_xy`` / ``init_sigma_yaw``: the robot is
    localised when tracking starts). Topics come from ``cfg.topics`` (auto-detected when unset).
    Returns the trace and :class:`TrackInfo` (topics, initial pose, laser pose, notes).
    """
    f = cfg.filter
    d = cfg.detect
    sx = init_sigma_xy if init_sigma_xy is not None else d.init_sigma_xy
    sy = init_sigma_yaw if init_sigma_yaw is not None else d.init_sigma_yaw
    rng = rng if rng is not None else np.random.default_rng(cfg.seed)
    grid = load_map(Path(map_yaml))
    notes: list[str] = []
    with open_bag(bag_path) as bag:
        robot = open_robot(bag, cfg, ("scan", "odom"))
        st = str(robot.topics.scan)
        map_frame, base_frame = robot.frames.map, robot.frames.base
        tf = robot.tf.buf
        notes += robot.notes
        t0 = robot.first_scan_ns
        start_ns: int | None = None
        if initial_pose is None:
            pose0, t_init = initial_pose_from_tf(tf, t0, map_frame, base_frame)
            if t_init != t0:
                start_ns = t_init
                notes.append(
                    f"tracking starts at the first {map_frame}→odom stamp, {(t_init - bag.start_ns) * 1e-9:.3f} s"
                )
        else:
            pose0 = (float(initial_pose[0]), float(initial_pose[1]), float(initial_pose[2]))
            if not bool(grid.near_free(np.array([pose0[:2]]), 0.5)[0]):
                raise RunError(
                    f"--initial-pose {pose0[0]:g},{pose0[1]:g},{pose0[2]:g} is not in the map's free space "
                    f"({map_yaml}); give the robot's pose at the first scan in the map frame"
                )
        laser_pose = tuple(float(v) for v in robot.laser_pose)
        pf = make_filter(grid, f, laser_pose)
        sensor = pf.sensor
        pf.init_gaussian([(pose0[0], pose0[1], pose0[2], 1.0)], sx, sy, f.particles, rng)
        t_list: list[float] = []
        mw_ll: list[float] = []
        nb: list[int] = []
        ent: list[float] = []
        lev: list[float] = []
        thesis: list[float] = []
        ess: list[float] = []
        npart: list[int] = []
        poses: list[NDArray[np.float64]] = []
        spread: list[float] = []
        fit: list[float] = []
        counts = {"scans": 0, "skipped": 0}
        total = bag.topics[st].count

        def samples() -> Iterator[ScanSample]:
            angles: NDArray[np.float64] | None = None
            for t, odom, raw in scans_with_odometry(bag, st, robot.odom, cfg.frames.time_source, start_ns):
                scan = prepare_scan(raw, robot.mount)
                counts["scans"] += 1
                if progress is not None and counts["scans"] % 25 == 0:
                    progress("detect", counts["scans"], total)
                if odom is None:
                    counts["skipped"] += 1
                    continue
                if angles is None or angles.size != scan.ranges.size:
                    angles = scan.angles()
                beams = (scan.ranges, angles, scan.range_min, scan.range_max)

                def given(b: tuple[Any, Any, float, float] = beams) -> tuple[Any, Any, float, float]:
                    return b

                yield t, odom, given

        for t, e in run_updates(pf, samples(), rng):
            s = pf.last_stats
            assert s is not None
            t_list.append((t - bag.start_ns) * 1e-9)
            mw_ll.append(s.max_log_likelihood)
            nb.append(s.n_beams)
            ent.append(s.entropy)
            lev.append(s.log_evidence)
            # The thesis' normalised max weight, rescaled from [1/N, 1] to [0, 1].
            thesis.append((s.n_particles * s.max_weight - 1.0) / max(s.n_particles - 1, 1))
            ess.append(s.ess)
            npart.append(s.n_particles)
            poses.append(e.pose)
            spread.append(e.spread)
            fit.append(s.score)
        n_scans, skipped = counts["scans"], counts["skipped"]
        if progress is not None:
            progress("detect", n_scans, total)
        info: TrackInfo = {
            "scan_topic": st,
            "odom_topic": robot.topics.odom,
            "initial_pose": pose0,
            "laser_pose": laser_pose,
            "bag_start_ns": bag.start_ns,
            "duration_s": bag.duration_s,
            "notes": notes,
            "p_max": sensor.p_max,
            "p_min": sensor.p_min,
        }
    nb_a = np.asarray(nb, dtype=np.float64)
    trace = TrackTrace(
        t_s=np.asarray(t_list, dtype=np.float64),
        max_weight=max_weight_score(np.asarray(mw_ll), nb_a, sensor.p_max, sensor.p_min),
        entropy=np.asarray(ent, dtype=np.float64),
        wfast_wslow=wfast_wslow(np.asarray(lev), nb_a, d.alpha_fast, d.alpha_slow),
        thesis_max_weight=np.asarray(thesis, dtype=np.float64),
        ess=np.asarray(ess, dtype=np.float64),
        particles=np.asarray(npart, dtype=np.int64),
        pose=np.asarray(poses, dtype=np.float64).reshape(-1, 3),
        spread=np.asarray(spread, dtype=np.float64),
        fit=np.asarray(fit, dtype=np.float64),
        log_evidence=np.asarray(lev, dtype=np.float64),
        n_beams=np.asarray(nb, dtype=np.int64),
        scans=n_scans,
        skipped_scans=skipped,
    )
    if skipped:
        notes.append(
            f"{skipped} scans had no odometry within {robot.odom.tolerance_ns * 1e-9:g} s and were skipped"
        )
    return trace, info


# ============================================================================ output


def _csv(trace: TrackTrace, score: NDArray[np.float64]) -> str:
    lines = [CSV_HEADER]
    for i in range(trace.t_s.size):
        x, y, yaw = trace.pose[i]
        lines.append(
            f"{trace.t_s[i]:.6f},{score[i]:.6f},{trace.max_weight[i]:.6f},{trace.entropy[i]:.6f},"
            f"{trace.wfast_wslow[i]:.6f},{trace.fit[i]:.6f},{trace.thesis_max_weight[i]:.6g},{trace.ess[i]:.3f},"
            f"{int(trace.particles[i])},{x:.4f},{y:.4f},{yaw:.5f},{trace.spread[i]:.4f}"
        )
    return "\n".join(lines) + "\n"


def detect(
    bag: str | os.PathLike[str],
    map_yaml: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    cfg: Config,
    initial_pose: tuple[float, float, float] | None = None,
    progress: Progress | None = None,
    *,
    true_kidnap_times_s: Sequence[float] | None = None,
    tolerance_s: float = 2.0,
    overwrite: bool = False,
) -> DetectResult:
    """Track a bag on ``map_yaml`` and report kidnap events of ``cfg.detect.detector``.

    ``initial_pose``: (x, y, yaw) in ``map`` at the first scan; None: from the bag's TF.
    ``cfg.detect``: ``detector``, ``threshold`` (None = the detector's default; the release
    level keeps the default hysteresis gap), ``min_duration_s``. ``true_kidnap_times_s``
    (seconds from the bag's first message): when given, events.json also holds
    :func:`score_detection`. ``out_dir`` must not exist (or be empty) unless ``overwrite``.
    """
    d = cfg.detect
    if d.detector not in SPECS:
        raise ConfigError(f"unknown detector '{d.detector}': use one of {', '.join(SPECS)}")
    if d.min_duration_s < 0:
        raise ConfigError(f"detect.min_duration_s must be >= 0, got {d.min_duration_s}")
    out = Path(out_dir)
    with staged_output(out, overwrite, "kidnap detection", inputs=[Path(bag), Path(map_yaml)]) as tmp:
        trace, info = track(bag, map_yaml, cfg, initial_pose, progress)
        if trace.t_s.size == 0:
            raise RunError(
                f"the filter never updated on {bag}: the robot did not move more than "
                f"{cfg.filter.update_min_d} m / {cfg.filter.update_min_a} rad, or no scan had odometry"
            )
        events, thr, rel, below, armed = events_from_trace(
            trace, d.detector, d.threshold, None, d.min_duration_s
        )
        notes = list(info["notes"])
        if armed is None:
            notes.append(
                "the filter was never localised (score never reached the release level): no detection"
            )
        duration = float(info["duration_s"])
        evaluation = None
        if true_kidnap_times_s is not None:
            evaluation = score_detection(events, true_kidnap_times_s, duration, tolerance_s)
        score = trace.series(d.detector)
        atomic_write_text(tmp / "score.csv", _csv(trace, score))
        title = f"{Path(bag).name}: {d.detector} ({len(events)} event{'s' if len(events) != 1 else ''})"
        from vprtool.io.files import atomic_write_bytes
        from vprtool.report.plots import plot_score

        atomic_write_bytes(
            tmp / "score.png", plot_score(trace, d.detector, thr, events, title, true_kidnap_times_s)
        )
        p0 = info["initial_pose"]
        write_events(
            tmp / "events.json",
            EventsFile(
                events=[KidnapEvent(e.t_detect, e.peak, e.t_start, e.t_end) for e in events],
                bag=str(Path(bag)),
                map=str(Path(map_yaml)),
                detector=d.detector,
                threshold=thr,
                release=rel,
                fires="below" if below else "above",
                min_duration_s=d.min_duration_s,
                armed_at_s=armed,
                bag_start_ns=int(info["bag_start_ns"]),
                duration_s=duration,
                initial_pose=(float(p0[0]), float(p0[1]), float(p0[2])),
                updates=int(trace.t_s.size),
                scans=trace.scans,
                evaluation=evaluation,
                notes=notes,
            ),
        )
        write_effective_config(cfg, tmp)
    final = out.resolve()
    return DetectResult(
        out_dir=final,
        bag=Path(bag),
        detector=d.detector,
        threshold=thr,
        release=rel,
        below=below,
        min_duration_s=d.min_duration_s,
        events=events,
        trace=trace,
        initial_pose=info["initial_pose"],
        armed_at_s=armed,
        duration_s=duration,
        bag_start_ns=int(info["bag_start_ns"]),
        score_csv=final / "score.csv",
        plot=final / "score.png",
        events_json=final / "events.json",
        evaluation=evaluation,
        notes=notes,
    )
