"""Particle clusters ("modes") of a particle filter, and resampling that keeps them apart.

Look-alike places fit a scan equally well. Plain resampling lets chance empty one of them
after a few cycles, and the cloud then "converges" on whichever got the first lucky scan.
:func:`resample_modes` gives each of the heaviest clusters a minimum share of the particles
while each particle's weight keeps its cluster's true posterior share, so estimates, spreads
and convergence rules still read the real posterior. (A cluster's weight share is itself no
evidence between twins: with a sharp likelihood it drifts by orders of magnitude in a few
updates, and a cluster given fewer particles than its twin drifts down on average — which
is why the outcome judges the modes by their refined scan fit, not their mass.)

Clusters are AMCL-like: particles binned on a 0.5 m grid, 8-connected bins form a cluster
(no yaw). Poses are (x, y, yaw) in ``map``, metres and radians.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.geometry import circular_mean

BIN_M = 0.5  # cluster grid (m)


def logsumexp(a: NDArray[np.float64]) -> float:
    """log(sum(exp(a))) without overflow (-inf for an all -inf array)."""
    m = float(np.max(a))
    if not math.isfinite(m):
        return m
    return m + math.log(float(np.sum(np.exp(a - m))))


def systematic_resample(weights: ArrayLike, m: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """Low-variance resampling (Thrun et al., table 4.4): ``m`` parent indices drawn with
    one uniform offset; ``weights`` need not be normalised."""
    w = np.asarray(weights, dtype=np.float64).ravel()
    c = np.cumsum(w)
    c /= c[-1]
    u = (rng.random() + np.arange(m)) / m
    idx = np.searchsorted(c, u, side="right")
    return np.minimum(idx, w.size - 1).astype(np.int64)


def cluster_labels(p: NDArray[np.float64]) -> NDArray[np.int64]:
    """Cluster label (0..k-1) of every particle of ``p`` (n, 3). A cloud spread over more
    than 2 km is one cluster (the bin image would be too large)."""
    from scipy import ndimage

    ix = np.floor(p[:, 0] / BIN_M).astype(np.int64)
    iy = np.floor(p[:, 1] / BIN_M).astype(np.int64)
    ix -= ix.min()
    iy -= iy.min()
    if ix.max() > 4000 or iy.max() > 4000:
        return np.zeros(p.shape[0], dtype=np.int64)
    occ = np.zeros((int(iy.max()) + 1, int(ix.max()) + 1), dtype=bool)
    occ[iy, ix] = True
    lab, _ = ndimage.label(occ, structure=np.ones((3, 3), dtype=bool))
    return np.asarray(lab, dtype=np.int64)[iy, ix] - 1


def heaviest_modes(
    p: NDArray[np.float64], w: NDArray[np.float64], k: int = 8, min_mass: float = 1e-3
) -> list[tuple[NDArray[np.float64], float]]:
    """The ``k`` heaviest clusters of particles ``p`` with weights ``w`` holding at least
    ``min_mass`` of the weight, heaviest first: each its weighted mean pose and weight share."""
    labels = cluster_labels(p)
    mass = np.bincount(labels, weights=w) / float(w.sum())
    out: list[tuple[NDArray[np.float64], float]] = []
    for c in np.argsort(-mass)[:k]:
        if mass[c] < min_mass:
            break
        sel = labels == c
        ws = w[sel]
        pose = np.array(
            [float(ws @ p[sel, 0] / ws.sum()), float(ws @ p[sel, 1] / ws.sum()), circular_mean(p[sel, 2], ws)]
        )
        out.append((pose, float(mass[c])))
    return out


def resample_modes(
    particles: NDArray[np.float64],
    log_weights: NDArray[np.float64],
    m: int,
    quota: float,
    mode_max: int,
    min_mass: float,
    rng: np.random.Generator,
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """``m`` indices into ``particles`` drawn mode by mode, and their normalised log-weights.

    Each of the ``mode_max`` heaviest clusters holding at least ``min_mass`` of the weight
    gets at least ``quota`` of the particles (at most an equal split); the other clusters
    share the rest in proportion to their weight (the counts are drawn systematically from
    these shares); inside a cluster the draw is systematic on its weights. A particle's
    weight is its cluster's mass over the cluster's count, so the posterior each mode
    carries is unchanged by the quota.
    """
    labels = cluster_labels(particles)
    k = int(labels.max()) + 1
    # Cluster masses in log space: a twin mode's weight can fall far below 1e-300 by chance
    # and must still be ranked.
    log_mass = np.full(k, -np.inf)
    np.logaddexp.at(log_mass, labels, log_weights)
    log_mass -= logsumexp(log_mass)
    share = np.exp(log_mass)
    top = np.argsort(-log_mass)[:mode_max]
    floor = math.log(min_mass) if min_mass > 0 else -np.inf
    top = top[log_mass[top] >= floor]
    if top.size > 1:
        q = min(quota, 1.0 / top.size)
        boost = top[share[top] < q]
        rest = np.ones(k, dtype=bool)
        rest[boost] = False
        left = 1.0 - q * boost.size
        share[rest] *= left / share[rest].sum()
        share[boost] = q
    counts = np.bincount(systematic_resample(share / share.sum(), m, rng), minlength=k)
    idx_parts: list[NDArray[np.int64]] = []
    lw_parts: list[NDArray[np.float64]] = []
    for c in np.nonzero(counts)[0]:
        members = np.nonzero(labels == c)[0]
        lw_c = log_weights[members]
        wc = np.exp(lw_c - lw_c.max())
        pick = members[systematic_resample(wc / wc.sum(), int(counts[c]), rng)]
        idx_parts.append(pick)
        lw_parts.append(np.full(pick.size, float(log_mass[c]) - math.log(pick.size)))
    idx = np.concatenate(idx_parts)
    lw = np.concatenate(lw_parts)
    return idx, lw - logsumexp(lw)
