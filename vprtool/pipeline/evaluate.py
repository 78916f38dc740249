"""``vprtool evaluate``: score relocalization runs against motion-capture ground truth.

Inputs
------
- ``run_dirs``: folders holding one sub-folder per run (``<name>/result.json`` and
  ``<name>/trace.csv``, as written by ``vprtool relocalize``), or run folders themselves.
  The mode (``vpr`` / ``global``) comes from each ``result.json``; runs are grouped by mode,
  so the same trial names may appear in several RUN_DIRs (one per mode).
- ``gt``: one ground-truth file (used for every run), a folder of them (paired by file stem
  = run name), or a simulator ``manifest.json`` (``trials[].gt`` paired by trial name;
  ``trials[].env`` gives static/dynamic; ``mapping`` is the calibration run). A folder that
  holds a ``manifest.json`` is read as that manifest.

Frames and time
---------------
Ground truth lives in the motion-capture world frame ("vicon"); estimates in ``map``. The
transform between them is ``T = (x, y, yaw)``, **the pose of the Vicon world frame in the map
frame** (metres, radians): ``p_map = R(yaw) p_vicon + (x, y)`` and ``yaw_map = yaw_vicon + yaw``.
It is read from a calibration YAML (see :func:`read_calibration`), or estimated in closed
form (2-D Kabsch) from a calibration run whose bag has TF ``map → base_link`` and whose ground
truth covers it (``calibrate_bag`` + ``calibrate_gt``, or the manifest's ``mapping``), or —
with neither — taken as identity (ground truth already in ``map``; said in the report).

A result's times ``t_s`` are seconds from its bag's first message; ``bag_start_ns`` in
``result.json`` (or, failing that, the bag itself) turns them into absolute nanoseconds, the
clock of the ground truth. Ground truth is interpolated at each reference time (initial
pose, final pose, every trace row) and never extrapolated beyond ``cfg.gt_tolerance_s``.

Outputs (all in ``out_dir``; computed fully before anything is written, then written with
atomic renames — see :func:`_commit`)
--------------------------------------------------------------------------------------------
``table51.md/.csv`` (Table 5.1 of the primary mode: ``vpr`` if present),
``table51_<mode>.md/.csv`` for the other modes, ``comparison.md/.csv/.png`` (two or more
modes), ``error_<position>.png`` (distance error over time per kidnap position, static and
dynamic side by side), ``runs.csv``, ``results.json`` (everything, full precision),
``calibration.yaml`` (the transform used), ``config.yaml`` and ``report.md``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from vprtool.config import Config, EvalConfig, config_to_yaml
from vprtool.core.calibration import Se2Fit, apply_se2, fit_se2_poses
from vprtool.core.metrics import (
    ENVS,
    GroupedTable,
    RunMetrics,
    comparison_table,
    mode_label,
    pose_errors,
    run_metrics,
    summarize,
    table51,
)
from vprtool.core.trajectory import Trajectory, TrajectoryRangeError
from vprtool.errors import BagError, GroundTruthError, RunError, TfError
from vprtool.io.files import atomic_write_json, atomic_write_text

Progress = Callable[[str, int, "int | None"], None]

TRACE_COLUMNS = ("t_s", "x", "y", "yaw", "score", "spread", "particles")
GT_SUFFIXES = (".csv", ".txt", ".tum")
CALIB_SAMPLES = 200
MODE_ORDER = ("vpr", "global")
# A calibration worse than this (RMS, metres) is flagged in the report: every error in the
# table carries it.
CALIB_WARN_RMS_M = 0.10


# =========================================================================== data


@dataclass
class Trace:
    """A run's ``trace.csv``: times (s from bag start) and filter estimates (``map``)."""

    t_s: NDArray[np.float64]
    poses: NDArray[np.float64]


@dataclass
class RunRecord:
    """One relocalization run as read from its folder."""

    name: str
    mode: str
    folder: Path
    result: dict[str, Any]
    bag_start_ns: int | None
    initial: dict[str, float] | None
    final: dict[str, float] | None
    converged: bool
    time_to_converge_s: float | None
    trace: Trace | None


@dataclass
class GtEntry:
    """Ground truth for one run name (``env``/``position`` from the manifest when known)."""

    name: str
    path: Path
    env: str | None = None
    position: str | None = None
    bag: Path | None = None


@dataclass
class GtSource:
    """Resolved ``--gt``: kind ``file`` | ``folder`` | ``manifest``."""

    kind: str
    path: Path
    entries: dict[str, GtEntry]
    single: Path | None = None
    mapping_bag: Path | None = None
    mapping_gt: Path | None = None


@dataclass
class CalibrationInfo:
    """The Vicon→map transform used: ``pose`` = pose of the Vicon frame in ``map`` (m, rad).

    ``source``: ``file`` (a YAML), ``estimated`` (from a calibration run) or ``identity``.
    Residuals (metres / degrees) and ``n`` pose pairs only for ``estimated``.
    """

    pose: tuple[float, float, float]
    source: str
    path: str | None = None
    bag: str | None = None
    gt: str | None = None
    n: int | None = None
    rms_m: float | None = None
    max_m: float | None = None
    yaw_rms_deg: float | None = None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["pose"] = {"x": self.pose[0], "y": self.pose[1], "yaw": self.pose[2]}
        return d


