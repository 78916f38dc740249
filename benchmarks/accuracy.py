"""Accuracy: the thesis' relocalization protocol in simulation, and place recognition on real images.

Part 1 — Table 5.1 in simulation (thesis chapter 5.1). For each world (``lab``, ``office``,
``willow``) and seed (0, 1, 2): simulate a mapping run and 10 kidnap positions ×
static/dynamic trials (``vprtool.pipeline.sim.simulate``), build the image database from the
mapping run (``build_db``), relocalize every trial with ``configs/default.yaml`` and
``configs/thesis.yaml`` in ``--mode vpr`` and ``--mode global`` (the thesis' MCL-only
baseline, same particle count), and score them against the simulator's ground truth
(``evaluate``). Out come one Table 5.1 per (world, config, mode) over all seeds, the
vpr-vs-global comparison per (world, config), and a summary beside the thesis' own numbers
(real lab, Table 5.1). Seeds (``--seed-scope``, default ``auto``): in the lab every seed is
its own simulated data set; office and willow (minutes to simulate each) are simulated once
and their seeds vary the filter's randomness only — that is what fits 30 minutes.

The thesis config names ResNet-50, whose ImageNet weights are not available offline here: it
runs with every thesis parameter but ``model.backbone=efficientnet-lite0`` (said in the
output), unless ``--resnet50-weights FILE`` gives the real weights.

Part 2 — recall@1/5/10 on the real VPR-Bench Corridor images (``../shared/datasets/corridor``,
Milford 2013) for each backbone available offline: EfficientNet-Lite0 with its ImageNet
weights, and random weights as floors (EfficientNet-Lite0, ResNet-50), euclidean and cosine.

Part 3 — real laser data (intel, freiburg-079 CARMEN logs): ``benchmarks/carmen_global.py``
(run from here when present, its RESULT lines passed through).

    python benchmarks/accuracy.py            # full protocol, ~30 min on 2 cores
    python benchmarks/accuracy.py --quick    # lab, 1 seed, 5 positions; ~3 min
    python benchmarks/accuracy.py --worlds lab,willow --seeds 0 --configs default --modes vpr,global

Simulations and databases are cached in ``benchmarks/.cache/{sim,db}`` (keyed by the
simulator/model source code and parameters, shared with ``bench_reloc.py``; ``--fresh``
rebuilds them; ``VPRTOOL_BENCH_CACHE`` moves the cache); relocalizations and
evaluations are always recomputed. Everything lands in ``--out`` (default ``out/accuracy``):
``results.json`` (machine-readable), ``summary.md``, ``tables/`` (Table 5.1 and comparisons),
``runs/`` (relocalize output per world/seed/config/mode) and ``eval/`` (evaluate output).

RESULT lines (first = headline): ``lab_default_vpr_success`` (% of lab trials, static and
dynamic, that converged within 0.5 m / 15°), then success / initial mean / final mean per
(world, config, mode), recall@K per backbone, and the CARMEN figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from _common import (
    BENCH_DIR,
    DATASETS,
    DB_SOURCES,
    ROOT,
    WORKER_CACHE,
    cache_dir,
    cached_map,
    content_key,
    machine_info,
    machine_line,
    results_in,
    sim_database,
    sim_dataset,
    smoke,
    source_hash,
    value_line,
    worker_init,
    write_json,
)

WORLDS = ("lab", "office", "willow")
CONFIGS = ("default", "thesis")
MODES = ("vpr", "global")
ENVS = ("static", "dynamic")

THESIS_BACKBONE_NOTE = (
    "thesis parameters, EfficientNet-Lite0 backbone (ResNet-50 weights unavailable offline)"
)

# The thesis' Table 5.1 (real lab, Vicon ground truth, 10 positions): static / dynamic.
THESIS_TABLE = {
    "success_pct": (85.0, 82.0),
    "initial_mean_m": (0.666, 0.734),
    "initial_min_m": (0.087, 0.218),
    "initial_max_m": (1.810, 1.806),
    "final_mean_m": (0.340, 0.328),
    "final_min_m": (0.095, 0.095),
    "final_max_m": (0.744, 0.690),
}

# Issue 5's quality targets, lab world, default config, vpr mode: (key, label, bound, sense).
TARGETS = (
    ("success_pct", "success (static+dynamic) (%)", 95.0, ">="),
    ("final_mean_static_m", "final position error mean, static (m)", 0.05, "<="),
    ("initial_mean_m", "VPR initial position error mean (m)", 0.35, "<="),
    ("initial_yaw_median_deg", "VPR initial yaw error median (deg)", 10.0, "<="),
)

# A full run must fit in this many seconds on 2 cores (issue 8).
BUDGET_S = 1800.0

# Mapping-route waypoints of the smoke run's simulation (the full tour takes minutes).
SMOKE_WAYPOINTS = 2


# =========================================================================== plan


@dataclass
class Plan:
    """What one accuracy run covers."""

    worlds: list[str]
    seeds: list[int]
    trials: int
    env: str
    configs: list[str]
    modes: list[str]
    overrides: list[str]
    recall_backbones: list[tuple[str, str | None]]
    recall_limit: int | None
    carmen: bool
    resnet50_weights: str | None
    seed_scope: str  # sim | reloc | auto (see sim_seed)
    label: str  # full | quick | smoke | custom

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def sim_seed(self, world: str, seed: int) -> int:
        """The seed of the simulated data set that ``seed``'s runs of ``world`` use.

        ``sim``: every seed its own data set (world textures, noise, positions, people);
        ``reloc``: one data set per world (the first seed), the seeds vary only the filter's
        randomness; ``auto``: ``sim`` for the cheap lab world, ``reloc`` for office and willow
        (a full run simulating those three times each does not fit in 30 minutes on 2 cores).
        """
        per_seed = self.seed_scope == "sim" or (self.seed_scope == "auto" and world == "lab")
        return seed if per_seed else self.seeds[0]


def make_plan(args: argparse.Namespace) -> Plan:
    tiny = smoke()
    quick = args.quick or tiny
    label = "smoke" if tiny else "quick" if quick else "full"
    worlds = ["lab"] if quick else list(WORLDS)
    seeds = [0] if quick else [0, 1, 2]
    trials = 1 if tiny else 5 if quick else 10
    configs = ["default"] if tiny else list(CONFIGS)
    overrides: list[str] = []
    if tiny:
        # Keep the smoke run to seconds: the filter gives up early.
        overrides += ["filter.time_limit_s=4.0", "database.rate_hz=1.0"]
    if args.worlds:
        worlds, label = _split(args.worlds, WORLDS, "--worlds"), "custom"
    if args.seeds:
        seeds, label = [int(s) for s in args.seeds.split(",") if s.strip()], "custom"
    if args.trials:
        trials, label = int(args.trials), "custom"
    if args.configs:
        configs, label = _split(args.configs, CONFIGS, "--configs"), "custom"
    modes = _split(args.modes, MODES, "--modes") if args.modes else list(MODES)
    overrides += list(args.set or [])

    if args.no_recall:
        recall: list[tuple[str, str | None]] = []
    elif tiny:
        recall = [("efficientnet-lite0", None)]
    elif quick:
        recall = [("efficientnet-lite0", None), ("efficientnet-lite0", "random")]
    else:
        recall = [("efficientnet-lite0", None), ("efficientnet-lite0", "random"), ("resnet50", "random")]
    if args.resnet50_weights and not args.no_recall:
        recall.insert(1, ("resnet50", args.resnet50_weights))
    carmen = args.carmen if args.carmen is not None else not quick
    return Plan(
        worlds=worlds,
        seeds=seeds,
        trials=trials,
        env=args.env,
        configs=configs,
        modes=modes,
        overrides=overrides,
        recall_backbones=recall,
        recall_limit=16 if tiny else None,
        carmen=carmen,
        resnet50_weights=args.resnet50_weights,
        seed_scope=args.seed_scope,
        label=label,
    )


def _split(text: str, allowed: tuple[str, ...], flag: str) -> list[str]:
    items = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in items if s not in allowed]
    if bad or not items:
        raise SystemExit(f"{flag}: {', '.join(bad) or 'nothing'} not in {', '.join(allowed)}")
    return items


def config_for(name: str, plan: Plan, seed: int) -> tuple[Any, str]:
    """The effective Config of a named variant and its human label."""
    from vprtool.config import load_config

    extra: list[str] = []
    label = f"configs/{name}.yaml"
    if name == "thesis":
        if plan.resnet50_weights:
            extra.append(f"model.weights={plan.resnet50_weights}")
            label = "thesis parameters, ResNet-50 backbone (weights from --resnet50-weights)"
        else:
            extra.append("model.backbone=efficientnet-lite0")
            label = THESIS_BACKBONE_NOTE
    cfg = load_config(name, extra + plan.overrides)
    cfg.seed = seed
    return cfg, label


# =========================================================================== data sets


def ensure_sim(world: str, seed: int, plan: Plan, fresh: bool, log: Log) -> tuple[Path, bool]:
    """A simulated data set (manifest.json) for (world, seed); reused when the same code made it."""
    sim_overrides = [o for o in plan.overrides if o.startswith("sim.")]
    waypoints = SMOKE_WAYPOINTS if plan.label == "smoke" else None  # smoke: a short mapping run
    with log.stage(f"simulate {world} seed {seed} ({plan.trials} positions, env {plan.env})", "sim") as st:
        manifest, hit = sim_dataset(world, seed, plan.trials, plan.env, waypoints, sim_overrides, fresh)
        st.note = "reused from the cache" if hit else ""
    return manifest, hit


def ensure_db(world: str, seed: int, manifest: Path, cfg: Any, fresh: bool, log: Log) -> tuple[Path, bool]:
    """The image database of the manifest's mapping run for this config's database/model sections.

    Configs that agree on those sections (default and thesis-with-EfficientNet do) share it.
    """
    with log.stage(f"build-db {world} seed {seed} ({cfg.model.backbone})", "build_db") as st:
        out, hit, res = sim_database(manifest, cfg, fresh)
        st.note = (
            "reused from the cache" if hit else f"{res.kept} images ({res.images_seen} seen), {res.dim}-D"
        )
    return out, hit


# =========================================================================== log


class Log:
    """Stage timings and one-line progress on stdout."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()
        self.seconds: dict[str, float] = {}

    def say(self, msg: str) -> None:
        print(msg, flush=True)

    def stage(self, msg: str, key: str) -> _Stage:
        return _Stage(self, msg, key)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


