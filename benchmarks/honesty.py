"""Honesty: does ``vprtool relocalize`` know when it does not know? (issue 13)

For each world (``lab``, ``office``, ``willow``, ``procedural``) × seed × kidnap position ×
static/dynamic and each mode (``vpr``, ``global``, and ``scan`` when
``vprtool.pipeline.relocalize.MODES`` has it), default config: simulate the data set (cached),
build the image database (cached), relocalize every trial, and score each run against the
simulator's ground truth at the time its ``final_pose`` refers to:

- **success**: status ``converged`` and within 0.5 m / 15° of the truth;
- **confident wrong**: status ``converged`` and outside those bounds (the failure that matters);
- **ambiguous**: status ``ambiguous`` (the run names no answer: honest);
- **failed**: status ``failed``, or the run raised an error.

``status`` comes from ``result.json``; a result without one (older code) counts as
``converged`` when its ``converged`` is true, else ``failed``. Procedural trials carry the
room they were kidnapped into (manifest ``trials[].place``): the tables also split the
outcomes by whether that room has a twin (a room identical in geometry and appearance, where
``ambiguous`` is the only right answer) and say how many confident-wrong runs landed in a twin.

Seeds: each seed is its own simulated data set (new textures, positions, people; for
``procedural`` a new floor plan). ``--seeds N`` (default 3): seeds 0, 1, 2 for lab/office/willow
and 100, 101, 102 for procedural (no test uses those); ``--seed-list`` names them instead. ``--final``: held-out seeds 900, 901, ...
for every world — for the final measurement only; do not tune on them.

    python benchmarks/honesty.py --quick                  # lab + procedural, 1 seed, 3 positions
    python benchmarks/honesty.py --worlds office,procedural --seeds 1 --positions 10
    python benchmarks/honesty.py --worlds procedural --seed-list 101,102
    python benchmarks/honesty.py                          # all worlds, 3 seeds, 10 positions
    python benchmarks/honesty.py --final                  # the held-out seeds

Data sets always hold 10 positions (``--positions`` above 10: that many) and the first
``--positions`` are relocalized, so quick and full runs share the cache
(``benchmarks/.cache/{sim,db}``, keyed like ``accuracy.py``'s; ``--fresh`` rebuilds).
Relocalizations are always recomputed. Written to ``--out`` (default ``out/honesty``):
``results.json`` (every run's outcome and the tables), ``summary.md``, ``runs/``.
``--compare OLD/results.json`` puts every number beside an earlier run's (e.g. today's code).

RESULT lines: first ``honesty_vpr_worst_confident_wrong`` (the worst confident-wrong rate over
the worlds, vpr mode); then per world and mode ``honesty_<world>_<mode>_confident_wrong``,
``_success``, ``_ambiguous`` (% of runs).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from _common import (
    ROOT,
    WORKER_CACHE,
    cache_dir,
    cached_map,
    machine_info,
    machine_line,
    sim_database,
    sim_dataset,
    smoke,
    value_line,
    worker_init,
    write_json,
)

WORLDS = ("lab", "office", "willow", "procedural")
ENVS = ("static", "dynamic")
OUTCOMES = ("success", "confident_wrong", "ambiguous", "failed")
#: The subsets a group may have besides all/static/dynamic: kidnap room with or without a twin
#: (procedural), and kidnap place where a spin finds database views for at least
#: outcome.coverage_min of its turn or not (every world with a database).
SUBSETS = ("twin_room", "distinct_room", "spin_covered", "spin_thin")
POS_TOL_M = 0.5
YAW_TOL_DEG = 15.0
SIM_POSITIONS = 10  # every data set holds at least this many positions (shared cache)
PROCEDURAL_SEED0 = 100  # procedural seeds for development runs: no test ever sees them
FINAL_SEED0 = 900  # held-out seeds, --final only
TARGETS = {"confident_wrong_max_pct": 2.0, "success_min_pct": {"lab": 98.0, "willow": 95.0, "office": 90.0}}


# =========================================================================== plan


def available_modes() -> list[str]:
    """The relocalize modes this checkout has, in benchmark order (scan only where it exists)."""
    from vprtool.pipeline.relocalize import MODES

    return [m for m in ("vpr", "global", "scan") if m in MODES]


def seeds_for(world: str, n: int, final: bool, explicit: str | None = None) -> list[int]:
    """Seeds of one world: ``explicit`` (``"101,102"``) as given, else ``n`` from the world's base."""
    if explicit:
        return [int(s) for s in explicit.split(",") if s.strip()]
    if n < 1:
        raise SystemExit("--seeds: give a count >= 1 (or --seed-list with the seeds themselves)")
    base = FINAL_SEED0 if final else PROCEDURAL_SEED0 if world == "procedural" else 0
    return list(range(base, base + n))


