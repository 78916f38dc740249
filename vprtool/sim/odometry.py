"""Wheel odometry with drift from the standard odometry noise model, and a "SLAM" pose error.

Odometry: between consecutive odometry samples the true motion is decomposed into
``(rot1, trans, rot2)`` (Thrun et al., *Probabilistic Robotics*, Table 5.6 — the model AMCL
uses), each perturbed by zero-mean Gaussian noise of variance

    rot1:  a1·rot1² + a2·trans²
    trans: a3·trans² + a4·(rot1² + rot2²)
    rot2:  a1·rot2² + a2·trans²

and the noisy increments are integrated from a starting odometry pose. The noise is drawn per
odometry step (1 / rate seconds). For backward motion rot1 is taken modulo pi in the noise
terms, as AMCL does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vprtool.core.geometry import se2_compose, se2_inverse, wrap_angle

F64 = NDArray[np.float64]


def decompose(poses: F64) -> tuple[F64, F64, F64]:
    """True increments (rot1, trans, rot2) between consecutive poses (n, 3) → (n-1,) each."""
    p = np.asarray(poses, dtype=np.float64)
    dx = np.diff(p[:, 0])
    dy = np.diff(p[:, 1])
    trans = np.hypot(dx, dy)
    th0 = p[:-1, 2]
    dth = wrap_angle(np.diff(p[:, 2]))
    # Below a tenth of a millimetre the direction of travel is meaningless: all rotation is rot2.
    rot1 = np.where(trans > 1e-4, wrap_angle(np.arctan2(dy, dx) - th0), 0.0)
    rot2 = wrap_angle(dth - rot1)
    return rot1, trans, rot2


def noise_std(
    rot1: F64, trans: F64, rot2: F64, alphas: list[float] | tuple[float, ...]
) -> tuple[F64, F64, F64]:
    """Standard deviations of the (rot1, trans, rot2) noise for the given increments."""
    a1, a2, a3, a4 = (float(a) for a in alphas)
    r1 = np.minimum(np.abs(wrap_angle(rot1)), np.abs(wrap_angle(rot1 - np.pi)))
    r2 = np.minimum(np.abs(wrap_angle(rot2)), np.abs(wrap_angle(rot2 - np.pi)))
    s_r1 = np.sqrt(a1 * r1 * r1 + a2 * trans * trans)
    s_t = np.sqrt(a3 * trans * trans + a4 * (r1 * r1 + r2 * r2))
    s_r2 = np.sqrt(a1 * r2 * r2 + a2 * trans * trans)
    return s_r1, s_t, s_r2


def sample_increments(
    rot1: F64, trans: F64, rot2: F64, alphas: list[float] | tuple[float, ...], rng: np.random.Generator
) -> tuple[F64, F64, F64]:
    """Noisy increments (rot1, trans, rot2) drawn from the odometry noise model."""
    s_r1, s_t, s_r2 = noise_std(rot1, trans, rot2, alphas)
    n = rng.standard_normal((3, rot1.size))
    return rot1 - s_r1 * n[0], trans - s_t * n[1], rot2 - s_r2 * n[2]


def integrate(start: tuple[float, float, float] | F64, rot1: F64, trans: F64, rot2: F64) -> F64:
    """Odometry poses (n+1, 3) from ``start`` through the increments (vectorised)."""
    x0, y0, th0 = (float(v) for v in start)
    dth = rot1 + rot2
    th_before = th0 + np.concatenate([[0.0], np.cumsum(dth)[:-1]])
    head = th_before + rot1
    x = x0 + np.concatenate([[0.0], np.cumsum(trans * np.cos(head))])
    y = y0 + np.concatenate([[0.0], np.cumsum(trans * np.sin(head))])
    th = th0 + np.concatenate([[0.0], np.cumsum(dth)])
    return np.stack([x, y, wrap_angle(th)], axis=1)


@dataclass
class OdometryTrack:
    """Odometry poses of ``base_link`` in ``odom`` at times ``t_ns`` and body velocities."""

    t_ns: NDArray[np.int64]
    poses: F64
    vx: F64
    wz: F64


def simulate_odometry(
    t_ns: NDArray[np.int64],
    true_poses: F64,
    alphas: list[float] | tuple[float, ...],
    rng: np.random.Generator,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> OdometryTrack:
    """Noisy odometry along a true trajectory sampled at the odometry times ``t_ns``.

    ``true_poses`` (n, 3) in ``map``; the result is in ``odom``, starting at ``start``.
    Velocities are the noisy increments over the sample interval (m/s, rad/s).
    """
    r1, tr, r2 = decompose(true_poses)
    h1, ht, h2 = sample_increments(r1, tr, r2, alphas, rng)
    poses = integrate(start, h1, ht, h2)
    dt = np.diff(np.asarray(t_ns, dtype=np.int64)).astype(np.float64) * 1e-9
    vx = np.concatenate([[0.0], ht * np.cos(h1) / dt])
    wz = np.concatenate([[0.0], (h1 + h2) / dt])
    return OdometryTrack(np.asarray(t_ns, dtype=np.int64), poses, vx, wz)


@dataclass
class SlamError:
    """A smooth SE(2) error of a SLAM pose estimate (metres, radians): Gaussian knots every
    ``knot_s`` seconds from ``t0_ns``, linearly interpolated; evaluate with :meth:`at`."""

    t0_ns: int
    knot_s: float
    knots: F64  # (k, 3)

    @staticmethod
    def draw(
        t0_ns: int,
        duration_s: float,
        rng: np.random.Generator,
        sigma_xy: float = 0.02,
        sigma_yaw: float = 0.006,
        knot_s: float = 2.0,
    ) -> SlamError:
        n_k = int(np.ceil(max(duration_s, 0.0) / knot_s)) + 2
        k = rng.standard_normal((n_k, 3)) * np.array([sigma_xy, sigma_xy, sigma_yaw])
        return SlamError(int(t0_ns), float(knot_s), k)

    def at(self, t_ns: NDArray[np.int64]) -> F64:
        t = (np.asarray(t_ns, dtype=np.int64) - self.t0_ns).astype(np.float64) * 1e-9
        kt = np.arange(self.knots.shape[0]) * self.knot_s
        return np.stack([np.interp(t, kt, self.knots[:, j]) for j in range(3)], axis=-1)

    def apply(self, t_ns: NDArray[np.int64], true_poses: F64) -> F64:
        """SLAM estimate = truth + error (component-wise, yaw wrapped)."""
        p = np.asarray(true_poses, dtype=np.float64) + self.at(t_ns)
        p[..., 2] = wrap_angle(p[..., 2])
        return p


def map_to_odom(slam_poses: F64, odom_poses: F64) -> F64:
    """``map→odom`` = slam(map→base) ⊕ inverse(odom→base), per sample."""
    return se2_compose(slam_poses, se2_inverse(odom_poses))
