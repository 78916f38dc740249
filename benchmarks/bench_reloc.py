"""One end-to-end relocalization, model already loaded: the default configuration vs torch eager.

What is timed is ``vprtool.pipeline.relocalize.relocalize_bag`` on one simulated lab trial
(``configs/default.yaml``): read the bag's odometry and TF, find the spin, take the 18 query
images, embed them, top-N retrieval against a 1000-image database, DBSCAN + hypotheses (+ the
scan check), then the particle filter on the saved map until it converges. The database and
the backbone are loaded once beforehand (``load_vpr``), as in a long-running process; plots
are off (they are output, not relocalization). One untimed warm-up call first (the first torch
forward of a process is several times slower); the cold call's time is reported too.

Ours is the default configuration (``configs/default.yaml``: ``model.runtime=onnx``);
the baseline is the same relocalization with ``model.runtime=torch`` (the eager backbone),
its own backbone loaded beside ours. The two are called in turns on the same trial, in one
process, so load from other processes hits both alike; each side's figure is its median.

The 1000-image database: the simulator's lab mapping run gives about 900 images after the
thesis' 0.15 m / 10° sparsification (it depends on the tour: 500–900); the rest are
**replicated rows with jitter** (descriptor + Gaussian noise of 5 % of each dimension's
spread, pose + 5 cm / 2°, image files hard-linked), which costs retrieval exactly what 1000
real rows cost. The output says how many rows are real. The query window is set to take
exactly 18 images from the spin (``--queries``; the thesis' 18 per turn). The simulation and
database are cached in ``benchmarks/.cache/{sim,db}`` (shared with ``accuracy.py``), the padded
database in ``benchmarks/.cache/reloc``; ``--fresh`` rebuilds them. Building them is not timed.

Stage split: every stage comes from the result's own ``timings`` (``read``, ``query_images``:
reading and decoding the query images, ``embed``, ``retrieval``, ``clustering``, ``scan_check``,
``filter``, ``write``); embed, retrieval, clustering and the scan check are also timed by
wrapping those calls, which is what counts when a result lacks the finer timings.

    python benchmarks/bench_reloc.py           # 5 timed runs of each side
    python benchmarks/bench_reloc.py --quick   # 3 timed runs of each side

RESULT lines (first = headline; ``threads=`` is torch's and the runtimes' thread count):
    reloc_one     ours = median wall-clock of one relocalize_bag call (default configuration),
                  baseline = the same with model.runtime=torch
    reloc_<stage> value = seconds of that stage in our median run
    reloc_torch_embed  value = the embed stage of the baseline's median run
    reloc_goal    ours vs the 5 s goal on 2 cores
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import (
    cache_dir,
    machine_info,
    machine_line,
    result_line,
    sim_database,
    sim_dataset,
    smoke,
    value_line,
    write_json,
)

GOAL_S = 5.0
DB_ROWS = 1000
STAGES = ("read", "query_images", "embed", "retrieval", "clustering", "scan_check", "filter", "write")


# --------------------------------------------------------------------------- data


def ensure_db(manifest: Path, cfg: Any, rows: int, fresh: bool, seed: int) -> tuple[Path, int]:
    """The mapping run's database (shared cache) padded to ``rows`` rows; returns (folder, real rows)."""
    from vprtool.io.database import load_database

    t = time.perf_counter()
    real_dir, hit, res = sim_database(manifest, cfg, fresh)
    if not hit:
        print(f"built database: {res.kept} images in {time.perf_counter() - t:.1f} s", flush=True)
    real = load_database(real_dir)
    out = cache_dir("reloc") / f"{real_dir.name}-padded{rows}"
    if hit and not fresh and (out / "meta.json").exists():
        if load_database(out, check_images=False).n == max(rows, real.n):
            return out, real.n
    pad_database(real, out, rows, np.random.default_rng(seed))
    return out, real.n