class _Stage:
    def __init__(self, log: Log, msg: str, key: str) -> None:
        self.log, self.msg, self.key = log, msg, key

    def __enter__(self) -> _Stage:
        self.t = time.perf_counter()
        self.note = ""
        return self

    def __exit__(self, *exc: Any) -> None:
        dt = time.perf_counter() - self.t
        self.log.seconds[self.key] = self.log.seconds.get(self.key, 0.0) + dt
        state = "failed" if exc[0] is not None else "done"
        note = f" ({self.note})" if self.note else ""
        self.log.say(f"[{self.log.elapsed():7.1f} s] {self.msg}: {state} in {dt:.1f} s{note}")


# =========================================================================== part 1


@dataclass
class Group:
    """All runs of one (world, config, mode) over the seeds."""

    world: str
    config: str
    mode: str
    metrics: list[Any] = field(default_factory=list)  # vprtool.core.metrics.RunMetrics
    wall_s: list[float] = field(default_factory=list)  # relocalize_bag wall-clock per run
    errors: list[str] = field(default_factory=list)  # trials that raised (counted as failures)
    particles: int = 0
    # VPR mode: error (m) of the chosen hypothesis' cluster centre *before* the scan check, per env
    centre_m: dict[str, list[float]] = field(default_factory=dict)


