"""Shared helpers for the scripts in ``benchmarks/``: RESULT lines, timing, memory, sizes.

Every benchmark is a script run from the repository root (``python benchmarks/<name>.py``). Use
this module with ``from _common import ...`` after the scripts' usual ``sys.path`` line; it puts
the repository root on ``sys.path`` itself, so ``import vprtool`` works without an install.

Conventions shared by all benchmarks (see ``benchmarks/README.md``):

- ``--quick``: a reduced run (under a minute; ``accuracy.py`` under three).
- ``VPRTOOL_BENCH_SMOKE=1`` in the environment: smaller still, for the smoke test in
  ``tests/test_benchmarks.py`` (a few seconds; the numbers mean nothing, the code paths run).
  Read it with :func:`smoke`; it implies ``--quick``.
- Output ends with one line per headline figure, the first being the headline goal::

      RESULT <name> ours=<value><unit> baseline=<value><unit> ratio=<speed-up>
      RESULT <name> value=<value><unit>            (accuracy figures)

  Build them with :func:`result_line` / :func:`value_line`; :func:`parse_result_line` reads
  them back (the smoke test and ``accuracy.py`` use it).
"""

from __future__ import annotations

import json
import math
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BENCH_DIR = ROOT / "benchmarks"
SHARED = ROOT.parent / "shared"
DATASETS = SHARED / "datasets"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SMOKE_ENV = "VPRTOOL_BENCH_SMOKE"
CACHE_ENV = "VPRTOOL_BENCH_CACHE"

# A value with an optional unit: 1.5s, 12MB, 85.0%, 3.2e+08/s, -0.1, nan, inf.
_NUM = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?|[-+]?nan|[-+]?inf"
_VALUE_RE = re.compile(rf"^(?P<num>{_NUM})(?P<unit>[A-Za-z%/_\-\^0-9]*)$")
_NAME_RE = re.compile(r"^[A-Za-z0-9_.\-@]+$")


# --------------------------------------------------------------------------- sizes


def smoke() -> bool:
    """True when ``VPRTOOL_BENCH_SMOKE`` is set (to anything but empty/``0``): tiniest sizes."""
    return os.environ.get(SMOKE_ENV, "").strip() not in ("", "0")


def cache_dir(name: str = "") -> Path:
    """Folder for built artefacts reused between runs (``benchmarks/.cache/<name>``, gitignored).

    ``VPRTOOL_BENCH_CACHE`` moves it (the smoke test points it into a temporary folder).
    """
    base = Path(os.environ[CACHE_ENV]) if os.environ.get(CACHE_ENV) else BENCH_DIR / ".cache"
    d = base / name if name else base
    d.mkdir(parents=True, exist_ok=True)
    return d


# --------------------------------------------------------------------------- RESULT lines


