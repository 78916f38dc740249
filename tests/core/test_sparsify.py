"""Sparsification: 15 cm / 10 deg from the last kept pose (thesis 3.1.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core.sparsify import EPS, Sparsifier, sparsify_poses


def _brute_force(poses: np.ndarray, min_dist: float, min_yaw: float) -> list[int]:
    """Reference: for every frame, compare with the last kept frame using plain math."""
    kept: list[int] = []
    for i in range(len(poses)):
        if not kept:
            kept.append(i)
            continue
        j = kept[-1]
        dx, dy = poses[i][0] - poses[j][0], poses[i][1] - poses[j][1]
        dyaw = poses[i][2] - poses[j][2]
        dyaw = math.atan2(math.sin(dyaw), math.cos(dyaw))
        if math.sqrt(dx * dx + dy * dy) >= min_dist - EPS or abs(dyaw) >= min_yaw - EPS:
            kept.append(i)
    return kept


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_equals_brute_force_on_random_walks(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 2000
    steps = np.column_stack([rng.normal(0, 0.03, n), rng.normal(0, 0.03, n), rng.normal(0, 0.06, n)])
    poses = np.cumsum(steps, axis=0)
    poses[:, 2] = np.angle(np.exp(1j * poses[:, 2]))
    got = sparsify_poses(poses, 0.15, math.radians(10))
    ref = _brute_force(poses, 0.15, math.radians(10))
    assert got.tolist() == ref
    # A real reduction, not keep-all or keep-one.
    assert 50 < got.size < n // 2


def test_straight_line_keeps_every_15_cm() -> None:
    x = np.arange(0, 301) * 0.01  # 1 cm steps, 3 m
    poses = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    kept = sparsify_poses(poses, 0.15, math.radians(10))
    assert kept.tolist() == list(range(0, 301, 15))


def test_pure_rotation_in_place_is_kept_every_10_degrees() -> None:
    # A full turn in 1-degree steps without moving: the distance rule never fires.
    yaw = np.angle(np.exp(1j * np.deg2rad(np.arange(0, 361))))
    poses = np.column_stack([np.full(361, 2.0), np.full(361, -1.0), yaw])
    kept = sparsify_poses(poses, 0.15, math.radians(10))
    assert kept.tolist() == list(range(0, 361, 10))
    assert np.allclose(poses[kept, :2], [2.0, -1.0])
    # Consecutive kept frames are 10 degrees apart (wrapped), including across +-180.
    d = np.rad2deg(np.abs(np.angle(np.exp(1j * np.diff(poses[kept, 2])))))
    assert np.allclose(d, 10.0)


def test_yaw_difference_is_wrapped() -> None:
    # 175 deg then -178 deg is a 7-degree turn (not 353): dropped; -175 is 10 deg: kept.
    poses = np.array([[0, 0, math.radians(175)], [0, 0, math.radians(-178)], [0, 0, math.radians(-175)]])
    assert sparsify_poses(poses, 0.15, math.radians(10)).tolist() == [0, 2]


def test_online_matches_batch_and_edge_cases() -> None:
    s = Sparsifier(0.15, math.radians(10))
    assert s.would_keep(0, 0, 0)
    assert s.offer(0, 0, 0) and s.kept == 1
    assert not s.offer(0.1, 0, 0)  # 10 cm: dropped, last kept stays at the origin
    assert s.offer(0.16, 0, 0)  # 16 cm from the last *kept* pose
    assert sparsify_poses(np.zeros((0, 3)), 0.15, 0.1).tolist() == []
    assert sparsify_poses(np.zeros((5, 3)), 0.15, 0.1).tolist() == [0]
    with pytest.raises(ValueError):
        sparsify_poses(np.zeros((3, 2)), 0.15, 0.1)
    with pytest.raises(ValueError):
        Sparsifier(-1.0, 0.1)
