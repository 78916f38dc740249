from __future__ import annotations

import numpy as np
import pytest

from vprtool.core.geometry import wrap_angle
from vprtool.core.spin import find_spins


def _odom(segments: list[tuple[float, float, float]], hz: float = 50.0):
    """segments: (duration s, forward speed m/s, yaw rate rad/s)."""
    t, x, y, yaw = [0.0], [0.0], [0.0], [0.0]
    for dur, v, w in segments:
        for _ in range(int(round(dur * hz))):
            dt = 1.0 / hz
            yaw.append(yaw[-1] + w * dt)
            x.append(x[-1] + v * np.cos(yaw[-1]) * dt)
            y.append(y[-1] + v * np.sin(yaw[-1]) * dt)
            t.append(t[-1] + dt)
    return (np.array(t) * 1e9).astype(np.int64), np.array(x), np.array(y), wrap_angle(np.array(yaw))


def test_finds_the_spin_after_driving_and_its_first_turn() -> None:
    t, x, y, yaw = _odom([(3.0, 0.4, 0.0), (1.0, 0.0, 0.0), (16.0, 0.0, 1.0), (2.0, 0.0, 0.0)])
    spins = find_spins(t, x, y, yaw)
    assert len(spins) == 1
    s = spins[0]
    assert s.start_ns * 1e-9 == pytest.approx(4.0, abs=0.35)
    assert s.end_ns * 1e-9 == pytest.approx(20.0, abs=0.35)
    assert s.total_rotation == pytest.approx(16.0, abs=0.6)
    assert s.turn_ns is not None
    assert (s.turn_ns - s.start_ns) * 1e-9 == pytest.approx(2 * np.pi, abs=0.35)


def test_driving_in_a_circle_is_not_a_spin() -> None:
    t, x, y, yaw = _odom([(20.0, 0.5, 0.5)])
    assert find_spins(t, x, y, yaw) == []


def test_short_wiggle_is_ignored() -> None:
    t, x, y, yaw = _odom([(1.0, 0.0, 0.0), (1.5, 0.0, 1.0), (1.0, 0.0, 0.0)])
    assert find_spins(t, x, y, yaw) == []
