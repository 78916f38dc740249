"""PCA-whitening fitted on database descriptors: identity covariance on the kept axes, unit
outputs, rank limits, round trip through its arrays."""

from __future__ import annotations

import numpy as np
import pytest

from vprtool.core.whitening import PcaWhitening, fit_whitening, l2_normalize


def _db(n: int = 200, d: int = 12, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # strongly anisotropic: a few directions dominate, as with ImageNet features of one place
    scales = np.geomspace(10.0, 0.1, d)
    return rng.normal(size=(n, d)) * scales + rng.normal(size=d) * 5.0


def test_database_covariance_is_identity_on_the_kept_axes() -> None:
    x = _db()
    w = fit_whitening(x)
    assert w.max_dim == 12 and w.in_dim == 12
    for dim in (None, 5):
        y = w.project(x, dim, power=0.5)
        k = 12 if dim is None else 5
        assert y.shape == (200, k)
        np.testing.assert_allclose(y.mean(axis=0), 0.0, atol=1e-9)
        np.testing.assert_allclose(np.cov(y, rowvar=False), np.eye(k), atol=1e-9)
    # eigenvalues sorted, and they are the variances of the normalised inputs along the axes
    assert np.all(np.diff(w.eigenvalues) <= 0)
    y0 = w.project(x, power=0.0)
    np.testing.assert_allclose(y0.var(axis=0, ddof=1), w.eigenvalues, rtol=1e-9)
    # power 0 is a pure rotation of the centred, normalised data: distances are kept
    xn = l2_normalize(x) - w.mean
    np.testing.assert_allclose(
        np.linalg.norm(y0[:7] - y0[7:14], axis=1), np.linalg.norm(xn[:7] - xn[7:14], axis=1)
    )


def test_transform_gives_unit_rows_and_queries_use_the_database_fit() -> None:
    x = _db()
    w = fit_whitening(x[:150])
    q = w.transform(x[150:], dim=6)
    assert q.dtype == np.float32 and q.shape == (50, 6)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=1e-6)
    # descriptor scale carries no information: a scaled query whitens to the same vector
    np.testing.assert_allclose(w.transform(3.0 * x[150:], dim=6), q, atol=1e-6)
    # fitted on the database only: the same fit whatever the queries
    np.testing.assert_array_equal(fit_whitening(x[:150]).components, w.components)


def test_fewer_rows_than_dims_keeps_n_minus_1_axes() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(10, 64))
    w = fit_whitening(x)
    assert w.max_dim == 9
    y = w.project(x)
    np.testing.assert_allclose(np.cov(y, rowvar=False), np.eye(9), atol=1e-8)
    assert fit_whitening(x, max_dim=4).max_dim == 4 and w.out_dim(100) == 9 and w.out_dim(3) == 3


def test_round_trip_and_bad_input() -> None:
    w = fit_whitening(_db(seed=5))
    v = PcaWhitening.from_arrays(**w.to_arrays())
    q = _db(n=4, seed=6)
    np.testing.assert_array_equal(v.transform(q), w.transform(q))
    with pytest.raises(ValueError, match="at least 2"):
        fit_whitening(np.ones((1, 4)))
    with pytest.raises(ValueError, match="descriptors are the same"):
        fit_whitening(np.ones((5, 4)))
    with pytest.raises(ValueError, match=r"takes \(m, 12\)"):
        w.transform(np.ones((2, 3)))
    with pytest.raises(ValueError, match="inconsistent"):
        PcaWhitening.from_arrays(np.zeros(3), np.zeros((3, 2)), np.ones(3))
