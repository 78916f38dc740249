"""Calibrate ``scanmatch.min_fit`` and ``scanmatch.margin`` on simulated query spins.

For every trial of the simulated lab, office and willow data sets (``vprtool sim``, seed 0,
10 positions x static/dynamic, cached like ``accuracy.py``'s), ``scan_relocalize`` runs on the
trial's spin with the decision switched off (``min_fit = margin = 0``) and records the best
distinct candidate's fit, the runner-up's, and whether the best is right (<= 0.5 m, 15 deg of
the true pose at the reference scan). Then:

- ``min_fit``: below the lowest fit of a *right* best candidate (people in the room included),
  so no spin the matcher gets right is called failed;
- ``margin``: above the largest lead a *wrong* best candidate had over its runner-up, so every
  wrong best is called ambiguous instead of converged.

It prints the table and what the configured values decide (converged right / converged wrong /
ambiguous / failed per world).

    python benchmarks/scan_calibrate.py            # lab, office, willow (simulates office/willow once, minutes)
    python benchmarks/scan_calibrate.py --quick    # lab only

RESULT lines (first = headline): scancal_wrong_converged (with the configured values; goal 0),
scancal_min_right_fit, scancal_max_wrong_lead, then per world _right / _ambiguous / _wrong.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_line, sim_dataset, smoke, value_line  # noqa: E402

from vprtool.config import load_config  # noqa: E402
from vprtool.core.geometry import angle_diff  # noqa: E402
from vprtool.io.bags import open_bag  # noqa: E402
from vprtool.io.groundtruth import read_trajectory  # noqa: E402
from vprtool.io.maps import load_map  # noqa: E402
from vprtool.pipeline.scanmode import make_pyramid, scan_relocalize  # noqa: E402


def trials(manifest: Path) -> list[dict[str, object]]:
    """Best fit, runner-up fit and rightness of every trial of one simulated data set."""
    m = json.loads(manifest.read_text())
    root = manifest.parent
    cfg = load_config("default", ["scanmatch.margin=0.0", "scanmatch.min_fit=0.0"])
    grid = load_map(root / m["map"])
    pyr = make_pyramid(grid, cfg)
    rows: list[dict[str, object]] = []
    for t in m["trials"]:
        bag = root / t["bag"]
        traj = read_trajectory(root / "truth" / "trajectories" / f"{t['name']}.csv")
        with open_bag(bag) as b:
            start = b.start_ns
        out, det = scan_relocalize(bag, grid, cfg, pyramid=pyr)
        g = traj.interpolate(np.array([start + int(det["ref_t_s"] * 1e9)]), tolerance_ns=int(1e8))[0]
        c = out.candidates
        right = bool(
            c
            and math.hypot(c[0].x - g[0], c[0].y - g[1]) <= 0.5
            and abs(math.degrees(float(angle_diff(c[0].yaw, g[2])))) <= 15
        )
        rows.append(
            {
                "name": t["name"],
                "best": c[0].scan_score if c else 0.0,
                "second": c[1].scan_score if len(c) > 1 else None,
                "right": right,
            }
        )
        sec = rows[-1]["second"]
        print(
            f"  {m['world']} {t['name']}: best {rows[-1]['best']:.3f} "
            f"second {'—' if sec is None else f'{sec:.3f}'} {'right' if right else 'WRONG'}",
            flush=True,
        )
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the lab only")
    args = ap.parse_args()
    tiny = smoke()
    worlds = ["lab"] if (args.quick or tiny) else ["lab", "office", "willow"]
    print(machine_line(), flush=True)
    cfg = load_config("default")
    min_fit, margin = cfg.scanmatch.min_fit, cfg.scanmatch.margin
    per: dict[str, list[dict[str, object]]] = {}
    for w in worlds:
        manifest, _ = sim_dataset(
            w, 0, 1 if tiny else 10, "static" if tiny else "both", waypoints=3 if tiny else None
        )
        per[w] = trials(manifest)
    allrows = [r for rows in per.values() for r in rows]
    right_fits = [float(r["best"]) for r in allrows if r["right"]]  # type: ignore[arg-type]
    leads = [float(r["best"]) - float(r["second"] or 0.0) for r in allrows if not r["right"]]  # type: ignore[arg-type]
    lines = []
    wrong_conv = 0
    tail = []
    for w, rows in per.items():
        n = len(rows)
        conv_right = amb = conv_wrong = failed = 0
        for r in rows:
            best, sec = float(r["best"]), r["second"]  # type: ignore[arg-type]
            if best < min_fit:
                failed += 1
            elif sec is not None and float(sec) >= best - margin:  # type: ignore[arg-type]
                amb += 1
            elif r["right"]:
                conv_right += 1
            else:
                conv_wrong += 1
        wrong_conv += conv_wrong
        print(
            f"{w}: converged right {conv_right}/{n}, ambiguous {amb}, converged WRONG {conv_wrong}, failed {failed} "
            f"(min_fit {min_fit}, margin {margin})",
            flush=True,
        )
        tail += [
            value_line(f"scancal_{w}_right", conv_right / n),
            value_line(f"scancal_{w}_ambiguous", amb / n),
            value_line(f"scancal_{w}_wrong", conv_wrong / n),
        ]
    print(
        f"lowest right fit {min(right_fits, default=math.nan):.3f} (min_fit must stay below); "
        f"largest wrong lead {max(leads, default=math.nan):.4f} (margin must stay above)",
        flush=True,
    )
    lines.append(value_line("scancal_wrong_converged", float(wrong_conv)))
    lines.append(value_line("scancal_min_right_fit", min(right_fits, default=math.nan)))
    lines.append(value_line("scancal_max_wrong_lead", max(leads, default=math.nan)))
    for ln in lines + tail:
        print(ln)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
