from __future__ import annotations

import numpy as np
import pytest

from vprtool.core.trajectory import Trajectory, TrajectoryRangeError


def test_interpolation_and_range() -> None:
    tr = Trajectory(
        np.array([0, 1_000_000_000, 2_000_000_000]), np.array([[0, 0, 3.0], [1, 2, -3.0], [3, 2, 0]])
    )
    p = tr.interpolate([500_000_000, 1_500_000_000])
    assert p[0, :2] == pytest.approx([0.5, 1.0])
    # yaw takes the short way across pi
    assert abs(abs(p[0, 2]) - np.pi) < 0.2
    assert p[1, :2] == pytest.approx([2.0, 2.0])
    assert tr.interpolate([2_000_000_010], tolerance_ns=100)[0, 0] == pytest.approx(3.0)
    with pytest.raises(TrajectoryRangeError):
        tr.interpolate([2_500_000_000], tolerance_ns=100)


def test_rejects_decreasing_time() -> None:
    with pytest.raises(ValueError):
        Trajectory(np.array([0, 2, 1]), np.zeros((3, 3)))


def test_interpolation_is_exact_at_epoch_nanoseconds() -> None:
    # 1.7e18 ns is beyond float64's exact integers (steps of 256 ns): the fraction must come
    # from integer differences, as the odometry track's does (one shared implementation)
    import numpy as np

    from vprtool.core.trajectory import Trajectory

    t0 = 1_700_000_000_000_000_001
    traj = Trajectory(np.array([t0, t0 + 100]), np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.5]]))
    p = traj.interpolate([t0 + 25, t0 + 50])
    np.testing.assert_allclose(p, [[0.25, 0.5, 0.125], [0.5, 1.0, 0.25]], atol=1e-12)