@dataclass
class RunEvaluation:
    """A run's metrics plus what they were computed from (times in absolute ns, ``map``)."""

    metrics: RunMetrics
    folder: Path
    gt_path: Path
    initial_t_ns: int | None
    final_t_ns: int | None
    initial_gt: NDArray[np.float64] | None
    final_gt: NDArray[np.float64] | None
    trace_t_s: NDArray[np.float64] | None = None
    trace_error_m: NDArray[np.float64] | None = None
    trace_yaw_error_deg: NDArray[np.float64] | None = None
    converge_t_s: float | None = None
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = dataclasses.asdict(self.metrics)
        d["reason"] = self.reason
        d["run_dir"] = str(self.folder)
        d["gt"] = str(self.gt_path)
        d["initial_t_ns"] = self.initial_t_ns
        d["final_t_ns"] = self.final_t_ns
        d["initial_gt_pose"] = _pose_dict(self.initial_gt)
        d["final_gt_pose"] = _pose_dict(self.final_gt)
        if self.trace_error_m is not None and self.trace_error_m.size:
            st = summarize(list(self.trace_error_m))
            d["trace"] = {
                "rows": int(self.trace_error_m.size),
                "error_first_m": float(self.trace_error_m[0]),
                "error_last_m": float(self.trace_error_m[-1]),
                "error_min_m": st.min,
                "error_mean_m": st.mean,
            }
        else:
            d["trace"] = None
        return d


@dataclass
class EvalResult:
    """What :func:`evaluate` computed and wrote.

    ``tables``: Table 5.1 per mode; ``primary_mode``: the mode of ``table51.md`` (``vpr`` when
    present); ``comparison``: the Fig. 5.13 table (None with a single mode); ``missing``:
    ``(what, mode, name)`` for each result without ground truth (``what`` = "ground truth")
    and each ground truth without a result in a mode (``what`` = "result"); ``files``: output
    name → path.
    """

    out_dir: Path
    runs: list[RunEvaluation]
    tables: dict[str, GroupedTable]
    primary_mode: str
    comparison: GroupedTable | None
    calibration: CalibrationInfo
    missing: list[tuple[str, str, str]]
    files: dict[str, Path] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def table51(self) -> GroupedTable:
        return self.tables[self.primary_mode]

    @property
    def metrics(self) -> list[RunMetrics]:
        return [r.metrics for r in self.runs]

    def renderables(self) -> list[Any]:
        """rich renderables for the terminal: Table 5.1 per mode, the comparison, unpaired."""
        from vprtool.report.tables import pairing_rich, table_rich

        out: list[Any] = [table_rich(self.tables[m]) for m in self.tables]
        if self.comparison is not None:
            out.append(table_rich(self.comparison))
        if self.missing:
            out.append(pairing_rich(self.missing))
        return out


def _pose_dict(p: NDArray[np.float64] | None) -> dict[str, float] | None:
    if p is None:
        return None
    return {"x": float(p[0]), "y": float(p[1]), "yaw": float(p[2])}


# =========================================================================== reading runs


def _num(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RunError(f"{where} must be a number, got {v!r}; re-run vprtool relocalize")
    return float(v)


def _pose_field(res: dict[str, Any], key: str, path: Path, need_yaw: bool = False) -> dict[str, float] | None:
    v = res.get(key)
    if v is None:
        return None
    if not isinstance(v, dict):
        raise RunError(f"{path}: '{key}' must be an object {{x, y, yaw, t_s}} or null, got {v!r}")
    for k in ("x", "y", "t_s"):
        if k not in v:
            raise RunError(f"{path}: '{key}' lacks '{k}'; re-run vprtool relocalize")
    yaw = v.get("yaw")
    return {
        "x": _num(v["x"], f"{path}: {key}.x"),
        "y": _num(v["y"], f"{path}: {key}.y"),
        # A null yaw means the heading was not estimated: no yaw error for it.
        "yaw": math.nan if yaw is None else _num(yaw, f"{path}: {key}.yaw"),
        "t_s": _num(v["t_s"], f"{path}: {key}.t_s"),
    }


def read_trace(path: Path) -> Trace:
    """Read ``trace.csv`` (header ``t_s,x,y,yaw,score,spread,particles``; ``t_s``, ``x``,
    ``y`` required). Raises RunError on missing columns, non-numeric cells or decreasing time."""
    try:
        text = path.read_text()
    except OSError as e:
        raise RunError(f"cannot read {path}: {e.strerror}") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise RunError(f"{path} is empty; expected a header {','.join(TRACE_COLUMNS)}")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in ("t_s", "x", "y") if c not in header]
    if missing:
        raise RunError(
            f"{path}: missing column(s) {', '.join(missing)} (header is {','.join(header)}); "
            f"expected {','.join(TRACE_COLUMNS)}"
        )
    idx = [header.index(c) for c in ("t_s", "x", "y")]
    iyaw = header.index("yaw") if "yaw" in header else None
    data: list[list[float]] = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise RunError(f"{path} line {lineno}: {len(row)} cells for {len(header)} columns")
        vals = []
        for i in idx + ([iyaw] if iyaw is not None else []):
            try:
                vals.append(float(row[i]))
            except ValueError:
                raise RunError(
                    f"{path} line {lineno}: column '{header[i]}' is not a number ({row[i]!r})"
                ) from None
        if iyaw is None:
            vals.append(math.nan)
        data.append(vals)
    arr = np.asarray(data, dtype=np.float64).reshape(-1, 4)
    if arr.shape[0] > 1:
        bad = np.nonzero(np.diff(arr[:, 0]) < 0)[0]
        if bad.size:
            i = int(bad[0])
            raise RunError(
                f"{path}: time decreases at data row {i + 2} "
                f"({arr[i, 0]:.3f} s then {arr[i + 1, 0]:.3f} s); rows must be in time order"
            )
    if not np.isfinite(arr[:, :3]).all():
        raise RunError(f"{path}: t_s, x and y must be finite numbers")
    return Trace(t_s=arr[:, 0].copy(), poses=arr[:, 1:4].copy())


