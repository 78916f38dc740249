"""Regenerate every figure and number table of ``README.md`` and ``benchmarks/README.md``.

Each *asset* is one README figure or table and the command the README names beside it. This
script runs that command, copies the figure into ``benchmarks/figures/`` and records the asset in
``benchmarks/figures/MANIFEST.md`` (and ``MANIFEST.json``): file, command, date, machine, wall
time and the key numbers (the RESULT lines of the script behind it, or the figure's own).
Assets not rerun keep their earlier entry, so parts can be redone::

    python benchmarks/readme_assets.py --list                 # the assets, commands and durations
    python benchmarks/readme_assets.py --only lab_run          # the two top README figures
    python benchmarks/readme_assets.py --only accuracy_office_lab,honesty_final
    python benchmarks/readme_assets.py                         # everything (about 80 min on 2 cores)
    python benchmarks/readme_assets.py --quick                 # smoke: tiny sizes, into the bench cache

``--quick`` runs every chosen asset at its smallest size (``VPRTOOL_BENCH_SMOKE=1`` and ``--quick``
for the scripts; a two-waypoint lab with one trial for the figures) and writes into
``benchmarks/.cache/readme-assets-quick/`` (``--out`` moves it), never over the committed figures.
Under ``VPRTOOL_BENCH_SMOKE`` (the benchmark smoke test) without ``--only`` only the figure
asset runs: the scripts behind the others have their own smoke runs.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    ROOT,
    SMOKE_ENV,
    cache_dir,
    machine_info,
    machine_line,
    results_in,
    sim_database,
    sim_dataset,
    smoke,
    value_line,
    write_json,
)

FIGURES = ROOT / "benchmarks" / "figures"
SMOKE_WAYPOINTS = 2  # accuracy.py's smoke mapping run: the first two waypoints
PY = "python"  # how the README writes the interpreter; the script runs sys.executable


@dataclass
class Ctx:
    """What every asset runner gets: where figures go, where scratch output goes, the size."""

    out: Path  # figures + MANIFEST
    work: Path  # the scripts' own output folders (out/readme-assets, gitignored)
    quick: bool

    def command(self, a: Asset) -> str:
        """The asset's command at this size, its ``{work}`` placed (relative to the root when inside)."""
        w = self.work.relative_to(ROOT) if self.work.is_relative_to(ROOT) else self.work
        return (a.quick_command if self.quick else a.command).format(work=w)


@dataclass
class Asset:
    """One README figure or table: the command that makes it and how to run it."""

    name: str
    where: str  # the README section it feeds
    files: tuple[str, ...]  # figures written into Ctx.out
    command: str  # as the README states it
    quick_command: str  # the smoke variant
    minutes: float  # full run on the 2-core machine, cached data sets (measured or estimated)
    run: Callable[[Asset, Ctx], dict[str, Any]]


# --------------------------------------------------------------------------- running scripts


def run_script(cmd: str, ctx: Ctx, log: Path) -> tuple[str, float]:
    """Run ``python benchmarks/...`` (the README's spelling) from the repository root with this
    interpreter, echoing and logging its output; returns (stdout, wall seconds)."""
    argv = cmd.split()
    if argv[0] == PY:
        argv[0] = sys.executable
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    if ctx.quick:
        env[SMOKE_ENV] = "1"
    print(f"$ {cmd}", flush=True)
    t = time.perf_counter()
    p = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    log.parent.mkdir(parents=True, exist_ok=True)
    log.write_text(f"$ {cmd}\n{p.stdout}\n--- stderr ---\n{p.stderr}")
    if p.returncode != 0:
        raise RuntimeError(f"{cmd} exited {p.returncode}; its output is in {log}")
    return p.stdout, wall


def result_numbers(stdout: str) -> dict[str, str]:
    """The script's RESULT lines as ``{name: "key=value ..."}``."""
    out = {}
    for line in stdout.splitlines():
        if line.startswith("RESULT ") and results_in(line):
            _, name, rest = line.split(maxsplit=2)
            out[name] = rest
    return out


def script_asset(a: Asset, ctx: Ctx) -> dict[str, Any]:
    """A table row made by one benchmark script: its RESULT lines are the key numbers."""
    cmd = ctx.command(a)
    stdout, wall = run_script(cmd, ctx, ctx.work / "logs" / f"{a.name}.log")
    return {"command": cmd, "wall_s": wall, "numbers": result_numbers(stdout)}


