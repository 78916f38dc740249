"""Simulator speed: the default lab set, camera frames/s and lidar rays/s against naive loops.

    python benchmarks/bench_sim.py            # full: mapping run + 10 positions x static/dynamic
    python benchmarks/bench_sim.py --quick    # 2 positions, the full set time extrapolated

Headline goal: generating the default lab set takes <= 60 s on 2 cores. Baselines for the
sensors are straightforward per-ray Python loops on a sample of rays (``cast_naive`` for
segments, a per-ray DDA for grids).
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vprtool.config import SimConfig  # noqa: E402
from vprtool.pipeline.sim import simulate  # noqa: E402
from vprtool.sim import raycast  # noqa: E402
from vprtool.sim.camera import CameraModel, Light  # noqa: E402
from vprtool.sim.lidar import LidarModel  # noqa: E402
from vprtool.sim.textures import TEX_H, TEX_W  # noqa: E402
from vprtool.sim.worlds import lab_world, willow_world  # noqa: E402

GOAL_S = 60.0


def result(name: str, ours: float, base: float, unit: str, higher_is_better: bool = True) -> None:
    ratio = ours / base if higher_is_better else base / ours
    print(f"RESULT {name} ours={ours:.4g}{unit} baseline={base:.4g}{unit} ratio={ratio:.3g}")


def bench_set(quick: bool) -> tuple[float, dict[str, float]]:
    """Wall-clock seconds for the default lab set (mapping + 10 positions x 2 envs)."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_sim_"))
    try:
        trials = 2 if quick else 10
        t0, c0 = time.perf_counter(), time.process_time()
        res = simulate(tmp / "lab", SimConfig(world="lab", trials=trials, env="both"), seed=1)
        total = time.perf_counter() - t0
        tm = dict(res.timings)
        # CPU time of this (single-threaded) process: the wall time on an unloaded machine.
        tm["cpu_s"] = time.process_time() - c0
        if quick:
            # Every position costs the same (same trial length): scale the trial part.
            total = total - tm["trials_s"] + tm["trials_s"] * 10 / trials
            tm["cpu_s"] = tm["cpu_s"] * total / (time.perf_counter() - t0)
        tm["images"] = float(sum(r.images for r in res.runs))
        tm["scans"] = float(sum(r.scans for r in res.runs))
        return total, tm
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def naive_render(world, scene, cam: CameraModel, pose: tuple[float, float, float]) -> np.ndarray:  # type: ignore[no-untyped-def]
    """One ray per column in a Python loop, then the column filled texel by texel in Python."""
    st = scene.structure
    p0 = np.concatenate([st.p0, scene._fp0])
    p1 = np.concatenate([st.p1, scene._fp1])
    img = np.zeros((cam.height, cam.width, 3), dtype=np.uint8)
    tex = world.atlas.levels[0]
    for c in range(cam.width):
        a = pose[2] + cam.col_off[c]
        t = raycast.cast_naive((pose[0], pose[1]), a, p0, p1)
        z = t * math.cos(cam.col_off[c])
        for r in range(cam.height):
            h = cam.z + cam.k[r] * z
            if 0.0 <= h <= 2.5:
                img[r, c] = tex[0, min(TEX_H - 1, int((2.5 - h) / 2.5 * TEX_H)), c % TEX_W]
    return img