def pad_database(db: Any, out: Path, rows: int, rng: np.random.Generator) -> None:
    """Write ``db`` plus jittered copies of its rows up to ``rows`` rows into ``out``.

    Copies: descriptor + N(0, (0.05·std_j)²) per dimension j, pose + N(0, 0.05 m) / N(0, 2°),
    same image file (hard link). Real rows come first, unchanged.
    """
    from vprtool.core.geometry import wrap_angle
    from vprtool.io.database import DatabaseWriter

    n = db.n
    desc = np.asarray(db.descriptors, dtype=np.float32)
    extra = max(0, rows - n)
    src = rng.integers(0, n, size=extra)
    spread = desc.std(axis=0, keepdims=True) + 1e-12
    new_desc = (
        desc[src] + rng.normal(0.0, 1.0, size=(extra, desc.shape[1])).astype(np.float32) * 0.05 * spread
    )
    poses = np.asarray(db.poses, dtype=np.float64)
    new_poses = poses[src] + rng.normal(0.0, 1.0, size=(extra, 3)) * np.array([0.05, 0.05, math.radians(2.0)])
    new_poses[:, 2] = [wrap_angle(float(a)) for a in new_poses[:, 2]]
    meta = {
        k: v
        for k, v in db.meta.items()
        if k not in ("format", "format_version", "n", "dim", "dtype", "created")
    }
    meta["replicated"] = {
        "real_rows": n,
        "copies": extra,
        "descriptor_noise": "0.05 * per-dimension std",
        "pose_noise": "0.05 m, 2 deg",
    }
    with DatabaseWriter(out, overwrite=True) as w:
        for i in range(n):
            w.add_file(int(db.t_ns[i]), poses[i], db.image_path(i), int(db.ids[i]), db.images[i])
        next_id = int(db.ids.max()) + 1
        for j, s in enumerate(src):
            ext = db.images[s].rsplit(".", 1)[-1]
            w.add_file(
                int(db.t_ns[s]), new_poses[j], db.image_path(int(s)), next_id + j, f"{next_id + j:06d}.{ext}"
            )
        w.finish(np.concatenate([desc, new_desc]), meta, str(db.meta.get("dtype", "float32")))


# --------------------------------------------------------------------------- instrumentation