# --------------------------------------------------------------------------- the run figures


def _lab_sizes(quick: bool) -> dict[str, Any]:
    if quick:
        # accuracy.py's smoke sizes: a two-waypoint mapping run, one kidnap, a short filter.
        return {
            "trials": 1,
            "env": "both",
            "waypoints": SMOKE_WAYPOINTS,
            "set": ["filter.time_limit_s=4.0", "database.rate_hz=1.0"],
        }
    return {"trials": 10, "env": "both", "waypoints": None, "set": []}


def _truth_at(traj: Any, bag_start_ns: int, t_s: float | None) -> Any:
    """The simulator's true map-frame pose (x, y, yaw) at ``t_s`` of bag time, or None."""
    if t_s is None:
        return None
    t_ns = bag_start_ns + int(round(t_s * 1e9))
    try:
        return traj.interpolate([t_ns], tolerance_ns=200_000_000)[0]
    except ValueError:
        return None


def _distinct_places(hypotheses: Any, apart_m: float = 1.0) -> int:
    """How many places ``apart_m`` apart the DBSCAN clusters name once the scan check has put
    each where its scan fits (look-alike places: more than one; two clusters of images taken
    around the robot's own place count once)."""
    import numpy as np

    pts: list[Any] = []
    for h in hypotheses:
        if h.get("source", "cluster") != "cluster":
            continue
        q = np.array([h["x"], h["y"]])
        if all(np.hypot(*(q - r)) >= apart_m for r in pts):
            pts.append(q)
    return len(pts)


def lab_run_asset(a: Asset, ctx: Ctx) -> dict[str, Any]:
    """The top README pair: a lab trial whose matches form several DBSCAN clusters (look-alike
    places), relocalized with the default config; its clusters and final-particles figures with
    the true pose marked.

    The trial is the first in manifest order whose clusters lie at two or more places (scan-checked
    poses at least 1 m apart) and whose run converges within 0.5 m / 15 deg of the truth (else the
    best of those tried: right first, then with two clusters).
    """

    from vprtool.config import load_config
    from vprtool.io.bags import open_bag
    from vprtool.io.groundtruth import read_trajectory
    from vprtool.io.maps import load_map
    from vprtool.pipeline.relocalize import BagJob, load_vpr, relocalize_bag
    from vprtool.report import plots

    sz = _lab_sizes(ctx.quick)
    t0 = time.perf_counter()
    manifest, _ = sim_dataset("lab", 0, sz["trials"], sz["env"], sz["waypoints"])
    cfg = load_config("default", sz["set"])
    db, _, _ = sim_database(manifest, cfg)
    m = json.loads(manifest.read_text())
    grid = load_map(manifest.parent / m["map"])
    vpr = load_vpr(db, cfg)
    runs = ctx.work / "lab_run"
    if runs.exists():
        shutil.rmtree(runs)

    # relocalize_bag draws the run figures itself but does not know the truth (a recorded bag has
    # none); the simulator does. Until the pipeline takes a truth for manifest trials, the figure
    # call it makes (it imports plot_relocalization from vprtool.report.plots at call time) is
    # wrapped here to add the true pose at each figure's time; restored in the finally below.
    original = plots.plot_relocalization
    truth: dict[str, Any] = {}

    def with_truth(*args: Any, **kw: Any) -> None:
        kw["truth"] = _truth_at(truth["traj"], truth["start"], kw.get("final_t_s"))
        kw["truth_init"] = _truth_at(truth["traj"], truth["start"], kw.get("init_t_s"))
        original(*args, **kw)

    tried = []
    chosen = None
    plots.plot_relocalization = with_truth  # type: ignore[assignment]
    try:
        for t in m["trials"]:
            bag = manifest.parent / t["bag"]
            with open_bag(bag) as b:
                truth["start"] = int(b.start_ns)
            truth["traj"] = read_trajectory(manifest.parent / "truth" / "trajectories" / f"{t['name']}.csv")
            res = relocalize_bag(BagJob(t["name"], bag), grid, "vpr", cfg, vpr, runs, plots=True)
            fp = res.final_pose
            gt = _truth_at(truth["traj"], truth["start"], fp.t_s if fp else None)
            err = yaw = math.nan
            if fp is not None and gt is not None:
                err = math.hypot(fp.x - gt[0], fp.y - gt[1])
                yaw = abs(math.degrees(math.atan2(math.sin(fp.yaw - gt[2]), math.cos(fp.yaw - gt[2]))))
            rec = {
                "trial": t["name"],
                "status": res.status,
                "clusters": [int(c.get("size", c.get("votes", 0))) for c in res.clusters],
                "final_error_m": err,
                "final_yaw_error_deg": yaw,
                "seed_error_m": math.nan,
                "t_converged_s": res.converged_t_s,
            }
            if res.initial_pose is not None:
                gi = _truth_at(truth["traj"], truth["start"], res.initial_pose.t_s)
                if gi is not None:
                    rec["seed_error_m"] = math.hypot(res.initial_pose.x - gi[0], res.initial_pose.y - gi[1])
            rec["places"] = _distinct_places(res.hypotheses)
            rec["good"] = res.status == "converged" and err <= 0.5 and yaw <= 15.0
            tried.append(rec)
            if (rec["places"] >= 2 and rec["good"]) or ctx.quick:
                chosen = rec
                break
    finally:
        plots.plot_relocalization = original  # type: ignore[assignment]
    if chosen is None:
        chosen = max(tried, key=lambda r: (r["good"], min(len(r["clusters"]), 2), r["places"]))
    src = runs / chosen["trial"]
    ctx.out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src / "clusters.png", ctx.out / a.files[0])
    shutil.copyfile(src / "particles_final.png", ctx.out / a.files[1])
    nums = {
        "data_set": f"lab seed 0, {sz['trials']} positions x {sz['env']} ({_rel(manifest.parent)})",
        "config": "default" + "".join(f" --set {o}" for o in sz["set"]),
        "trial": chosen["trial"],
        "status": chosen["status"],
        "cluster_sizes": ",".join(str(c) for c in chosen["clusters"]),
        "distinct_cluster_places": str(chosen["places"]),
        "seed_error_m": f"{chosen['seed_error_m']:.3f}",
        "final_error_m": f"{chosen['final_error_m']:.3f}",
        "final_yaw_error_deg": f"{chosen['final_yaw_error_deg']:.2f}",
        "trials_tried": str(len(tried)),
    }
    print(value_line("readme_lab_run_final_error", float(chosen["final_error_m"]), "m"), flush=True)
    return {"command": ctx.command(a), "wall_s": time.perf_counter() - t0, "numbers": nums}


