"""Particle-filter update (predict + weight + resample) on the real Willow Garage map.

Ours: ``vprtool.core.particle_filter.ParticleFilter.step`` with the likelihood-field model,
resampling forced on every update (like AMCL, which resamples every update by default).
Baseline: the Nav2 AMCL C++ core through the PyPI ``amcl`` binding (GPLv3). It is installed
by this script into its own virtual environment ``benchmarks/.venv-amcl`` (never a
dependency of vprtool) and driven in a subprocess on the same map, scans and odometry. The
binding exposes only AMCL's *beam* model (ray casting per beam), not its likelihood field,
so the comparison is "our filter as we run it" against "AMCL's filter as the binding runs
it" — different sensor models, same particle and beam counts. A second, like-for-like
baseline is a straightforward per-particle Python loop over the same likelihood field
(motion, weight and resampling written the plain way); at large sizes it is timed on fewer
updates. If the ``amcl`` package cannot be installed (no network, no wheel for this Python),
the Python loop becomes the headline baseline and the output says so.

Scenario: a robot drives a gentle curve through the Willow map (0.1 m and a few degrees per
update), scans of 360 beams (12 m) are ray-cast from the true poses with 1 cm noise, and the
filters start from a Gaussian around the true pose (0.3 m, 0.2 rad), i.e. tracking.

    python benchmarks/bench_pf.py            # 500/2000/5000 particles x 30/60/180 beams
    python benchmarks/bench_pf.py --quick    # 2000x60, 500x30, 5000x180, fewer updates
    python benchmarks/bench_pf.py --no-amcl  # skip installing/running the AMCL baseline

RESULT lines (first = headline):
    pf_update_2000x60        ours = ms per update, baseline = AMCL (or Python loop) ms
    pf_beams_per_s_2000x60   ours = beam evaluations per second of a whole update
                             (particles x beams / update time), baseline = AMCL's
    pf_sensor_beams_per_s_2000x60  the same for our sensor model alone (log-likelihood of
                             all particles), against AMCL's whole update
    pf_update_<N>x<B>        the other sizes
    pf_update_pyloop_2000x60 ours vs the per-particle Python loop
    pf_update_numpy_2000x60  ours with the numba kernels (pip extra ``fast``) vs ours on the
                             plain numpy path (``VPRTOOL_NUMBA=0``): what the kernels buy

"Ours" is the numba path when numba is installed (the output says which); without it the
numpy path is the headline and the numpy-vs-numba line is left out.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import BENCH_DIR, DATASETS, machine_line, result_line, smoke, time_it

WILLOW = DATASETS / "willow" / "willow-full-0.05.yaml"
AMCL_VENV = BENCH_DIR / ".venv-amcl"
MAX_RANGE = 12.0
N_RAYS = 360
INIT_SIGMA_XY = 0.3
INIT_SIGMA_YAW = 0.2
ALPHAS = (0.2, 0.2, 0.2, 0.2)

AMCL_SCRIPT = r"""
import json, sys, time
import numpy as np
import amcl

d = np.load(sys.argv[1])
cfgs = json.loads(sys.argv[2])
grid = amcl.create_occupancy_grid_from_list(
    d["grid"].astype(int).tolist(), float(d["res"]), float(d["origin"][0]), float(d["origin"][1])
)
angles = d["angles"]
scans = d["scans"]
odom = d["odom"]
init = d["init"]
truth = d["truth"]
out = {}
for n, b, steps in cfgs:
    mp = amcl.MotionParameters(0.2, 0.2, 0.2, 0.2, 0.2)
    lp = amcl.LaserParameters(0.5, 0.05, 0.05, 0.5, 0.2, 0.1, 0.05, int(b))
    loc = amcl.AMCL(int(n), int(n), 0.0, 0.0, mp, lp, "differential")
    loc.set_map(grid)
    loc.set_initial_pose(
        amcl.Vector3D(float(init[0]), float(init[1]), float(init[2])),
        amcl.create_diagonal_covariance(float(d["sxy"]) ** 2, float(d["sxy"]) ** 2, float(d["syaw"]) ** 2),
    )
    loc.set_laser_pose(amcl.Vector3D(0.0, 0.0, 0.0))
    times = []
    for k in range(min(int(steps), scans.shape[0])):
        r = np.minimum(scans[k], float(d["max_range"]))
        sc = amcl.create_laser_scan_from_list(np.column_stack([r, angles]).tolist(), float(d["max_range"]))
        od = amcl.Vector3D(float(odom[k, 0]), float(odom[k, 1]), float(odom[k, 2]))
        t = time.perf_counter()
        loc.update(sc, od)
        times.append(time.perf_counter() - t)
    p = loc.get_pose_mean()
    k = min(int(steps), scans.shape[0]) - 1
    err = float(np.hypot(p.x - truth[k, 0], p.y - truth[k, 1]))
    out[f"{n}x{b}"] = {"times": times, "final_error_m": err}
