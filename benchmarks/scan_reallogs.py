"""``--mode scan`` vs ``--mode global`` on real laser logs (Radish CARMEN: intel, freiburg-079).

Each log is imported with ``vprtool.pipeline.carmen.import_carmen`` (bag with drifting
odometry synthesised from the corrected poses, seed 0; occupancy map from the corrected poses;
cached under ``benchmarks/.cache/carmen``, shared with ``carmen_global.py``). Then K random
windows of ``--window-s`` seconds (seeded) are relocalized twice, from nothing but the map,
the scans and the odometry of the window:

- **scan**: :func:`vprtool.pipeline.scanmode.scan_relocalize` with ``configs/default.yaml``:
  the window's scans fused into a submap (capped at ``scanmatch.max_travel_m`` of odometry
  before the window's last scan), matched against the whole map by branch and bound, decided
  converged / ambiguous / failed. Its answer is the pose at the window's last fused scan.
- **global**: ``relocalize_bag(..., mode="global")`` (the uniform-cloud particle filter of
  ``vprtool relocalize --mode global``, ``configs/default.yaml``: ``filter.particles``
  particles) started at the window's start, given the window's length as its time limit.

Success: the method names a pose (scan: ``converged``; global: the filter's convergence rule
held) within 0.5 m and 15 degrees of the corrected pose at that time. **Confident wrong**:
it names a pose outside those bounds. Scan mode may also answer ``ambiguous`` or ``failed``
(no answer; never counted as success). Time: wall-clock seconds per window (scan: the whole
``scan_relocalize`` call with the map's pyramid built once per log, reported apart; global:
the whole ``relocalize_bag`` call), median.

Data: the Radish repository (Intel Research Lab Seattle; University of Freiburg building 079),
as redistributed in acschaefer/ple; corrected poses from GMapping. Cite the original authors.

    python benchmarks/scan_reallogs.py            # K = 20 windows of 60 s per log, both modes
    python benchmarks/scan_reallogs.py --quick    # K = 5

RESULT lines (first = headline), per log (intel, freiburg079):
    carmen_<log>_scan_success / _scan_wrong / _scan_ambiguous / _scan_failed / _scan_time_s
    carmen_<log>_global_success / _global_wrong / _global_time_s
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import DATASETS, machine_line, smoke, value_line, write_json  # noqa: E402
from carmen_global import LOGS, imported  # noqa: E402

from vprtool.config import load_config  # noqa: E402
from vprtool.core.geometry import angle_diff  # noqa: E402
from vprtool.io.bags import open_bag  # noqa: E402
from vprtool.io.maps import load_map  # noqa: E402
from vprtool.pipeline.relocalize import BagJob, relocalize_bag  # noqa: E402
from vprtool.pipeline.scanmode import make_pyramid, scan_relocalize  # noqa: E402


def truth(folder: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """The bag, scan times (s from the bag's first message) and corrected poses."""
    summary = json.loads((folder / "import.json").read_text())
    bag = folder / summary["files"]["bag"]
    with open_bag(bag) as b:
        rows = [(t, m.pose) for _, t, m in b.messages("/ground_truth")]
        start = b.start_ns
    t_s = (np.array([t for t, _ in rows]) - start) * 1e-9
    return bag, t_s, np.array([p for _, p in rows], dtype=np.float64)


def near(t_s: np.ndarray, gt: np.ndarray, t: float, pose: tuple[float, float, float]) -> tuple[float, float]:
    """Position (m) and yaw (deg) error of ``pose`` against the corrected pose nearest ``t``."""
    k = int(np.argmin(np.abs(t_s - t)))
    e = math.hypot(pose[0] - gt[k, 0], pose[1] - gt[k, 1])
    return e, abs(math.degrees(float(angle_diff(pose[2], gt[k, 2]))))


def share(trials: list[dict[str, Any]], key: str, val: str) -> float:
    return sum(1 for r in trials if r.get(key) == val) / len(trials) if trials else math.nan


def med(trials: list[dict[str, Any]], key: str) -> float:
    v = [float(r[key]) for r in trials if r.get(key) is not None]
    return statistics.median(v) if v else math.nan


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="5 windows per log")
    ap.add_argument("--k", type=int, default=None, help="windows per log (default 20; quick 5)")
    ap.add_argument("--window-s", type=float, default=60.0, help="window length (s of log time)")
    ap.add_argument("--logs", default="intel,freiburg079", help="comma-separated: intel, freiburg079")
    ap.add_argument("--no-global", action="store_true", help="skip the --mode global runs")
    ap.add_argument("--set", action="append", default=[], help="config override, e.g. scanmatch.margin=0.05")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="write every window to this JSON file")
    args = ap.parse_args()
    tiny = smoke()
    k = args.k or (1 if tiny else 5 if args.quick else 20)
    window = 20.0 if tiny else args.window_s
    names = ["intel"] if tiny else [n.strip() for n in args.logs.split(",") if n.strip()]
    print(machine_line(), flush=True)
    if not (DATASETS / "carmen").exists():
        print(f"data sets not found at {DATASETS}; nothing to do")
        return 1
    for name in names:
        if name not in LOGS:
            print(f"unknown log {name!r}; choose from {', '.join(LOGS)}")
            return 2
    cfg = load_config("default", args.set)
    lo = cfg.eval.success_dist
    lo_yaw = cfg.eval.success_yaw_deg
    print(
        f"K={k} windows of {window:g} s per log, seed {args.seed}; success <= {lo} m and {lo_yaw} deg",
        flush=True,
    )
    report: dict[str, Any] = {"k": k, "window_s": window, "logs": {}}
    lines: list[str] = []
    for name in names:
        folder = imported(name, 150 if tiny else None, args.seed)
        bag, t_s, gt = truth(folder)
        grid = load_map(folder / "map.yaml")
        t = time.perf_counter()
        pyr = make_pyramid(grid, cfg)
        t_pyr = time.perf_counter() - t
        rng = np.random.default_rng([args.seed, 18])
        ok = np.nonzero(t_s <= t_s[-1] - window)[0]
        starts = sorted(int(i) for i in rng.choice(ok, size=min(k, ok.size), replace=False))
        trials: list[dict[str, Any]] = []
        for j, s in enumerate(starts):
            a, b = float(t_s[s]), float(t_s[s] + window)
            t = time.perf_counter()
            out, det = scan_relocalize(bag, grid, cfg, a, b, pyramid=pyr)
            wall = time.perf_counter() - t
            row: dict[str, Any] = {"start_s": a, "end_s": b, "status": out.status, "scan_wall_s": wall}
            row["match_s"] = det["timings"]["match_s"]
            row["used"] = len(det["used"])
            if out.best is not None:
                e, ey = near(t_s, gt, det["ref_t_s"], (out.best.x, out.best.y, out.best.yaw))
                row.update(error_m=e, error_deg=ey, score=out.best.scan_score)
                row["runner_up"] = out.candidates[1].scan_score if len(out.candidates) > 1 else None
            within = out.best is not None and row["error_m"] <= lo and row["error_deg"] <= lo_yaw
            row["scan"] = ("success" if within else "wrong") if out.status == "converged" else out.status
            msg = f"  {name} window {j + 1}/{len(starts)} at {a:.0f} s: scan {row['scan']}"
            if "error_m" in row:
                msg += f" ({row['error_m']:.2f} m, {row['error_deg']:.1f} deg, fit {row['score']:.3f})"
            msg += f" {wall:.2f} s"
            if not args.no_global:
                gcfg = load_config(
                    "default",
                    args.set + [f"query.start_s={a}", f"query.end_s={a}", f"filter.time_limit_s={window}"],
                )
                with tempfile.TemporaryDirectory() as tmp:
                    t = time.perf_counter()
                    r = relocalize_bag(
                        BagJob(f"w{j}", bag), grid, "global", gcfg, None, Path(tmp), plots=False
                    )
                    gwall = time.perf_counter() - t
                fp = r.final_pose
                assert fp is not None
                ge, gey = near(t_s, gt, fp.t_s, (fp.x, fp.y, fp.yaw))
                gwithin = ge <= lo and gey <= lo_yaw
                row.update(
                    global_wall_s=gwall, global_error_m=ge, global_error_deg=gey, global_fit=r.final_fit
                )
                if r.candidates:
                    row["global_see_through"] = r.candidates[0].see_through
                # the same honest outcome as every mode: converged (right or wrong), ambiguous, failed
                row["global"] = ("success" if gwithin else "wrong") if r.converged else r.status
                msg += f" | global {row['global']} ({ge:.2f} m, {gey:.0f} deg) {gwall:.1f} s"
            print(msg, flush=True)
            trials.append(row)
        summ = {
            "scan_success": share(trials, "scan", "success"),
            "scan_wrong": share(trials, "scan", "wrong"),
            "scan_ambiguous": share(trials, "scan", "ambiguous"),
            "scan_failed": share(trials, "scan", "failed"),
            "scan_time_s": med(trials, "scan_wall_s"),
            "scan_match_s": med(trials, "match_s"),
            "pyramid_s": t_pyr,
        }
        if not args.no_global:
            summ.update(
                global_success=share(trials, "global", "success"),
                global_wrong=share(trials, "global", "wrong"),
                global_ambiguous=share(trials, "global", "ambiguous"),
                global_time_s=med(trials, "global_wall_s"),
            )
        print(
            f"{name}: scan success {summ['scan_success']:.0%}, confident wrong {summ['scan_wrong']:.0%}, "
            f"ambiguous {summ['scan_ambiguous']:.0%}, failed {summ['scan_failed']:.0%}, "
            f"median {summ['scan_time_s']:.2f} s (match {summ['scan_match_s']:.2f} s; pyramid once {t_pyr:.2f} s)"
            + (
                ""
                if args.no_global
                else f" | global success {summ['global_success']:.0%}, confident wrong {summ['global_wrong']:.0%}, "
                f"ambiguous {summ['global_ambiguous']:.0%}, median {summ['global_time_s']:.1f} s"
            ),
            flush=True,
        )
        report["logs"][name] = {"summary": summ, "trials": trials}
        lines += [
            value_line(f"carmen_{name}_scan_success", summ["scan_success"]),
            value_line(f"carmen_{name}_scan_wrong", summ["scan_wrong"]),
            value_line(f"carmen_{name}_scan_ambiguous", summ["scan_ambiguous"]),
            value_line(f"carmen_{name}_scan_failed", summ["scan_failed"]),
            value_line(f"carmen_{name}_scan_time_s", summ["scan_time_s"], "s"),
        ]
        if not args.no_global:
            lines += [
                value_line(f"carmen_{name}_global_success", summ["global_success"]),
                value_line(f"carmen_{name}_global_wrong", summ["global_wrong"]),
                value_line(f"carmen_{name}_global_ambiguous", summ["global_ambiguous"]),
                value_line(f"carmen_{name}_global_time_s", summ["global_time_s"], "s"),
            ]
    if args.json:
        write_json(args.json, report)
    for ln in lines:
        print(ln)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
