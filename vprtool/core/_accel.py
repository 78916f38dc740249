"""Optional numba kernels for the particle filter's two hot loops (pip extra ``fast``).

``bench_pf.py`` showed it pays: at 2000 particles x 60 beams the numpy update spends most of
its time in passes over (particles x beams) temporaries (affine map, truncation, index
arithmetic, gather, row sums) and in the motion model's per-particle trigonometry; one loop
over particles that keeps everything in registers does the same work about twice as fast.

- :func:`lookup_sum`: the likelihood-field table summed over each pose's beam endpoints — the
  same cells as :meth:`vprtool.core.sensor.LikelihoodField._lookup` (float64 instead of its
  float32 affine map, so an endpoint within ~1e-6 cell of a cell edge may land next door).
- :func:`move`: the odometry motion model's update of every particle from already drawn
  noise (the noise still comes from the caller's numpy Generator, so seeds mean the same).

Without numba (or with ``VPRTOOL_NUMBA=0``) ``ENABLED`` is False and the numpy code runs:
both paths are tested against the same brute-force references.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

ENABLED = False
_numba: Any = None
if os.environ.get("VPRTOOL_NUMBA", "1").strip().lower() not in ("0", "false", "no", "off"):
    try:
        import numba as _numba

        ENABLED = True
    except ImportError:  # the numpy path serves
        _numba = None


#: Poses per thread below which :func:`in_parts` runs the loop on the caller's thread: a
#: tracking cloud (2000 particles) is not worth a hand-over; a position search (10^4-10^5
#: poses) is.
PART_MIN = 8192
_POOL: tuple[ThreadPoolExecutor, int] | None = None  # the pool and its size


def threads() -> int:
    """Threads a compiled loop may spread over: numba's own setting (``NUMBA_NUM_THREADS``);
    1 without numba (the numpy path holds the GIL)."""
    return max(1, int(_numba.get_num_threads())) if ENABLED else 1


def in_parts(run: Callable[[int, int], None], n: int) -> None:
    """Call ``run(a, b)`` over ``[0, n)`` in contiguous parts, on :func:`threads` threads when
    ``n`` is large and the loop is compiled (it lets go of the GIL), else once on this thread.

    Each part writes only its own slice, and every item is computed by the same code in the
    same order whichever part holds it, so the result is the same bit for bit.
    """
    k = min(threads(), n // PART_MIN)
    if k <= 1:
        run(0, n)
        return
    global _POOL
    if _POOL is None or _POOL[1] < k:
        _POOL = (ThreadPoolExecutor(max_workers=k, thread_name_prefix="vprtool-accel"), k)
    edges = np.linspace(0, n, k + 1).round().astype(np.int64)
    parts = [_POOL[0].submit(run, int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    for f in parts:
        f.result()


def _jit(fn: Any) -> Any:
    return _numba.njit(cache=True, nogil=True, fastmath=True)(fn) if ENABLED else fn


@_jit
def lookup_sum(  # pragma: no cover - compiled
    poses: Any,
    bx: Any,
    by: Any,
    table: Any,
    stride: int,
    pad: float,
    ox: float,
    oy: float,
    co: float,
    so: float,
    oyaw: float,
    inv: float,
    w: int,
    h: int,
    hi_u: float,
    hi_v: float,
    out: Any,
) -> None:
    """``out[i]`` = sum over beams of ``table`` at pose i's endpoints (``bx``/``by``: beam
    endpoints in base_link, in cells). Poses off the grid get ``b * table[0]``."""
    n = poses.shape[0]
    m = bx.shape[0]
    # Beam-major: for one beam the endpoints of a (tracking) cloud fall in a small patch of
    # the table, which stays in cache; particle-major order jumps between 60 patches.
    u0 = np.empty(n)
    v0 = np.empty(n)
    cs = np.empty(n)
    sn = np.empty(n)
    on = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        dx = poses[i, 0] - ox
        dy = poses[i, 1] - oy
        gx = (co * dx + so * dy) * inv
        gy = (-so * dx + co * dy) * inv
        out[i] = 0.0
        if gx < 0.0 or gx >= w or gy < 0.0 or gy >= h:
            out[i] = m * table[0]
            continue
        on[i] = True
        th = poses[i, 2] - oyaw
        cs[i] = math.cos(th)
        sn[i] = math.sin(th)
        u0[i] = gx + pad
        v0[i] = gy + pad
    for j in range(m):
        bxj = bx[j]
        byj = by[j]
        for i in range(n):
            if on[i]:
                u = min(max(u0[i] + cs[i] * bxj - sn[i] * byj, 0.0), hi_u)
                v = min(max(v0[i] + sn[i] * bxj + cs[i] * byj, 0.0), hi_v)
                out[i] += table[int(v) * stride + int(u)]


@_jit
def move(  # pragma: no cover - compiled
    p: Any, noise: Any, rot1: float, trans: float, rot2: float, s1: float, st: float, s2: float, out: Any
) -> None:
    """Thrun's sample_motion_model_odometry for every particle: ``noise`` (3, n) standard
    normals; rot1/trans/rot2 the odometry step and s1/st/s2 their noise std."""
    two_pi = 2.0 * math.pi
    for i in range(p.shape[0]):
        a1 = rot1 - s1 * noise[0, i]
        t = trans - st * noise[1, i]
        a2 = rot2 - s2 * noise[2, i]
        hd = p[i, 2] + a1
        out[i, 0] = p[i, 0] + t * math.cos(hd)
        out[i, 1] = p[i, 1] + t * math.sin(hd)
        hd += a2
        if not math.isfinite(hd):
            out[i, 2] = hd
            continue
        while hd > math.pi:
            hd -= two_pi
        while hd <= -math.pi:
            hd += two_pi
        out[i, 2] = hd


__all__ = ["ENABLED", "lookup_sum", "move"]
