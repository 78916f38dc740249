"""The files that cross stage boundaries: one typed record, one writer and one reader each.

- ``RUN_DIR/<name>/result.json`` of ``vprtool relocalize``: :class:`RunResult`,
  :func:`write_result` / :func:`read_result`; a whole run folder: :func:`read_run`,
  :func:`find_runs`.
- ``RUN_DIR/<name>/trace.csv`` (``t_s,x,y,yaw,score,spread,particles``): :class:`Trace`,
  :func:`write_trace` / :func:`read_trace`.
- ``events.json`` of ``vprtool detect``: :class:`EventsFile`, :func:`write_events` /
  :func:`read_events`.
- the simulator's ``manifest.json``: :class:`Manifest`, :func:`write_manifest` /
  :func:`read_manifest`; what ``evaluate --gt`` points at: :func:`resolve_gt`.
- the Vicon→map calibration YAML: :class:`Calibration`, :func:`write_calibration` /
  :func:`read_calibration`.

Poses are ``(x, y, yaw)`` in ``map`` (metres, radians); ``t_s`` is seconds from the bag's
first message; ``*_ns`` are absolute nanoseconds. Readers accept what older versions wrote
(missing optional keys) and raise one-line errors saying what is wrong and how to fix it;
writers are atomic. Keys a reader does not know are kept in ``extra`` and written back.
"""

from vprtool.io.runs.calibration import (
    IDENTITY,
    Calibration,
    calibrate_from_run,
    calibration_yaml,
    estimate_calibration,
    read_bag_tf,
    read_calibration,
    write_calibration,
)
from vprtool.io.runs.events import EventsFile, KidnapEvent, read_events, write_events
from vprtool.io.runs.gtsource import GT_SUFFIXES, GtEntry, GtSource, read_gt, resolve_gt, run_labels
from vprtool.io.runs.manifest import (
    MANIFEST_FILE,
    Manifest,
    ManifestRun,
    ManifestTrial,
    manifest_to_json,
    read_manifest,
    write_manifest,
)
from vprtool.io.runs.result import (
    MODE_ORDER,
    RESULT_FILE,
    STATUSES,
    TRACE_COLUMNS,
    TRACE_FILE,
    Candidate,
    RunFolder,
    RunResult,
    Spin,
    TimedPose,
    Trace,
    find_runs,
    first_bag_start_ns,
    mode_rank,
    parse_result,
    read_result,
    read_run,
    read_trace,
    result_to_json,
    run_bag_start_ns,
    trace_csv,
    write_result,
    write_trace,
)

__all__ = [
    "IDENTITY", "Calibration", "calibrate_from_run", "calibration_yaml", "estimate_calibration", "read_bag_tf", "read_calibration", "write_calibration",
    "EventsFile", "KidnapEvent", "read_events", "write_events",
    "GT_SUFFIXES", "GtEntry", "GtSource", "read_gt", "resolve_gt", "run_labels",
    "MANIFEST_FILE", "Manifest", "ManifestRun", "ManifestTrial", "manifest_to_json", "read_manifest",
    "write_manifest",
    "MODE_ORDER", "RESULT_FILE", "STATUSES", "TRACE_COLUMNS", "TRACE_FILE", "Candidate", "RunFolder",
    "RunResult", "Spin", "TimedPose", "Trace", "find_runs", "first_bag_start_ns", "mode_rank",
    "parse_result", "read_result", "read_run", "read_trace", "result_to_json", "run_bag_start_ns", "trace_csv", "write_result",
    "write_trace",
]  # fmt: skip