def centre_error(result: dict[str, Any], gt_pose: dict[str, float] | None) -> float | None:
    """Distance (m) from the ground truth at the initial-pose time to the retrieval-only estimate
    of the hypothesis that seeded the filter: its DBSCAN cluster centre before the scan check
    moved it (``vpr_x``/``vpr_y``), or the hypothesis itself without a scan check."""
    hyps = result.get("hypotheses") or []
    ip = result.get("initial_pose")
    if not hyps or not ip or not gt_pose:
        return None
    # the hypothesis the initial pose came from (relocalize reports the best-scoring one)
    h = min(hyps, key=lambda h: math.hypot(h["x"] - ip["x"], h["y"] - ip["y"]))
    x, y = h.get("vpr_x", h["x"]), h.get("vpr_y", h["y"])
    return math.hypot(x - gt_pose["x"], y - gt_pose["y"])


def reloc_task(task: dict[str, Any]) -> dict[str, Any]:
    """Relocalize one trial bag (runs in a worker process or inline); returns a small record."""
    from vprtool.errors import VprError
    from vprtool.pipeline.relocalize import BagJob, load_vpr, relocalize_bag

    cfg = task["cfg"]
    grid = cached_map(task["map"])
    vpr = None
    if task["mode"] == "vpr":
        key = ("vpr", task["db"], cfg.retrieval.metric, cfg.model.backbone, cfg.model.weights)
        vpr = WORKER_CACHE.get(key)
        if vpr is None:
            vpr = WORKER_CACHE[key] = load_vpr(Path(task["db"]), cfg)
    t = time.perf_counter()
    try:
        res = relocalize_bag(
            BagJob(task["name"], Path(task["bag"])),
            grid,
            task["mode"],
            cfg,
            vpr,
            Path(task["run_dir"]),
            plots=False,
        )
    except VprError as e:
        return {**_task_id(task), "error": f"{type(e).__name__}: {e}", "wall_s": time.perf_counter() - t}
    return {
        **_task_id(task),
        "wall_s": time.perf_counter() - t,
        "converged": bool(res.converged),
        "timings": dict(res.timings),
        "queries": res.queries,
    }


def _task_id(task: dict[str, Any]) -> dict[str, Any]:
    return {k: task[k] for k in ("world", "seed", "config", "mode", "name")}