class _Timed:
    """Proxy that times one method of a wrapped object into ``acc[key]``."""

    def __init__(self, inner: Any, method: str, acc: dict[str, float], key: str) -> None:
        self._inner, self._method, self._acc, self._key = inner, method, acc, key

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._inner, name)
        if name != self._method:
            return attr

        def timed(*a: Any, **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return attr(*a, **k)
            finally:
                self._acc[self._key] = self._acc.get(self._key, 0.0) + time.perf_counter() - t

        return timed


def instrument(reloc_module: Any, vpr: Any, acc: dict[str, float]) -> tuple[Any, list[tuple[str, Any]]]:
    """A VprContext whose backbone/index are timed, and clustering calls of the relocalize
    module wrapped in place; returns (context, [(name, original)]) to undo the patching."""
    ctx = dataclasses.replace(
        vpr,
        backbone=_Timed(vpr.backbone, "embed", acc, "embed"),
        index=_Timed(vpr.index, "search", acc, "retrieval"),
    )
    patched: list[tuple[str, Any]] = []
    for name in dir(reloc_module):
        fn = getattr(reloc_module, name)
        is_cluster = callable(fn) and getattr(fn, "__module__", "") == "vprtool.core.clustering"
        if is_cluster or name == "_scan_check":
            patched.append((name, fn))
            setattr(
                reloc_module, name, _wrap(fn, acc, "scan_check" if name == "_scan_check" else "clustering")
            )
    return ctx, patched


def _wrap(fn: Any, acc: dict[str, float], key: str) -> Any:
    def timed(*a: Any, **k: Any) -> Any:
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            acc[key] = acc.get(key, 0.0) + time.perf_counter() - t

    return timed


def stage_split(timings: dict[str, float], acc: dict[str, float]) -> dict[str, float]:
    """Per-stage seconds from the result's timings and the wrapped calls.

    ``vpr_s`` (query images + embed + retrieval + clustering) is the pipeline's; the scan check
    (``scan_check_s``) runs after it, before the filter clock starts.
    """
    t = dict(timings)
    # Prefer the pipeline's own finer timings when it reports them.
    embed = t.get("embed_s", acc.get("embed", 0.0))
    retrieval = t.get("retrieval_s", acc.get("retrieval", 0.0))
    cluster_in = t.get("cluster_s", t.get("clustering_s", acc.get("clustering", 0.0)))
    scan_check = t.get("scan_check_s", acc.get("scan_check", 0.0))
    vpr = t.get("vpr_s", embed + retrieval + cluster_in)
    return {
        "read": t.get("read_s", math.nan),
        "query_images": t.get("query_images_s", max(0.0, vpr - embed - retrieval - cluster_in)),
        "embed": embed,
        "retrieval": retrieval,
        "clustering": cluster_in,
        "scan_check": scan_check,
        "filter": t.get("filter_s", math.nan),
        "write": t.get("write_s", math.nan),
    }


# --------------------------------------------------------------------------- main


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="three timed runs of each side instead of five")
    ap.add_argument("--repeat", type=int, default=None, help="timed runs of each side (default 5, --quick 3)")
    ap.add_argument("--rows", type=int, default=None, help=f"database rows (default {DB_ROWS})")
    ap.add_argument("--world", default="lab", choices=["lab", "office", "willow"])
    ap.add_argument("--config", default="default", help="config name or YAML (default: configs/default.yaml)")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="config override (repeatable)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trial", default=None, help="trial name (default: the first static one that converges)")
    ap.add_argument(
        "--queries",
        type=int,
        default=18,
        help="query images: the window is set to take exactly this many from the spin "
        "(0: the pipeline's own spin detection; it takes 16 at 1 rad/s and 2.5 Hz)",
    )
    ap.add_argument("--fresh", action="store_true", help="re-simulate and rebuild the cached database")
    ap.add_argument("--out", type=Path, default=None, help="write results.json here")
    args = ap.parse_args()

    import torch

    from vprtool.config import load_config
    from vprtool.io.maps import load_map
    from vprtool.pipeline import relocalize as reloc

    tiny = smoke()
    quick = args.quick or tiny
    repeat = args.repeat or (3 if quick else 5)
    rows = args.rows or (100 if tiny else DB_ROWS)
    overrides = list(args.set or [])
    if tiny:
        # Seconds, not minutes: a short mapping run, few database images, an early give-up.
        overrides += ["filter.time_limit_s=4.0", "database.rate_hz=1.0"]
    cfg = load_config(args.config, overrides)
    cfg.seed = args.seed
    print(machine_line(machine_info()), flush=True)

    # The same simulated sets as accuracy.py (shared cache): smoke = its smoke set (1 position,
    # short mapping tour), quick = its --quick set (5 positions), else its full set (10).
    trials, waypoints = (1, 2) if tiny else (5, None) if quick else (10, None)
    t = time.perf_counter()
    manifest, hit = sim_dataset(args.world, args.seed, trials, "both", waypoints, fresh=args.fresh)
    if not hit:
        print(f"simulated {args.world} (seed {args.seed}) in {time.perf_counter() - t:.1f} s", flush=True)
    db_dir, real_rows = ensure_db(manifest, cfg, rows, args.fresh, args.seed)
    m = json.loads(manifest.read_text())
    grid = load_map(manifest.parent / m["map"])

    t = time.perf_counter()
    vpr = reloc.load_vpr(db_dir, cfg)
    load_s = time.perf_counter() - t
    # The baseline: the same configuration with the eager torch backbone.
    cfg_torch = copy.deepcopy(cfg)
    cfg_torch.model.runtime = "torch"
    vpr_torch = reloc.load_vpr(db_dir, cfg_torch)
    n_db = int(np.asarray(vpr.db.descriptors).shape[0])
    print(
        f"database: {n_db} rows ({real_rows} real from the mapping run, {n_db - real_rows} replicated with jitter), "
        f"{cfg.model.backbone} {vpr.db.dim}-D, metric {cfg.retrieval.metric}; loaded with the model in {load_s:.2f} s "
        f"(not timed); model.runtime {cfg.model.runtime} vs torch; {torch.get_num_threads()} torch/runtime threads",
        flush=True,
    )

    trials = [t for t in m["trials"] if args.trial in (None, t["name"])]
    if not trials:
        raise SystemExit(f"--trial {args.trial}: not in {manifest}")
    # Static trials first: the goal is a relocalization that runs the filter to convergence.
    trials.sort(key=lambda t: t.get("env") != "static")
    tmp = Path(tempfile.mkdtemp(prefix="vprtool-bench-reloc-"))
    calls = 0

    def call(trial: dict[str, Any], label: str, torch_side: bool = False) -> dict[str, Any]:
        nonlocal calls
        tcfg = copy.deepcopy(cfg_torch if torch_side else cfg)
        if args.queries and trial.get("spin_start_s") is not None:
            # The thesis takes 18 images per turn; at the simulator's 1 rad/s and 2.5 Hz a
            # turn holds 16, so the window is given explicitly: exactly N frames of a 2.5 Hz
            # camera fit in N / rate seconds minus a hair, whatever the camera's phase.
            tcfg.query.start_s = float(trial["spin_start_s"])
            tcfg.query.end_s = tcfg.query.start_s + args.queries / tcfg.query.rate_hz - 1e-3
        job = reloc.BagJob(str(trial["name"]), (manifest.parent / trial["bag"]).resolve())
        acc: dict[str, float] = {}
        ctx, patched = instrument(reloc, vpr_torch if torch_side else vpr, acc)
        try:
            t0 = time.perf_counter()
            res = reloc.relocalize_bag(job, grid, "vpr", tcfg, ctx, tmp / f"call{calls}", plots=False)
            wall = time.perf_counter() - t0
        finally:
            for name, fn in patched:
                setattr(reloc, name, fn)
        calls += 1
        stages = stage_split(res.timings, acc)
        print(
            f"{label} [{trial['name']}]: {wall:.2f} s — "
            + ", ".join(f"{k} {v:.3f}" for k, v in stages.items())
            + f"; {res.queries} queries, {res.matches} matches, converged {res.converged}"
            + (
                f" after {res.time_to_converge_s:.1f} s of bag time"
                if res.time_to_converge_s is not None
                else ""
            ),
            flush=True,
        )
        return {
            "trial": trial["name"],
            "wall_s": wall,
            "stages": stages,
            "timings": res.timings,
            "queries": res.queries,
            "matches": res.matches,
            "converged": res.converged,
            "time_to_converge_s": res.time_to_converge_s,
            "query_window_s": [tcfg.query.start_s, tcfg.query.end_s],
        }

    runs: list[dict[str, Any]] = []
    base_runs: list[dict[str, Any]] = []
    try:
        # Warm-up calls (untimed; the first is the cold one) pick the first trial, of at most
        # five, whose filter converges; smoke runs make one call and report it as the timed one.
        warm: list[dict[str, Any]] = []
        chosen = trials[0]
        for trial in trials[: 1 if tiny else 5]:
            warm.append(call(trial, "warm-up" + (" (cold)" if not warm else "")))
            if warm[-1]["converged"]:
                chosen = trial
                break
        base_warm = call(chosen, "warm-up (torch)", torch_side=True)
        for i in range(0 if tiny else repeat):
            runs.append(call(chosen, f"run {i + 1}"))
            base_runs.append(call(chosen, f"run {i + 1} (torch)", torch_side=True))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    timed = runs or warm[:1]
    med = statistics.median(r["wall_s"] for r in timed)
    median_run = min(timed, key=lambda r: abs(r["wall_s"] - med))
    base_timed = base_runs or [base_warm]
    base_med = statistics.median(r["wall_s"] for r in base_timed)
    base_median_run = min(base_timed, key=lambda r: abs(r["wall_s"] - base_med))
    if median_run["queries"] != 18:
        print(f"note: {median_run['queries']} query images, not the thesis' 18", flush=True)
    if not median_run["converged"]:
        print(
            "note: the filter did not converge (before the bag or filter.time_limit_s ended) on any of "
            f"{len(warm)} trial(s); 'filter' is the time to give up",
            flush=True,
        )
    doc = {
        "machine": machine_info(),
        "world": args.world,
        "config": args.config,
        "overrides": overrides,
        "database_rows": n_db,
        "database_real_rows": real_rows,
        "database_padding": "replicated rows with jitter" if n_db > real_rows else "none",
        "model_load_s": load_s,
        "goal_s": GOAL_S,
        "median_s": med,
        "cold_s": warm[0]["wall_s"],
        "trial": median_run["trial"],
        "warmup": warm,
        "runs": runs,
        "runtime": cfg.model.runtime,
        "baseline_runtime": "torch",
        "baseline_median_s": base_med,
        "baseline_runs": base_runs,
        "threads": torch.get_num_threads(),
    }
    if args.out:
        write_json(args.out / "bench_reloc.json", doc)
    print(result_line("reloc_one", med, base_med, "s") + f" threads={torch.get_num_threads()}")
    print(value_line("reloc_cold", warm[0]["wall_s"], "s"))
    for k in STAGES:
        v = median_run["stages"].get(k, math.nan)
        print(value_line(f"reloc_{k}", v, "s"))
    print(value_line("reloc_torch_embed", base_median_run["stages"].get("embed", math.nan), "s"))
    print(result_line("reloc_goal", med, GOAL_S, "s"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