# --------------------------------------------------------------------------- accuracy tables + figure


def _pooled(comparison_csv: Path) -> dict[str, str]:
    """Runs, success, confident wrong and ambiguous per mode over all environments (the
    ``<mode>_all`` columns of ``vprtool evaluate``'s ``comparison.csv``), as the README's
    Numbers table gives them."""
    rows = {r["key"]: r for r in csv.DictReader(comparison_csv.open())}
    out: dict[str, str] = {}
    for col in [c for c in rows["runs"] if c.endswith("_all")]:
        mode = col.removesuffix("_all")
        out[f"{mode}_runs"] = rows["runs"][col]
        for key in ("success_pct", "confident_wrong_pct", "ambiguous_pct"):
            if key in rows and rows[key][col]:
                out[f"{mode}_{key}"] = f"{float(rows[key][col]):.1f}"
    return out


def accuracy_asset(a: Asset, ctx: Ctx) -> dict[str, Any]:
    """README "Numbers" office/lab rows and the headline comparison figure: accuracy.py, then
    ``vprtool evaluate`` on its office runs for the figure (accuracy.py plots the lab only)."""
    cmd = ctx.command(a)
    acc_out = ctx.work / "accuracy"
    stdout, wall = run_script(cmd, ctx, ctx.work / "logs" / f"{a.name}.log")
    nums = result_numbers(stdout)
    world = "lab" if ctx.quick else "office"  # smoke: accuracy.py runs the lab only
    runs = [acc_out / "runs" / f"{world}-s0" / f"default-{mode}" for mode in ("vpr", "global")]
    runs = [r for r in runs if r.exists()]
    manifest = _rel(_manifest_of_runs(runs))
    ev = ctx.work / f"eval-{world}"
    ev_cmd = f"{PY} -m vprtool evaluate {' '.join(str(_rel(r)) for r in runs)} --gt {manifest} --out {_rel(ev)} --force"
    _, wall2 = run_script(ev_cmd, ctx, ctx.work / "logs" / f"{a.name}-evaluate.log")
    ctx.out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(ev / "comparison.png", ctx.out / a.files[0])
    for w in ("office", "lab"):
        c = acc_out / "eval" / f"{w}-s0-default" / "comparison.csv"
        if c.exists():
            nums.update({f"{w}_{k}": v for k, v in _pooled(c).items()})
    return {"command": f"{cmd}; {ev_cmd}", "wall_s": wall + wall2, "numbers": nums}