def fmt_num(v: float, digits: int = 4) -> str:
    """A compact number: ``digits`` significant figures, no exponent for ordinary magnitudes."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "nan" if v is None or math.isnan(v) else ("inf" if v > 0 else "-inf")
    if v == 0:
        return "0"
    a = abs(v)
    if 1e-4 <= a < 1e9:
        decimals = max(0, digits - 1 - int(math.floor(math.log10(a))))
        s = f"{v:.{decimals}f}"
        return s.rstrip("0").rstrip(".") if "." in s else s
    return f"{v:.{digits - 1}e}"


def ratio_of(ours: float, baseline: float, higher_is_better: bool = False) -> float:
    """Speed-up of ours over the baseline: ``baseline / ours`` for times (lower is better),
    ``ours / baseline`` for rates (``higher_is_better``); nan when undefined."""
    try:
        r = ours / baseline if higher_is_better else baseline / ours
    except ZeroDivisionError:
        return math.nan
    return float(r)


def result_line(
    name: str,
    ours: float,
    baseline: float,
    unit: str = "",
    ratio: float | None = None,
    higher_is_better: bool = False,
    baseline_unit: str | None = None,
) -> str:
    """``RESULT <name> ours=<v><unit> baseline=<v><unit> ratio=<x>``.

    ``ratio`` defaults to the speed-up (:func:`ratio_of`); pass it to report something else.
    """
    _check_name(name)
    r = ratio if ratio is not None else ratio_of(ours, baseline, higher_is_better)
    bu = unit if baseline_unit is None else baseline_unit
    return f"RESULT {name} ours={_with_unit(ours, unit)} baseline={_with_unit(baseline, bu)} ratio={fmt_num(r, 3)}"


def _with_unit(v: float, unit: str) -> str:
    # "nan" stays bare: "nans" or "nanm" would read as a word, not a missing number.
    text = fmt_num(v)
    return text if text.endswith(("nan", "inf")) else f"{text}{unit}"


def value_line(name: str, value: float, unit: str = "") -> str:
    """``RESULT <name> value=<v><unit>`` (accuracy figures)."""
    _check_name(name)
    return f"RESULT {name} value={_with_unit(value, unit)}"


def _check_name(name: str) -> None:
    if not _NAME_RE.match(name):
        raise ValueError(f"RESULT name {name!r} must be one word of letters, digits, _ . - @")


@dataclass
class Result:
    """A parsed RESULT line: ``fields`` maps each key to (number, unit)."""

    name: str
    fields: dict[str, tuple[float, str]] = field(default_factory=dict)

    def value(self, key: str) -> float:
        return self.fields[key][0]


def parse_result_line(line: str) -> Result | None:
    """Parse a RESULT line; None when the line is not one or is malformed.

    Well-formed: ``RESULT <name>`` then either ``ours= baseline= ratio=`` (in that order, maybe
    followed by more ``key=value`` pairs) or ``value=`` first; every value a number with an
    optional unit.
    """
    parts = line.strip().split()
    if len(parts) < 3 or parts[0] != "RESULT" or not _NAME_RE.match(parts[1]):
        return None
    res = Result(parts[1])
    keys = []
    for p in parts[2:]:
        if "=" not in p:
            return None
        k, v = p.split("=", 1)
        m = _VALUE_RE.match(v)
        if not k or m is None:
            return None
        res.fields[k] = (float(m.group("num")), m.group("unit"))
        keys.append(k)
    if keys[:3] == ["ours", "baseline", "ratio"] or keys[:1] == ["value"]:
        return res
    return None


def results_in(text: str) -> list[Result]:
    """All well-formed RESULT lines of a script's output, in order."""
    out = []
    for line in text.splitlines():
        r = parse_result_line(line)
        if r is not None:
            out.append(r)
    return out


# --------------------------------------------------------------------------- timing


@contextmanager
def stopwatch(into: dict[str, float], key: str) -> Iterator[None]:
    """Add the wall-clock seconds of the ``with`` block to ``into[key]``."""
    t = time.perf_counter()
    try:
        yield
    finally:
        into[key] = into.get(key, 0.0) + time.perf_counter() - t


@dataclass
class Timing:
    """Seconds per call over ``repeat`` runs (each the mean of ``number`` calls)."""

    runs: list[float]

    @property
    def best(self) -> float:
        return min(self.runs)

    @property
    def median(self) -> float:
        return statistics.median(self.runs)

    @property
    def mean(self) -> float:
        return statistics.fmean(self.runs)


def time_it(fn: Callable[[], Any], repeat: int = 5, number: int = 1, warmup: int = 1) -> Timing:
    """Time ``fn()``: ``warmup`` untimed calls, then ``repeat`` runs of ``number`` calls each."""
    for _ in range(warmup):
        fn()
    runs = []
    for _ in range(max(1, repeat)):
        t = time.perf_counter()
        for _ in range(max(1, number)):
            fn()
        runs.append((time.perf_counter() - t) / max(1, number))
    return Timing(runs)


# --------------------------------------------------------------------------- memory


