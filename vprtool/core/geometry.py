"""SE(2) geometry, angle helpers and quaternion conversion (used only at the I/O edge).

Poses are ``(x, y, yaw)`` in metres and radians; yaw wrapped to (-pi, pi].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles (radians) to (-pi, pi]."""
    arr = np.asarray(a, dtype=np.float64)
    out = np.pi - np.mod(np.pi - arr, 2.0 * np.pi)
    return np.asarray(out, dtype=np.float64)


def angle_diff(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Wrapped difference ``a - b`` in radians, in (-pi, pi]."""
    return wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def yaw_gap(a: float, b: float) -> float:
    """The absolute wrapped difference of two yaws (radians, scalars), in [0, pi]."""
    d = (a - b + math.pi) % (2.0 * math.pi) - math.pi
    return abs(d)


def circular_mean(angles: ArrayLike, weights: ArrayLike | None = None) -> float:
    """Circular (vector) mean of angles in radians; optional non-negative weights.

    Returns 0.0 for an empty input. Never averages quaternion components.
    """
    a = np.asarray(angles, dtype=np.float64).ravel()
    if a.size == 0:
        return 0.0
    w = np.ones_like(a) if weights is None else np.asarray(weights, dtype=np.float64).ravel()
    s = float(np.sum(w * np.sin(a)))
    c = float(np.sum(w * np.cos(a)))
    return float(wrap_angle(np.arctan2(s, c)))


def circular_std(angles: ArrayLike) -> float:
    """Circular standard deviation (radians), sqrt(-2 ln R)."""
    a = np.asarray(angles, dtype=np.float64).ravel()
    if a.size == 0:
        return 0.0
    r = float(np.hypot(np.mean(np.sin(a)), np.mean(np.cos(a))))
    r = min(max(r, 1e-12), 1.0)
    return float(np.sqrt(-2.0 * np.log(r)))


def se2_compose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Compose poses ``a ⊕ b`` (b expressed in a's frame). Broadcasts over leading axes."""
    pa = np.asarray(a, dtype=np.float64)
    pb = np.asarray(b, dtype=np.float64)
    c, s = np.cos(pa[..., 2]), np.sin(pa[..., 2])
    x = pa[..., 0] + c * pb[..., 0] - s * pb[..., 1]
    y = pa[..., 1] + s * pb[..., 0] + c * pb[..., 1]
    yaw = wrap_angle(pa[..., 2] + pb[..., 2])
    return np.stack([x, y, yaw], axis=-1)


def se2_inverse(a: ArrayLike) -> FloatArray:
    """Inverse pose ``a^-1``. Broadcasts over leading axes."""
    p = np.asarray(a, dtype=np.float64)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    x = -c * p[..., 0] - s * p[..., 1]
    y = s * p[..., 0] - c * p[..., 1]
    return np.stack([x, y, wrap_angle(-p[..., 2])], axis=-1)


def se2_between(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Relative pose ``a^-1 ⊕ b``: where b is, seen from a."""
    return se2_compose(se2_inverse(a), b)


def transform_points(pose: ArrayLike, pts: ArrayLike) -> FloatArray:
    """Map 2-D points (…, 2) from the pose's local frame into its parent frame."""
    p = np.asarray(pose, dtype=np.float64).reshape(3)
    q = np.asarray(pts, dtype=np.float64)
    c, s = math.cos(p[2]), math.sin(p[2])
    x = p[0] + c * q[..., 0] - s * q[..., 1]
    y = p[1] + s * q[..., 0] + c * q[..., 1]
    return np.stack([x, y], axis=-1)


def yaw_from_quaternion(qx: ArrayLike, qy: ArrayLike, qz: ArrayLike, qw: ArrayLike) -> FloatArray:
    """Yaw (rotation about z, radians) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = (np.asarray(v, dtype=np.float64) for v in (qx, qy, qz, qw))
    return wrap_angle(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a pure rotation about z by ``yaw`` radians."""
    return (0.0, 0.0, float(np.sin(yaw / 2.0)), float(np.cos(yaw / 2.0)))


def interpolate_pose(p0: ArrayLike, p1: ArrayLike, f: float) -> FloatArray:
    """Interpolate between two poses: linear in x, y; shortest arc in yaw; ``f`` in [0, 1]."""
    a = np.asarray(p0, dtype=np.float64)
    b = np.asarray(p1, dtype=np.float64)
    xy = a[:2] + f * (b[:2] - a[:2])
    yaw = wrap_angle(a[2] + f * float(angle_diff(b[2], a[2])))
    return np.array([xy[0], xy[1], float(yaw)])