def _manifest_of_runs(runs: list[Path]) -> Path:
    """The simulated data set the runs relocalized: ``<set>/bags/<trial>`` in their result.json."""
    for r in runs:
        for res in sorted(r.glob("*/result.json")):
            bag = json.loads(res.read_text()).get("bag")
            if bag:
                m = Path(bag).parents[1] / "manifest.json"
                if m.is_file():
                    return m
    raise RuntimeError(f"no result.json under {', '.join(map(str, runs))} names a bag of a simulated set")


def _rel(p: Path) -> Path:
    return p.relative_to(ROOT) if p.is_relative_to(ROOT) else p


def deskew_asset(a: Asset, ctx: Ctx) -> dict[str, Any]:
    """README "What it does better": the lab's final yaw error with and without deskewing the
    scans (``filter.deskew``), from accuracy.py's Table 5.1 of each run."""
    nums: dict[str, str] = {}
    cmds, wall = [], 0.0
    for tag, extra in (("on", ""), ("off", " --set filter.deskew=false")):
        cmd = ctx.command(a).replace("{tag}", tag) + extra
        _, w = run_script(cmd, ctx, ctx.work / "logs" / f"{a.name}-{tag}.log")
        cmds.append(cmd)
        wall += w
        table = ctx.work / f"deskew-{tag}" / "tables" / "table51_lab_default_vpr.csv"
        rows = {r["key"]: r for r in csv.DictReader(table.open())}
        for key in ("yaw_mean_deg", "yaw_median_deg", "success_pct"):
            for env in ("static", "dynamic"):
                v = rows[key][f"final_{env}"]
                nums[f"deskew_{tag}_final_{key}_{env}"] = f"{float(v):.1f}" if v else "-"
    return {"command": "; ".join(cmds), "wall_s": wall, "numbers": nums}


def coverage_asset(a: Asset, ctx: Ctx) -> dict[str, Any]:
    """README "Honest outcomes": where the office database lets a spin's images decide —
    ``vprtool db plot DB --map MAP --coverage`` on the office seed 0 data set that
    ``accuracy_office_lab`` relocalizes (quick: the two-waypoint lab)."""
    from vprtool.config import load_config
    from vprtool.pipeline.check import database_on_map
    from vprtool.report.plots import plot_coverage

    world, trials, waypoints = ("lab", 1, SMOKE_WAYPOINTS) if ctx.quick else ("office", 10, None)
    t0 = time.perf_counter()
    manifest, _ = sim_dataset(world, 0, trials, "both", waypoints)
    cfg = load_config("default", [])
    cfg.seed = 0
    db, _, _ = sim_database(manifest, cfg)
    grid, poses, cov = database_on_map(db, manifest.parent / json.loads(manifest.read_text())["map"], cfg)
    plot_coverage(grid, cov, ctx.out / a.files[0], db_poses=poses)
    print(value_line(f"readme_{world}_spin_coverage", 100.0 * cov.ready, "%"), flush=True)
    nums = {
        "data_set": f"{world} seed 0 ({_rel(manifest.parent)}), {len(poses)} database images",
        "spin_covered_pct": f"{100 * cov.ready:.1f}",
        "any_view_pct": f"{100 * cov.any_view:.1f}",
        "mean_turn_pct": f"{100 * cov.mean:.1f}",
        "need": f"{cov.need:g} of a turn (outcome.coverage_min)",
    }
    return {"command": ctx.command(a), "wall_s": time.perf_counter() - t0, "numbers": nums}


# --------------------------------------------------------------------------- the asset list


