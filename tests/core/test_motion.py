import math

import numpy as np
import pytest

from vprtool.core.geometry import angle_diff, wrap_angle
from vprtool.core.motion import noise_std, odometry_delta, sample_motion_odometry

# Small enough that a sampled translation practically never changes sign (which would
# flip the recovered heading by pi and spoil the statistics).
ALPHAS = (0.02, 0.05, 0.05, 0.01)
N = 200_000


def recovered(start, moved):
    """(rot1, trans, rot2) each particle actually did, from its start and end poses."""
    d = moved[:, :2] - start[:2]
    trans = np.hypot(d[:, 0], d[:, 1])
    rot1 = angle_diff(np.arctan2(d[:, 1], d[:, 0]), start[2])
    rot2 = angle_diff(angle_diff(moved[:, 2], start[2]), rot1)
    return rot1, trans, rot2


def test_delta_decomposition():
    r1, t, r2 = odometry_delta([1.0, 1.0, 0.5], [1.0 + 0.3, 1.0 + 0.4, 0.5 + 1.2])
    assert t == pytest.approx(0.5)
    assert r1 == pytest.approx(math.atan2(0.4, 0.3) - 0.5)
    assert r1 + r2 == pytest.approx(1.2)
    # Below 1 cm the heading of the motion is meaningless: all rotation goes to rot2.
    r1, t, r2 = odometry_delta([0, 0, 0], [0.005, 0.005, 0.3])
    assert r1 == 0.0 and r2 == pytest.approx(0.3)


def test_sample_statistics_match_the_alphas():
    rng = np.random.default_rng(0)
    odom_prev, odom_now = np.array([0.0, 0.0, 0.0]), np.array([0.5, 0.2, 0.4])
    rot1, trans, rot2 = odometry_delta(odom_prev, odom_now)
    start = np.array([2.0, -1.0, 1.0])  # the particle's map pose: the model is relative
    out = sample_motion_odometry(np.tile(start, (N, 1)), odom_prev, odom_now, ALPHAS, rng)
    r1, t, r2 = recovered(start, out)
    a1, a2, a3, a4 = ALPHAS
    s1 = math.sqrt(a1 * rot1**2 + a2 * trans**2)
    st = math.sqrt(a3 * trans**2 + a4 * rot1**2 + a4 * rot2**2)
    s2 = math.sqrt(a1 * rot2**2 + a2 * trans**2)
    assert noise_std(rot1, trans, rot2, ALPHAS) == pytest.approx((s1, st, s2))
    tol = 4.0 / math.sqrt(N)
    assert np.mean(r1) == pytest.approx(rot1, abs=4 * s1 / math.sqrt(N) + 1e-12)
    assert np.mean(t) == pytest.approx(trans, abs=4 * st / math.sqrt(N))
    assert np.std(r1) == pytest.approx(s1, rel=tol)
    assert np.std(t) == pytest.approx(st, rel=tol)
    assert np.std(r2) == pytest.approx(s2, rel=tol)
    # The three noises are independent.
    assert abs(np.corrcoef(r1, t)[0, 1]) < 0.02
    assert abs(np.corrcoef(r1, r2)[0, 1]) < 0.02


def test_backwards_motion_is_not_a_half_turn():
    rng = np.random.default_rng(1)
    out = sample_motion_odometry(np.zeros((N, 3)), [0, 0, 0], [-0.5, 0.0, 0.0], ALPHAS, rng)
    # rot1 = pi, rot2 = -pi: read as rotations of 0 for the noise (AMCL), so only a2 counts.
    s_rot = math.sqrt(ALPHAS[1] * 0.25)
    assert np.std(wrap_angle(out[:, 2])) == pytest.approx(math.sqrt(2) * s_rot, rel=0.02)
    assert np.mean(out[:, 0]) == pytest.approx(-0.5, abs=0.01)
    assert np.std(np.hypot(out[:, 0], out[:, 1])) == pytest.approx(math.sqrt(ALPHAS[2] * 0.25), rel=0.02)


def test_pure_rotation_and_no_motion():
    rng = np.random.default_rng(2)
    out = sample_motion_odometry(np.zeros((N, 3)), [0, 0, 0], [0.0, 0.0, 0.6], ALPHAS, rng)
    assert np.std(out[:, 2]) == pytest.approx(math.sqrt(ALPHAS[0]) * 0.6, rel=0.02)
    assert np.std(np.hypot(out[:, 0], out[:, 1])) == pytest.approx(
        math.sqrt(1 - 2 / math.pi) * math.sqrt(ALPHAS[3]) * 0.6, rel=0.02
    )
    still = sample_motion_odometry(np.ones((10, 3)), [0, 0, 0], [0, 0, 0], ALPHAS, rng)
    np.testing.assert_allclose(still, np.ones((10, 3)))


def test_reproducible_with_seed():
    p = np.zeros((100, 3))
    a = sample_motion_odometry(p, [0, 0, 0], [1, 0, 0.1], ALPHAS, np.random.default_rng(7))
    b = sample_motion_odometry(p, [0, 0, 0], [1, 0, 0.1], ALPHAS, np.random.default_rng(7))
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="four"):
        sample_motion_odometry(p, [0, 0, 0], [1, 0, 0], (0.1, 0.1), np.random.default_rng(0))
