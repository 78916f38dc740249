"""PCA-whitening of global descriptors, fitted on the database (pure numpy).

Why: ImageNet features of one building share a few dominant directions (lighting, the
corridor's overall look) that swamp the small differences between places. Whitening
(Jégou & Chum, ECCV 2012) removes the database mean, rotates onto the principal axes and
divides each axis by ``eigenvalue ** power`` (``power = 0.5``: full whitening, unit variance on
every kept axis; smaller: partial), then L2-normalises, so rare directions weigh as much as
common ones in the distance.

The fit is unsupervised: it needs only the database descriptors, never the queries. Inputs
are L2-normalised before the mean is taken (descriptor scale is not information here). With
``n`` database rows the covariance has rank ``<= n - 1``: only those axes can be kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Axes whose variance is below this share of the largest are numerical null space: dropped.
REL_EIG_FLOOR = 1e-10


def l2_normalize(x: ArrayLike) -> NDArray[np.float64]:
    """Rows of ``x`` scaled to unit L2 norm (all-zero rows stay zero)."""
    a = np.asarray(x, dtype=np.float64)
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    out: NDArray[np.float64] = a / np.where(n > 0, n, 1.0)
    return out


@dataclass(frozen=True)
class PcaWhitening:
    """A fitted whitening. ``mean`` (d,), ``components`` (d, r) principal axes as columns sorted
    by decreasing variance, ``eigenvalues`` (r,) their variances (of the L2-normalised inputs)."""

    mean: NDArray[np.float64]
    components: NDArray[np.float64]
    eigenvalues: NDArray[np.float64]

    @property
    def in_dim(self) -> int:
        """Descriptor length it takes."""
        return int(self.mean.shape[0])

    @property
    def max_dim(self) -> int:
        """Most output dimensions it can give (the number of kept axes)."""
        return int(self.eigenvalues.shape[0])

    def out_dim(self, dim: int | None = None) -> int:
        """Output length for a requested ``dim`` (None or above :attr:`max_dim`: all axes)."""
        if dim is None or dim >= self.max_dim:
            return self.max_dim
        if dim < 1:
            raise ValueError(f"whitening dim must be >= 1, got {dim}")
        return int(dim)

    def project(self, x: ArrayLike, dim: int | None = None, power: float = 0.5) -> NDArray[np.float64]:
        """``(m, d)`` descriptors → ``(m, k)`` whitened coordinates, not normalised.

        ``k = out_dim(dim)`` leading axes, each divided by ``eigenvalue ** power``; with
        ``power = 0.5`` the database rows have identity covariance on those axes.
        """
        a = np.asarray(x, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != self.in_dim:
            raise ValueError(f"whitening takes (m, {self.in_dim}) descriptors, got shape {a.shape}")
        if not 0.0 <= power <= 1.0:
            raise ValueError(f"whitening power must be in [0, 1], got {power}")
        k = self.out_dim(dim)
        scale = self.eigenvalues[:k] ** -power
        out: NDArray[np.float64] = ((l2_normalize(a) - self.mean) @ self.components[:, :k]) * scale
        return out

    def transform(self, x: ArrayLike, dim: int | None = None, power: float = 0.5) -> NDArray[np.float32]:
        """:meth:`project`, then L2-normalised rows, as float32 ``(m, k)``: ready for cosine or
        euclidean search (the same ranking on unit vectors)."""
        return l2_normalize(self.project(x, dim, power)).astype(np.float32)

    def to_arrays(self) -> dict[str, NDArray[np.float64]]:
        """The arrays that define it (for saving next to a database)."""
        return {"mean": self.mean, "components": self.components, "eigenvalues": self.eigenvalues}

    @staticmethod
    def from_arrays(mean: ArrayLike, components: ArrayLike, eigenvalues: ArrayLike) -> PcaWhitening:
        """Rebuild from :meth:`to_arrays` (shapes checked; ValueError when inconsistent)."""
        m = np.asarray(mean, dtype=np.float64)
        c = np.asarray(components, dtype=np.float64)
        e = np.asarray(eigenvalues, dtype=np.float64)
        if m.ndim != 1 or c.ndim != 2 or e.ndim != 1 or c.shape != (m.shape[0], e.shape[0]):
            raise ValueError(
                f"inconsistent whitening arrays: mean {m.shape}, components {c.shape}, eigenvalues {e.shape}"
            )
        if e.size == 0 or not np.all(np.isfinite(e)) or np.any(e <= 0):
            raise ValueError("whitening eigenvalues must be finite and > 0")
        return PcaWhitening(m, c, e)


def fit_whitening(db: ArrayLike, max_dim: int | None = None) -> PcaWhitening:
    """Fit PCA-whitening on database descriptors ``(n, d)`` (n >= 2).

    Keeps at most ``max_dim`` axes (None: all with non-negligible variance, at most
    ``min(n - 1, d)``). Deterministic: the sign of each axis is fixed so that its largest
    absolute coefficient is positive. Raises ValueError for fewer than two rows or rows
    that are all the same.
    """
    x = l2_normalize(db)
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"whitening needs at least 2 database descriptors, got shape {x.shape}")
    mean = x.mean(axis=0)
    xc = x - mean
    # SVD of the centred data, not an eigendecomposition of the d x d covariance: cheaper
    # when n < d, and no squaring of the condition number.
    _, s, vt = np.linalg.svd(xc, full_matrices=False)
    eig = s**2 / (x.shape[0] - 1)
    if eig.size == 0 or eig[0] <= 0:
        raise ValueError("whitening cannot be fitted: all database descriptors are the same")
    keep = int(np.sum(eig > REL_EIG_FLOOR * eig[0]))
    keep = min(keep, x.shape[0] - 1)
    if max_dim is not None:
        keep = min(keep, int(max_dim))
    comps = vt[:keep].T.copy()
    signs = np.sign(comps[np.argmax(np.abs(comps), axis=0), np.arange(keep)])
    comps *= np.where(signs == 0, 1.0, signs)
    return PcaWhitening(mean, comps, eig[:keep].copy())
