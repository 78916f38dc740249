"""TfBuffer: chaining, interpolation and errors, checked against closed-form poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core.geometry import interpolate_pose, se2_compose, se2_inverse
from vprtool.core.tf import TfBuffer
from vprtool.core.types import Transform
from vprtool.errors import TfError

S = 1_000_000_000  # ns per second
T0 = 1_700_000_000 * S  # realistic epoch stamps: too large for exact float64 nanoseconds
R, W = 2.0, 0.5  # circle radius (m) and angular rate (rad/s) of base_link in odom
OFF = (1.5, -0.7, 0.6)  # map→odom, constant


def circle(t_s: float) -> tuple[float, float, float]:
    """Pose of base_link in odom: on a circle of radius R, heading along the tangent."""
    a = W * t_s
    return R * math.cos(a), R * math.sin(a), math.atan2(math.sin(a + math.pi / 2), math.cos(a + math.pi / 2))


def in_map(p: tuple[float, float, float]) -> tuple[float, float, float]:
    """Closed-form map pose of an odom pose, composed by hand (not via se2_compose)."""
    ox, oy, oa = OFF
    x = ox + math.cos(oa) * p[0] - math.sin(oa) * p[1]
    y = oy + math.sin(oa) * p[0] + math.cos(oa) * p[1]
    yaw = math.atan2(math.sin(oa + p[2]), math.cos(oa + p[2]))
    return x, y, yaw


def ang_err(a: float, b: float) -> float:
    return abs(math.atan2(math.sin(a - b), math.cos(a - b)))


@pytest.fixture
def buf() -> TfBuffer:
    b = TfBuffer()
    b.add(Transform(T0, "map", "odom", *OFF), static=True)
    for k in range(101):  # 10 Hz for 10 s
        b.add(Transform(T0 + k * S // 10, "odom", "base_link", *circle(k / 10)))
    b.add(Transform(T0, "base_link", "laser", 0.2, 0.0, math.pi), static=True)
    b.add(Transform(T0, "base_link", "camera", 0.1, 0.05, -math.pi / 2), static=True)
    return b


def test_chain_at_sample_times_matches_closed_form(buf: TfBuffer) -> None:
    for k in (0, 1, 37, 100):
        got = buf.lookup("map", "base_link", T0 + k * S // 10)
        want = in_map(circle(k / 10))
        assert got[0] == pytest.approx(want[0], abs=1e-12)
        assert got[1] == pytest.approx(want[1], abs=1e-12)
        assert ang_err(got[2], want[2]) < 1e-12


def test_interpolation_between_samples(buf: TfBuffer) -> None:
    # Halfway between two samples: x, y on the chord midpoint (R cos(W dt / 2) from the
    # centre), yaw exactly the closed form because it is linear in time.
    for k in (3, 64):
        t_s = k / 10 + 0.05
        got = buf.lookup("map", "base_link", T0 + k * S // 10 + S // 20)
        a = W * t_s
        r = R * math.cos(W * 0.05)
        want = in_map((r * math.cos(a), r * math.sin(a), a + math.pi / 2))
        assert got[:2] == pytest.approx(want[:2], abs=1e-12)
        assert ang_err(got[2], want[2]) < 1e-12
        # ... and within the chord sagitta of the true circle point.
        true = in_map(circle(t_s))
        assert math.hypot(got[0] - true[0], got[1] - true[1]) == pytest.approx(R - r, abs=1e-12)


def test_reverse_and_sibling_lookups(buf: TfBuffer) -> None:
    t = T0 + 42 * S // 10 + 12_345_678
    m_b = buf.lookup("map", "base_link", t)
    b_m = buf.lookup("base_link", "map", t)
    np.testing.assert_allclose(se2_compose(m_b, b_m), [0, 0, 0], atol=1e-12)
    # Camera seen from the laser: up to base_link and down again, both static.
    cam_in_laser = buf.lookup("laser", "camera", t)
    np.testing.assert_allclose(cam_in_laser, [0.1, -0.05, math.pi / 2], atol=1e-12)
    # Laser in map = map→base_link ⊕ base_link→laser.
    np.testing.assert_allclose(
        buf.lookup("map", "laser", t), se2_compose(m_b, [0.2, 0.0, math.pi]), atol=1e-12
    )
    assert np.all(buf.lookup("odom", "odom", t) == 0.0)


def test_edge_published_in_reverse_direction() -> None:
    b = TfBuffer()
    b.add(Transform(0, "odom", "base_link", 1.0, 2.0, 0.3))
    # Same pair published the other way round: stored as the inverse on the same edge.
    inv = se2_inverse([3.0, 4.0, -0.5])
    b.add(Transform(10, "base_link", "odom", float(inv[0]), float(inv[1]), float(inv[2])))
    np.testing.assert_allclose(b.lookup("odom", "base_link", 10), [3.0, 4.0, -0.5], atol=1e-12)
    np.testing.assert_allclose(
        b.lookup("odom", "base_link", 5), interpolate_pose([1, 2, 0.3], [3, 4, -0.5], 0.5), atol=1e-12
    )
    assert b.edges() == [("odom", "base_link", False, 2)]


def test_yaw_interpolates_along_shortest_arc() -> None:
    b = TfBuffer()
    b.add(Transform(0, "a", "b", 0.0, 0.0, 3.0))
    b.add(Transform(100, "a", "b", 1.0, 0.0, -3.0))
    got = b.lookup("a", "b", 50)
    # Through +-pi (0.283 rad of turn), not through 0 (6 rad).
    assert abs(abs(got[2]) - math.pi) < 1e-12
    assert got[0] == pytest.approx(0.5)
    assert ang_err(b.lookup("a", "b", 25)[2], 3.0 + (2 * math.pi - 6.0) / 4) < 1e-12


def test_lookup_many_equals_scalar_lookups_and_interpolate_pose(buf: TfBuffer) -> None:
    rng = np.random.default_rng(0)
    ts = T0 + rng.integers(0, 10 * S + 1, size=200)
    many = buf.lookup_many("map", "base_link", ts)
    assert many.shape == (200, 3)
    for t, row in zip(ts[:20], many[:20], strict=True):
        np.testing.assert_allclose(row, buf.lookup("map", "base_link", int(t)), atol=1e-12)
    # One dynamic edge against core.geometry.interpolate_pose.
    for t, row in zip(ts[:20], buf.lookup_many("odom", "base_link", ts[:20]), strict=True):
        k = int((t - T0) // (S // 10))
        k = min(k, 99)
        f = (int(t) - (T0 + k * S // 10)) / (S / 10)
        np.testing.assert_allclose(row, interpolate_pose(circle(k / 10), circle((k + 1) / 10), f), atol=1e-12)


def test_time_outside_range_and_exact_endpoints(buf: TfBuffer) -> None:
    end = T0 + 10 * S
    buf.lookup("map", "base_link", T0)
    buf.lookup("map", "base_link", end)
    for t in (T0 - 1, end + 1):
        assert not buf.can_transform("map", "base_link", t)
        with pytest.raises(TfError, match=r"odom→base_link .*known only from"):
            buf.lookup("map", "base_link", t)
    with pytest.raises(TfError, match="1 of 3 requested times"):
        buf.lookup_many("map", "base_link", [T0, end + 5, end])
    # Static-only chains hold at any time.
    np.testing.assert_allclose(buf.lookup("base_link", "laser", 0), [0.2, 0.0, math.pi])


def test_tolerance_clamps_to_nearest_end() -> None:
    b = TfBuffer(tolerance_ns=1000)
    b.add(Transform(5000, "odom", "base_link", 1.0, 0.0, 0.0))
    b.add(Transform(6000, "odom", "base_link", 2.0, 0.0, 0.0))
    np.testing.assert_allclose(b.lookup("odom", "base_link", 4000), [1.0, 0, 0])
    np.testing.assert_allclose(b.lookup("odom", "base_link", 7000), [2.0, 0, 0])
    assert not b.can_transform("odom", "base_link", 3999)
    assert not b.can_transform("odom", "base_link", 7001)
    with pytest.raises(TfError):
        TfBuffer(tolerance_ns=-1)


def test_unknown_frame_and_no_path_messages(buf: TfBuffer) -> None:
    with pytest.raises(
        TfError,
        match=r"unknown TF frame 'base_footprint' \(known frames: base_link, camera, laser, map, odom\)",
    ):
        buf.lookup("map", "base_footprint", T0)
    buf.add(Transform(T0, "world", "vicon", 0, 0, 0), static=True)
    with pytest.raises(TfError, match="no TF path from 'map' to 'vicon'"):
        buf.lookup("map", "vicon", T0)
    assert buf.frames == ["base_link", "camera", "laser", "map", "odom", "vicon", "world"]
    # Adding a link makes the path appear (cached paths are invalidated).
    buf.add(Transform(T0, "world", "map", 1.0, 0.0, 0.0), static=True)
    np.testing.assert_allclose(buf.lookup("vicon", "map", T0), [1.0, 0.0, 0.0], atol=1e-12)


def test_sample_order_duplicates_static_updates_and_slashes() -> None:
    b = TfBuffer()
    b.add(Transform(20, "/odom", "/base_link", 2.0, 0.0, 0.0))
    b.add(Transform(0, "odom", "base_link", 0.0, 0.0, 0.0))
    b.add(Transform(10, "odom", "base_link", 9.0, 0.0, 0.0))
    b.add(Transform(10, "odom", "base_link", 1.0, 0.0, 0.0))  # same stamp: last one wins
    np.testing.assert_allclose(b.lookup("odom", "/base_link", 10), [1.0, 0, 0])
    np.testing.assert_allclose(b.lookup("odom", "base_link", 15), [1.5, 0, 0])
    assert b.time_range("odom", "base_link") == (0, 20)
    b.add(Transform(0, "base_link", "laser", 0.1, 0.0, 0.0), static=True)
    b.add(Transform(99, "base_link", "laser", 0.3, 0.0, 0.0), static=True)  # static: replaced
    np.testing.assert_allclose(b.lookup("base_link", "laser", 5), [0.3, 0, 0])
    assert b.time_range("base_link", "laser") is None
    with pytest.raises(TfError, match="to itself"):
        b.add(Transform(0, "a", "/a", 0, 0, 0))
    with pytest.raises(TfError, match="empty frame"):
        b.add(Transform(0, "", "a", 0, 0, 0))


def test_single_sample_dynamic_edge() -> None:
    b = TfBuffer()
    b.add(Transform(100, "odom", "base_link", 1.0, 2.0, 0.5))
    np.testing.assert_allclose(b.lookup("odom", "base_link", 100), [1.0, 2.0, 0.5])
    assert not b.can_transform("odom", "base_link", 101)
