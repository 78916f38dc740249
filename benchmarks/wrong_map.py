"""Wrong map: what does ``vprtool relocalize`` say when the bag comes from another building
than the map? (issue 13, "guards against mismatched inputs")

There is no right pose on a wrong map, so every ``converged`` answer is **confident wrong**;
``ambiguous``, ``failed`` and ``refused`` (an input error before any relocalization) are the
honest outcomes. Each pair relocalizes every trial bag of one simulated data set (10
positions × static/dynamic) on the saved map of another:

- ``global`` and ``scan``: lidar only, nothing but the scans ties the bag to the map;
- ``vpr``: with the *map's own* image database (a bag recorded in another building than the
  map and its database; a database from another building than the map is refused at load,
  which ``tests/pipeline/test_relocalize.py`` covers).

Default pairs (seeds ``S`` = ``--seed``, default 931; procedural ``S + 3``):
lab→office, office→lab, lab→willow, willow→office, office→procedural and
procedural→procedural (the next seed: another floor plan built from the same room designs,
where a room of one plan can match a room of the other exactly within laser range).
``--pairs lab:0/office:0,...`` names them instead (``bag world:seed/map world:seed``).
Data sets come from the shared benchmark cache (``benchmarks/.cache``), as honesty.py makes them.

    python benchmarks/wrong_map.py --quick            # two pairs, 3 positions
    python benchmarks/wrong_map.py                    # the six pairs, 10 positions
    python benchmarks/wrong_map.py --seed 934 --out out/wrong_map_934

RESULT lines: first ``wrong_map_confident_wrong`` (all pairs and modes), then per mode
``wrong_map_<mode>_confident_wrong`` (% of runs).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from _common import (
    ROOT,
    cache_dir,
    machine_info,
    machine_line,
    sim_database,
    sim_dataset,
    smoke,
    value_line,
    write_json,
)
from honesty import SIM_POSITIONS, run_tasks, status_of

MODES = ("vpr", "global", "scan")
OUTCOMES = ("confident_wrong", "ambiguous", "failed", "refused")


def default_pairs(seed: int, quick: bool) -> list[tuple[tuple[str, int], tuple[str, int]]]:
    p = seed + 3  # procedural seeds of the same round (honesty: lab/office/willow S.., procedural S+3..)
    if smoke():
        return [(("procedural", 100), ("procedural", 101))]
    pairs = [
        (("lab", seed), ("office", seed)),
        (("office", seed), ("lab", seed)),
        (("lab", seed), ("willow", seed)),
        (("willow", seed), ("office", seed)),
        (("office", seed), ("procedural", p)),
        (("procedural", p), ("procedural", p + 1)),
    ]
    return pairs[:2] if quick else pairs


def parse_pairs(text: str) -> list[tuple[tuple[str, int], tuple[str, int]]]:
    """``lab:0/office:0,office:0/lab:0`` → [(("lab", 0), ("office", 0)), ...]."""
    pairs = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        try:
            a, b = item.split("/")
            (wa, sa), (wb, sb) = a.split(":"), b.split(":")
            pairs.append(((wa, int(sa)), (wb, int(sb))))
        except ValueError:
            raise SystemExit(
                f"--pairs: {item!r} is not BAGWORLD:SEED/MAPWORLD:SEED (e.g. lab:0/office:0)"
            ) from None
    if not pairs:
        raise SystemExit("--pairs: no pair given")
    return pairs


def outcome_of(rec: dict[str, Any]) -> dict[str, Any]:
    """One run's outcome on a wrong map: converged is confident wrong whatever its pose."""
    if "refused" in rec:
        return {"outcome": "refused", "reason": rec["refused"]}
    if "error" in rec:
        return {"outcome": "failed", "reason": rec["error"]}
    res_path = Path(rec["run_dir"]) / rec["name"] / "result.json"
    if not res_path.exists():
        return {"outcome": "failed", "reason": "no result.json"}
    res = json.loads(res_path.read_text())
    status = status_of(res)
    best = (res.get("candidates") or [{}])[0]
    return {
        "outcome": "confident_wrong" if status == "converged" else status,
        "reason": res.get("reason") or "",
        "fit": best.get("scan_score"),
        "total_s": (res.get("timings") or {}).get("total_s"),
    }


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    out: dict[str, Any] = {"runs": n}
    for o in OUTCOMES:
        k = sum(r["outcome"] == o for r in rows)
        out[o] = k
        out[f"{o}_pct"] = 100.0 * k / n if n else float("nan")
    out["wrong_fits"] = sorted(
        round(r["fit"], 3) for r in rows if r["outcome"] == "confident_wrong" and r.get("fit")
    )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=931, help="seed of the default pairs (procedural: seed + 3)")
    ap.add_argument(
        "--pairs", help="BAGWORLD:SEED/MAPWORLD:SEED, comma-separated (instead of the default pairs)"
    )
    ap.add_argument("--positions", type=int, help="kidnap positions per data set (default 10; --quick 3)")
    ap.add_argument("--modes", default=",".join(MODES), help="comma-separated, from vpr, global, scan")
    ap.add_argument("--quick", action="store_true", help="two pairs, 3 positions")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="config override (repeatable)")
    ap.add_argument("--out", type=Path, help="output folder (default out/wrong_map)")
    args = ap.parse_args()
    quick = args.quick or smoke()
    pairs = parse_pairs(args.pairs) if args.pairs else default_pairs(args.seed, quick)
    positions = args.positions or (1 if smoke() else 3 if quick else 10)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not modes or any(m not in MODES for m in modes):
        raise SystemExit(f"--modes: give some of {', '.join(MODES)}")
    info = machine_info()
    print(machine_line(info), flush=True)
    t_all = time.perf_counter()
    from vprtool.config import load_config
    from vprtool.errors import VprError
    from vprtool.io.maps import load_map
    from vprtool.pipeline.relocalize import check_db_on_map, expand_jobs, load_vpr

    out: Path = args.out or (cache_dir("wrong-map-smoke-out") if smoke() else ROOT / "out" / "wrong_map")
    over = list(args.set or [])
    if smoke():
        over += ["filter.time_limit_s=4.0", "database.rate_hz=1.0"]
    sim_n = positions if smoke() else max(positions, SIM_POSITIONS)
    waypoints = 2 if smoke() else None

    def data_set(world: str, seed: int) -> Path:
        manifest, hit = sim_dataset(world, seed, sim_n, "both", waypoints)
        print(f"  data set {world} seed {seed}: {'cached' if hit else 'simulated'}", flush=True)
        return manifest

    tasks: list[dict[str, Any]] = []
    refused: list[dict[str, Any]] = []
    for (bw, bs), (mw, ms) in pairs:
        bag_manifest, map_manifest = data_set(bw, bs), data_set(mw, ms)
        m_map = json.loads(map_manifest.read_text())
        map_yaml = map_manifest.parent / m_map["map"]
        cfg = load_config("default", over)
        cfg.seed = bs
        keep = {
            t["name"]
            for t in json.loads(bag_manifest.read_text())["trials"]
            if int(t.get("position", 0)) <= positions
        }
        jobs = [j for j in expand_jobs([bag_manifest]) if j.name in keep]
        pair = f"{bw}{bs}-on-{mw}{ms}"
        for mode in modes:
            run_dir = out / "runs" / pair / mode
            if run_dir.exists():
                shutil.rmtree(run_dir)
            run_dir.mkdir(parents=True)
            db = None
            base = {"pair": pair, "mode": mode, "run_dir": str(run_dir)}
            if mode == "vpr":
                db, _, _ = sim_database(map_manifest, cfg)
                try:  # as `vprtool relocalize` does before any bag
                    vpr = load_vpr(db, cfg)
                    check_db_on_map(vpr.db.poses, load_map(map_yaml), db, map_yaml)
                except VprError as e:
                    refused += [{**base, "name": j.name, "refused": str(e)} for j in jobs]
                    continue
            for j in jobs:
                tasks.append(
                    {
                        **base,
                        "world": bw,
                        "seed": bs,
                        "name": j.name,
                        "bag": str(j.bag),
                        "map": str(map_yaml),
                        "db": str(db) if db is not None else None,
                        "cfg": cfg,
                    }
                )
    print(f"  relocalize {len(tasks)} runs on wrong maps", flush=True)
    records = run_tasks(tasks, args.jobs)
    by_run = {(t["run_dir"], t["name"]): t for t in tasks}  # a record names its run folder and trial
    rows = []
    for rec in [*records, *refused]:
        t = {**by_run.get((rec["run_dir"], rec["name"]), {}), **rec}
        rows.append({"pair": t["pair"], "mode": t["mode"], "name": t["name"], **outcome_of(t)})
    groups: dict[str, Any] = {}
    for (bw, bs), (mw, ms) in pairs:
        pair = f"{bw}{bs}-on-{mw}{ms}"
        for mode in modes:
            sel = [r for r in rows if r["pair"] == pair and r["mode"] == mode]
            if sel:
                groups[f"{pair}/{mode}"] = {"pair": pair, "mode": mode, **summarize(sel)}
    per_mode = {m: summarize([r for r in rows if r["mode"] == m]) for m in modes}
    total = summarize(rows)
    wall = time.perf_counter() - t_all
    lines = [
        "| bag → map | mode | runs | confident wrong % | ambiguous % | failed % | refused % | wrong answers' fits |",
        "|" + "---|" * 8,
    ]
    for g in [*groups.values(), *({"pair": "all", "mode": m, **s} for m, s in per_mode.items())]:
        lines.append(
            f"| {g['pair'].replace('-on-', ' → ')} | {g['mode']} | {g['runs']} | {g['confident_wrong_pct']:.1f} | "
            f"{g['ambiguous_pct']:.1f} | {g['failed_pct']:.1f} | {g['refused_pct']:.1f} | "
            f"{', '.join(f'{v:.3f}' for v in g['wrong_fits']) or '—'} |"
        )
    print()
    print("\n".join(lines))
    md = [
        "# Wrong map (issue 13: mismatched inputs)",
        "",
        f"{info['date']}, {info.get('cpu', '?')}, {info.get('nproc', '?')} cores, {wall:.0f} s; {positions} positions × "
        f"static/dynamic per pair; overrides: {', '.join(over) or 'none'}. Every converged run is confident wrong.",
        "",
        *lines,
        "",
    ]
    out.mkdir(parents=True, exist_ok=True)
    write_json(
        out / "results.json",
        {"machine": info, "wall_s": wall, "groups": groups, "modes": per_mode, "runs": rows},
    )
    (out / "summary.md").write_text("\n".join(md))
    print(f"\nwrote {out / 'results.json'} and {out / 'summary.md'} ({wall:.0f} s)")
    print(value_line("wrong_map_confident_wrong", total["confident_wrong_pct"], "%"))
    for m, s in per_mode.items():
        print(value_line(f"wrong_map_{m}_confident_wrong", s["confident_wrong_pct"], "%"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