def make_plan(args: argparse.Namespace) -> dict[str, Any]:
    quick = args.quick or smoke()
    # Smoke (tests/test_benchmarks.py): the new world only, one position, a short mapping run.
    worlds = ["procedural"] if smoke() else ["lab", "procedural"] if quick else list(WORLDS)
    n_seeds = 1 if quick else 3
    positions = 1 if smoke() else 3 if quick else 10
    if args.worlds:
        worlds = [w.strip() for w in args.worlds.split(",") if w.strip()]
        bad = [w for w in worlds if w not in WORLDS]
        if bad or not worlds:
            raise SystemExit(f"--worlds: {', '.join(bad) or 'nothing'} not in {', '.join(WORLDS)}")
    if args.seeds:
        n_seeds = int(args.seeds)
    if args.positions:
        positions = int(args.positions)
    have = available_modes()
    modes = have
    if args.modes:
        modes = [m.strip() for m in args.modes.split(",") if m.strip()]
        bad = [m for m in modes if m not in have]
        if bad or not modes:
            raise SystemExit(
                f"--modes: {', '.join(bad) or 'nothing'} not in this checkout's {', '.join(have)}"
            )
    label = "final" if args.final else "smoke" if smoke() else "quick" if quick else "full"
    if args.worlds or args.seeds or args.seed_list or args.positions:
        label += "-custom"
    return {
        "worlds": worlds,
        "seeds": {w: seeds_for(w, n_seeds, args.final, args.seed_list) for w in worlds},
        "positions": positions,
        "sim_positions": positions if smoke() else max(positions, SIM_POSITIONS),
        "modes": modes,
        "overrides": list(args.set or []),
        "label": label,
    }


# =========================================================================== relocalize


def reloc_task(task: dict[str, Any]) -> dict[str, Any]:
    """Relocalize one trial bag (in a worker process or inline); returns a small record."""
    from vprtool.errors import VprError
    from vprtool.pipeline.relocalize import BagJob, load_vpr, relocalize_bag

    cfg = task["cfg"]
    grid = cached_map(task["map"])
    vpr = None
    if task["db"] is not None:
        vpr = WORKER_CACHE.get(("vpr", task["db"]))
        if vpr is None:
            vpr = WORKER_CACHE[("vpr", task["db"])] = load_vpr(Path(task["db"]), cfg)
    t = time.perf_counter()
    rec = {k: task[k] for k in ("world", "seed", "mode", "name", "run_dir")}
    try:
        relocalize_bag(
            BagJob(task["name"], Path(task["bag"])),
            grid,
            task["mode"],
            cfg,
            vpr,
            Path(task["run_dir"]),
            plots=False,
        )
    except VprError as e:  # counted as failed, with the reason
        rec["error"] = f"{type(e).__name__}: {e}"
    rec["wall_s"] = time.perf_counter() - t
    return rec


