"""Particle clusters and mode-keeping resampling (vprtool.core.pf_modes)."""

import math

import numpy as np
import pytest

from vprtool.core.pf_modes import cluster_labels, heaviest_modes, logsumexp, resample_modes


def _two_blobs(rng, n_a=900, n_b=100):
    a = np.tile([2.0, 1.0, 0.3], (n_a, 1)) + rng.normal(0, 0.05, (n_a, 3))
    b = np.tile([10.0, 1.0, -0.3], (n_b, 1)) + rng.normal(0, 0.05, (n_b, 3))
    return np.vstack([a, b])


def test_clusters_are_connected_half_metre_bins():
    rng = np.random.default_rng(0)
    p = _two_blobs(rng)
    lab = cluster_labels(p)
    assert len(set(lab[:900])) == 1 and len(set(lab[900:])) == 1 and lab[0] != lab[900]
    # a chain of bins 0.4 m apart is one cluster; a 1.2 m gap splits it
    chain = np.array([[x, 0.0, 0.0] for x in (0.0, 0.4, 0.8, 2.0)])
    assert list(cluster_labels(chain)) in ([0, 0, 0, 1], [1, 1, 1, 0])


def test_heaviest_modes_are_ordered_with_their_weight_share_and_mean_pose():
    rng = np.random.default_rng(1)
    p = _two_blobs(rng)
    w = np.r_[np.full(900, 0.2 / 900), np.full(100, 0.8 / 100)]
    modes = heaviest_modes(p, w, k=8, min_mass=0.0)
    assert [round(m[1], 6) for m in modes] == [0.8, 0.2]
    assert modes[0][0][0] == pytest.approx(10.0, abs=0.02) and modes[0][0][2] == pytest.approx(-0.3, abs=0.02)
    assert len(heaviest_modes(p, w, k=1)) == 1 and len(heaviest_modes(p, w, min_mass=0.5)) == 1


def test_resample_modes_gives_light_modes_the_quota_and_keeps_their_mass():
    rng = np.random.default_rng(2)
    p = _two_blobs(rng)
    lw = np.log(np.r_[np.full(900, 0.99 / 900), np.full(100, 0.01 / 100)])
    idx, new_lw = resample_modes(p, lw, 1000, 0.25, 8, 1e-3, rng)
    in_b = p[idx, 0] > 6
    assert in_b.sum() == pytest.approx(250, abs=2)
    assert math.exp(logsumexp(new_lw[in_b])) == pytest.approx(0.01, rel=1e-9)
    # below min_mass a mode gets no quota: its share of the draw is its weight (~0 here)
    tiny = np.log(np.r_[np.full(900, (1 - 1e-5) / 900), np.full(100, 1e-7)])
    idx, _ = resample_modes(p, tiny, 1000, 0.25, 8, 1e-3, rng)
    assert (p[idx, 0] > 6).sum() == 0
    assert logsumexp(np.array([-np.inf, -np.inf])) == -np.inf
