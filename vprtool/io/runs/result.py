"""``result.json`` and ``trace.csv`` of a relocalization run, and whole run folders.

Poses are ``(x, y, yaw)`` in ``map`` (metres, radians); ``t_s`` is seconds from the bag's
first message; ``bag_start_ns`` absolute nanoseconds (the clock of the ground truth).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vprtool.core.outcome import Candidate as Candidate  # result.json's candidates are the outcome's
from vprtool.errors import BagError, RunError
from vprtool.io.files import atomic_write_json, atomic_write_text, require_regular
from vprtool.io.runs._json import (
    RERUN,
    JsonObject,
    extra_keys,
    finite_or_none,
    is_num,
    jsonable,
    load_json,
    num,
    opt_int,
    opt_num,
)

RESULT_FILE = "result.json"
TRACE_FILE = "trace.csv"
TRACE_COLUMNS = ("t_s", "x", "y", "yaw", "score", "spread", "particles")
STATUSES = ("converged", "ambiguous", "failed")
MODE_ORDER = ("vpr", "global", "scan")


# =========================================================================== result.json


@dataclass(frozen=True)
class TimedPose:
    """A pose in ``map`` (m, rad) at ``t_s`` (s from the bag's first message); a NaN yaw
    means the heading was not estimated (``null`` in JSON)."""

    x: float
    y: float
    yaw: float
    t_s: float

    def to_json(self) -> JsonObject:
        return {"x": self.x, "y": self.y, "yaw": self.yaw, "t_s": self.t_s}

    def xyz(self) -> NDArray[np.float64]:
        """``[x, y, yaw]`` as an array."""
        return np.array([self.x, self.y, self.yaw])


@dataclass(frozen=True)
class Spin:
    """The in-place spin the query images came from: start/end (s from bag start), rotation (rad)."""

    start_s: float
    end_s: float
    rotation_rad: float

    def to_json(self) -> JsonObject:
        return {"start_s": self.start_s, "end_s": self.end_s, "rotation_rad": self.rotation_rad}


@dataclass(frozen=True)
class RunResult:
    """``result.json`` of one relocalization run (see design.md, "Files that cross stage
    boundaries").

    ``status`` is ``converged`` | ``ambiguous`` | ``failed``; ``converged`` is true exactly
    when it is ``converged``. ``time_to_converge_s`` counts from ``trigger_t_s``; both and
    ``converged_t_s`` are seconds of bag time. ``clusters`` / ``hypotheses`` are the VPR
    stage's JSON objects as relocalize wrote them; ``timings`` are wall seconds per stage.
    ``env`` / ``position`` are optional labels for evaluate (written only when set).
    """

    name: str
    mode: str
    bag: str | None = None
    bag_start_ns: int | None = None
    initial_pose: TimedPose | None = None
    final_pose: TimedPose | None = None
    status: str = "failed"
    final_fit: float | None = None
    time_to_converge_s: float | None = None
    trigger_t_s: float | None = None
    converged_t_s: float | None = None
    reason: str = ""
    spin: Spin | None = None
    queries: int = 0
    matches: int = 0
    clusters: Sequence[JsonObject] = ()
    hypotheses: Sequence[JsonObject] = ()
    candidates: Sequence[Candidate] = ()
    timings: Mapping[str, float] = field(default_factory=dict)
    env: str | None = None
    position: str | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise RunError(f"run status must be one of {', '.join(STATUSES)}, got {self.status!r}")

    @property
    def converged(self) -> bool:
        return self.status == "converged"


_RESULT_KEYS = (
    "name", "bag", "mode", "bag_start_ns", "initial_pose", "final_pose", "status", "converged", "final_fit",
    "time_to_converge_s", "trigger_t_s", "converged_t_s", "reason", "spin", "queries", "matches",
    "clusters", "hypotheses", "candidates", "timings", "env", "position",
)  # fmt: skip


def result_to_json(r: RunResult) -> JsonObject:
    """The JSON object :func:`write_result` writes (key order as relocalize has always used)."""
    d: JsonObject = {
        "name": r.name,
        "bag": r.bag,
        "mode": r.mode,
        "bag_start_ns": r.bag_start_ns,
        "initial_pose": None if r.initial_pose is None else r.initial_pose.to_json(),
        "final_pose": None if r.final_pose is None else r.final_pose.to_json(),
        "status": r.status,
        "converged": r.converged,
        "final_fit": r.final_fit,
        "time_to_converge_s": r.time_to_converge_s,
        "trigger_t_s": r.trigger_t_s,
        "converged_t_s": r.converged_t_s,
        "reason": r.reason,
        "spin": None if r.spin is None else r.spin.to_json(),
        "queries": r.queries,
        "matches": r.matches,
        "clusters": list(r.clusters),
        "hypotheses": list(r.hypotheses),
        "candidates": [c.to_dict() for c in r.candidates],
        "timings": dict(r.timings),
    }
    if r.env is not None:
        d["env"] = r.env
    if r.position is not None:
        d["position"] = r.position
    d.update({k: v for k, v in r.extra.items() if k not in d})
    return jsonable(d)  # type: ignore[no-any-return]


def _result_path(folder_or_path: Path) -> Path:
    p = Path(folder_or_path)
    return p / RESULT_FILE if p.is_dir() or p.suffix != ".json" else p


def write_result(folder_or_path: Path, result: RunResult) -> Path:
    """Write ``result.json`` (into a run folder, or to the given ``.json`` path), atomically."""
    path = _result_path(folder_or_path)
    atomic_write_json(path, result_to_json(result))
    return path


def _timed_pose(res: Mapping[str, Any], key: str, path: Path) -> TimedPose | None:
    v = res.get(key)
    if v is None:
        return None
    if not isinstance(v, dict):
        raise RunError(f"{path}: '{key}' must be an object {{x, y, yaw, t_s}} or null, got {v!r}")
    for k in ("x", "y", "t_s"):
        if k not in v:
            raise RunError(f"{path}: '{key}' lacks '{k}'; {RERUN}")
    yaw = v.get("yaw")
    return TimedPose(
        x=num(v["x"], f"{path}: {key}.x"),
        y=num(v["y"], f"{path}: {key}.y"),
        # A null yaw means the heading was not estimated: no yaw error for it.
        yaw=math.nan if yaw is None else num(yaw, f"{path}: {key}.yaw"),
        t_s=num(v["t_s"], f"{path}: {key}.t_s"),
    )


def _objects(res: Mapping[str, Any], key: str, path: Path) -> list[JsonObject]:
    v = res.get(key)
    if v is None:
        return []
    if not isinstance(v, list) or not all(isinstance(o, dict) for o in v):
        raise RunError(f"{path}: '{key}' must be a list of objects; {RERUN}")
    return v


def _candidate(c: Mapping[str, Any], where: str) -> Candidate:
    for k in ("x", "y", "yaw"):
        if k not in c:
            raise RunError(f"{where} lacks '{k}'; {RERUN}")
    weight = opt_num(c.get("weight"), f"{where}.weight")
    scan = opt_num(c.get("scan_score"), f"{where}.scan_score")
    return Candidate(
        x=num(c["x"], f"{where}.x"),
        y=num(c["y"], f"{where}.y"),
        yaw=num(c["yaw"], f"{where}.yaw"),
        weight=0.0 if weight is None else weight,
        appearance_score=opt_num(c.get("appearance_score"), f"{where}.appearance_score"),
        scan_score=math.nan if scan is None else scan,  # files that did not record it
        source=str(c.get("source") or ""),
        appearance_coverage=opt_num(c.get("appearance_coverage"), f"{where}.appearance_coverage"),
        see_through=opt_num(c.get("see_through"), f"{where}.see_through"),
        view_scores=_view_scores(c.get("view_scores"), f"{where}.view_scores"),
        scan_ll=opt_num(c.get("scan_ll"), f"{where}.scan_ll"),
        mapped_fit=opt_num(c.get("mapped_fit"), f"{where}.mapped_fit"),
    )


def _view_scores(v: Any, where: str) -> tuple[float, ...] | None:
    """Per-image view scores: a list of numbers and nulls (null = no database view: NaN)."""
    if v is None:
        return None
    if not isinstance(v, list):
        raise RunError(f"{where} must be a list of numbers, got {v!r}; {RERUN}")
    return tuple(math.nan if x is None else num(x, f"{where}[{i}]") for i, x in enumerate(v))


def _status(res: Mapping[str, Any], path: Path) -> str:
    converged = res.get("converged")
    if converged is not None and not isinstance(converged, bool):
        raise RunError(f"{path}: 'converged' must be true or false, got {converged!r}")
    status = res.get("status")
    if status is None:
        # Files from before 'status' existed: converged or not is all they say.
        return "converged" if converged else "failed"
    if status not in STATUSES:
        raise RunError(f"{path}: 'status' must be one of {', '.join(STATUSES)}, got {status!r}; {RERUN}")
    if converged is not None and converged != (status == "converged"):
        raise RunError(f"{path}: 'status' {status!r} contradicts 'converged': {converged}; {RERUN}")
    return str(status)


def _spin(v: Any, path: Path) -> Spin | None:
    if v is None:
        return None
    if not isinstance(v, dict) or not all(k in v for k in ("start_s", "end_s", "rotation_rad")):
        raise RunError(f"{path}: 'spin' must be {{start_s, end_s, rotation_rad}} or null; {RERUN}")
    return Spin(*(num(v[k], f"{path}: spin.{k}") for k in ("start_s", "end_s", "rotation_rad")))


def parse_result(res: Mapping[str, Any], path: Path, default_name: str = "") -> RunResult:
    """A :class:`RunResult` from the JSON object of ``path`` (named in messages)."""
    mode = res.get("mode")
    if not isinstance(mode, str) or not mode:
        raise RunError(f'{path}: \'mode\' missing (expected "vpr" or "global"); {RERUN}')
    bsn = res.get("bag_start_ns")
    if bsn is not None and (isinstance(bsn, bool) or not isinstance(bsn, int)):
        raise RunError(f"{path}: 'bag_start_ns' must be an integer (ns), got {bsn!r}")
    cands = _objects(res, "candidates", path)
    timings = res.get("timings") or {}
    if not isinstance(timings, dict):
        raise RunError(f"{path}: 'timings' must be an object of seconds; {RERUN}")
    env, pos, bag = res.get("env"), res.get("position"), res.get("bag")
    return RunResult(
        name=str(res.get("name") or default_name),
        mode=mode,
        bag=bag if isinstance(bag, str) and bag else None,
        bag_start_ns=bsn,
        initial_pose=_timed_pose(res, "initial_pose", path),
        final_pose=_timed_pose(res, "final_pose", path),
        status=_status(res, path),
        final_fit=finite_or_none(res.get("final_fit")),
        time_to_converge_s=opt_num(res.get("time_to_converge_s"), f"{path}: time_to_converge_s"),
        trigger_t_s=finite_or_none(res.get("trigger_t_s")),
        converged_t_s=finite_or_none(res.get("converged_t_s")),
        reason=str(res.get("reason") or ""),
        spin=_spin(res.get("spin"), path),
        queries=opt_int(res.get("queries"), f"{path}: queries") or 0,
        matches=opt_int(res.get("matches"), f"{path}: matches") or 0,
        clusters=tuple(_objects(res, "clusters", path)),
        hypotheses=tuple(_objects(res, "hypotheses", path)),
        candidates=tuple(_candidate(c, f"{path}: candidates[{i}]") for i, c in enumerate(cands)),
        timings={str(k): float(v) for k, v in timings.items() if is_num(v)},
        env=env if isinstance(env, str) and env else None,
        position=str(pos) if pos is not None and str(pos) else None,
        extra=extra_keys(res, _RESULT_KEYS),
    )


def read_result(folder_or_path: Path) -> RunResult:
    """Read ``result.json`` from a run folder (or the file itself). RunError when it is
    missing, not JSON, or lacks/mistypes a key (the message names the file and the key)."""
    path = _result_path(folder_or_path)
    res = load_json(path, "a relocalization result", f"{RERUN} --out DIR and pass that DIR")
    return parse_result(res, path, default_name=path.parent.name)


# =========================================================================== trace.csv


@dataclass(frozen=True, eq=False)
class Trace:
    """A run's ``trace.csv``: times ``t_s`` (s from bag start, non-decreasing), filter
    estimates ``poses`` (N, 3) in ``map``, and per row the convergence ``score``, cloud
    ``spread`` (m) and ``particles`` count (NaN / -1 where the file lacks the column)."""

    t_s: NDArray[np.float64]
    poses: NDArray[np.float64]
    score: NDArray[np.float64] | None = None
    spread: NDArray[np.float64] | None = None
    particles: NDArray[np.int64] | None = None

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[float]]) -> Trace:
        """From ``(t_s, x, y, yaw, score, spread, particles)`` tuples, as the filter emits them."""
        a = np.asarray(rows, dtype=np.float64).reshape(-1, len(TRACE_COLUMNS))
        return cls(a[:, 0].copy(), a[:, 1:4].copy(), a[:, 4].copy(), a[:, 5].copy(), a[:, 6].astype(np.int64))

    def __len__(self) -> int:
        return int(self.t_s.size)


def trace_csv(trace: Trace) -> str:
    """CSV text of ``trace`` (6 decimals, as relocalize has always written it)."""
    n = len(trace)
    nan = np.full(n, math.nan)
    score = trace.score if trace.score is not None else nan
    spread = trace.spread if trace.spread is not None else nan
    parts = trace.particles if trace.particles is not None else np.full(n, -1, dtype=np.int64)
    lines = [",".join(TRACE_COLUMNS)]
    for i in range(n):
        x, y, yaw = trace.poses[i]
        lines.append(
            f"{trace.t_s[i]:.6f},{x:.6f},{y:.6f},{yaw:.6f},{score[i]:.6f},{spread[i]:.6f},{int(parts[i])}"
        )
    return "\n".join(lines) + "\n"


def write_trace(folder_or_path: Path, trace: Trace) -> Path:
    """Write ``trace.csv`` (into a run folder, or to the given ``.csv`` path), atomically."""
    p = Path(folder_or_path)
    path = p / TRACE_FILE if p.is_dir() or p.suffix != ".csv" else p
    atomic_write_text(path, trace_csv(trace))
    return path


def _cell(v: str) -> float:
    try:
        return float(v)
    except ValueError:
        return math.nan


def read_trace(path: Path) -> Trace:
    """Read ``trace.csv`` (header ``t_s,x,y,yaw,score,spread,particles``; ``t_s``, ``x``,
    ``y`` required, ``yaw`` NaN when absent). RunError on missing columns, non-numeric cells,
    non-finite positions or decreasing time."""
    require_regular(Path(path), "trace file", RunError)
    try:
        text = Path(path).read_text()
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
    strict = [header.index(c) for c in ("t_s", "x", "y", "yaw") if c in header]
    col = {c: header.index(c) if c in header else None for c in TRACE_COLUMNS}
    data: list[list[float]] = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise RunError(f"{path} line {lineno}: {len(row)} cells for {len(header)} columns")
        for i in strict:
            try:
                float(row[i])
            except ValueError:
                raise RunError(
                    f"{path} line {lineno}: column '{header[i]}' is not a number ({row[i]!r})"
                ) from None
        data.append([math.nan if (j := col[c]) is None else _cell(row[j]) for c in TRACE_COLUMNS])
    arr = np.asarray(data, dtype=np.float64).reshape(-1, len(TRACE_COLUMNS))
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
    parts = np.where(np.isfinite(arr[:, 6]), arr[:, 6], -1).astype(np.int64)
    return Trace(arr[:, 0].copy(), arr[:, 1:4].copy(), arr[:, 4].copy(), arr[:, 5].copy(), parts)


# =========================================================================== run folders


@dataclass(frozen=True)
class RunFolder:
    """One relocalization run as read from its folder: ``result.json`` and, if present, ``trace.csv``."""

    folder: Path
    result: RunResult
    trace: Trace | None

    @property
    def name(self) -> str:
        return self.result.name

    @property
    def mode(self) -> str:
        return self.result.mode


def read_run(folder: Path) -> RunFolder:
    """Read one run folder (``result.json`` and, if present, ``trace.csv``)."""
    folder = Path(folder)
    tpath = folder / TRACE_FILE
    return RunFolder(folder, read_result(folder / RESULT_FILE), read_trace(tpath) if tpath.exists() else None)


def mode_rank(mode: str) -> int:
    """Sort key of a mode: vpr, global, then the rest."""
    return MODE_ORDER.index(mode) if mode in MODE_ORDER else len(MODE_ORDER)


def find_runs(run_dirs: Sequence[Path]) -> list[RunFolder]:
    """All runs under the given RUN_DIRs (each a run folder or a folder of run folders),
    ordered by mode (vpr, global, others) then name. RunError for a RUN_DIR without results
    or a run name appearing twice in one mode."""
    if not run_dirs:
        raise RunError("no RUN_DIR given; pass the --out folder of vprtool relocalize")
    runs: list[RunFolder] = []
    for d in map(Path, run_dirs):
        if not d.exists():
            raise RunError(f"RUN_DIR {d} does not exist")
        if (d / RESULT_FILE).is_file():
            folders = [d]
        elif d.is_dir():
            # Hidden folders are half-written outputs (atomic writers' temporaries).
            folders = sorted(
                p.parent for p in d.glob(f"*/{RESULT_FILE}") if not p.parent.name.startswith(".")
            )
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
        if (r.mode, r.name) in seen:
            raise RunError(
                f"run '{r.name}' (mode {r.mode}) appears twice: {seen[(r.mode, r.name)]} and {r.folder}; "
                "pass each run once"
            )
        seen[(r.mode, r.name)] = r.folder
    return sorted(runs, key=lambda r: (mode_rank(r.mode), r.mode, r.name))


def first_bag_start_ns(candidates: Sequence[Path]) -> int | None:
    """Start time (ns) of the first of ``candidates`` that exists and opens as a bag, else None."""
    from vprtool.io.bags import open_bag

    for c in candidates:
        if c.exists():
            try:
                with open_bag(c) as reader:
                    return int(reader.start_ns)
            except BagError:
                continue
    return None


def run_bag_start_ns(run: RunFolder, other_bag: Path | None = None) -> int:
    """Absolute start (ns) of the bag a run's ``t_s`` count from: ``bag_start_ns`` of its
    result, else the start of its bag (``bag``, relative to the run folder or as given, then
    ``other_bag``, e.g. the manifest's). RunError when neither is available."""
    if run.result.bag_start_ns is not None:
        return run.result.bag_start_ns
    bag = run.result.bag
    cands = [] if not bag else [Path(bag)] if Path(bag).is_absolute() else [run.folder / bag, Path(bag)]
    start = first_bag_start_ns(cands + ([other_bag] if other_bag is not None else []))
    if start is None:
        raise RunError(
            f"{run.folder / RESULT_FILE} has no 'bag_start_ns' and its bag ({bag!r}) cannot be opened, so "
            f"its times cannot be matched to ground truth; {RERUN} or restore the bag path"
        )
    return start