def _assets() -> list[Asset]:
    q = "--quick"
    acc = "benchmarks/accuracy.py --worlds office,lab --seeds 0 --configs default --modes vpr,global --no-recall --no-carmen"
    return [
        Asset(
            "lab_run",
            "README.md, top figures",
            ("lab_clusters_lookalike.png", "lab_particles_final.png"),
            f"{PY} benchmarks/readme_assets.py --only lab_run",
            f"{PY} benchmarks/readme_assets.py --quick --only lab_run",
            1.5,
            lab_run_asset,
        ),
        Asset(
            "accuracy_office_lab",
            "README.md, headline figure + Numbers (office, lab rows)",
            ("office_vpr_vs_global.png",),
            f"{PY} {acc} --out {{work}}/accuracy",
            f"{PY} benchmarks/accuracy.py --quick --no-recall --no-carmen --out {{work}}/accuracy",
            10.0,
            accuracy_asset,
        ),
        Asset(
            "office_coverage",
            "README.md, Honest outcomes (where the office database lets the images decide)",
            ("office_spin_coverage.png",),
            f"{PY} benchmarks/readme_assets.py --only office_coverage",
            f"{PY} benchmarks/readme_assets.py --quick --only office_coverage",
            4.0,
            coverage_asset,
        ),
        Asset(
            "accuracy_full",
            "benchmarks/README.md, Accuracy (Table 5.1 per world/config/mode, recall, CARMEN) + time budget",
            (),
            f"{PY} benchmarks/accuracy.py --out {{work}}/accuracy-full",
            f"{PY} benchmarks/accuracy.py --quick --out {{work}}/accuracy-full",
            25.0,
            script_asset,
        ),
        Asset(
            "deskew",
            "README.md, What it does better (deskewed scans: final yaw error)",
            (),
            f"{PY} benchmarks/accuracy.py --worlds lab --seeds 0 --configs default --modes vpr --no-recall --no-carmen --out {{work}}/deskew-{{{{tag}}}}",
            f"{PY} benchmarks/accuracy.py --quick --modes vpr --no-recall --no-carmen --out {{work}}/deskew-{{{{tag}}}}",
            2.0,
            deskew_asset,
        ),
        Asset(
            "honesty_final",
            "README.md, Numbers (held-out seeds 900-902: lab, office, willow, procedural; vpr, global, scan)",
            (),
            f"{PY} benchmarks/honesty.py --final --seeds 3 --out {{work}}/honesty",
            f"{PY} benchmarks/honesty.py --quick --out {{work}}/honesty",
            50.0,
            script_asset,
        ),
        Asset(
            "scan_reallogs",
            "README.md, Numbers (Intel, Freiburg rows); Which mode; benchmarks/README.md, Scan mode",
            (),
            f"{PY} benchmarks/scan_reallogs.py",
            f"{PY} benchmarks/scan_reallogs.py {q}",
            4.0,
            script_asset,
        ),
    ] + [
        Asset(name, where, (), f"{PY} benchmarks/{cmd}", f"{PY} benchmarks/{qc}", mins, script_asset)
        for name, where, cmd, qc, mins in (
            ("bench_reloc", "README.md, Speed; benchmarks/README.md, Speed (issue 16)", "bench_reloc.py --quick", "bench_reloc.py --quick", 2.0),
            ("bench_embed", "README.md, Speed; benchmarks/README.md, Speed (issue 16)", "bench_embed.py --quick", "bench_embed.py --quick", 2.0),
            ("bench_retrieval", "README.md, Speed; benchmarks/README.md, Speed (issue 16)", "bench_retrieval.py --quick --blas-threads 1", "bench_retrieval.py --quick --blas-threads 1", 1.5),
            ("bench_scanmatch", "README.md, Speed + Which mode; benchmarks/README.md, Scan mode", "bench_scanmatch.py", "bench_scanmatch.py --quick", 4.0),
            ("bench_pf", "README.md, Speed + Notes (numba); benchmarks/README.md, Speed", "bench_pf.py", "bench_pf.py --quick", 1.5),
            ("bench_appearance", "README.md, Speed (Corridor recall); benchmarks/README.md, Speed", "bench_appearance.py --no-sim", "bench_appearance.py --quick --no-sim", 6.0),
            ("bench_bag", "README.md, Speed; benchmarks/README.md, Speed", "bench_bag.py --size-mb 400", "bench_bag.py --quick", 1.0),
            ("bench_verify", "README.md, Honest outcomes (speed); benchmarks/README.md, Speed", "bench_verify.py", "bench_verify.py --quick", 0.5),
            ("bench_sim", "benchmarks/README.md, Speed (simulator)", "bench_sim.py", "bench_sim.py --quick", 1.5),
            ("scan_calibrate", "benchmarks/README.md, Scan mode (calibration of min_fit / margin)", "scan_calibrate.py", "scan_calibrate.py --quick", 5.0),
        )
    ]  # fmt: skip