def read_run(folder: Path) -> RunRecord:
    """Read one run folder (``result.json`` and, if present, ``trace.csv``)."""
    path = folder / "result.json"
    try:
        res = json.loads(path.read_text())
    except OSError as e:
        raise RunError(f"cannot read {path}: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise RunError(
            f"{path} is not valid JSON ({e.msg} at line {e.lineno}); re-run vprtool relocalize"
        ) from None
    if not isinstance(res, dict):
        raise RunError(f"{path} must hold a JSON object")
    name = str(res.get("name") or folder.name)
    mode = res.get("mode")
    if not isinstance(mode, str) or not mode:
        raise RunError(f'{path}: \'mode\' missing (expected "vpr" or "global"); re-run vprtool relocalize')
    converged = res.get("converged", False)
    if not isinstance(converged, bool):
        raise RunError(f"{path}: 'converged' must be true or false, got {converged!r}")
    ttc = res.get("time_to_converge_s")
    ttc_f = None if ttc is None else _num(ttc, f"{path}: time_to_converge_s")
    bsn = res.get("bag_start_ns")
    if bsn is not None and (isinstance(bsn, bool) or not isinstance(bsn, int)):
        raise RunError(f"{path}: 'bag_start_ns' must be an integer (ns), got {bsn!r}")
    tpath = folder / "trace.csv"
    return RunRecord(
        name=name,
        mode=mode,
        folder=folder,
        result=res,
        bag_start_ns=bsn,
        initial=_pose_field(res, "initial_pose", path),
        final=_pose_field(res, "final_pose", path),
        converged=converged,
        time_to_converge_s=ttc_f,
        trace=read_trace(tpath) if tpath.exists() else None,
    )


def find_runs(run_dirs: Sequence[Path]) -> list[RunRecord]:
    """All runs under the given RUN_DIRs (each a run folder or a folder of run folders),
    ordered by mode (vpr, global, others) then name. RunError for a RUN_DIR without results
    or a run name appearing twice in one mode."""
    if not run_dirs:
        raise RunError("no RUN_DIR given; pass the --out folder of vprtool relocalize")
    runs: list[RunRecord] = []
    for d in run_dirs:
        d = Path(d)
        if not d.exists():
            raise RunError(f"RUN_DIR {d} does not exist")
        if (d / "result.json").is_file():
            folders = [d]
        elif d.is_dir():
            # Hidden folders are half-written outputs (atomic writers' temporaries).
            folders = sorted(p.parent for p in d.glob("*/result.json") if not p.parent.name.startswith("."))
        else:
            folders = []
        if not folders:
            raise RunError(
                f"no results in {d}: expected {d}/<name>/result.json or {d}/result.json; "
                "run vprtool relocalize --out DIR first and pass that DIR"
            )
        runs += [read_run(f) for f in folders]
    seen: dict[tuple[str, str], Path] = {}
    for r in runs:
        key = (r.mode, r.name)
        if key in seen:
            raise RunError(
                f"run '{r.name}' (mode {r.mode}) appears twice: {seen[key]} and {r.folder}; "
                "pass each run once"
            )
        seen[key] = r.folder
    return sorted(runs, key=lambda r: (_mode_rank(r.mode), r.mode, r.name))


def _mode_rank(mode: str) -> int:
    return MODE_ORDER.index(mode) if mode in MODE_ORDER else len(MODE_ORDER)


# =========================================================================== ground truth


def _manifest_path(gt: Path) -> Path | None:
    if gt.is_dir() and (gt / "manifest.json").is_file():
        return gt / "manifest.json"
    if gt.is_file() and gt.suffix.lower() == ".json":
        return gt
    return None


def _read_manifest(path: Path) -> GtSource:
    try:
        man = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise GroundTruthError(f"cannot read manifest {path}: {e}") from None
    if not isinstance(man, dict) or not isinstance(man.get("trials"), list):
        raise GroundTruthError(f"{path} is not a simulator manifest (no 'trials' list)")
    base = path.parent
    entries: dict[str, GtEntry] = {}
    for i, t in enumerate(man["trials"]):
        if not isinstance(t, dict) or "name" not in t or "gt" not in t:
            raise GroundTruthError(f"{path}: trials[{i}] needs 'name' and 'gt'")
        name = str(t["name"])
        env = t.get("env")
        pos = t.get("position")
        entries[name] = GtEntry(
            name=name,
            path=base / str(t["gt"]),
            env=str(env) if env is not None else None,
            position=str(pos) if pos is not None else None,
            bag=base / str(t["bag"]) if t.get("bag") else None,
        )
    src = GtSource(kind="manifest", path=path, entries=entries)
    mapping = man.get("mapping")
    if isinstance(mapping, dict) and mapping.get("bag") and mapping.get("gt"):
        src.mapping_bag = base / str(mapping["bag"])
        src.mapping_gt = base / str(mapping["gt"])
    return src