def rss_mb() -> float:
    """Current resident set size of this process (MiB; Linux /proc, else the peak)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return peak_rss_mb()


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far (MiB)."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 2**20 if sys.platform == "darwin" else r / 1024  # bytes on macOS, KiB on Linux


# --------------------------------------------------------------------------- machine / output


def machine_info() -> dict[str, Any]:
    """What the numbers were measured on: CPU, cores, torch threads, versions, date (UTC)."""
    info: dict[str, Any] = {
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "nproc": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }
    try:
        info["nproc_available"] = len(os.sched_getaffinity(0))
    except AttributeError:
        pass
    cpu = platform.processor()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                cpu = line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    info["cpu"] = cpu
    try:
        import numpy

        info["numpy"] = numpy.__version__
    except ImportError:
        pass
    if "torch" in sys.modules:
        torch = sys.modules["torch"]
        info["torch"] = torch.__version__
        info["torch_threads"] = torch.get_num_threads()
        info["cuda"] = bool(torch.cuda.is_available())
    return info


def machine_line(info: dict[str, Any] | None = None) -> str:
    """One human line about the machine, printed at the top of each benchmark's output."""
    i = info or machine_info()
    extra = f", torch {i['torch']} ({i['torch_threads']} threads)" if "torch" in i else ""
    return (
        f"machine: {i.get('cpu', '?')}, {i.get('nproc', '?')} cores, Python {i['python']}{extra}; {i['date']}"
    )


def write_json(path: Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON (non-finite floats become null), creating folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(_jsonable(obj), indent=2) + "\n")
    os.replace(tmp, path)
    return path


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if hasattr(o, "item") and callable(o.item):  # numpy scalars
        return _jsonable(o.item())
    if hasattr(o, "tolist"):
        return _jsonable(o.tolist())
    return o


def quiet_progress(stage: str, done: int, total: int | None = None) -> None:
    """A ``progress(stage, done, total)`` callback that prints nothing."""
    return None


def printer_progress(prefix: str = "") -> Callable[[str, int, int | None], None]:
    """A ``progress`` callback printing one line when a stage finishes (keeps logs short)."""

    def report(stage: str, done: int, total: int | None = None) -> None:
        if total is not None and done == total and total > 0:
            print(f"  {prefix}{stage}: {done}/{total}", flush=True)

    return report


# --------------------------------------------------------------------------- cached data sets

# Cache entries this process made: ``fresh`` rebuilds each entry once per run, not per use.
_MADE_HERE: set[Path] = set()

# Source files whose content decides a cached simulation / database (a code change rebuilds).
SIM_SOURCES = ("vprtool/sim", "vprtool/pipeline/sim.py", "vprtool/io/bags.py", "vprtool/io/bag_types.py")
DB_SOURCES = (
    "vprtool/models",
    "vprtool/pipeline/build_db.py",
    "vprtool/io/database.py",
    "vprtool/core/sparsify.py",
)


def source_hash(paths: tuple[str, ...]) -> str:
    """SHA-256 (12 hex) of the named source files' / folders' ``.py`` code: the syntax tree
    without docstrings, so editing a comment, a docstring or the layout keeps the cached data
    sets (re-simulating them all takes hours); a file that does not parse counts as its bytes."""
    import hashlib

    h = hashlib.sha256()
    for rel in paths:
        p = ROOT / rel
        files = sorted(p.rglob("*.py")) if p.is_dir() else [p] if p.is_file() else []
        for f in files:
            h.update(str(f.relative_to(ROOT)).encode())
            h.update(_code_of(f.read_bytes()))
    return h.hexdigest()[:12]


def _code_of(src: bytes) -> bytes:
    """A module's code as its syntax tree, docstrings left out (comments never reach it)."""
    import ast

    try:
        tree = ast.parse(src)
    except SyntaxError:
        return src
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree, include_attributes=False).encode()


def content_key(obj: Any) -> str:
    """12-hex digest of a JSON-able object (sorted keys)."""
    import hashlib

    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


