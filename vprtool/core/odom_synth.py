"""Odometry and stamps for logs that have neither: drifting wheel odometry synthesised from
true poses (the odometry motion model's noise, applied per small sub-step), scan stamps
repaired or retimed, and the body twist between two poses. Used by ``import carmen``; pure
numpy.

Poses are (x, y, yaw) in metres and radians; stamps in nanoseconds unless named ``_s``.
"""

from __future__ import annotations

import math

import numpy as np

from vprtool.core.geometry import se2_compose, se2_inverse, wrap_angle
from vprtool.core.motion import MIN_TRANS_FOR_HEADING, odometry_delta
from vprtool.errors import RunError

__all__ = [
    "DEFAULT_ODOM_NOISE",
    "DEFAULT_SCAN_RATE_HZ",
    "body_twist",
    "retime",
    "synthesize_odometry",
]

#: Default drift (alpha1..alpha4 of the odometry model), the simulator's default.
DEFAULT_ODOM_NOISE: tuple[float, float, float, float] = (0.02, 0.02, 0.02, 0.02)
#: Smallest step between two scan stamps after repairing backward jumps (ns).
MIN_DT_NS = 1_000_000
#: Odometry noise is applied per sub-step of at most this (metres / radians): about 20 Hz at 1 m/s.
SUBSTEP_M = 0.05
SUBSTEP_RAD = 0.05
#: Most odometry sub-steps :func:`synthesize_odometry` builds (about 2500 km at 5 cm).
MAX_SUBSTEPS = 50_000_000
#: Nominal laser rate (Hz) for retiming logs whose stamps are degenerate (too few digits).
DEFAULT_SCAN_RATE_HZ = 5.0
#: Stamps are degenerate when at least this share of the scans repeat the stamp before them.
DEGENERATE_SHARE = 0.05


def _substeps(a: np.ndarray, b: np.ndarray, max_m: float, max_rad: float) -> list[np.ndarray]:
    """True intermediate poses from ``a`` to ``b`` (ending with ``b``), the way a differential
    drive makes the motion model's step: turn (rot1), drive straight (trans), turn (rot2), each
    cut into pieces of at most ``max_m`` / ``max_rad``. A step whose direction points behind
    the robot is driven backwards, not as a half turn."""
    rot1, trans, rot2 = odometry_delta(a, b)
    sign = 1.0
    if abs(rot1) > math.pi / 2:
        rot1 = float(wrap_angle(rot1 - math.pi))
        rot2 = float(wrap_angle(rot2 - math.pi))
        sign = -1.0
    out: list[np.ndarray] = []
    x, y, th = float(a[0]), float(a[1]), float(a[2])
    n1 = int(math.ceil(abs(rot1) / max_rad))
    for j in range(1, n1 + 1):
        out.append(np.array([x, y, float(wrap_angle(th + rot1 * j / n1))]))
    h = th + rot1
    n2 = int(math.ceil(trans / max_m))
    for j in range(1, n2 + 1):
        d = sign * trans * j / n2
        out.append(np.array([x + d * math.cos(h), y + d * math.sin(h), float(wrap_angle(h))]))
    n3 = int(math.ceil(abs(rot2) / max_rad))
    x2, y2 = (out[-1][0], out[-1][1]) if n2 else (x, y)
    for j in range(1, n3 + 1):
        out.append(np.array([x2, y2, float(wrap_angle(h + rot2 * j / n3))]))
    # Land exactly on b (the decomposition is exact up to rounding).
    if out:
        out[-1] = np.asarray(b, dtype=np.float64).copy()
    else:
        out.append(np.asarray(b, dtype=np.float64).copy())
    return out


def _increments(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rot1, trans, rot2) between consecutive poses (vectorised :func:`odometry_delta`)."""
    dx = np.diff(p[:, 0])
    dy = np.diff(p[:, 1])
    trans = np.hypot(dx, dy)
    th = p[:-1, 2]
    rot1 = np.where(trans < MIN_TRANS_FOR_HEADING, 0.0, wrap_angle(np.arctan2(dy, dx) - th))
    rot2 = wrap_angle(wrap_angle(np.diff(p[:, 2])) - rot1)
    return rot1, trans, rot2


def _noise_std(
    rot1: np.ndarray, trans: np.ndarray, rot2: np.ndarray, alphas: tuple[float, float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`vprtool.core.motion.noise_std` (rotations read modulo pi)."""
    a1, a2, a3, a4 = (float(a) for a in alphas)
    r1 = np.minimum(np.abs(wrap_angle(rot1)), np.abs(wrap_angle(rot1 - math.pi)))
    r2 = np.minimum(np.abs(wrap_angle(rot2)), np.abs(wrap_angle(rot2 - math.pi)))
    t2 = trans * trans
    return (
        np.sqrt(a1 * r1 * r1 + a2 * t2),
        np.sqrt(a3 * t2 + a4 * (r1 * r1 + r2 * r2)),
        np.sqrt(a1 * r2 * r2 + a2 * t2),
    )