def resolve_gt(gt: Path) -> GtSource:
    """Classify ``--gt``: a manifest (file, or folder holding ``manifest.json``), a folder of
    ground-truth files (``.csv``/``.txt``/``.tum``, paired by stem), or one file."""
    gt = Path(gt)
    if not gt.exists():
        raise GroundTruthError(f"ground truth {gt} does not exist")
    man = _manifest_path(gt)
    if man is not None:
        return _read_manifest(man)
    if gt.is_dir():
        entries: dict[str, GtEntry] = {}
        for p in sorted(gt.iterdir()):
            if not p.is_file() or p.name.startswith(".") or p.suffix.lower() not in GT_SUFFIXES:
                continue
            if p.stem in entries:
                raise GroundTruthError(
                    f"two ground-truth files for run '{p.stem}' in {gt}: {entries[p.stem].path.name} and "
                    f"{p.name}; keep one"
                )
            entries[p.stem] = GtEntry(name=p.stem, path=p)
        if not entries:
            raise GroundTruthError(
                f"no ground-truth files ({', '.join(GT_SUFFIXES)}) in {gt}; name them <run name>.csv"
            )
        return GtSource(kind="folder", path=gt, entries=entries)
    return GtSource(kind="file", path=gt, entries={}, single=gt)


def _read_traj(path: Path, rotation: str, gt_start_ns: int | None) -> Trajectory:
    from vprtool.io.groundtruth import read_trajectory

    if not path.is_file():
        raise GroundTruthError(f"ground-truth file {path} does not exist")
    traj = read_trajectory(path, fmt="auto", rotation=rotation, gt_start_ns=gt_start_ns)
    if len(traj) == 0:
        raise GroundTruthError(f"ground truth {path} holds no poses")
    return traj


# =========================================================================== calibration