print("AMCLJSON " + json.dumps(out))
"""


# --------------------------------------------------------------------------- data


def load_willow():
    try:
        from vprtool.io.maps import load_map
    except ImportError:  # before io/maps.py existed
        load_map = None
    if load_map is not None:
        return load_map(WILLOW)
    import cv2

    from vprtool.core.grid import OccupancyGrid

    img = cv2.imread(str(WILLOW.with_suffix(".pgm")), cv2.IMREAD_UNCHANGED)
    p = (255.0 - img.astype(np.float64)) / 255.0
    data = np.full(img.shape, -1, dtype=np.int16)
    data[p > 0.65] = 100
    data[p < 0.196] = 0
    return OccupancyGrid(data[::-1].copy(), 0.05, (0.0, 0.0, 0.0))


def scenario(grid, steps: int, rng: np.random.Generator):
    """True poses along a gentle curve in open space, odometry (exact) and ray-cast scans.

    Returns the pose of the first scan (``truth[0]``), then truth, odometry, scans, angles.
    """
    from vprtool.core.geometry import se2_compose
    from vprtool.core.raycast import raycast

    free = grid.free_cells_world()
    dist = grid.distance_at(free, 2.0)
    start = None
    for _ in range(5000):
        i = int(rng.integers(free.shape[0]))
        c = free[i]
        # Enough clearance around the start and along the whole drive.
        if dist[i] < 1.0:
            continue
        yaw = rng.uniform(-math.pi, math.pi)
        ok = True
        pose = np.array([c[0], c[1], yaw])
        for _ in range(steps):
            pose = se2_compose(pose, [0.1, 0.0, 0.02])
            if grid.distance_at(pose[None, :2], 2.0)[0] < 0.4:
                ok = False
                break
        if ok:
            start = np.array([c[0], c[1], yaw])
            break
    if start is None:
        raise SystemExit("could not find a drivable stretch in the map")
    angles = np.linspace(-math.pi, math.pi, N_RAYS, endpoint=False)
    truth, odom, scans = [], [], []
    pose, od = start.copy(), np.zeros(3)
    for _ in range(steps):
        pose = se2_compose(pose, [0.1, 0.0, 0.02])
        od = se2_compose(od, [0.1, 0.0, 0.02])
        truth.append(pose)
        odom.append(od)
        scans.append(raycast(grid, pose, angles, MAX_RANGE) + rng.normal(0.0, 0.01, N_RAYS))
    return truth[0], np.array(truth), np.array(odom), np.array(scans), angles


# --------------------------------------------------------------------------- ours


def time_ours(grid, n: int, b: int, start, truth, odom, scans, angles, steps: int):
    from vprtool.core.particle_filter import ParticleFilter
    from vprtool.core.sensor import LikelihoodField

    rng = np.random.default_rng(1)
    lf = LikelihoodField(grid, max_range=MAX_RANGE, beams=b)
    # resample_ess > 1: resample on every update, as AMCL does.
    pf = ParticleFilter(lf, alphas=ALPHAS, update_min_d=0.0, update_min_a=0.0, resample_ess=1.01)
    pf.init_gaussian(
        [(start[0], start[1], start[2], 1.0)], INIT_SIGMA_XY, INIT_SIGMA_YAW, n, rng, free_only=False
    )
    pf.step(odom[0], scans[0], angles, rng)  # the first update has no motion: not timed
    times = []
    last = min(steps, len(scans))
    for k in range(1, last):
        t = time.perf_counter()
        pf.step(odom[k], scans[k], angles, rng)
        times.append(time.perf_counter() - t)
    e = pf.estimate()
    beams = lf.select_beams(scans[last - 1], angles)
    parts = pf.particles.copy()
    sensor_t = time_it(lambda: lf.log_likelihood(parts, beams), repeat=max(5, steps)).median
    return times, float(np.hypot(*(e.pose[:2] - truth[last - 1, :2]))), sensor_t


# --------------------------------------------------------------------------- Python loop


def time_pyloop(grid, n: int, b: int, start, odom, scans, angles, steps: int):
    """The plain way: one particle at a time for motion and weight, a Python resampler."""
    from vprtool.core.motion import noise_std, odometry_delta
    from vprtool.core.sensor import LikelihoodField

    lf = LikelihoodField(grid, max_range=MAX_RANGE, beams=b)
    field = grid.distance_field(2.0)
    rng = np.random.default_rng(1)
    parts = [
        [
            start[0] + INIT_SIGMA_XY * rng.standard_normal(),
            start[1] + INIT_SIGMA_XY * rng.standard_normal(),
            start[2] + INIT_SIGMA_YAW * rng.standard_normal(),
        ]
        for _ in range(n)
    ]
    res, (ox, oy, _) = grid.resolution, grid.origin
    h, w = field.shape
    zr = 0.5 / MAX_RANGE
    times = []
    for k in range(1, min(steps, len(scans))):
        beams = lf.select_beams(scans[k], angles)
        t = time.perf_counter()
        r1, tr, r2 = odometry_delta(odom[k - 1], odom[k])
        s1, st, s2 = noise_std(r1, tr, r2, ALPHAS)
        logw = []
        for p in parts:
            a1 = r1 - s1 * rng.standard_normal()
            tt = tr - st * rng.standard_normal()
            a2 = r2 - s2 * rng.standard_normal()
            p[0] += tt * math.cos(p[2] + a1)
            p[1] += tt * math.sin(p[2] + a1)
            p[2] += a1 + a2
            c, s = math.cos(p[2]), math.sin(p[2])
            total = 0.0
            for bx, by in beams.points:
                col = int(math.floor((p[0] + c * bx - s * by - ox) / res))
                row = int(math.floor((p[1] + s * bx + c * by - oy) / res))
                d = float(field[row, col]) if 0 <= col < w and 0 <= row < h else 2.0
                total += math.log(0.5 * math.exp(-d * d / 0.08) + zr)
            logw.append(total)
        m = max(logw)
        wts = [math.exp(v - m) for v in logw]
        tot = sum(wts)
        u0 = rng.random() / n
        new, c_acc, i = [], wts[0] / tot, 0
        for j in range(n):
            u = u0 + j / n
            while u > c_acc and i < n - 1:
                i += 1
                c_acc += wts[i] / tot
            new.append(list(parts[i]))
        parts = new
        times.append(time.perf_counter() - t)
    return times


# --------------------------------------------------------------------------- AMCL


def amcl_python() -> Path | None:
    """The venv's python with ``amcl`` importable, creating the venv on first use."""
    py = AMCL_VENV / "bin" / "python"
    try:
        if not py.exists():
            print(
                f"  creating {AMCL_VENV.relative_to(BENCH_DIR.parent)} and installing amcl (first run only)",
                flush=True,
            )
            subprocess.run(
                [sys.executable, "-m", "venv", str(AMCL_VENV)], check=True, capture_output=True, timeout=300
            )
            subprocess.run(
                [str(py), "-m", "pip", "install", "-q", "amcl", "numpy"],
                check=True,
                capture_output=True,
                timeout=600,
            )
        subprocess.run([str(py), "-c", "import amcl"], check=True, capture_output=True, timeout=60)
        return py
    except (OSError, subprocess.SubprocessError) as e:
        msg = getattr(e, "stderr", b"") or b""
        tail = msg.decode(errors="replace").strip().splitlines()[-1:] if msg else [str(e)]
        print(f"  the amcl baseline is unavailable ({tail[0] if tail else e}); using the Python loop instead")
        return None