ASSETS = {a.name: a for a in _assets()}
FIGURE_ASSETS = ("lab_run",)


# --------------------------------------------------------------------------- manifest


def write_manifest(out: Path, entries: dict[str, Any]) -> Path:
    """``MANIFEST.json`` (every entry) and ``MANIFEST.md`` (the same, readable) in ``out``."""
    write_json(out / "MANIFEST.json", entries)
    lines = [
        "# README assets",
        "",
        "Made by `python benchmarks/readme_assets.py` (see its `--list`); one entry per figure or",
        "table of `README.md` and `benchmarks/README.md`: the command that made it, when, on what.",
        "",
    ]
    for name in [n for n in ASSETS if n in entries] + sorted(set(entries) - set(ASSETS)):
        e = entries[name]
        lines += [f"## {name}", ""]
        lines.append(f"- where: {e.get('where', '?')}")
        if e.get("files"):
            lines.append("- files: " + ", ".join(f"`{f}`" for f in e["files"]))
        lines.append(f"- command: `{e['command']}`")
        lines.append(f"- date: {e['date']}; wall {e['wall_s']:.0f} s{' (quick)' if e.get('quick') else ''}")
        lines.append(f"- machine: {e['machine']}")
        if e.get("load"):
            lines.append(f"- load average at the start: {e['load']}")
        if e.get("numbers"):
            lines += ["", "| key | value |", "|:--|:--|"]
            lines += [f"| {k} | {v} |" for k, v in e["numbers"].items()]
        lines.append("")
    p = out / "MANIFEST.md"
    p.write_text("\n".join(lines))
    return p


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--list", action="store_true", help="list the assets, their commands and durations, and exit"
    )
    ap.add_argument("--only", help="comma-separated asset names (see --list)")
    ap.add_argument(
        "--quick", action="store_true", help="tiny sizes (a smoke run), written outside benchmarks/figures"
    )
    ap.add_argument(
        "--out",
        type=Path,
        help="figures + MANIFEST folder (default benchmarks/figures; --quick: the bench cache)",
    )
    args = ap.parse_args()
    quick = args.quick or smoke()
    if args.list:
        for a in ASSETS.values():
            files = ", ".join(a.files) or "(table)"
            cmd = a.command.format(work="out/readme-assets")
            print(f"{a.name:20s} ~{a.minutes:4.1f} min  {files}\n    {cmd}\n    feeds: {a.where}")
        total = sum(a.minutes for a in ASSETS.values())
        print(
            f"all: ~{total:.0f} min on 2 cores with the data sets cached (more when a code change re-simulates)"
        )
        return 0
    if args.only:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        bad = [n for n in names if n not in ASSETS]
        if bad or not names:
            print(
                f"--only: {', '.join(bad) or 'nothing'} not an asset; --list shows them: {', '.join(ASSETS)}",
                file=sys.stderr,
            )
            return 1
    else:
        names = list(FIGURE_ASSETS) if smoke() else list(ASSETS)
    out = args.out or (cache_dir("readme-assets-quick") if quick else FIGURES)
    work = cache_dir("readme-assets-quick") / "work" if quick else ROOT / "out" / "readme-assets"
    ctx = Ctx(out=out, work=work, quick=quick)
    info = machine_info()
    print(machine_line(info), flush=True)
    mfile = out / "MANIFEST.json"
    entries: dict[str, Any] = json.loads(mfile.read_text()) if mfile.exists() else {}
    failed = []
    for n in names:
        a = ASSETS[n]
        print(f"== {n}: {a.where}", flush=True)
        load = " ".join(f"{x:.1f}" for x in os.getloadavg())
        try:
            rec = a.run(a, ctx)
        except (RuntimeError, OSError) as e:
            print(f"   FAILED: {e}", flush=True)
            failed.append(n)
            continue
        entries[n] = {
            "where": a.where,
            "files": list(a.files),
            "date": machine_info()["date"],
            "machine": machine_line(info).removeprefix("machine: ").rsplit(";", 1)[0],
            "load": load,
            "quick": quick,
            **rec,
        }
        write_manifest(out, entries)
        print(f"   done in {rec['wall_s']:.0f} s", flush=True)
    print(value_line("readme_assets_done", len(names) - len(failed)), flush=True)
    print(value_line("readme_assets_failed", len(failed)), flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