def read_calibration(path: Path) -> CalibrationInfo:
    """Read a calibration YAML (or JSON): the pose of the Vicon world frame in ``map``.

    Accepted forms (``yaw`` in radians, or ``yaw_deg`` in degrees; x, y in metres)::

        x: 1.20
        y: -0.40
        yaw: 0.30

    or the same keys nested under ``vicon_to_map:`` (as ``calibration.yaml`` written by
    this command, so an estimated calibration can be reused).
    """
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as e:
        raise GroundTruthError(f"cannot read calibration {path}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise GroundTruthError(f"calibration {path} is not valid YAML: {str(e).splitlines()[0]}") from None
    if isinstance(data, dict) and isinstance(data.get("vicon_to_map"), dict):
        data = data["vicon_to_map"]
    if not isinstance(data, dict):
        raise GroundTruthError(
            f"calibration {path} must be a mapping with x, y, yaw (or vicon_to_map: {{x, y, yaw}})"
        )
    try:
        x = float(data["x"])
        y = float(data["y"])
        if "yaw" in data:
            yaw = float(data["yaw"])
        elif "yaw_deg" in data:
            yaw = math.radians(float(data["yaw_deg"]))
        else:
            raise KeyError("yaw")
    except KeyError as e:
        raise GroundTruthError(
            f"calibration {path} lacks '{e.args[0]}': give x, y (m) and yaw (rad) or yaw_deg (deg), "
            "the pose of the Vicon frame in the map"
        ) from None
    except (TypeError, ValueError):
        raise GroundTruthError(f"calibration {path}: x, y and yaw must be numbers") from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise GroundTruthError(f"calibration {path}: x, y and yaw must be finite")
    return CalibrationInfo(pose=(x, y, yaw), source="file", path=str(path))


def calibration_yaml(cal: CalibrationInfo) -> str:
    """YAML text of a calibration (readable back by :func:`read_calibration`)."""
    lines = [
        "# Pose of the Vicon (motion-capture) world frame in the map frame:",
        "#   p_map = R(yaw) * p_vicon + (x, y);  yaw_map = yaw_vicon + yaw",
        f"# source: {cal.source}" + (f" ({cal.path or cal.bag})" if (cal.path or cal.bag) else ""),
    ]
    if cal.rms_m is not None:
        lines.append(f"# residual: rms {cal.rms_m:.4f} m, max {cal.max_m:.4f} m over {cal.n} pose pairs")
    body = {"vicon_to_map": {"x": cal.pose[0], "y": cal.pose[1], "yaw": cal.pose[2]}}
    return "\n".join(lines) + "\n" + yaml.safe_dump(body, sort_keys=False)


def calibrate_from_run(
    bag: Path,
    gt: Trajectory,
    n_samples: int = CALIB_SAMPLES,
    map_frame: str = "map",
    base_frame: str = "base_link",
) -> Se2Fit:
    """Estimate the Vicon→map transform from a calibration run: ``n_samples`` times evenly
    over the overlap of the bag and the ground truth, TF ``map_frame → base_frame`` from the
    bag at each, ground truth interpolated there; closed-form SE(2) fit (positions).

    Times where TF cannot be looked up are skipped. Raises GroundTruthError for no overlap or
    fewer than 3 usable pose pairs.
    """
    from vprtool.io.bags import open_bag

    try:
        with open_bag(bag) as reader:
            tf = reader.read_tf()
            b0, b1 = reader.start_ns, reader.end_ns
    except BagError as e:
        raise GroundTruthError(f"calibration bag: {e}") from None
    lo, hi = max(b0, gt.start_ns), min(b1, gt.end_ns)
    if hi <= lo:
        raise GroundTruthError(
            f"calibration ground truth [{gt.start_ns * 1e-9:.3f}, {gt.end_ns * 1e-9:.3f}] s does not overlap "
            f"the calibration bag {bag} [{b0 * 1e-9:.3f}, {b1 * 1e-9:.3f}] s; check the pairing or --gt-start"
        )
    ts = np.unique(np.linspace(lo, hi, n_samples).round().astype(np.int64))
    map_poses: list[NDArray[np.float64]] = []
    keep: list[int] = []
    for t in ts:
        try:
            map_poses.append(tf.lookup(map_frame, base_frame, int(t)))
        except TfError:
            continue
        keep.append(int(t))
    if len(keep) < 3:
        raise GroundTruthError(
            f"calibration needs at least 3 usable poses, got {len(keep)}: the calibration bag {bag} has "
            f"too few TF {map_frame}→{base_frame} lookups inside the ground truth's time span; "
            "use a run with a localized robot (TF map→odom→base_link) that overlaps the ground truth"
        )
    vicon = gt.interpolate(np.asarray(keep, dtype=np.int64))
    return fit_se2_poses(vicon, np.asarray(map_poses))


def _resolve_calibration(
    calibration: Path | None,
    calibrate_gt: Path | None,
    calibrate_bag: Path | None,
    src: GtSource,
    rotation: str,
) -> CalibrationInfo:
    if calibration is not None:
        if calibrate_gt is not None or calibrate_bag is not None:
            raise GroundTruthError("give either a calibration file or a calibration run (gt + bag), not both")
        return read_calibration(calibration)
    if (calibrate_gt is None) != (calibrate_bag is None):
        raise GroundTruthError(
            "a calibration run needs both its ground truth (--calibrate) and its bag (--calibrate-bag)"
        )
    bag, gtp = calibrate_bag, calibrate_gt
    if bag is None and src.mapping_bag is not None:
        bag, gtp = src.mapping_bag, src.mapping_gt
    if bag is None or gtp is None:
        return CalibrationInfo(pose=(0.0, 0.0, 0.0), source="identity")
    traj = _read_traj(gtp, rotation, None)
    try:
        fit = calibrate_from_run(bag, traj)
    except GroundTruthError as e:
        raise GroundTruthError(f"calibration run ({bag}, {gtp}): {e}") from None
    return CalibrationInfo(
        pose=(float(fit.pose[0]), float(fit.pose[1]), float(fit.pose[2])),
        source="estimated",
        bag=str(bag),
        gt=str(gtp),
        n=fit.n,
        rms_m=fit.rms_m,
        max_m=fit.max_m,
        yaw_rms_deg=None if fit.yaw_rms_rad is None else math.degrees(fit.yaw_rms_rad),
    )


# =========================================================================== env / position

_ENV_TOKEN = re.compile(r"(?i)(^|[_\-. ])(static|dynamic)(?=$|[_\-. ])")


def _env_of(rec: RunRecord, entry: GtEntry | None) -> str:
    if entry is not None and entry.env:
        return entry.env
    env = rec.result.get("env")
    if isinstance(env, str) and env:
        return env
    m = _ENV_TOKEN.search(rec.name)
    return m.group(2).lower() if m else "unknown"


def _position_of(rec: RunRecord, entry: GtEntry | None) -> str:
    if entry is not None and entry.position:
        return entry.position
    pos = rec.result.get("position")
    if pos is not None and str(pos):
        return str(pos)
    stripped = _ENV_TOKEN.sub(r"\1", rec.name).strip("_-. ")
    stripped = re.sub(r"[_\-. ]{2,}", "_", stripped)
    return stripped or rec.name


def _position_title(pos: str) -> str:
    m = re.fullmatch(r"(?i)(?:p|pos|position|trial|t)?[_\-]?0*(\d+)", pos)
    return m.group(1) if m else pos


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "run"


# =========================================================================== evaluation


def _bag_start(rec: RunRecord, entry: GtEntry | None) -> int:
    if rec.bag_start_ns is not None:
        return rec.bag_start_ns
    cands: list[Path] = []
    bag = rec.result.get("bag")
    if isinstance(bag, str) and bag:
        b = Path(bag)
        cands += [b] if b.is_absolute() else [rec.folder / b, b]
    if entry is not None and entry.bag is not None:
        cands.append(entry.bag)
    for c in cands:
        if c.exists():
            from vprtool.io.bags import open_bag

            try:
                with open_bag(c) as reader:
                    return int(reader.start_ns)
            except BagError:
                continue
    raise RunError(
        f"{rec.folder / 'result.json'} has no 'bag_start_ns' and its bag ({bag!r}) cannot be opened, so "
        "its times cannot be matched to ground truth; re-run vprtool relocalize or restore the bag path"
    )


def _gt_at(
    traj: Trajectory, t_ns: NDArray[np.int64], tol_ns: int, rec: RunRecord, gt_path: Path, what: str
) -> NDArray[np.float64]:
    lo, hi = traj.start_ns - tol_ns, traj.end_ns + tol_ns
    bad = (t_ns < lo) | (t_ns > hi)
    if np.any(bad):
        b = t_ns[bad]
        shown = ", ".join(f"{t * 1e-9:.3f}" for t in b[:3]) + (" …" if b.size > 3 else "")
        raise GroundTruthError(
            f"ground truth {gt_path} does not cover run '{rec.name}' ({rec.mode}): {int(b.size)} {what} time(s) "
            f"outside [{traj.start_ns * 1e-9:.3f}, {traj.end_ns * 1e-9:.3f}] s (+/- {tol_ns * 1e-9:g} s), "
            f"e.g. {shown} s; check the pairing, the ground-truth start time (--gt-start) or eval.gt_tolerance_s"
        )
    try:
        return traj.interpolate(t_ns, tolerance_ns=tol_ns)
    except TrajectoryRangeError as e:
        raise GroundTruthError(f"ground truth {gt_path}, run '{rec.name}': {e}") from None


def _evaluate_run(
    rec: RunRecord,
    traj: Trajectory,
    gt_path: Path,
    entry: GtEntry | None,
    cal: CalibrationInfo,
    cfg: EvalConfig,
) -> RunEvaluation:
    start = _bag_start(rec, entry)
    tol = int(round(cfg.gt_tolerance_s * 1e9))

    def abs_ns(t_s: float) -> int:
        return start + int(round(t_s * 1e9))

    def gt_map(ts: NDArray[np.int64], what: str) -> NDArray[np.float64]:
        return apply_se2(cal.pose, _gt_at(traj, ts, tol, rec, gt_path, what))

    def est(p: dict[str, float] | None) -> NDArray[np.float64] | None:
        return None if p is None else np.array([p["x"], p["y"], p["yaw"]])

    it = abs_ns(rec.initial["t_s"]) if rec.initial else None
    ft = abs_ns(rec.final["t_s"]) if rec.final else None
    igt = gt_map(np.array([it]), "initial-pose")[0] if it is not None else None
    fgt = gt_map(np.array([ft]), "final-pose")[0] if ft is not None else None
    m = run_metrics(
        name=rec.name,
        mode=rec.mode,
        env=_env_of(rec, entry),
        position=_position_of(rec, entry),
        initial_est=est(rec.initial),
        initial_gt=igt,
        final_est=est(rec.final),
        final_gt=fgt,
        converged=rec.converged,
        time_to_converge_s=rec.time_to_converge_s,
        success_dist=cfg.success_dist,
        success_yaw_deg=cfg.success_yaw_deg,
    )
    ev = RunEvaluation(
        metrics=m,
        folder=rec.folder,
        gt_path=gt_path,
        initial_t_ns=it,
        final_t_ns=ft,
        initial_gt=igt,
        final_gt=fgt,
        reason=str(rec.result.get("reason") or ""),
    )
    if rec.trace is not None and rec.trace.t_s.size:
        ts = np.array([abs_ns(t) for t in rec.trace.t_s], dtype=np.int64)
        g = gt_map(ts, "trace")
        d, y = pose_errors(rec.trace.poses, g)
        # Time axis origin: the bag time the relocalization was triggered (what
        # time_to_converge_s counts from) when the result says so, else the first trace row.
        trig = _as_float(rec.result.get("trigger_t_s"))
        origin = trig if trig is not None else float(rec.trace.t_s[0])
        ev.trace_t_s = rec.trace.t_s - origin
        ev.trace_error_m = d
        ev.trace_yaw_error_deg = np.degrees(y)
        if m.converged:
            # relocalize stops the filter at convergence, so the final pose's time is the
            # moment of convergence (an explicit converged_t_s wins).
            ct = _as_float(rec.result.get("converged_t_s"))
            if ct is not None:
                ev.converge_t_s = ct - origin
            elif rec.final is not None:
                ev.converge_t_s = rec.final["t_s"] - origin
    return ev


def _as_float(v: Any) -> float | None:
    """``v`` as a finite float, or None when it is not a number."""
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
        return float(v)
    return None


def _pair(
    runs: list[RunRecord], src: GtSource
) -> tuple[list[tuple[RunRecord, Path, GtEntry | None]], list[tuple[str, str, str]]]:
    paired: list[tuple[RunRecord, Path, GtEntry | None]] = []
    missing: list[tuple[str, str, str]] = []
    for r in runs:
        if src.single is not None:
            paired.append((r, src.single, None))
        elif r.name in src.entries:
            e = src.entries[r.name]
            paired.append((r, e.path, e))
        else:
            missing.append(("ground truth", r.mode, r.name))
    if src.single is None:
        modes = sorted({r.mode for r in runs}, key=lambda m: (_mode_rank(m), m))
        for mode in modes:
            have = {r.name for r in runs if r.mode == mode}
            missing += [("result", mode, n) for n in sorted(src.entries) if n not in have]
    return paired, missing


def evaluate(
    run_dirs: list[Path],
    gt: Path,
    out_dir: Path,
    cfg: EvalConfig,
    calibration: Path | None = None,
    calibrate_gt: Path | None = None,
    calibrate_bag: Path | None = None,
    gt_start_ns: int | None = None,
    rotation: str = "euler-xyz",
    full_config: Config | None = None,
    progress: Progress | None = None,
    plots: bool = True,
) -> EvalResult:
    """Score relocalization runs against ground truth and write the report into ``out_dir``.

    ``run_dirs``: RUN_DIRs of ``vprtool relocalize`` (or run folders). ``gt``: a ground-truth
    file (for every run), a folder of ``<run name>.csv``, or a simulator ``manifest.json``.
    ``calibration``: a YAML with the pose of the Vicon frame in ``map`` (see
    :func:`read_calibration`); or ``calibrate_gt`` + ``calibrate_bag``: a calibration run to
    estimate it; with neither, the manifest's mapping run, else identity. ``gt_start_ns``:
    absolute start (ns) of a single Vicon export without a sidecar. ``rotation``: the Vicon
    rotation convention (``euler-xyz`` or ``helical``). ``full_config``: when given, its
    effective YAML is written as ``config.yaml`` (else the ``eval`` section alone).
    ``progress(stage, done, total)``: optional progress callback. ``plots=False`` skips the
    PNG figures (tables and JSON only).

    Success thresholds come from ``cfg`` (``success_dist`` m, ``success_yaw_deg`` deg);
    ``cfg.gt_tolerance_s`` bounds how far outside the ground truth a time may be.

    Raises RunError (no results, malformed result/trace), GroundTruthError (malformed or
    non-covering ground truth, bad calibration). Nothing is written unless everything
    succeeded.
    """
    out_dir = Path(out_dir)
    runs = find_runs([Path(d) for d in run_dirs])
    src = resolve_gt(Path(gt))
    if gt_start_ns is not None and src.kind != "file":
        raise GroundTruthError(
            "--gt-start applies to a single ground-truth file; for a folder or manifest give each "
            "Vicon export its own start time (sidecar)"
        )
    cal = _resolve_calibration(calibration, calibrate_gt, calibrate_bag, src, rotation)
    paired, missing = _pair(runs, src)
    if not paired:
        names = ", ".join(sorted({r.name for r in runs})[:5])
        raise GroundTruthError(
            f"no run has ground truth in {gt} (runs: {names}…); ground-truth files must be named "
            "<run name>.csv or listed in the manifest's trials"
        )
    cache: dict[Path, Trajectory] = {}
    evals: list[RunEvaluation] = []
    for i, (rec, gpath, entry) in enumerate(paired):
        if progress is not None:
            progress("evaluate", i, len(paired))
        traj = cache.get(gpath)
        if traj is None:
            traj = _read_traj(gpath, rotation, gt_start_ns if src.kind == "file" else None)
            cache[gpath] = traj
        evals.append(_evaluate_run(rec, traj, gpath, entry, cal, cfg))
    if progress is not None:
        progress("evaluate", len(paired), len(paired))

    modes = sorted({e.metrics.mode for e in evals}, key=lambda m: (_mode_rank(m), m))
    tables = {
        m: table51(
            [e.metrics for e in evals if e.metrics.mode == m],
            title=f"Table 5.1 — {mode_label(m)} ({m})",
        )
        for m in modes
    }
    primary = modes[0]
    comparison = comparison_table([e.metrics for e in evals], modes) if len(modes) >= 2 else None
    notes: list[str] = []
    if cal.source == "identity":
        notes.append(
            "No calibration given and none in the manifest: ground truth is taken to be in the map frame already."
        )
    elif cal.rms_m is not None and cal.rms_m > CALIB_WARN_RMS_M:
        notes.append(
            f"Calibration residual is {cal.rms_m:.3f} m RMS (> {CALIB_WARN_RMS_M} m): every error carries it; "
            "check the calibration run."
        )
    no_trace = [f"{e.metrics.name} ({e.metrics.mode})" for e in evals if e.trace_error_m is None]
    if no_trace:
        notes.append(f"No trace.csv, so no error-over-time curve: {', '.join(no_trace)}.")
    result = EvalResult(
        out_dir=out_dir,
        runs=evals,
        tables=tables,
        primary_mode=primary,
        comparison=comparison,
        calibration=cal,
        missing=missing,
        notes=notes,
    )
    _write_outputs(result, cfg, full_config, run_dirs, Path(gt), progress, plots)
    return result


# =========================================================================== outputs


def _write_outputs(
    res: EvalResult,
    cfg: EvalConfig,
    full_config: Config | None,
    run_dirs: Sequence[Path],
    gt: Path,
    progress: Progress | None,
    make_plots: bool = True,
) -> None:
    from vprtool.report import plots
    from vprtool.report.tables import runs_csv, table_json, write_table

    out = res.out_dir
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        files: dict[str, str] = {}
        for mode, tab in res.tables.items():
            stem = "table51" if mode == res.primary_mode else f"table51_{_safe(mode)}"
            write_table(tab, stage, stem, caption="Results of the tests on relocalization phase")
            files[f"{stem}.md"] = f"{stem}.md"
            files[f"{stem}.csv"] = f"{stem}.csv"
        if res.comparison is not None:
            write_table(res.comparison, stage, "comparison")
            files.update({k: k for k in ("comparison.md", "comparison.csv")})
            if make_plots:
                plots.plot_comparison(res.comparison, stage / "comparison.png")
                files["comparison.png"] = "comparison.png"

        positions: dict[str, list[RunEvaluation]] = {}
        for e in res.runs:
            positions.setdefault(e.metrics.position, []).append(e)
        pos_files: list[tuple[str, str]] = []
        for k, (pos, evs) in enumerate(sorted(positions.items(), key=lambda kv: _natural(kv[0]))):
            if progress is not None:
                progress("plots", k, len(positions))
            series = [
                plots.ErrorSeries(
                    name=e.metrics.name,
                    mode=e.metrics.mode,
                    env=e.metrics.env,
                    t_s=e.trace_t_s,
                    error_m=e.trace_error_m,
                    converge_t_s=e.converge_t_s,
                    success=e.metrics.success,
                )
                for e in evs
                if e.trace_t_s is not None and e.trace_error_m is not None
            ]
            if not series or not make_plots:
                continue
            fname = f"error_{_safe(pos)}.png"
            plots.plot_position_errors(
                _position_title(pos), series, stage / fname, success_dist=cfg.success_dist, envs=ENVS
            )
            pos_files.append((pos, fname))
            files[fname] = fname
        if progress is not None:
            progress("plots", len(positions), len(positions))

        atomic_write_text(stage / "runs.csv", runs_csv(res.metrics))
        atomic_write_text(stage / "calibration.yaml", calibration_yaml(res.calibration))
        if full_config is not None:
            cfg_text = config_to_yaml(full_config)
        else:
            cfg_text = yaml.safe_dump({"eval": dataclasses.asdict(cfg)}, sort_keys=False)
        atomic_write_text(stage / "config.yaml", "# effective config of vprtool evaluate\n" + cfg_text)
        files.update(
            {k: k for k in ("runs.csv", "calibration.yaml", "config.yaml", "results.json", "report.md")}
        )

        doc = {
            "inputs": {"run_dirs": [str(d) for d in run_dirs], "gt": str(gt)},
            "config": dataclasses.asdict(cfg),
            "calibration": res.calibration.to_dict(),
            "primary_mode": res.primary_mode,
            "tables": {m: table_json(t) for m, t in res.tables.items()},
            "comparison": table_json(res.comparison) if res.comparison is not None else None,
            "runs": [e.to_dict() for e in res.runs],
            "missing": [{"missing": w, "mode": m, "name": n} for w, m, n in res.missing],
            "notes": res.notes,
            "files": sorted(files),
        }
        atomic_write_json(stage / "results.json", _jsonable(doc))

        md = _report_md(res, cfg, pos_files, set(files))
        atomic_write_text(stage / "report.md", md)
        _commit(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    res.files = {k: out / v for k, v in files.items()}


def _natural(s: str) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, np.generic):
        return _jsonable(o.item())
    return o


def _report_md(res: EvalResult, cfg: EvalConfig, pos_files: list[tuple[str, str]], files: set[str]) -> str:
    from vprtool.report.tables import pairing_markdown, runs_markdown, table_markdown

    cal = res.calibration
    L: list[str] = ["# Relocalization evaluation", ""]
    n_by_mode = {m: sum(1 for e in res.runs if e.metrics.mode == m) for m in res.tables}
    L.append(
        "Runs evaluated: "
        + ", ".join(f"{n} × {mode_label(m)} (`{m}`)" for m, n in n_by_mode.items())
        + f". Success: converged and final error ≤ {cfg.success_dist:g} m and ≤ {cfg.success_yaw_deg:g}°."
    )
    L.append("")
    for m, tab in res.tables.items():
        stem = "table51" if m == res.primary_mode else f"table51_{_safe(m)}"
        L += [
            f"## {tab.title}",
            "",
            table_markdown(tab),
            f"Files: [{stem}.md]({stem}.md), [{stem}.csv]({stem}.csv)",
            "",
        ]
    if res.comparison is not None:
        L += [
            "## Comparison (Fig. 5.13)",
            "",
            table_markdown(res.comparison),
            "![comparison](comparison.png)" if "comparison.png" in files else "",
            "",
            "Files: [comparison.md](comparison.md), [comparison.csv](comparison.csv)",
            "",
        ]
    if pos_files:
        L += ["## Distance error over time per position (Figs 5.3–5.12)", ""]
        for pos, f in pos_files:
            L += [f"### Position {_position_title(pos)}", "", f"![error at {pos}]({f})", ""]
    L += [
        "## Runs",
        "",
        runs_markdown(res.metrics),
        "Machine-readable: [runs.csv](runs.csv), [results.json](results.json)",
        "",
    ]
    L += ["## Pairing", "", pairing_markdown(res.missing)]
    L += ["## Calibration (Vicon → map)", ""]
    x, y, yaw = cal.pose
    L.append(
        f"Pose of the Vicon frame in the map: x = {x:.4f} m, y = {y:.4f} m, yaw = {yaw:.5f} rad ({math.degrees(yaw):.2f}°)."
    )
    if cal.source == "file":
        L.append(f"Read from `{cal.path}`.")
    elif cal.source == "estimated":
        yr = f", heading residual {cal.yaw_rms_deg:.2f}° RMS" if cal.yaw_rms_deg is not None else ""
        L.append(
            f"Estimated (closed-form SE(2)) from the calibration run `{cal.bag}` with ground truth `{cal.gt}`: "
            f"{cal.n} pose pairs, residual {cal.rms_m:.4f} m RMS, {cal.max_m:.4f} m max{yr}."
        )
    else:
        L.append("Identity: no calibration given.")
    L += ["", "File: [calibration.yaml](calibration.yaml); effective config: [config.yaml](config.yaml)", ""]
    if res.notes:
        L += ["## Notes", ""] + [f"- {n}" for n in res.notes] + [""]
    return "\n".join(L)


def _commit(stage: Path, out: Path) -> None:
    """Move the finished outputs from ``stage`` into ``out``.

    A missing or empty ``out`` is replaced by ``stage`` in one rename (all or nothing). An
    existing folder with other content is not removed: each output file is renamed into it
    (each rename atomic), so a user's unrelated files there survive.
    """
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out} exists and is not a folder")
    if not out.exists() or not any(out.iterdir()):
        if out.exists():
            out.rmdir()
        os.replace(stage, out)
        return
    for p in sorted(stage.iterdir()):
        os.replace(p, out / p.name)
    shutil.rmtree(stage, ignore_errors=True)