def time_amcl(py: Path, grid, start, truth, odom, scans, angles, cfgs):
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "data.npz"
        np.savez(
            f,
            grid=grid.data.astype(np.int8),
            res=grid.resolution,
            origin=np.asarray(grid.origin),
            angles=angles,
            scans=np.where(np.isfinite(scans), scans, MAX_RANGE),
            odom=odom,
            init=start,
            truth=truth,
            sxy=INIT_SIGMA_XY,
            syaw=INIT_SIGMA_YAW,
            max_range=MAX_RANGE,
        )
        script = Path(tmp) / "run_amcl.py"
        script.write_text(AMCL_SCRIPT)
        env = dict(os.environ)
        env.pop("PYTHONPATH", None)
        p = subprocess.run(
            [str(py), str(script), str(f), json.dumps(cfgs)],
            capture_output=True,
            text=True,
            timeout=1800,
            env=env,
        )
    for line in p.stdout.splitlines():
        if line.startswith("AMCLJSON "):
            return json.loads(line[len("AMCLJSON ") :])
    print("  amcl run failed:", (p.stderr.strip().splitlines() or ["?"])[-1])
    return None


# --------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="three sizes, fewer updates (under a minute)")
    ap.add_argument("--no-amcl", action="store_true", help="skip the AMCL baseline")
    args = ap.parse_args()
    tiny = smoke()
    quick = args.quick or tiny
    print(machine_line())
    if tiny:
        sizes, steps, loop_steps = [(2000, 60), (500, 30)], 4, 2
    elif quick:
        sizes, steps, loop_steps = [(2000, 60), (500, 30), (5000, 180)], 16, 3
    else:
        sizes = [(2000, 60)] + [
            (n, b) for n in (500, 2000, 5000) for b in (30, 60, 180) if (n, b) != (2000, 60)
        ]
        steps, loop_steps = 41, 6
    grid = load_willow()
    print(f"map: {WILLOW.name} {grid.width}x{grid.height} cells at {grid.resolution} m")
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    start, truth, odom, scans, angles = scenario(grid, steps, rng)
    print(f"scenario: {steps} scans of {N_RAYS} beams ray-cast in {time.perf_counter() - t:.1f} s")

    ours = {}
    sensor: dict[tuple[int, int], float] = {}
    for n, b in sizes:
        times, err, sensor_t = time_ours(grid, n, b, start, truth, odom, scans, angles, steps)
        ours[(n, b)] = (float(np.median(times)), err)
        sensor[(n, b)] = sensor_t
        print(
            f"  ours {n:5d} x {b:3d}: {1e3 * np.median(times):7.2f} ms/update "
            f"(sensor model alone {1e3 * sensor_t:.2f} ms), final error {err:.3f} m"
        )

    from vprtool.core import _accel

    path = "numba kernels" if _accel.ENABLED else "numpy (numba not installed)"
    print(f"ours: {path}")
    numpy_ms = None
    if _accel.ENABLED:
        _accel.ENABLED = False
        try:
            times, err, _ = time_ours(grid, 2000, 60, start, truth, odom, scans, angles, steps)
        finally:
            _accel.ENABLED = True
        numpy_ms = 1e3 * float(np.median(times))
        print(f"  ours 2000 x  60 on the numpy path: {numpy_ms:7.2f} ms/update, final error {err:.3f} m")

    py = None if (args.no_amcl or tiny) else amcl_python()
    base_name = "amcl"
    amcl_res = None
    if py is not None:
        amcl_res = time_amcl(py, grid, start, truth, odom, scans, angles, [[n, b, steps] for n, b in sizes])
    loop_t = time_pyloop(grid, 2000, 60, start, odom, scans, angles, loop_steps + 1)
    loop_ms = 1e3 * float(np.median(loop_t))
    print(f"  python loop 2000 x 60: {loop_ms:.1f} ms/update (median of {len(loop_t)})")
    base: dict[tuple[int, int], float] = {}
    if amcl_res is not None:
        for (n, b), _ in ours.items():
            r = amcl_res.get(f"{n}x{b}")
            if r:
                # AMCL's first update initialises; skip it like ours.
                base[(n, b)] = 1e3 * float(np.median(r["times"][1:]))
                print(
                    f"  amcl {n:5d} x {b:3d}: {base[(n, b)]:7.2f} ms/update, final error {r['final_error_m']:.3f} m"
                )
    else:
        base_name = "pyloop"
        base[(2000, 60)] = loop_ms
    print(
        f"baseline: {'Nav2 AMCL C++ core (PyPI amcl, beam model)' if base_name == 'amcl' else 'per-particle Python loop'}"
    )

    lines = []
    o = 1e3 * ours[(2000, 60)][0]
    lines.append(result_line("pf_update_2000x60", o, base[(2000, 60)], "ms"))
    rate = 2000 * 60 / (o / 1e3)
    b_rate = 2000 * 60 / (base[(2000, 60)] / 1e3)
    lines.append(result_line("pf_beams_per_s_2000x60", rate, b_rate, "/s", higher_is_better=True))
    s_rate = 2000 * 60 / sensor[(2000, 60)]
    lines.append(result_line("pf_sensor_beams_per_s_2000x60", s_rate, b_rate, "/s", higher_is_better=True))
    for (n, b), (tt, _) in ours.items():
        if (n, b) == (2000, 60) or (n, b) not in base:
            continue
        lines.append(result_line(f"pf_update_{n}x{b}", 1e3 * tt, base[(n, b)], "ms"))
    if base_name == "amcl":
        lines.append(result_line("pf_update_pyloop_2000x60", o, loop_ms, "ms"))
    if numpy_ms is not None:
        lines.append(result_line("pf_update_numpy_2000x60", o, numpy_ms, "ms"))
    for line in lines:
        print(line)


if __name__ == "__main__":
    main()
