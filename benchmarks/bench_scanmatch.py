"""Global scan matching (``--mode scan``): branch and bound vs brute force on 500/2000/8000 m².

Maps: seeded synthetic office floors (square, ``A`` m² at 0.05 m cells): a grid of rooms
(4-7 m) with walls, one or two doors each, and furniture boxes, so that places differ but
look alike. Query: one 360-degree, 360-beam scan (12 m range, 2 cm range noise) from a random
free pose at least 0.4 m from any wall, downsampled as scan mode does (``scanmatch.voxel``,
``scanmatch.max_points``).

- ``ours``: :func:`vprtool.core.globalmatch.match` with the ``configs/default.yaml``
  settings (0.1 m lattice, 1-degree yaw steps, every pose within ``scanmatch.window`` of the
  optimum, 5 distinct candidates, each refined on the full-resolution field), pyramid built
  beforehand (its time is reported apart), numba compiled beforehand. Median over queries.
- ``baseline``: brute force at the same lattice and yaw step
  (:func:`vprtool.core.globalmatch.brute_force`: every free cell x every yaw, the same
  compiled kernel, on both cores) — also the exactness check: the branch-and-bound optimum
  must equal the brute-force maximum (score to 1e-12, same pose), and its candidates must be
  exactly those brute force picks (same non-maximum suppression) from every pose it finds
  within the window. At 8000 m² the brute force is
  skipped unless ``--brute-8000`` (it takes minutes).
- ``lookalike``: a query with 12 people round the robot, as the look-alike search inside vpr
  and global mode runs it (``keep`` = ``outcome.lookalikes``): stopping once the picks settle
  (the product) vs
  collecting every pose within the window (``exhaustive=True``, the code before 2026-12-25);
  the picks must be the same (counted in ``scanmatch_exact``).

Goal (issue 18): 2000 m² in <= 1 s on 2 cores.

    python benchmarks/bench_scanmatch.py            # 3 queries per map, brute force at 500 and 2000 m²
    python benchmarks/bench_scanmatch.py --quick    # 1 query per map, 2-degree yaw steps for both (about a minute)

RESULT lines (first = headline):
    scanmatch_2000m2     ours=<s> baseline=<brute-force s> ratio=<speed-up>
    scanmatch_500m2      the same at 500 m²
    scanmatch_8000m2     ours (baseline when brute-forced)
    scanmatch_lookalike_<area>  ours=<settling s> baseline=<exhaustive s> ratio (same picks)
    scanmatch_exact      1 when every brute-forced query matched exactly and every settling
                         search picked what the exhaustive one did, else 0
    scanmatch_found      share of queries whose best candidate is within 0.5 m / 15 deg of the truth
    scanmatch_pyramid_2000m2  pyramid build time
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_line, result_line, smoke, value_line  # noqa: E402

from vprtool.config import load_config  # noqa: E402
from vprtool.core import globalmatch as gm  # noqa: E402
from vprtool.core.geometry import angle_diff  # noqa: E402
from vprtool.core.grid import OccupancyGrid  # noqa: E402
from vprtool.core.raycast import raycast  # noqa: E402
from vprtool.core.sensor import LikelihoodField  # noqa: E402
from vprtool.core.submap import voxel_downsample  # noqa: E402

RES = 0.05


def office(area_m2: float, rng: np.random.Generator) -> OccupancyGrid:
    """A square office floor of ``area_m2``: rooms of 4-7 m, doors, furniture; 0.05 m cells."""
    side = math.sqrt(area_m2)
    n = int(round(side / RES))
    d = np.zeros((n, n), dtype=np.int16)
    wall = 100
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = wall
    xs = [0]
    while xs[-1] < n - int(4 / RES):
        xs.append(min(n - 1, xs[-1] + int(rng.uniform(4, 7) / RES)))
    ys = [0]
    while ys[-1] < n - int(4 / RES):
        ys.append(min(n - 1, ys[-1] + int(rng.uniform(4, 7) / RES)))
    xs[-1] = ys[-1] = n - 1
    for x in xs[1:-1]:
        d[:, x : x + 2] = wall
    for y in ys[1:-1]:
        d[y : y + 2, :] = wall
    door = int(1.0 / RES)
    # doors: every wall segment between two rooms gets one (some two), at a random place
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            x0, x1, y0, y1 = xs[i], xs[i + 1], ys[j], ys[j + 1]
            if i + 1 < len(xs) - 1:
                for _ in range(1 + int(rng.random() < 0.3)):
                    p = int(rng.integers(y0 + 4, max(y0 + 5, y1 - door - 3)))
                    d[p : p + door, x1 : x1 + 2] = 0
            if j + 1 < len(ys) - 1:
                for _ in range(1 + int(rng.random() < 0.3)):
                    p = int(rng.integers(x0 + 4, max(x0 + 5, x1 - door - 3)))
                    d[y1 : y1 + 2, p : p + door] = 0
            for _ in range(int(rng.integers(0, 4))):  # furniture
                w, h = (int(rng.uniform(0.3, 1.2) / RES) for _ in range(2))
                cx = int(rng.integers(x0 + 3, max(x0 + 4, x1 - w - 2)))
                cy = int(rng.integers(y0 + 3, max(y0 + 4, y1 - h - 2)))
                d[cy : cy + h, cx : cx + w] = wall
    return OccupancyGrid(d, RES)


def query(
    grid: OccupancyGrid, rng: np.random.Generator, voxel: float, max_points: int, people: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """A free pose (>= 0.4 m from walls) and its 360-degree scan as base_link points;
    ``people``: that many 0.5 m wide people stand 0.6-3 m from the robot and cut the beams
    they block short."""
    dist = grid.distance_field(2.0)
    rows, cols = np.nonzero((dist >= 0.4) & grid.free_mask())
    k = int(rng.integers(rows.size))
    xy = grid.cell_to_world(np.array([cols[k], rows[k]]))
    pose = np.array(
        [xy[0] + rng.uniform(-0.02, 0.02), xy[1] + rng.uniform(-0.02, 0.02), rng.uniform(-math.pi, math.pi)]
    )
    ang = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    r = raycast(grid, pose, ang, 12.0) + rng.normal(0.0, 0.02, ang.size)
    for _ in range(people):
        d, at = rng.uniform(0.6, 3.0), rng.uniform(-math.pi, math.pi)
        blocked = np.abs(angle_diff(ang, at)) <= math.atan2(0.25, d)
        r[blocked] = np.minimum(r[blocked], d)
    ok = np.isfinite(r) & (r < 12.0)
    pts = np.column_stack([r[ok] * np.cos(ang[ok]), r[ok] * np.sin(ang[ok])])
    pts = voxel_downsample(pts, voxel)
    if pts.shape[0] > max_points:
        order = np.argsort(np.arctan2(pts[:, 1], pts[:, 0]), kind="stable")
        pts = pts[order[np.round(np.linspace(0, order.size - 1, max_points)).astype(np.int64)]]
    return pose, pts


def run_match(
    pyr: gm.MatchPyramid,
    pts: np.ndarray,
    yaw_step: float,
    s: Any,
    lf: LikelihoodField,
    grid: OccupancyGrid,
    keep: int | None = None,
    exhaustive: bool = False,
) -> gm.MatchResult:
    """What scan mode does with a submap: the search and the refinement of its candidates
    (``keep``: as many as the look-alike search asks for, default scan mode's)."""
    return gm.match(
        pyr,
        pts,
        yaw_step,
        keep=s.keep if keep is None else keep,
        exhaustive=exhaustive,
        window=s.window,
        min_separation_m=s.min_separation_m,
        min_separation_rad=math.radians(s.min_separation_deg),
        refine_score=lambda p: lf.score(p, pts),
        refine_free=grid.is_free,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="one query per map")
    ap.add_argument("--queries", type=int, default=None, help="queries per map (default 3; quick 1)")
    ap.add_argument("--brute-8000", action="store_true", help="also brute-force the 8000 m² map (minutes)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    tiny = smoke()
    quick = args.quick or tiny
    nq = args.queries or (1 if quick else 3)
    areas = [100.0, 200.0, 400.0] if tiny else [500.0, 2000.0, 8000.0]
    names = ["500m2", "2000m2", "8000m2"]
    cfg = load_config("default")
    s = cfg.scanmatch
    f = cfg.filter
    # --quick: 2-degree yaw steps for ours and brute force alike (halves the brute force)
    yaw_step = math.radians(s.yaw_step_deg * (4 if tiny else 2 if quick else 1))
    print(machine_line(), flush=True)
    print(
        f"lattice {s.resolution} m, yaw step {math.degrees(yaw_step):g} deg, window {s.window}, keep {s.keep}, "
        f"<= {s.max_points} points, depth {s.depth}; {nq} queries per map",
        flush=True,
    )
    rows: dict[str, dict[str, float]] = {}
    exact_all = True
    found = 0
    total = 0
    for area, name in zip(areas, names, strict=True):
        rng = np.random.default_rng([args.seed, int(area)])
        grid = office(area, rng)
        t = time.perf_counter()
        pyr = gm.build_pyramid(
            grid, s.resolution, f.sigma_hit, f.likelihood_max_dist, reach=13.0, depth=s.depth
        )
        t_pyr = time.perf_counter() - t
        lf = LikelihoodField(grid, sigma_hit=f.sigma_hit, max_range=13.0, max_dist=f.likelihood_max_dist)
        free_m2 = pyr.free_cells * pyr.resolution**2
        ours: list[float] = []
        base: list[float] = []
        settle: list[tuple[float, float]] = []
        for qi in range(nq):
            pose, pts = query(grid, rng, s.voxel, s.max_points)

            run = partial(run_match, pyr, pts, yaw_step, s, lf, grid)

            if not ours and area == areas[0] and qi == 0:
                run()  # compile / load the numba kernels outside the timing
            t = time.perf_counter()
            res = run()
            ours.append(time.perf_counter() - t)
            best = res.poses[0]
            ok = (
                math.hypot(*(best[:2] - pose[:2])) <= 0.5
                and abs(math.degrees(float(angle_diff(best[2], pose[2])))) <= 15
            )
            found += int(ok)
            total += 1
            line = (
                f"  {name} query {qi + 1}: {ours[-1]:.3f} s, {res.stats['evaluated']} nodes in "
                f"{res.stats['passes']} pass(es), best {res.scores[0]:.3f} "
                f"{'at the truth' if ok else 'NOT at the truth'}"
            )
            if area != areas[-1] or args.brute_8000:
                t = time.perf_counter()
                bf = gm.brute_force(pyr, pts, yaw_step)
                base.append(time.perf_counter() - t)
                top = float(bf.max())
                j, v, u = np.unravel_index(int(np.argmax(bf)), bf.shape)
                want = np.array(
                    [pyr.origin[0] + (u + 0.5) * pyr.resolution, pyr.origin[1] + (v + 0.5) * pyr.resolution]
                )
                # the picks brute force makes from every pose within the window
                jj, vv, uu = np.nonzero(bf >= top - s.window - 1e-12)
                yaws = gm.yaw_grid(yaw_step)
                sep = (s.keep, s.min_separation_m, math.radians(s.min_separation_deg))
                window = gm.Leaves(jj, uu, vv, bf[jj, vv, uu])
                picked = window.take(gm.pick_leaves(pyr, yaws, window, sep))
                exact = (
                    abs(top - float(res.lattice_scores[0])) <= 1e-12
                    and bool(np.allclose(want, res.lattice_poses[0, :2]))
                    and np.array_equal(picked.score, res.lattice_scores)
                    and np.array_equal(picked.poses(pyr, yaws), res.lattice_poses)
                )
                exact_all &= exact
                line += f"; brute force {base[-1]:.2f} s, {'exact' if exact else 'NOT EXACT'}"
            print(line, flush=True)
            # The look-alike search inside vpr/global mode: keep = outcome.lookalikes; stopping
            # once the picks settle vs collecting the whole window (same picks), on a scan
            # with 12 people round the robot (a crowd: the fit drops, the window fills up).
            look = max(s.keep, cfg.outcome.lookalikes)
            _, crowd = query(grid, rng, s.voxel, s.max_points, people=12)
            t = time.perf_counter()
            quick_res = run_match(pyr, crowd, yaw_step, s, lf, grid, keep=look)
            t_settle = time.perf_counter() - t
            t = time.perf_counter()
            full_res = run_match(pyr, crowd, yaw_step, s, lf, grid, keep=look, exhaustive=True)
            settle.append((t_settle, time.perf_counter() - t))
            same = np.array_equal(quick_res.poses, full_res.poses) and np.array_equal(
                quick_res.lattice_poses, full_res.lattice_poses
            )
            exact_all &= same
            print(
                f"    look-alike search (keep {look}, crowded scan, best {quick_res.lattice_scores[0]:.2f}): "
                f"{t_settle:.3f} s settling, {settle[-1][1]:.3f} s exhaustive, "
                f"{'same picks' if same else 'PICKS DIFFER'}",
                flush=True,
            )
        rows[name] = {
            "settle": statistics.median(a for a, _ in settle),
            "settle_base": statistics.median(b for _, b in settle),
            "ours": statistics.median(ours),
            "base": statistics.median(base) if base else math.nan,
            "pyramid": t_pyr,
            "free_m2": free_m2,
        }
        print(
            f"{name}: free {free_m2:.0f} m², pyramid {t_pyr:.2f} s, match median {rows[name]['ours']:.3f} s",
            flush=True,
        )
    lines = []
    for name in ["2000m2", "500m2", "8000m2"]:
        r = rows[name]
        if math.isfinite(r["base"]):
            lines.append(result_line(f"scanmatch_{name}", r["ours"], r["base"], "s"))
        else:
            lines.append(value_line(f"scanmatch_{name}", r["ours"], "s"))
        lines.append(result_line(f"scanmatch_lookalike_{name}", r["settle"], r["settle_base"], "s"))
    lines.append(value_line("scanmatch_exact", 1.0 if exact_all else 0.0))
    lines.append(value_line("scanmatch_found", found / max(total, 1)))
    lines.append(value_line("scanmatch_pyramid_2000m2", rows["2000m2"]["pyramid"], "s"))
    for ln in lines:
        print(ln)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
