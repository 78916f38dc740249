"""Odometry motion model (Thrun, Burgard, Fox, *Probabilistic Robotics*, table 5.6).

The odometry step between two odometry poses is decomposed into a first rotation, a
translation and a second rotation; each is perturbed with zero-mean Gaussian noise whose
variance grows with the motion (alphas 1-4, Nav2 AMCL's ``alpha1..alpha4``):

- rot1, rot2: variance ``a1 * rot² + a2 * trans²``
- trans:      variance ``a3 * trans² + a4 * (rot1² + rot2²)``

As in AMCL's differential model: when the translation is below 1 cm ``rot1`` is 0 (its
direction is meaningless), and the rotations enter the noise as the smaller of their
forward and backward readings, so a robot that reverses is not treated as having turned
by pi.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core import _accel
from vprtool.core.geometry import wrap_angle

# Below this translation (metres) the heading of the motion is undefined: rot1 = 0 (AMCL).
MIN_TRANS_FOR_HEADING = 0.01


def wrap_scalar(a: float) -> float:
    """Wrap one angle (radians) to (-pi, pi] with math, not numpy (cheap for scalars)."""
    return math.pi - math.fmod(math.fmod(math.pi - a, 2.0 * math.pi) + 2.0 * math.pi, 2.0 * math.pi)


def odometry_delta(odom_prev: ArrayLike, odom_now: ArrayLike) -> tuple[float, float, float]:
    """(rot1, trans, rot2) of the motion between two odometry poses (x, y, yaw), odom frame.

    Radians, metres, radians. ``rot1`` is 0 below 1 cm of translation.
    """
    p = np.asarray(odom_prev, dtype=np.float64).reshape(3)
    q = np.asarray(odom_now, dtype=np.float64).reshape(3)
    px, py, pyaw = float(p[0]), float(p[1]), float(p[2])
    dx, dy = float(q[0]) - px, float(q[1]) - py
    trans = math.hypot(dx, dy)
    rot1 = 0.0 if trans < MIN_TRANS_FOR_HEADING else wrap_scalar(math.atan2(dy, dx) - pyaw)
    rot2 = wrap_scalar(wrap_scalar(float(q[2]) - pyaw) - rot1)
    return rot1, trans, rot2


def noise_std(rot1: float, trans: float, rot2: float, alphas: Sequence[float]) -> tuple[float, float, float]:
    """Standard deviations (rad, m, rad) of the rot1, trans and rot2 noise for one step."""
    a1, a2, a3, a4 = (float(a) for a in alphas)
    # Backward motion reads as a rotation by pi: use the smaller reading for the noise.
    r1 = min(abs(wrap_scalar(rot1)), abs(wrap_scalar(rot1 - math.pi)))
    r2 = min(abs(wrap_scalar(rot2)), abs(wrap_scalar(rot2 - math.pi)))
    s_rot1 = math.sqrt(a1 * r1 * r1 + a2 * trans * trans)
    s_trans = math.sqrt(a3 * trans * trans + a4 * r1 * r1 + a4 * r2 * r2)
    s_rot2 = math.sqrt(a1 * r2 * r2 + a2 * trans * trans)
    return s_rot1, s_trans, s_rot2


def sample_motion_odometry(
    particles: ArrayLike,
    odom_prev: ArrayLike,
    odom_now: ArrayLike,
    alphas: Sequence[float],
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Move every particle (n, 3) by the odometry step, with sampled noise.

    ``particles`` are poses (x, y, yaw) in ``map``; ``odom_prev``/``odom_now`` poses of
    ``base_link`` in ``odom``. Returns a new (n, 3) array, yaw wrapped to (-pi, pi].
    """
    p = np.asarray(particles, dtype=np.float64).reshape(-1, 3)
    if len(alphas) != 4:
        raise ValueError("alphas must hold four values (alpha1..alpha4)")
    rot1, trans, rot2 = odometry_delta(odom_prev, odom_now)
    s1, st, s2 = noise_std(rot1, trans, rot2, alphas)
    n = p.shape[0]
    if _accel.ENABLED:
        raw = rng.standard_normal((3, n), dtype=np.float32)
        moved = np.empty_like(p)
        _accel.move(np.ascontiguousarray(p), raw, rot1, trans, rot2, s1, st, s2, moved)
        return moved
    noise = rng.standard_normal((3, n), dtype=np.float32).astype(np.float64)
    noise[0] *= -s1
    noise[0] += rot1
    noise[1] *= -st
    noise[1] += trans
    noise[2] *= -s2
    noise[2] += rot2
    out = np.empty_like(p)
    h = p[:, 2] + noise[0]
    out[:, 0] = p[:, 0] + noise[1] * np.cos(h)
    out[:, 1] = p[:, 1] + noise[1] * np.sin(h)
    h += noise[2]
    # Cheaper than a general wrap: |h| stays below 3 pi for any sane step.
    h[h > math.pi] -= 2.0 * math.pi
    h[h <= -math.pi] += 2.0 * math.pi
    out[:, 2] = h if np.all(np.abs(h) <= math.pi) else wrap_angle(h)
    return out