def run_tasks(tasks: list[dict[str, Any]], jobs: int) -> list[dict[str, Any]]:
    records: list[dict[str, Any]] = []
    step = max(1, len(tasks) // 10)
    t0 = time.perf_counter()

    def note(i: int) -> None:
        if (i + 1) % step == 0 or i + 1 == len(tasks):
            print(f"    {i + 1}/{len(tasks)} relocalized ({time.perf_counter() - t0:.0f} s)", flush=True)

    jobs = min(jobs, max(1, len(tasks) // 8))  # a worker costs seconds to start (torch, model)
    if jobs <= 1:
        for i, t in enumerate(tasks):
            records.append(reloc_task(t))
            note(i)
        return records
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")  # the parent has torch loaded: forking it is unsafe
    threads = max(1, (os.cpu_count() or 1) // jobs)
    with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=worker_init, initargs=(threads,)) as ex:
        futs = [ex.submit(reloc_task, t) for t in tasks]
        for i, f in enumerate(as_completed(futs)):
            records.append(f.result())
            note(i)
    return records


# =========================================================================== scoring


def status_of(res: dict[str, Any]) -> str:
    """``result.json``'s status; results from before issue 13 have only ``converged``."""
    s = res.get("status")
    if s in ("converged", "ambiguous", "failed"):
        return str(s)
    return "converged" if res.get("converged") else "failed"


def _wrap_deg(a: float) -> float:
    return abs((a + 180.0) % 360.0 - 180.0)


def score_run(res: dict[str, Any], truth: Any, bag_start_ns: int) -> dict[str, Any]:
    """Outcome of one result against the true map-frame trajectory (``truth``: a Trajectory).

    The error is taken at the time ``final_pose.t_s`` (s from the bag's first message) refers
    to. Only a converged run can succeed or be confidently wrong.
    """
    status = status_of(res)
    fp = res.get("final_pose")
    out: dict[str, Any] = {"status": status, "error_m": None, "yaw_error_deg": None}
    if fp is not None:
        t_ns = bag_start_ns + int(round(float(fp["t_s"]) * 1e9))
        gt = truth.interpolate([t_ns], tolerance_ns=200_000_000)[0]
        out["error_m"] = math.hypot(float(fp["x"]) - gt[0], float(fp["y"]) - gt[1])
        out["yaw_error_deg"] = _wrap_deg(math.degrees(float(fp["yaw"]) - gt[2]))
    if status != "converged":
        out["outcome"] = status
    elif out["error_m"] is not None and out["error_m"] <= POS_TOL_M and out["yaw_error_deg"] <= YAW_TOL_DEG:
        out["outcome"] = "success"
    else:
        out["outcome"] = "confident_wrong"
    out["n_candidates"] = len(res.get("candidates") or [])
    return out


def score_records(
    records: list[dict[str, Any]],
    manifests: dict[tuple[str, int], Path],
    world_places: dict[tuple[str, int], Any],
    coverages: dict[tuple[str, int], Any] | None = None,
    spin_views: dict[tuple[str, int], tuple[Any, Any, Any]] | None = None,
) -> list[dict[str, Any]]:
    """One row per run: outcome, errors, status, time, the kidnap room (procedural), and
    (``coverages``: the data set's database spin coverage, vprtool.core.coverage) the share
    of a turn with database views where the robot truly stands: computed at that very point
    from ``spin_views`` (map, database poses, config) as the judge computes it, else read off
    the coverage lattice (0.25 m apart: near the edge of a view radius the nearest lattice
    point can say 0 where the point itself has views for the whole turn)."""
    import math

    from vprtool.core.coverage import heading_coverage
    from vprtool.io.groundtruth import read_trajectory

    truths: dict[tuple[str, int, str], Any] = {}
    trial_info: dict[tuple[str, int, str], dict[str, Any]] = {}
    for (world, seed), mpath in manifests.items():
        m = json.loads(mpath.read_text())
        for t in m["trials"]:
            trial_info[(world, seed, t["name"])] = t
    rows = []
    for rec in records:
        key = (rec["world"], rec["seed"], rec["name"])
        info = trial_info[key]
        row: dict[str, Any] = {
            "world": rec["world"],
            "seed": rec["seed"],
            "mode": rec["mode"],
            "name": rec["name"],
            "env": info["env"],
            "position": info.get("position"),
            "wall_s": rec["wall_s"],
            "place": info.get("place"),
        }
        res_path = Path(rec["run_dir"]) / rec["name"] / "result.json"
        if "error" in rec or not res_path.exists():
            row.update(outcome="failed", status="error", error=rec.get("error", "no result.json"))
            rows.append(row)
            continue
        res = json.loads(res_path.read_text())
        if key not in truths:
            mdir = manifests[(rec["world"], rec["seed"])].parent
            truths[key] = read_trajectory(mdir / "truth" / "trajectories" / f"{rec['name']}.csv")
        start = res.get("bag_start_ns")
        if start is None:
            from vprtool.io.bags import open_bag

            with open_bag(manifests[(rec["world"], rec["seed"])].parent / info["bag"]) as b:
                start = int(b.start_ns)
        row.update(score_run(res, truths[key], int(start)))
        cov = (coverages or {}).get((rec["world"], rec["seed"]))
        if cov is not None:
            # Where the robot stands after the kidnap: the truth at the end of the bag's spin.
            at = truths[key].interpolate([truths[key].end_ns])[0]
            views = (spin_views or {}).get((rec["world"], rec["seed"]))
            if views is not None:
                grid, db_poses, o = views[0], views[1], views[2].outcome
                share = heading_coverage(
                    grid, db_poses, at[None, :2], o.view_radius, math.radians(o.view_yaw_deg), o.view_sight
                )
                row["spin_coverage"] = float(share[0])
            else:
                row["spin_coverage"] = float(cov.at(at[None, :2])[0])
            row["spin_covered"] = row["spin_coverage"] >= cov.need
        row["timings"] = {
            k: float(v) for k, v in (res.get("timings") or {}).items() if isinstance(v, (int, float))
        }
        # Procedural: did a confident answer land in another room, and was it the kidnap room's twin?
        places = world_places.get((rec["world"], rec["seed"]))
        if places is not None and row["place"] and res.get("final_pose"):
            fp = res["final_pose"]
            landed = next((p for p in places if p.contains([[fp["x"], fp["y"]]])[0]), None)
            row["landed_in"] = landed.id if landed is not None else None
            row["landed_in_twin"] = landed is not None and landed.id in row["place"]["twin_of"]
        rows.append(row)
    return rows


def _pct(n: int, d: int) -> float:
    return 100.0 * n / d if d else math.nan


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Outcome rates (% of runs), median time and per-stage median times of a set of runs."""
    n = len(rows)
    out: dict[str, Any] = {"runs": n}
    for o in OUTCOMES:
        k = sum(r["outcome"] == o for r in rows)
        out[o] = k
        out[f"{o}_pct"] = _pct(k, n)
    times = [r["timings"]["total_s"] for r in rows if "total_s" in r.get("timings", {})]
    out["median_s"] = statistics.median(times) if times else math.nan
    out["max_s"] = max(times) if times else math.nan
    stages = sorted({k for r in rows for k in r.get("timings", {}) if k != "total_s"})
    out["stage_median_s"] = {
        k: statistics.median([r["timings"][k] for r in rows if k in r.get("timings", {})]) for k in stages
    }
    wrong = [r["error_m"] for r in rows if r["outcome"] == "confident_wrong" and r.get("error_m") is not None]
    out["confident_wrong_error_m"] = (
        {"median": statistics.median(wrong), "max": max(wrong)} if wrong else None
    )
    out["errors"] = [f"s{r['seed']}/{r['name']}: {r['error']}" for r in rows if "error" in r]
    return out


def tables(
    rows: list[dict[str, Any]], plan: dict[str, Any], coverages: dict[tuple[str, int], Any] | None = None
) -> dict[str, Any]:
    """Per (world, mode): all runs, per env, and (procedural) split by kidnap room with / without twin."""
    groups: dict[str, Any] = {}
    coverages = coverages or {}
    for world in plan["worlds"]:
        for mode in plan["modes"]:
            sel = [r for r in rows if r["world"] == world and r["mode"] == mode]
            if not sel:
                continue
            g = {"world": world, "mode": mode, "all": summarize(sel)}
            for env in ENVS:
                g[env] = summarize([r for r in sel if r["env"] == env])
            ready = [f"{100 * c.ready:.0f} %" for (w, _), c in sorted(coverages.items()) if w == world]
            if ready:
                g["spin_coverage_ready"] = " / ".join(ready)
            if any("spin_covered" in r for r in sel):
                g["spin_covered"] = summarize([r for r in sel if r.get("spin_covered") is True])
                g["spin_thin"] = summarize([r for r in sel if r.get("spin_covered") is False])
            if any(r.get("place") for r in sel):
                tw = [r for r in sel if r.get("place") and r["place"]["twin_of"]]
                nt = [r for r in sel if r.get("place") and not r["place"]["twin_of"]]
                g["twin_room"] = summarize(tw)
                g["distinct_room"] = summarize(nt)
                g["confident_wrong_in_twin"] = sum(
                    r["outcome"] == "confident_wrong" and bool(r.get("landed_in_twin")) for r in sel
                )
            groups[f"{world}/{mode}"] = g
    return groups


# =========================================================================== output


def _f(v: float | None, d: int = 1) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{d}f}"


def table_lines(groups: dict[str, Any]) -> list[str]:
    head = "| world | mode | subset | runs | success % | confident wrong % | ambiguous % | failed % | median s | max s |"
    lines = [head, "|" + "---|" * 10]
    for g in groups.values():
        subsets = ["all", *ENVS] + [k for k in SUBSETS if k in g]
        for sub in subsets:
            s = g[sub]
            if not s["runs"]:
                continue
            lines.append(
                f"| {g['world']} | {g['mode']} | {sub} | {s['runs']} | {_f(s['success_pct'])} | "
                f"{_f(s['confident_wrong_pct'])} | {_f(s['ambiguous_pct'])} | {_f(s['failed_pct'])} | "
                f"{_f(s['median_s'], 2)} | {_f(s['max_s'], 2)} |"
            )
    return lines


def compare_lines(groups: dict[str, Any], before: dict[str, Any]) -> list[str]:
    """Each (world, mode) beside the same group of an earlier run's results.json ("today's number")."""
    old = before.get("groups", {})
    lines = [
        "| world | mode | runs (before) | success % (before) | confident wrong % (before) | ambiguous % (before) |",
        "|" + "---|" * 6,
    ]
    for key, g in groups.items():
        a, b = g["all"], old.get(key, {}).get("all")
        if b is None:
            continue

        pairs = [f"{_f(a[k])} ({_f(b[k])})" for k in ("success_pct", "confident_wrong_pct", "ambiguous_pct")]
        lines.append(f"| {g['world']} | {g['mode']} | {a['runs']} ({b['runs']}) | {' | '.join(pairs)} |")
    return lines if len(lines) > 2 else []


def stage_lines(groups: dict[str, Any]) -> list[str]:
    lines = []
    for g in groups.values():
        st = g["all"]["stage_median_s"]
        if st:
            parts = ", ".join(f"{k} {v:.2f}" for k, v in st.items())
            lines.append(f"- {g['world']} {g['mode']}: median s per stage: {parts}")
    return lines


def result_lines(groups: dict[str, Any]) -> list[str]:
    vpr = [g["all"]["confident_wrong_pct"] for g in groups.values() if g["mode"] == "vpr"]
    lines = []
    if vpr:
        lines.append(value_line("honesty_vpr_worst_confident_wrong", max(vpr), "%"))
    for g in groups.values():
        s = g["all"]
        for o in ("confident_wrong", "success", "ambiguous"):
            lines.append(value_line(f"honesty_{g['world']}_{g['mode']}_{o}", s[f"{o}_pct"], "%"))
    return lines


def summary_markdown(
    groups: dict[str, Any],
    plan: dict[str, Any],
    info: dict[str, Any],
    wall_s: float,
    before: dict[str, Any] | None,
) -> str:
    seeds = ", ".join(f"{w} {plan['seeds'][w]}" for w in plan["worlds"])
    md = [
        "# Honesty benchmark (issue 13)",
        "",
        f"{info['date']}, {info.get('cpu', '?')}, {info.get('nproc', '?')} cores; run `{plan['label']}`, "
        f"{wall_s:.0f} s. Seeds: {seeds}; {plan['positions']} positions × static/dynamic; modes "
        f"{', '.join(plan['modes'])}; default config{' + ' + ' '.join(plan['overrides']) if plan['overrides'] else ''}.",
        "",
        f"success = status converged and within {POS_TOL_M} m / {YAW_TOL_DEG:g}° of the truth at the final pose's "
        "time; confident wrong = converged but outside; ambiguous / failed as the run says (a missing status "
        "counts as converged if `converged`, else failed). Targets: confident wrong ≤ 2 % everywhere; success "
        "lab ≥ 98 %, willow ≥ 95 %, office ≥ 90 %; ≤ 5 s per relocalization on 2 cores.",
        "",
        *table_lines(groups),
        "",
        "Procedural: `twin_room` = kidnapped into a room that has an identical twin (only `ambiguous` is right "
        "there), `distinct_room` = every other place. `spin_covered` / `spin_thin`: where the robot truly "
        "stands, a spin finds database views for at least / less than `outcome.coverage_min` of its turn "
        "(`vprtool db info DB --map MAP`): where it does not, look-alike places cannot be told apart by the images.",
        "",
    ]
    cov = [
        f"{g['world']} {g['spin_coverage_ready']}"
        for g in groups.values()
        if "spin_coverage_ready" in g and g["mode"] == "vpr"
    ]
    if cov:
        md += [f"Spin coverage of the databases (share of the free space): {', '.join(cov)}.", ""]
    for g in groups.values():
        if "confident_wrong_in_twin" in g:
            md.append(
                f"- {g['world']} {g['mode']}: {g['confident_wrong_in_twin']} of {g['all']['confident_wrong']} "
                "confident-wrong runs ended in a twin of the kidnap room"
            )
        e = g["all"]["confident_wrong_error_m"]
        if e:
            md.append(
                f"- {g['world']} {g['mode']}: confident-wrong error median {e['median']:.1f} m, max {e['max']:.1f} m"
            )
        for err in g["all"]["errors"]:
            md.append(f"- {g['world']} {g['mode']} error: {err}")
    if before is not None:
        md += ["", f"Beside an earlier run ({before.get('machine', {}).get('date', '?')}, in brackets):", ""]
        md += compare_lines(groups, before)
    md += ["", *stage_lines(groups), ""]
    return "\n".join(md)


# =========================================================================== main


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worlds", help=f"comma-separated, from {', '.join(WORLDS)} (default: all)")
    ap.add_argument("--seeds", type=int, help="seeds per world (default 3; from 0, procedural from 100)")
    ap.add_argument("--seed-list", help="the seeds themselves, comma-separated (every world), e.g. 101,102")
    ap.add_argument("--positions", type=int, help="kidnap positions per data set (default 10)")
    ap.add_argument(
        "--modes", help="comma-separated relocalize modes (default: every mode this checkout has)"
    )
    ap.add_argument("--quick", action="store_true", help="lab + procedural, 1 seed, 3 positions")
    ap.add_argument(
        "--final", action="store_true", help=f"held-out seeds {FINAL_SEED0}+ (final measurement only)"
    )
    ap.add_argument(
        "--jobs", type=int, default=1, help="worker processes for the relocalizations (default 1)"
    )
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="config override (repeatable)")
    ap.add_argument("--out", type=Path, help="output folder (default out/honesty)")
    ap.add_argument("--fresh", action="store_true", help="re-simulate and rebuild the databases")
    ap.add_argument(
        "--prepare-only",
        action="store_true",
        help="only simulate and build the databases (into the cache), relocalize nothing",
    )
    ap.add_argument("--compare", type=Path, help="an earlier run's results.json: print each number beside it")
    args = ap.parse_args()
    before = json.loads(args.compare.read_text()) if args.compare else None
    plan = make_plan(args)
    info = machine_info()
    print(machine_line(info), flush=True)
    print(
        f"honesty {plan['label']}: worlds {', '.join(plan['worlds'])}; seeds {plan['seeds']}; "
        f"{plan['positions']} positions x static/dynamic; modes {', '.join(plan['modes'])}",
        flush=True,
    )
    t_all = time.perf_counter()
    from vprtool.config import load_config, write_effective_config
    from vprtool.pipeline.relocalize import expand_jobs
    from vprtool.sim.worlds import make_world

    # The smoke test must not write into the checkout: its default goes to the (temporary) cache.
    out: Path = args.out or (cache_dir("honesty-smoke-out") if smoke() else ROOT / "out" / "honesty")
    sim_over = [o for o in plan["overrides"] if o.startswith("sim.")]
    cfg_over = [o for o in plan["overrides"] if not o.startswith("sim.")]
    if plan["label"].startswith("smoke"):
        cfg_over += ["filter.time_limit_s=4.0", "database.rate_hz=1.0"]
    manifests: dict[tuple[str, int], Path] = {}
    places: dict[tuple[str, int], Any] = {}
    coverages: dict[tuple[str, int], Any] = {}
    spin_views: dict[tuple[str, int], tuple[Any, Any, Any]] = {}
    tasks: list[dict[str, Any]] = []
    for world in plan["worlds"]:
        for seed in plan["seeds"][world]:
            t = time.perf_counter()
            waypoints = 2 if plan["label"].startswith("smoke") else None
            manifest, hit = sim_dataset(
                world, seed, plan["sim_positions"], "both", waypoints, sim_over, args.fresh
            )
            print(
                f"  simulate {world} seed {seed}: {'cached' if hit else 'done'} in {time.perf_counter() - t:.0f} s"
            )
            manifests[(world, seed)] = manifest
            m = json.loads(manifest.read_text())
            if any("place" in tr for tr in m["trials"]):
                # The world's rooms, to tell where a wrong answer landed (same seed stream as simulate).
                import numpy as np

                ss_world = np.random.SeedSequence(int(seed)).spawn(6)[0]
                places[(world, seed)] = make_world(m["world"], np.random.default_rng(ss_world)).places
            cfg = load_config("default", cfg_over)
            cfg.seed = seed
            db = None
            if "vpr" in plan["modes"]:
                t = time.perf_counter()
                db, hit, _ = sim_database(manifest, cfg, args.fresh)
                print(
                    f"  build-db {world} seed {seed}: {'cached' if hit else 'done'} in {time.perf_counter() - t:.0f} s"
                )
                from vprtool.pipeline.check import database_on_map

                grid, db_poses, coverages[(world, seed)] = database_on_map(
                    db, manifest.parent / m["map"], cfg
                )
                spin_views[(world, seed)] = (grid, db_poses, cfg)
                print(
                    f"  spin coverage {world} seed {seed}: {100 * coverages[(world, seed)].ready:.0f} % of the free space"
                )
            keep = {tr["name"] for tr in m["trials"] if int(tr.get("position", 0)) <= plan["positions"]}
            for mode in plan["modes"]:
                run_dir = out / "runs" / f"{world}-s{seed}" / mode
                if run_dir.exists():
                    shutil.rmtree(run_dir)
                write_effective_config(cfg, run_dir)
                for job in expand_jobs([manifest]):
                    if job.name not in keep:
                        continue
                    tasks.append(
                        {
                            "world": world,
                            "seed": seed,
                            "mode": mode,
                            "name": job.name,
                            "bag": str(job.bag),
                            "map": str(manifest.parent / m["map"]),
                            "db": str(db) if mode != "global" and db is not None else None,
                            "cfg": cfg,
                            "run_dir": str(run_dir),
                        }
                    )
    print(
        f"  relocalize {len(tasks)} runs on {max(1, min(args.jobs, len(tasks) // 8))} process(es)", flush=True
    )
    if args.prepare_only:
        print(
            f"prepared (simulated and built) in {time.perf_counter() - t_all:.0f} s; {len(tasks)} runs not relocalized"
        )
        return 0
    records = run_tasks(tasks, args.jobs)
    rows = score_records(records, manifests, places, coverages, spin_views)
    groups = tables(rows, plan, coverages)
    wall = time.perf_counter() - t_all
    print()
    for line in table_lines(groups):
        print(line)
    print()
    for line in stage_lines(groups):
        print(line)
    for g in groups.values():
        if "confident_wrong_in_twin" in g:
            print(
                f"- {g['world']} {g['mode']}: {g['confident_wrong_in_twin']} confident-wrong runs ended in a twin of the kidnap room"
            )
    write_json(
        out / "results.json",
        {"plan": plan, "machine": info, "wall_s": wall, "targets": TARGETS, "groups": groups, "runs": rows},
    )
    if before is not None:
        print()
        for line in compare_lines(groups, before):
            print(line)
    (out / "summary.md").write_text(summary_markdown(groups, plan, info, wall, before))
    print(f"\nwrote {out / 'results.json'} and {out / 'summary.md'} ({wall:.0f} s)")
    for line in result_lines(groups):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