def synthesize_odometry(
    poses: np.ndarray,
    alphas: tuple[float, float, float, float],
    rng: np.random.Generator,
    max_step_m: float = SUBSTEP_M,
    max_step_rad: float = SUBSTEP_RAD,
) -> np.ndarray:
    """Drifting odometry ``(N, 3)`` (``odom`` frame, starting at 0, 0, 0) from true poses.

    The motion between consecutive true poses (metres, radians) is replayed as a
    differential drive would make it (turn, drive straight, turn) in sub-steps of at most
    ``max_step_m`` / ``max_step_rad``; each sub-step's (rot1, trans, rot2) is perturbed with
    the odometry motion model's noise (alphas 1-4, as :mod:`vprtool.core.motion`) and the
    noisy sub-steps are chained, so the error accumulates like wheel odometry read at a high
    rate. The model's noise grows with the size of a step, so without sub-steps the drift
    would depend on the log's scan spacing.
    """
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if P.shape[0] < 2:
        return np.zeros_like(P)
    if not (max_step_m > 0 and max_step_rad > 0) or not np.all(np.isfinite(P)):
        raise ValueError("poses must be finite and the sub-step sizes positive")
    # Count the sub-steps before making them: one corrupt pose must not build a billion.
    r1, tr, r2 = _increments(P)
    need = float(
        np.sum(
            np.ceil(np.abs(r1) / max_step_rad) + np.ceil(tr / max_step_m) + np.ceil(np.abs(r2) / max_step_rad)
        )
    )
    if need > MAX_SUBSTEPS:
        k = int(np.argmax(tr)) + 1
        raise ValueError(
            f"the path needs {need:.3g} odometry sub-steps (at most {MAX_SUBSTEPS:g}); its largest step, "
            f"{float(tr[k - 1]):.4g} m into pose {k}, looks like a corrupt pose"
        )
    chain = [P[0]]
    ends = [0]
    for k in range(1, P.shape[0]):
        chain.extend(_substeps(P[k - 1], P[k], max_step_m, max_step_rad))
        ends.append(len(chain) - 1)
    S = np.asarray(chain)
    rot1, trans, rot2 = _increments(S)
    s1, st, s2 = _noise_std(rot1, trans, rot2, alphas)
    z = rng.standard_normal((3, rot1.size))
    r1 = rot1 - s1 * z[0]
    tr = trans - st * z[1]
    r2 = rot2 - s2 * z[2]
    # Chain the noisy sub-steps from (0, 0, 0): heading before each, then positions.
    turn = r1 + r2
    before = np.concatenate([[0.0], np.cumsum(turn)[:-1]])
    head = before + r1
    x = np.concatenate([[0.0], np.cumsum(tr * np.cos(head))])
    y = np.concatenate([[0.0], np.cumsum(tr * np.sin(head))])
    th = wrap_angle(np.concatenate([[0.0], np.cumsum(turn)]))
    odo = np.stack([x, y, th], axis=1)
    return np.asarray(odo[np.asarray(ends)], dtype=np.float64)


def retime(t_s: np.ndarray, rate_hz: float = DEFAULT_SCAN_RATE_HZ) -> tuple[np.ndarray, int, bool]:
    """Scan stamps (ns) from the log's stamps (s): ``(t_ns, repaired, nominal)``.

    Degenerate stamps — at least :data:`DEGENERATE_SHARE` of the scans repeat the stamp before
    them, as when a log prints 6 significant digits and hundreds of scans share one — say
    nothing about the time between scans: every scan is retimed at the nominal ``rate_hz``
    from the first stamp (``nominal`` True, ``repaired`` = the repeats). Otherwise a stamp that
    goes backwards or repeats now and then is moved 1 ms after the one before (``repaired``).
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    if not (math.isfinite(rate_hz) and 0 < rate_hz <= 1e4):
        raise RunError(f"--scan-rate must be in (0, 10000] Hz, got {rate_hz}")
    t_ns = np.rint(t * 1e9).astype(np.int64)
    if t_ns.size == 0:
        return t_ns, 0, False
    repeats = int(np.count_nonzero(np.diff(t_ns) == 0))
    if t_ns.size > 2 and repeats >= max(2, DEGENERATE_SHARE * (t_ns.size - 1)):
        step = int(round(1e9 / rate_hz))
        return t_ns[0] + step * np.arange(t_ns.size, dtype=np.int64), repeats, True
    repaired = 0
    for k in range(1, t_ns.size):
        if t_ns[k] < t_ns[k - 1] + MIN_DT_NS:
            t_ns[k] = t_ns[k - 1] + MIN_DT_NS
            repaired += 1
    return t_ns, repaired, False


def body_twist(prev: np.ndarray, now: np.ndarray, dt: float) -> tuple[float, float, float]:
    """Body-frame velocity (m/s, m/s, rad/s) that moves ``prev`` to ``now`` in ``dt`` seconds."""
    if dt <= 0:
        return 0.0, 0.0, 0.0
    d = se2_compose(se2_inverse(prev), now)
    return float(d[0] / dt), float(d[1] / dt), float(d[2] / dt)