def naive_grid_ray(occ: np.ndarray, res: float, o: np.ndarray, ang: float, max_range: float) -> float:
    """Amanatides-Woo for one ray in plain Python."""
    h, w = occ.shape
    px, py = o[0] / res, o[1] / res
    vx, vy = math.cos(ang), math.sin(ang)
    ci, ri = int(math.floor(px)), int(math.floor(py))
    sx, sy = (1 if vx > 0 else -1), (1 if vy > 0 else -1)
    tdx = abs(1 / vx) if vx != 0 else math.inf
    tdy = abs(1 / vy) if vy != 0 else math.inf
    tmx = ((ci + 1 - px) if vx > 0 else (px - ci)) * tdx if vx != 0 else math.inf
    tmy = ((ri + 1 - py) if vy > 0 else (py - ri)) * tdy if vy != 0 else math.inf
    while True:
        if tmx < tmy:
            t, ci, tmx = tmx, ci + sx, tmx + tdx
        else:
            t, ri, tmy = tmy, ri + sy, tmy + tdy
        if t * res > max_range or not (0 <= ci < w and 0 <= ri < h):
            return math.inf
        if occ[ri, ci]:
            return t * res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick", action="store_true", help="2 positions (full set time extrapolated), fewer repeats"
    )
    args = ap.parse_args()
    quick = args.quick

    total, tm = bench_set(quick)
    note = " (extrapolated from 2 of 10 positions)" if quick else ""
    print(
        f"lab set: {total:.1f} s wall, {tm['cpu_s']:.1f} s CPU{note}; world {tm['world_s']:.1f} s, mapping {tm['mapping_s']:.1f} s, "
        f"map {tm['map_s']:.1f} s, trials {tm['trials_s']:.1f} s; {tm['images']:.0f} images, {tm['scans']:.0f} scans"
    )
    result("lab_set_generation", total, GOAL_S, "s", higher_is_better=False)

    # --- camera frames/s (160x120, lab)
    world = lab_world(np.random.default_rng(7))
    scene = world.scene()
    rng = np.random.default_rng(0)
    poses = [(1.0 + 0.05 * i, 2.0, 0.3 * i) for i in range(40)]
    for w, h in ((160, 120), (320, 240)):
        cam = CameraModel(w, h)
        walls = cam.cast_walls(scene, np.array(poses))
        n = 10 if quick else len(poses)
        t0 = time.perf_counter()
        for i in range(n):
            cam.render(world, scene, poses[i], Light(), rng, wall_hits=walls[i])
        fps = n / (time.perf_counter() - t0)
        nb = 2 if quick else 4
        t0 = time.perf_counter()
        for i in range(nb):
            naive_render(world, scene, cam, poses[i])
        fps_naive = nb / (time.perf_counter() - t0)
        result(f"render_fps_{w}x{h}", fps, fps_naive, "fps")

    # --- lidar rays/s, segment world (lab): batched static ranges vs a per-ray loop
    lid = LidarModel()
    n_scans = 64 if quick else 256
    pp = np.array([[1.0 + 0.01 * i, 2.0, 0.05 * i] for i in range(n_scans)])
    laser = np.repeat(pp[:, None, :], lid.beams, axis=1)
    t0 = time.perf_counter()
    lid.static_ranges(scene, laser)
    rays = n_scans * lid.beams / (time.perf_counter() - t0)
    p0 = np.concatenate([scene.structure.p0, scene._fp0])
    p1 = np.concatenate([scene.structure.p1, scene._fp1])
    ang = lid.beam_angles()
    t0 = time.perf_counter()
    k = 360 if quick else 1440
    for i in range(k):
        raycast.cast_naive((1.0, 2.0), float(ang[i % 360]), p0, p1, lid.range_max)
    naive = k / (time.perf_counter() - t0)
    result("lidar_rays_per_s_lab", rays, naive, "rays/s")

    # --- lidar rays/s, grid world (Willow map): sphere tracing + DDA vs a per-ray Python DDA
    try:
        will = willow_world(np.random.default_rng(3))
    except Exception as e:  # the map is part of the repository; say so rather than crash
        print(f"willow map unavailable ({e}); skipping the grid benchmark")
        return
    ws = will.scene(furniture=[])
    x, y, _ = will.start_pose
    n_scans = 16 if quick else 64
    pp = np.array([[x + 0.01 * i, y, 0.05 * i] for i in range(n_scans)])
    laser = np.repeat(pp[:, None, :], lid.beams, axis=1)
    ws.structure.cast(np.array([x, y]), np.array([[1.0, 0.0]]), 12.0)  # builds the distance field
    t0 = time.perf_counter()
    lid.static_ranges(ws, laser)
    rays = n_scans * lid.beams / (time.perf_counter() - t0)
    occ = ws.structure.occupied  # type: ignore[union-attr]
    t0 = time.perf_counter()
    k = 360 if quick else 720
    for i in range(k):
        naive_grid_ray(occ, 0.05, np.array([x, y]), float(ang[i % 360]), lid.range_max)
    naive = k / (time.perf_counter() - t0)
    result("lidar_rays_per_s_willow", rays, naive, "rays/s")


if __name__ == "__main__":
    main()