def run_protocol(plan: Plan, out: Path, fresh: bool, jobs: int, log: Log) -> dict[str, Any]:
    from vprtool.config import write_effective_config
    from vprtool.pipeline.evaluate import evaluate
    from vprtool.pipeline.relocalize import expand_jobs

    groups: dict[tuple[str, str, str], Group] = {}
    labels: dict[str, str] = {}
    cache_hits: list[str] = []
    eval_dirs: list[str] = []

    # 1. data sets: one simulation per (world, seed) — or per world with --seed-scope reloc.
    sims: dict[tuple[str, int], Path] = {}
    for world in plan.worlds:
        for seed in plan.seeds:
            sim_seed = plan.sim_seed(world, seed)
            if (world, sim_seed) not in sims:
                sims[(world, sim_seed)], hit = ensure_sim(world, sim_seed, plan, fresh, log)
                if hit:
                    cache_hits.append(f"sim {world} seed {sim_seed}")

    # 2. databases (torch uses both cores here) and the task list.
    tasks: list[dict[str, Any]] = []
    cfgs: dict[tuple[str, int, str], Any] = {}
    # --mode global reads no VPR setting: configs that agree on everything else share its runs.
    global_src: dict[str, tuple[str, Path]] = {}  # global key -> (config, run_dir) that runs it
    aliases: list[tuple[str, int, str, Path, str, Path]] = []  # world, seed, config, dir <- config, dir
    for world in plan.worlds:
        for seed in plan.seeds:
            sim_seed = plan.sim_seed(world, seed)
            manifest = sims[(world, sim_seed)]
            m = json.loads(manifest.read_text())
            trials = expand_jobs([manifest])
            for cname in plan.configs:
                cfg, labels[cname] = config_for(cname, plan, seed)
                cfgs[(world, seed, cname)] = cfg
                db_dir = None
                if "vpr" in plan.modes:
                    db_dir, hit = ensure_db(world, sim_seed, manifest, cfg, fresh, log)
                    if hit:
                        cache_hits.append(f"db {world} seed {sim_seed} {cfg.model.backbone}")
                for mode in plan.modes:
                    run_dir = out / "runs" / f"{world}-s{seed}" / f"{cname}-{mode}"
                    if run_dir.exists():
                        shutil.rmtree(run_dir)
                    write_effective_config(cfg, run_dir)
                    g = groups.setdefault((world, cname, mode), Group(world, cname, mode))
                    g.particles = int(cfg.filter.particles)
                    if mode == "global":
                        gk = _global_key(cfg, world, seed)
                        if gk in global_src:
                            aliases.append((world, seed, cname, run_dir, *global_src[gk]))
                            continue
                        global_src[gk] = (cname, run_dir)
                    for job in trials:
                        tasks.append(
                            {
                                "world": world,
                                "seed": seed,
                                "config": cname,
                                "mode": mode,
                                "name": job.name,
                                "bag": str(job.bag),
                                "map": str(manifest.parent / m["map"]),
                                "db": str(db_dir) if db_dir is not None else None,
                                "cfg": cfg,
                                "run_dir": str(run_dir),
                            }
                        )

    # 3. relocalize every trial; tasks are independent (each seeds its own generator from
    # cfg.seed), so a pool gives the same numbers as a loop.
    with log.stage(f"relocalize {len(tasks)} trials", "relocalize"):
        records = _run_tasks(tasks, jobs, log)
    for world, seed, cname, run_dir, src_name, src_dir in aliases:
        for sub in src_dir.iterdir():
            if sub.is_dir():
                shutil.copytree(sub, run_dir / sub.name)
        log.say(
            f"    {world} s{seed} {cname} global: same runs as {src_name} global (no VPR setting differs)"
        )
        records += [
            {**r, "config": cname}
            for r in records
            if (r["world"], r["seed"], r["config"], r["mode"]) == (world, seed, src_name, "global")
        ]
    for rec in records:
        g = groups[(rec["world"], rec["config"], rec["mode"])]
        g.wall_s.append(float(rec["wall_s"]))
        if "error" in rec:
            g.errors.append(f"s{rec['seed']}/{rec['name']}: {rec['error']}")
            log.say(
                f"    FAILED {rec['world']} s{rec['seed']} {rec['config']} {rec['mode']} {rec['name']}: {rec['error']}"
            )

    # 4. evaluate per (world, seed, config), both modes together (Table 5.1 + comparison).
    for world in plan.worlds:
        for seed in plan.seeds:
            sim_seed = plan.sim_seed(world, seed)
            manifest = sims[(world, sim_seed)]
            for cname in plan.configs:
                cfg = cfgs[(world, seed, cname)]
                run_dirs = [
                    out / "runs" / f"{world}-s{seed}" / f"{cname}-{mode}"
                    for mode in plan.modes
                    if any((out / "runs" / f"{world}-s{seed}" / f"{cname}-{mode}").glob("*/result.json"))
                ]
                if not run_dirs:
                    continue
                ev_dir = out / "eval" / f"{world}-s{seed}-{cname}"
                # Error-over-time plots (Figs 5.3-5.12) for the lab only: they are the thesis'
                # figures, and plotting the big worlds costs a minute of the 30-minute budget.
                plots = plan.label in ("full", "custom") and world == "lab"
                with log.stage(f"evaluate {world} s{seed} {cname}", "evaluate"):
                    ev = evaluate(
                        run_dirs, manifest, ev_dir, cfg.eval, full_config=cfg, plots=plots, force=True
                    )
                eval_dirs.append(str(ev_dir))
                for e in ev.runs:
                    rm = e.metrics
                    # Trial names repeat across seeds: prefix the seed so pooled tables stay unique.
                    rm = dataclasses.replace(rm, name=f"s{seed}/{rm.name}", position=f"s{seed}/{rm.position}")
                    groups[(world, cname, rm.mode)].metrics.append(rm)
                    if rm.mode == "vpr":
                        res = json.loads((e.folder / "result.json").read_text())
                        gt = e.to_dict()["initial_gt_pose"]
                        ce = centre_error(res, gt)
                        if ce is not None:
                            groups[(world, cname, rm.mode)].centre_m.setdefault(str(rm.env), []).append(ce)
                for what, mode, name in ev.missing:
                    if what == "result":
                        continue  # a trial that failed: already counted in errors
                    log.say(f"    WARNING: {what} missing for {mode} run {name}")
    return {"groups": groups, "labels": labels, "cache_hits": cache_hits, "eval_dirs": eval_dirs}


def _global_key(cfg: Any, world: str, seed: int) -> str:
    d = cfg.to_dict()
    for section in ("model", "retrieval", "cluster", "database"):
        d.pop(section, None)
    # Global mode starts from a uniform cloud: the Gaussian seeding widths play no part.
    for k in ("init_sigma_xy", "init_sigma_yaw"):
        d["filter"].pop(k, None)
    return content_key({"cfg": d, "world": world, "seed": seed})


