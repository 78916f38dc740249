"""Lidar-only global relocalization on real laser logs (Radish CARMEN: intel, freiburg-079).

Each log is imported with ``vprtool.pipeline.carmen.import_carmen`` (bag with drifting
odometry synthesised from the corrected poses, occupancy map built from the corrected poses
and scans; cached under ``benchmarks/.cache/carmen``). Then, from K random start indices from
which the robot still drives ``--window-m`` metres (a driving robot, not an in-place spin),
the particle filter of ``vprtool.core.particle_filter`` starts uniform over the free space
(``init_uniform``; KLD-adaptive count from ``--particles`` down to 500) and is fed the
consecutive scans with their odometry over that window — no images: the thesis' MCL-only
baseline. A trial succeeds when, at the end of the window, the filter's convergence rule
holds (score >= 0.85, spread <= 0.3 m) and its estimate is within 0.5 m and 15 degrees of the
corrected pose; its time to converge is when the estimate entered those bounds for good. A
trial whose rule holds on a wrong pose at the end is a false convergence.

The filter as configured multiplies 60 beam likelihoods, which collapses a uniform cloud onto
its best particle at the first update; ``--likelihood-scales`` also runs it tempered
(``ParticleFilter(likelihood_scale=...)``), reported with a ``_t<scale>`` suffix.

Data: the Radish repository (Intel Research Lab Seattle; University of Freiburg building 079),
as redistributed in acschaefer/ple; corrected poses from GMapping. Cite the original authors.

    python benchmarks/carmen_global.py            # K = 20 per log, 20000 particles
    python benchmarks/carmen_global.py --quick    # K = 6, 10000 particles, 10 m windows

RESULT lines (first = headline):
    carmen_intel_global_success         fraction of trials converged to the right pose
    carmen_intel_global_time_s          median log time to convergence of the successes (s)
    carmen_intel_global_travel_m        median distance driven until convergence (m)
    carmen_intel_global_updates         median filter updates until convergence
    carmen_intel_global_false_converge  fraction whose filter says converged on a wrong pose
    (the same for freiburg079; then the tempered runs; then carmen_<log>_crispness, the
    fraction of scan end points within one cell of an occupied cell of the built map)
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import DATASETS, cache_dir, machine_line, smoke, value_line, write_json  # noqa: E402

from vprtool.config import Config  # noqa: E402
from vprtool.core.geometry import angle_diff  # noqa: E402
from vprtool.core.particle_filter import ParticleFilter  # noqa: E402
from vprtool.core.sensor import LikelihoodField  # noqa: E402
from vprtool.io.bags import open_bag  # noqa: E402
from vprtool.io.maps import load_map  # noqa: E402
from vprtool.io.odometry import read_odometry, scans_with_odometry  # noqa: E402
from vprtool.pipeline.carmen import import_carmen  # noqa: E402

LOGS = {"intel": "intel-corrected.log.gz", "freiburg079": "freiburg-079-corrected.log.gz"}


def imported(name: str, max_scans: int | None, seed: int) -> Path:
    """Import a log once (cached by name, scan limit and seed); the import folder."""
    src = DATASETS / "carmen" / LOGS[name]
    tag = f"{name}-s{seed}" + (f"-n{max_scans}" if max_scans else "")
    out = cache_dir("carmen") / tag
    if not (out / "import.json").exists():
        t = time.perf_counter()
        import_carmen(src, out, seed=seed, overwrite=True, max_scans=max_scans)
        print(f"  imported {name} in {time.perf_counter() - t:.1f} s", flush=True)
    return out


def load_run(folder: Path) -> dict[str, object]:
    """Scans (with odometry) and corrected poses of an imported bag, in memory."""
    summary = json.loads((folder / "import.json").read_text())
    bag_path = folder / summary["files"]["bag"]
    t_l, od_l, rg_l, gt_l = [], [], [], []
    with open_bag(bag_path) as bag:
        gt = {t: m.pose for _, t, m in bag.messages("/ground_truth")}
        angles = None
        range_min = range_max = 0.0
        track = read_odometry(bag, "/odom", "odom", "base_link")
        for t, odom, scan in scans_with_odometry(bag, "/scan", track):
            if odom is None:
                continue
            if angles is None:
                angles = scan.angles()
                range_min, range_max = scan.range_min, scan.range_max
            t_l.append(t)
            od_l.append(odom)
            rg_l.append(scan.ranges)
            gt_l.append(gt[t])
        start = bag.start_ns
    return {
        "t_s": (np.asarray(t_l) - start) * 1e-9,
        "odom": np.asarray(od_l),
        "ranges": np.asarray(rg_l),
        "gt": np.asarray(gt_l),
        "angles": angles,
        "range_min": range_min,
        "range_max": range_max,
        "crispness": float(summary["crispness"]),
        "map": folder / "map.yaml",
        "scans": int(summary["scans"]),
    }


def start_indices(gt: np.ndarray, k: int, window_m: float, rng: np.random.Generator) -> list[int]:
    """K distinct start indices from which the robot still drives ``window_m`` metres."""
    steps = np.hypot(np.diff(gt[:, 0]), np.diff(gt[:, 1]))
    cum = np.concatenate([[0.0], np.cumsum(steps)])
    ok = np.nonzero(cum[-1] - cum >= window_m)[0]
    if ok.size == 0:
        ok = np.arange(max(gt.shape[0] // 2, 1))
    pick = rng.choice(ok.size, size=min(k, ok.size), replace=False)
    return sorted(int(ok[j]) for j in pick)


def trial(
    run: dict[str, object],
    sensor: LikelihoodField,
    cfg: Config,
    start: int,
    particles: int,
    window_m: float,
    max_updates: int,
    likelihood_scale: float,
    rng: np.random.Generator,
) -> dict[str, object]:
    """One global relocalization from scan ``start`` over ``window_m`` metres of driving.

    Success: at the end of the window the filter's convergence rule holds and the estimate is
    within the success bounds. ``time_s``/``travel_m``/``updates``: from the start to the first
    update after which the estimate stays within the bounds to the end (successes only).
    ``first_converged_s``: when the filter's own rule first held (it may fire on a wrong pose).
    """
    f = cfg.filter
    pf = ParticleFilter(
        sensor,
        alphas=f.alphas,
        update_min_d=f.update_min_d,
        update_min_a=f.update_min_a,
        resample_ess=f.resample_ess,
        kld=True,
        min_particles=min(500, particles),
        max_particles=particles,
        pf_err=f.pf_err,
        pf_z=f.pf_z,
        likelihood_scale=likelihood_scale,
    )
    pf.init_uniform(particles, rng)
    t_s = run["t_s"]
    odom = run["odom"]
    ranges = run["ranges"]
    gt = run["gt"]
    angles = run["angles"]
    assert isinstance(t_s, np.ndarray) and isinstance(odom, np.ndarray) and isinstance(ranges, np.ndarray)
    assert isinstance(gt, np.ndarray) and isinstance(angles, np.ndarray)
    wall = time.perf_counter()
    travel = 0.0
    rows: list[tuple[float, float, int, bool, bool]] = []  # t, travel, update, within, converged
    first_conv: float | None = None
    i = start
    updates = 0
    rmin, rmax = run["range_min"], run["range_max"]
    assert isinstance(rmin, float) and isinstance(rmax, float)
    while i < t_s.size and travel < window_m and updates < max_updates:
        if i > start:
            travel += float(np.hypot(*(gt[i, :2] - gt[i - 1, :2])))
        if pf.step(odom[i], ranges[i], angles, rng, rmin, rmax):
            updates += 1
            e = pf.estimate()
            err = float(np.hypot(*(e.pose[:2] - gt[i, :2])))
            yerr = abs(float(np.degrees(angle_diff(e.pose[2], gt[i, 2]))))
            within = err <= cfg.eval.success_dist and yerr <= cfg.eval.success_yaw_deg
            conv = e.score >= f.converge_score and e.spread <= f.converge_spread
            if conv and first_conv is None:
                first_conv = float(t_s[i] - t_s[start])
            rows.append((float(t_s[i] - t_s[start]), travel, updates, within, conv))
            last = (err, yerr, conv, within)
        i += 1
    out: dict[str, object] = {"start": start, "updates_run": updates, "travel_run_m": travel}
    out["wall_s"] = time.perf_counter() - wall
    out["first_converged_s"] = first_conv
    if not rows:
        out.update(success=False, converged=False)
        return out
    err, yerr, conv, within = last
    out.update(final_error_m=err, final_error_deg=yerr, converged=conv, success=bool(conv and within))
    if out["success"]:
        k = len(rows) - 1
        while k > 0 and rows[k - 1][3]:
            k -= 1
        out.update(time_s=rows[k][0], travel_m=rows[k][1], updates=rows[k][2])
    return out


def summarise(trials: list[dict[str, object]]) -> dict[str, float]:
    ok = [t for t in trials if t["success"]]
    wrong = [t for t in trials if t["converged"] and not t["success"]]
    n = len(trials)

    def med(key: str, rows: list[dict[str, object]]) -> float:
        vals = [float(t[key]) for t in rows if t.get(key) is not None]  # type: ignore[arg-type]
        return statistics.median(vals) if vals else math.nan

    return {
        "success": len(ok) / n if n else math.nan,
        "false_converge": len(wrong) / n if n else math.nan,
        "time_s": med("time_s", ok),
        "travel_m": med("travel_m", ok),
        "updates": med("updates", ok),
        "wall_s": med("wall_s", trials),
        "n": float(n),
        "ok": float(len(ok)),
        "wrong": float(len(wrong)),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--quick", action="store_true", help="fewer trials and particles (about a minute per log)"
    )
    ap.add_argument("--k", type=int, default=None, help="start points per log (default 20; quick 6)")
    ap.add_argument(
        "--particles", type=int, default=None, help="initial particles (default 20000; quick 10000)"
    )
    ap.add_argument(
        "--window-m", type=float, default=None, help="metres driven per trial (default 20; quick 10)"
    )
    ap.add_argument("--max-updates", type=int, default=400, help="filter updates per trial at most")
    ap.add_argument(
        "--likelihood-scales",
        default="1.0,0.2",
        help="exponents on the scan likelihood, comma-separated; 1 = the filter as configured, the "
        "first is the headline; < 1 tempers the 60-beam product so the cloud does not collapse at once",
    )
    ap.add_argument("--logs", default="intel,freiburg079", help="comma-separated: intel, freiburg079")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="write all trials to this JSON file")
    args = ap.parse_args()
    tiny = smoke()
    quick = args.quick or tiny
    k = args.k or (1 if tiny else 6 if quick else 20)
    particles = args.particles or (2000 if tiny else 10000 if quick else 20000)
    window_m = args.window_m or (1.0 if tiny else 10.0 if quick else 20.0)
    max_updates = 5 if tiny else args.max_updates
    scales = [float(v) for v in args.likelihood_scales.split(",") if v.strip()]
    names = ["intel"] if tiny else [n.strip() for n in args.logs.split(",") if n.strip()]
    print(machine_line(), flush=True)
    print(
        f"K={k} particles={particles} window={window_m} m (<= {max_updates} updates) "
        f"likelihood scales={scales} seed={args.seed}",
        flush=True,
    )
    if not (DATASETS / "carmen").exists():
        print(f"data sets not found at {DATASETS}; nothing to do")
        return 1
    for name in names:
        if name not in LOGS:
            print(f"unknown log {name!r}; choose from {', '.join(LOGS)}")
            return 2
    cfg = Config()
    f = cfg.filter
    report: dict[str, object] = {
        "k": k,
        "particles": particles,
        "window_m": window_m,
        "max_updates": max_updates,
        "likelihood_scales": scales,
        "logs": {},
    }
    lines: list[str] = []
    tail: list[str] = []
    for name in names:
        folder = imported(name, 150 if tiny else None, args.seed)
        run = load_run(folder)
        grid = load_map(run["map"])  # type: ignore[arg-type]
        sensor = LikelihoodField(
            grid,
            z_hit=f.z_hit,
            z_rand=f.z_rand,
            sigma_hit=f.sigma_hit,
            max_range=f.laser_max_range,
            max_dist=f.likelihood_max_dist,
            beams=f.beams,
        )
        gt = run["gt"]
        assert isinstance(gt, np.ndarray)
        starts = start_indices(gt, k, window_m, np.random.default_rng([args.seed, 7]))
        per_scale: dict[str, object] = {}
        for si, scale in enumerate(scales):
            trials = []
            for j, s in enumerate(starts):
                r = trial(
                    run,
                    sensor,
                    cfg,
                    s,
                    particles,
                    window_m,
                    max_updates,
                    scale,
                    np.random.default_rng([args.seed, 11, s]),
                )
                trials.append(r)
                state = "ok" if r["success"] else ("WRONG" if r["converged"] else "not converged")
                extra = f" from {r['time_s']:.1f} s / {r['travel_m']:.1f} m" if r["success"] else ""
                if "final_error_m" in r:
                    extra += f", final error {r['final_error_m']:.2f} m {r['final_error_deg']:.0f} deg"
                print(
                    f"  {name} scale {scale:g} trial {j + 1}/{len(starts)} start {s}: {state}{extra} "
                    f"({r['wall_s']:.1f} s wall)",
                    flush=True,
                )
            sm = summarise(trials)
            print(
                f"{name} (likelihood scale {scale:g}): success {sm['ok']:g}/{sm['n']:g}, wrong convergence "
                f"{sm['wrong']:g}, median time {sm['time_s']:.1f} s, travel {sm['travel_m']:.1f} m, "
                f"updates {sm['updates']:g}; median wall {sm['wall_s']:.1f} s per trial",
                flush=True,
            )
            suffix = "" if si == 0 else f"_t{scale:g}"
            block = [
                value_line(f"carmen_{name}_global_success{suffix}", sm["success"]),
                value_line(f"carmen_{name}_global_time_s{suffix}", sm["time_s"], "s"),
                value_line(f"carmen_{name}_global_travel_m{suffix}", sm["travel_m"], "m"),
                value_line(f"carmen_{name}_global_updates{suffix}", sm["updates"]),
                value_line(f"carmen_{name}_global_false_converge{suffix}", sm["false_converge"]),
            ]
            (lines if si == 0 else tail).extend(block)
            per_scale[f"{scale:g}"] = {"summary": sm, "trials": trials}
        print(f"{name}: map crispness {run['crispness']:.3f} ({run['scans']} scans)", flush=True)
        tail.append(value_line(f"carmen_{name}_crispness", float(run["crispness"])))  # type: ignore[arg-type]
        report["logs"][name] = {"crispness": run["crispness"], "scans": run["scans"], "scales": per_scale}  # type: ignore[index]
    if args.json:
        write_json(args.json, report)
    for line in lines + tail:
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