def sim_dataset(
    world: str,
    seed: int,
    trials: int,
    env: str = "both",
    waypoints: int | None = None,
    sim_overrides: list[str] | None = None,
    fresh: bool = False,
) -> tuple[Path, bool]:
    """A simulated data set in ``cache_dir("sim")``; returns (manifest.json, reused?).

    Keyed by the sim config, seed, route and the simulator's source code, so scripts asking for
    the same set share it and a code change re-simulates. ``waypoints`` keeps only the first k
    waypoints of the mapping tour (a short mapping run for smoke/quick runs);
    ``sim_overrides`` are ``sim.key=value`` config overrides.
    """
    import dataclasses
    import shutil

    from vprtool.config import load_config
    from vprtool.pipeline.sim import simulate
    from vprtool.sim.world import RouteParams

    sc = load_config(None, list(sim_overrides or [])).sim
    sc.world, sc.trials, sc.env = world, int(trials), env
    route = RouteParams(max_waypoints=waypoints) if waypoints else None
    key = content_key(
        {"sim": dataclasses.asdict(sc), "seed": seed, "route": str(route), "code": source_hash(SIM_SOURCES)}
    )
    out = cache_dir("sim") / f"{world}-s{seed}-{key}"
    manifest = out / "manifest.json"
    if manifest.exists() and (not fresh or out in _MADE_HERE):
        return manifest, True
    if out.exists():
        shutil.rmtree(out)
    simulate(out, sc, seed, route=route)
    if not manifest.exists():
        raise RuntimeError(f"simulate() wrote no manifest.json into {out}")
    _MADE_HERE.add(out)
    return manifest, False


def sim_database(manifest: Path, cfg: Any, fresh: bool = False) -> tuple[Path, bool, Any]:
    """The image database of a simulated set's mapping run, in ``cache_dir("db")``.

    Keyed by the data set (its folder's name, not its path), the config's ``database`` and
    ``model`` sections (device and batch size aside) and the model/build-db source code:
    configs that agree on those share it, whichever checkout asks.
    Returns (folder, reused?, BuildDbResult or None when reused). ``fresh`` rebuilds it (once
    per process) from nothing.
    """
    import dataclasses
    import shutil

    from vprtool.pipeline.build_db import build_db

    m = json.loads(Path(manifest).read_text())
    folder = Path(manifest).resolve().parent
    bag = Path(manifest).parent / m["mapping"]["bag"]
    model = dataclasses.asdict(cfg.model)
    model.pop("device", None)
    model.pop("batch_size", None)
    key = content_key(
        {
            # A set of sim_dataset's carries its content key in its folder's name, so every
            # checkout and worktree finds the same database; any other set is keyed by its path.
            "data": folder.name if folder.parent == cache_dir("sim").resolve() else str(folder),
            "database": dataclasses.asdict(cfg.database),
            "model": model,
            "code": source_hash(DB_SOURCES),
        }
    )
    out = cache_dir("db") / f"{Path(manifest).parent.name}-{cfg.model.backbone}-{key}"
    if (out / "meta.json").exists() and (not fresh or out in _MADE_HERE):
        return out, True, None
    if out.exists():
        # Also when fresh: build_db would otherwise reuse the old folder's descriptors.
        shutil.rmtree(out)
    res = build_db(bag, out, cfg, force=True)
    _MADE_HERE.add(out)
    return out, False, res


# --------------------------------------------------------------------------- relocalization workers
#: Per worker process (accuracy.py, honesty.py): loaded maps and VPR contexts, reused across the
#: tasks that share them.
WORKER_CACHE: dict[Any, Any] = {}


def worker_init(threads: int) -> None:
    """ProcessPoolExecutor initializer: ``threads`` BLAS/OpenMP/torch threads per worker."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    import torch

    torch.set_num_threads(threads)


def cached_map(path: str) -> Any:
    """The occupancy grid at ``path`` (map_server YAML), loaded once per process."""
    from vprtool.io.maps import load_map

    grid = WORKER_CACHE.get(("map", path))
    if grid is None:
        grid = WORKER_CACHE[("map", path)] = load_map(Path(path))
    return grid