def _run_tasks(tasks: list[dict[str, Any]], jobs: int, log: Log) -> list[dict[str, Any]]:
    records: list[dict[str, Any]] = []
    step = max(1, len(tasks) // 10)

    def note(i: int) -> None:
        if (i + 1) % step == 0 or i + 1 == len(tasks):
            log.say(f"    {i + 1}/{len(tasks)} trials relocalized ({log.elapsed():.0f} s)")

    # A worker costs a few seconds of start-up (torch, the model): not worth it for a handful.
    jobs = min(jobs, max(1, len(tasks) // 8))
    log.say(f"    {len(tasks)} relocalizations on {jobs} worker process{'es' if jobs > 1 else ''}")
    if jobs <= 1:
        for i, t in enumerate(tasks):
            records.append(reloc_task(t))
            note(i)
        return records
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: the parent has torch (and its thread pool) loaded; forking that is unsafe.
    ctx = mp.get_context("spawn")
    threads = max(1, (os.cpu_count() or 1) // jobs)
    with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=worker_init, initargs=(threads,)) as ex:
        futs = [ex.submit(reloc_task, t) for t in tasks]
        for i, f in enumerate(as_completed(futs)):
            records.append(f.result())
            note(i)
    return records


def _stats(vals: list[float | None]) -> dict[str, float]:
    v = [float(x) for x in vals if x is not None and math.isfinite(float(x))]
    if not v:
        return {"mean": math.nan, "median": math.nan, "min": math.nan, "max": math.nan, "n": 0}
    s = sorted(v)
    mid = len(s) // 2
    med = s[mid] if len(s) % 2 else 0.5 * (s[mid - 1] + s[mid])
    return {"mean": sum(v) / len(v), "median": med, "min": s[0], "max": s[-1], "n": len(v)}


def summarize_group(g: Group) -> dict[str, Any]:
    """Headline numbers of a group: per env and pooled."""
    out: dict[str, Any] = {"world": g.world, "config": g.config, "mode": g.mode, "particles": g.particles}
    for env in (*ENVS, "all"):
        sel = [r for r in g.metrics if env == "all" or r.env == env]
        # A trial that raised counts as a failure (its env is in its name: trial_NN_<env>).
        failed = sum(1 for e in g.errors if env == "all" or e.split(":", 1)[0].endswith(env))
        n = len(sel) + failed
        out[env] = {
            "runs": n,
            "failed_runs": failed,
            "success_pct": 100.0 * sum(bool(r.success) for r in sel) / n if n else math.nan,
            "converged_pct": 100.0 * sum(bool(r.converged) for r in sel) / n if n else math.nan,
            "initial_m": _stats([r.initial_error_m for r in sel]),
            "centre_m": _stats(
                [v for k, vals in g.centre_m.items() if env == "all" or k == env for v in vals]
            ),
            "initial_yaw_deg": _stats([r.initial_yaw_error_deg for r in sel]),
            "final_m": _stats([r.final_error_m for r in sel]),
            "final_yaw_deg": _stats([r.final_yaw_error_deg for r in sel]),
            "ttc_s": _stats([r.time_to_converge_s for r in sel]),
        }
    out["wall_s_per_run"] = _stats(g.wall_s)
    out["errors"] = list(g.errors)
    return out


def check_targets(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 5's targets against the lab/default/vpr summary."""
    values = {
        "success_pct": summary["all"]["success_pct"],
        "final_mean_static_m": summary["static"]["final_m"]["mean"],
        "initial_mean_m": summary["all"]["initial_m"]["mean"],
        "initial_yaw_median_deg": summary["all"]["initial_yaw_deg"]["median"],
    }
    rows = []
    for key, label, bound, sense in TARGETS:
        v = values[key]
        ok = math.isfinite(v) and (v >= bound if sense == ">=" else v <= bound)
        rows.append({"key": key, "label": label, "value": v, "target": f"{sense} {bound:g}", "met": bool(ok)})
    return rows


def write_group_tables(
    groups: dict[tuple[str, str, str], Group], out: Path, labels: dict[str, str]
) -> dict[str, Any]:
    """Table 5.1 per (world, config, mode) and the vpr-vs-global comparison per (world, config)."""
    from vprtool.core.metrics import comparison_table, mode_label, table51
    from vprtool.report.tables import table_json, table_markdown, write_table

    tdir = out / "tables"
    tdir.mkdir(parents=True, exist_ok=True)
    docs: dict[str, Any] = {}
    for (world, cname, mode), g in groups.items():
        if not g.metrics:
            continue
        title = f"Table 5.1 — {world}, {cname} ({labels.get(cname, cname)}), {mode_label(mode)}"
        tab = table51(g.metrics, title=title)
        stem = f"table51_{world}_{cname}_{mode}"
        write_table(tab, tdir, stem, caption="Results of the tests on relocalization phase (simulation)")
        docs[stem] = table_json(tab)
        print(f"\n### {title}\n")
        print(table_markdown(tab))
    pairs = sorted({(w, c) for (w, c, _m) in groups})
    for world, cname in pairs:
        runs = [r for (w, c, _m), g in groups.items() if (w, c) == (world, cname) for r in g.metrics]
        modes = [m for m in MODES if (world, cname, m) in groups and groups[(world, cname, m)].metrics]
        if len(modes) < 2:
            continue
        tab = comparison_table(runs, modes, title=f"Comparison (Fig. 5.13) — {world}, {cname}")
        stem = f"comparison_{world}_{cname}"
        write_table(tab, tdir, stem)
        docs[stem] = table_json(tab)
        print(f"\n### {tab.title}\n")
        print(table_markdown(tab))
    return docs


def _f(v: float, d: int) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.{d}f}"


def summary_markdown(summaries: list[dict[str, Any]], labels: dict[str, str]) -> str:
    """The summary beside the thesis' own Table 5.1 (static / dynamic in each cell)."""
    head = (
        "| World | Config | Mode | Success % (S / D) | Initial mean m (S / D) | Cluster centre mean m (S / D) "
        "| Final mean m (S / D) | Initial yaw median ° | Converge mean s | Runs | Wall s/run |\n"
        "|:--|:--|:--|--:|--:|--:|--:|--:|--:|--:|--:|\n"
    )
    t = THESIS_TABLE
    rows = [
        f"| thesis (real lab, Vicon) | thesis | VPR + PF | {t['success_pct'][0]:.0f} / {t['success_pct'][1]:.0f} "
        f"| {t['initial_mean_m'][0]:.3f} / {t['initial_mean_m'][1]:.3f} | – "
        f"| {t['final_mean_m'][0]:.3f} / {t['final_mean_m'][1]:.3f} | – | – | 10 positions | – |"
    ]
    for s in summaries:
        st, dy, al = s["static"], s["dynamic"], s["all"]
        init = (
            f"{_f(st['initial_m']['mean'], 3)} / {_f(dy['initial_m']['mean'], 3)}"
            if s["mode"] == "vpr"
            else "–"
        )
        centre = (
            f"{_f(st['centre_m']['mean'], 3)} / {_f(dy['centre_m']['mean'], 3)}"
            if s["mode"] == "vpr"
            else "–"
        )
        yaw = _f(al["initial_yaw_deg"]["median"], 1) if s["mode"] == "vpr" else "–"
        rows.append(
            f"| {s['world']} | {s['config']} | {s['mode']} "
            f"| {_f(st['success_pct'], 1)} / {_f(dy['success_pct'], 1)} | {init} | {centre} "
            f"| {_f(st['final_m']['mean'], 3)} / {_f(dy['final_m']['mean'], 3)} | {yaw} "
            f"| {_f(al['ttc_s']['mean'], 2)} | {al['runs']} | {_f(s['wall_s_per_run']['mean'], 2)} |"
        )
    notes = [f"- `{k}`: {v}" for k, v in labels.items()]
    notes.append(
        "- Success = converged and final error ≤ 0.5 m and ≤ 15° (the thesis counted 'good convergence'). "
        "Simulation ground truth is exact; the thesis' was Vicon in a real lab."
    )
    notes.append("- vpr and global modes use the same particle count (filter.particles of the config).")
    notes.append(
        "- Initial = the VPR estimate that seeds the filter (default config: cluster + scan check); "
        "cluster centre = the same hypothesis from retrieval + DBSCAN alone, before the scan check "
        "(thesis config: the two are the same)."
    )
    return head + "\n".join(rows) + "\n\n" + "\n".join(notes) + "\n"


# =========================================================================== part 2


def recall_at_k(ranked: Any, gt: list[set[int]], ks: tuple[int, ...] = (1, 5, 10)) -> dict[int, float]:
    """Fraction of queries (%) whose top-k ranked references hold a correct one.

    ``ranked``: (n_queries, >= max(ks)) reference indices, best first; ``gt[i]``: the correct
    reference indices of query i (a query with none counts as a miss).
    """
    out = {}
    for k in ks:
        hits = sum(1 for i, g in enumerate(gt) if g & {int(v) for v in ranked[i][:k]})
        out[k] = 100.0 * hits / len(gt) if gt else math.nan
    return out


def load_corridor(root: Path, limit: int | None = None) -> tuple[list[Any], list[Any], list[set[int]]]:
    """Reference images, query images (RGB uint8) and per-query correct reference indices."""
    import cv2

    def read(folder: Path) -> list[Any]:
        files = sorted(folder.glob("*.jpg"))[: limit or None]
        imgs = []
        for f in files:
            bgr = cv2.imread(str(f), cv2.IMREAD_COLOR)
            if bgr is None:
                raise RuntimeError(f"cannot decode {f}")
            imgs.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        return imgs

    refs, queries = read(root / "ref"), read(root / "query")
    gt: list[set[int]] = [set() for _ in queries]
    for line in (root / "ground_truth.csv").read_text().splitlines()[1:]:
        if not line.strip():
            continue
        q, matches = line.split(",", 1)
        qi = int(q)
        if qi < len(queries):
            gt[qi] = {int(v) for v in matches.split() if int(v) < len(refs)}
    return refs, queries, gt


def run_recall(plan: Plan, fresh: bool, log: Log) -> dict[str, Any]:
    import numpy as np

    from vprtool.core.retrieval import top_n
    from vprtool.errors import ModelError
    from vprtool.models import embed_images, load_backbone

    root = DATASETS / "corridor"
    if not (root / "ground_truth.csv").exists():
        return {"skipped": f"{root} not found (the real data sets live in ../shared/datasets)"}
    refs, queries, gt = load_corridor(root, plan.recall_limit)
    ks = (1, 5, 10)
    rows = []
    for name, weights in plan.recall_backbones:
        tag = "random" if weights == "random" else "imagenet"
        with log.stage(f"recall corridor {name} ({tag})", "recall") as st:
            try:
                bb = load_backbone(name, weights, "cpu")
            except ModelError as e:
                log.say(f"    skipped {name} ({tag}): {e}")
                rows.append({"backbone": name, "weights": tag, "skipped": str(e)})
                continue
            # Descriptors are a pure function of the weights, the model code and the images:
            # cached, so a rerun re-scores without re-embedding 222 images per backbone.
            ck = content_key([name, bb.weights_sha256, source_hash(DB_SOURCES), plan.recall_limit, str(root)])
            cfile = cache_dir("recall") / f"corridor-{name}-{tag}-{ck}.npz"
            t = time.perf_counter()
            if cfile.exists() and not fresh:
                with np.load(cfile) as z:
                    r, q = z["refs"], z["queries"]
                st.note = "descriptors reused from the cache"
            else:
                r = embed_images(bb, refs, 16)
                q = embed_images(bb, queries, 16)
                np.savez(cfile, refs=r, queries=q)
            embed_s = time.perf_counter() - t
            for metric in ("euclidean", "cosine"):
                m = top_n(np.asarray(q), np.asarray(r), max(ks), metric)
                ranked = m.db_idx.reshape(len(queries), -1)
                rec = recall_at_k(ranked, gt, ks)
                rows.append(
                    {
                        "backbone": name,
                        "weights": tag,
                        "weights_sha256": getattr(bb, "weights_sha256", ""),
                        "metric": metric,
                        "dim": int(bb.dim),
                        **{f"recall@{k}": v for k, v in rec.items()},
                        "embed_s": embed_s,
                        "images": len(refs) + len(queries),
                    }
                )
    return {
        "dataset": "VPR-Bench Corridor (Milford, IJRR 2013)",
        "references": len(refs),
        "queries": len(queries),
        "rows": rows,
    }


def recall_markdown(rec: dict[str, Any]) -> str:
    if "rows" not in rec:
        return f"Corridor recall skipped: {rec.get('skipped', '?')}\n"
    lines = [
        f"Place recognition on {rec['dataset']}: {rec['references']} references, {rec['queries']} queries.\n",
        "| Backbone | Weights | Metric | Dim | R@1 % | R@5 % | R@10 % |",
        "|:--|:--|:--|--:|--:|--:|--:|",
    ]
    for r in rec["rows"]:
        if "skipped" in r:
            lines.append(f"| {r['backbone']} | {r['weights']} | – | – | skipped: {r['skipped'][:60]} | | |")
            continue
        lines.append(
            f"| {r['backbone']} | {r['weights']} | {r['metric']} | {r['dim']} "
            f"| {r['recall@1']:.1f} | {r['recall@5']:.1f} | {r['recall@10']:.1f} |"
        )
    return "\n".join(lines) + "\n"


# =========================================================================== part 3


def run_carmen(plan: Plan, out: Path, log: Log) -> dict[str, Any]:
    """Run ``carmen_global.py`` in a subprocess and pass its RESULT lines through.

    A full accuracy run must fit in 30 minutes: the full CARMEN benchmark runs only when at
    least 10 minutes of that budget are left, else its ``--quick`` variant (said in the output).
    """
    script = BENCH_DIR / "carmen_global.py"
    if not script.exists():
        return {"skipped": "benchmarks/carmen_global.py is not there yet (issue 7)"}
    left = BUDGET_S - log.elapsed()
    quick = plan.label in ("quick", "smoke") or left < 600
    cmd = (
        [sys.executable, str(script)] + (["--quick"] if quick else []) + ["--json", str(out / "carmen.json")]
    )
    note = ""
    if quick and plan.label not in ("quick", "smoke"):
        note = f"--quick: {max(0.0, left):.0f} s of the {BUDGET_S:.0f} s budget left"
        log.say(f"    carmen_global.py {note}")
    with log.stage("carmen_global.py (real laser logs)", "carmen"):
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=1200)
        except subprocess.TimeoutExpired:
            return {"command": " ".join(cmd), "skipped": "timed out after 1200 s", "lines": []}
    (out / "carmen_output.txt").write_text(p.stdout + ("\n--- stderr ---\n" + p.stderr if p.stderr else ""))
    res = results_in(p.stdout)
    doc = {
        "command": " ".join(cmd),
        "note": note,
        "returncode": p.returncode,
        "results": [
            {"name": r.name, **{k: {"value": v, "unit": u} for k, (v, u) in r.fields.items()}} for r in res
        ],
        "lines": [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")],
    }
    if p.returncode != 0:
        log.say(f"    carmen_global.py exited {p.returncode}: {p.stderr.strip().splitlines()[-1:]}")
    return doc


# =========================================================================== main


def result_lines(
    summaries: list[dict[str, Any]], recall: dict[str, Any], carmen: dict[str, Any]
) -> list[str]:
    lines: list[str] = []
    order = sorted(
        summaries,
        key=lambda s: (
            (s["world"], s["config"], s["mode"]) != ("lab", "default", "vpr"),
            WORLDS.index(s["world"]),
            CONFIGS.index(s["config"]),
            MODES.index(s["mode"]),
        ),
    )
    for s in order:
        p = f"{s['world']}_{s['config']}_{s['mode']}"
        al = s["all"]
        lines.append(value_line(f"{p}_success", al["success_pct"], "%"))
        if s["mode"] == "vpr":
            lines.append(value_line(f"{p}_initial_mean", al["initial_m"]["mean"], "m"))
            lines.append(value_line(f"{p}_cluster_centre_mean", al["centre_m"]["mean"], "m"))
            lines.append(value_line(f"{p}_initial_yaw_median", al["initial_yaw_deg"]["median"], "deg"))
        lines.append(value_line(f"{p}_final_mean", al["final_m"]["mean"], "m"))
        lines.append(value_line(f"{p}_converge_mean", al["ttc_s"]["mean"], "s"))
    # Issue 5: VPR seeding must beat global MCL with the same particles (percentage points).
    by = {(s["world"], s["config"], s["mode"]): s for s in summaries}
    for world in WORLDS:
        for cname in CONFIGS:
            v, g = by.get((world, cname, "vpr")), by.get((world, cname, "global"))
            if v and g:
                gain = v["all"]["success_pct"] - g["all"]["success_pct"]
                lines.append(value_line(f"{world}_{cname}_vpr_minus_global_success", gain, "pp"))
    for r in recall.get("rows", []):
        if "skipped" in r:
            continue
        tag = f"corridor_{r['backbone'].replace('-', '')}_{r['weights']}_{r['metric']}"
        for k in (1, 5, 10):
            lines.append(value_line(f"{tag}_r{k}", r[f"recall@{k}"], "%"))
    lines += carmen.get("lines", [])
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="lab only, 1 seed, 5 positions (~3 min)")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "accuracy", help="results folder")
    ap.add_argument("--fresh", action="store_true", help="re-simulate and rebuild databases even when cached")
    ap.add_argument("--worlds", help=f"comma list of {', '.join(WORLDS)}")
    ap.add_argument("--seeds", help="comma list of seeds (default 0,1,2)")
    ap.add_argument("--trials", type=int, help="kidnap positions per world (default 10)")
    ap.add_argument("--env", default="both", choices=["static", "dynamic", "both"])
    ap.add_argument("--configs", help=f"comma list of {', '.join(CONFIGS)}")
    ap.add_argument("--modes", help=f"comma list of {', '.join(MODES)}")
    ap.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="config override for every config (repeatable)"
    )
    ap.add_argument(
        "--resnet50-weights", help="ResNet-50 ImageNet weights file: the thesis config then uses them"
    )
    ap.add_argument(
        "--seed-scope",
        default="auto",
        choices=["auto", "sim", "reloc"],
        help="sim: each seed simulates its own data set (world textures, noise, positions); "
        "reloc: one data set per world, the seeds vary only the filter's randomness; "
        "auto (default): sim for lab, reloc for office and willow",
    )
    ap.add_argument(
        "--jobs",
        type=int,
        default=min(4, os.cpu_count() or 1),
        help="worker processes for the relocalizations (default: cores, at most 4)",
    )
    ap.add_argument("--no-recall", action="store_true", help="skip the Corridor recall part")
    ap.add_argument("--no-protocol", action="store_true", help="skip the simulation part (Table 5.1)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument(
        "--carmen",
        dest="carmen",
        action="store_true",
        default=None,
        help="run carmen_global.py (default: full runs)",
    )
    g.add_argument("--no-carmen", dest="carmen", action="store_false")
    args = ap.parse_args()

    os.environ.setdefault("VPRTOOL_OFFLINE", "1")  # never wait on a download probe in a benchmark
    plan = make_plan(args)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    log = Log()

    import torch  # noqa: F401  (so machine_info reports torch threads)

    from vprtool.errors import VprError

    info = machine_info()
    log.say(machine_line(info))
    log.say(
        f"plan ({plan.label}): worlds {','.join(plan.worlds)}; seeds {plan.seeds}; {plan.trials} positions × "
        f"{plan.env}; configs {','.join(plan.configs)}; modes {','.join(plan.modes)}; seed scope {plan.seed_scope}; "
        f"up to {max(1, args.jobs)} worker process(es)"
    )
    if "thesis" in plan.configs:
        log.say(
            f"thesis config: {THESIS_BACKBONE_NOTE if not plan.resnet50_weights else 'ResNet-50 weights given'}"
        )

    errors: list[str] = []
    proto: dict[str, Any] = {"groups": {}, "labels": {}, "cache_hits": [], "eval_dirs": []}
    try:
        if not args.no_protocol:
            proto = run_protocol(plan, out, args.fresh, max(1, args.jobs), log)
    except ImportError as e:
        errors.append(f"protocol: a pipeline module is missing ({e}); the simulation part did not run")
        log.say(f"ERROR: {errors[-1]}")
    except VprError as e:
        errors.append(f"protocol: {type(e).__name__}: {e}")
        log.say(f"ERROR: {errors[-1]}")
    groups: dict[tuple[str, str, str], Group] = proto["groups"]
    summaries = [summarize_group(g) for g in groups.values() if g.metrics or g.errors]
    table_docs = write_group_tables(groups, out, proto["labels"]) if summaries else {}
    targets: list[dict[str, Any]] = []
    for s in summaries:
        if (s["world"], s["config"], s["mode"]) == ("lab", "default", "vpr"):
            targets = check_targets(s)

    recall = run_recall(plan, args.fresh, log) if plan.recall_backbones else {"skipped": "--no-recall"}
    carmen = run_carmen(plan, out, log) if plan.carmen else {"skipped": "not asked for (--carmen)"}

    md = "# Accuracy summary\n\n" + machine_line(info) + "\n\n"
    if summaries:
        md += "## Relocalization in simulation beside the thesis' Table 5.1\n\n"
        md += summary_markdown(summaries, proto["labels"]) + "\n"
    if targets:
        md += (
            "## Issue-5 targets (lab, default, vpr)\n\n| Target | Value | Bound | Met |\n|:--|--:|--:|:--|\n"
        )
        md += "".join(
            f"| {t['label']} | {_f(t['value'], 3)} | {t['target']} | {'yes' if t['met'] else 'NO'} |\n"
            for t in targets
        )
        md += "\n"
    md += "## Place recognition on real images\n\n" + recall_markdown(recall) + "\n"
    if carmen.get("lines"):
        md += "## Real laser logs (carmen_global.py)\n\n```\n" + "\n".join(carmen["lines"]) + "\n```\n"
    elif "skipped" in carmen:
        md += f"Real laser logs: {carmen['skipped']}\n"
    (out / "summary.md").write_text(md)
    print("\n" + md)

    lines = result_lines(summaries, recall, carmen)
    total = log.elapsed()
    write_json(
        out / "results.json",
        {
            "plan": plan.to_dict(),
            "machine": info,
            "config_labels": proto["labels"],
            "thesis_table51": THESIS_TABLE,
            "summaries": summaries,
            "targets_issue5": targets,
            "tables": table_docs,
            "recall": recall,
            "carmen": carmen,
            "cache_hits": proto["cache_hits"],
            "eval_dirs": proto["eval_dirs"],
            "seconds": {**log.seconds, "total": total},
            "errors": errors,
            "result_lines": lines,
        },
    )
    log.say(
        f"results: {out / 'results.json'}; total {total:.0f} s ({', '.join(f'{k} {v:.0f} s' for k, v in log.seconds.items())})"
    )
    if plan.label == "full":
        fit = "within" if total <= BUDGET_S else "OVER"
        log.say(
            f"full run: {total:.0f} s, {fit} the {BUDGET_S:.0f} s budget (cached parts excluded: see below)"
        )
    if proto["cache_hits"]:
        log.say(f"reused from {cache_dir()}: {', '.join(proto['cache_hits'])} (--fresh rebuilds)")
    for line in lines:
        print(line)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
