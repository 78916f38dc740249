import numpy as np
import pytest

from vprtool.core.retrieval import Index, Matches, overlap, top_n
from vprtool.errors import ConfigError, DatabaseError


def brute_force(q: np.ndarray, db: np.ndarray, n: int, metric: str = "euclidean"):
    """Per-pair float64 reference: (q, n) indices and distances."""
    q64, d64 = q.astype(np.float64), db.astype(np.float64)
    if metric == "cosine":
        qn = q64 / np.linalg.norm(q64, axis=1, keepdims=True)
        dn = d64 / np.linalg.norm(d64, axis=1, keepdims=True)
        dist = 1.0 - qn @ dn.T
    else:
        dist = np.linalg.norm(q64[:, None, :] - d64[None, :, :], axis=2)
    idx = np.argsort(dist, axis=1, kind="stable")[:, :n]
    return idx, np.take_along_axis(dist, idx, axis=1)


def low_rank(rng, n, d=256, r=24, noise=0.05, dtype=np.float32):
    """Descriptor-like data: low-rank structure plus isotropic noise, non-negative."""
    w = rng.standard_normal((r, d))
    z = rng.standard_normal((n, r)) * (np.arange(1, r + 1) ** -0.5)
    x = np.maximum(z @ w + 0.5, 0.0) + noise * rng.standard_normal((n, d))
    return x.astype(dtype)


@pytest.mark.parametrize("metric", ["euclidean", "cosine"])
def test_top_n_matches_brute_force(metric):
    rng = np.random.default_rng(0)
    db = rng.standard_normal((500, 64)).astype(np.float32)
    q = rng.standard_normal((7, 64)).astype(np.float32)
    m = top_n(q, db, 5, metric)
    ref_idx, ref_d = brute_force(q, db, 5, metric)
    assert np.array_equal(m.as_table(), ref_idx)
    np.testing.assert_allclose(m.distance.reshape(7, 5), ref_d, rtol=1e-9, atol=1e-12)
    assert np.array_equal(m.query_idx, np.repeat(np.arange(7), 5))
    assert np.array_equal(m.rank, np.tile(np.arange(5), 7))


@pytest.mark.parametrize("metric", ["euclidean", "cosine"])
@pytest.mark.parametrize("dim", [8, 32, None])
def test_exact_index_equals_brute_force_on_random_data(metric, dim):
    # Isotropic random data is the worst case for the PCA bound: many rows need checking,
    # yet the exact mode must still give exactly the brute-force result.
    rng = np.random.default_rng(1)
    db = rng.standard_normal((3000, 96)).astype(np.float32)
    q = rng.standard_normal((18, 96)).astype(np.float32)
    idx = Index(db, metric=metric, dim=dim, exact=True)
    m = idx.search(q, 10)
    ref_idx, ref_d = brute_force(q, db, 10, metric)
    assert np.array_equal(m.as_table(), ref_idx)
    np.testing.assert_allclose(m.distance.reshape(18, 10), ref_d, rtol=1e-9, atol=1e-12)


def test_exact_index_on_structured_data_and_float16_storage():
    rng = np.random.default_rng(2)
    db = low_rank(rng, 5000, dtype=np.float16)
    q = (db[rng.integers(0, 5000, 18)].astype(np.float32) + 0.3 * rng.standard_normal((18, 256))).astype(
        np.float32
    )
    idx = Index(db, dim=32, exact=True)
    assert idx.dim == 32
    assert 0.5 < idx.explained_variance <= 1.0
    ref_idx, _ = brute_force(q, db, 5)
    assert np.array_equal(idx.search(q, 5).as_table(), ref_idx)


def test_approximate_index_keeps_recall():
    rng = np.random.default_rng(3)
    db = low_rank(rng, 6000)
    src = rng.integers(0, 6000, 30)
    q = db[src] + 0.2 * rng.standard_normal((30, 256)).astype(np.float32)
    exact = top_n(q, db, 5)
    approx = Index(db, dim=32, exact=False, shortlist=4).search(q, 5)
    assert overlap(approx, exact) >= 0.99
    # The shortlist is re-ranked with the full descriptors: distances are the exact ones.
    same = approx.db_idx == exact.db_idx
    np.testing.assert_allclose(approx.distance[same], exact.distance[same], rtol=1e-9)


def test_auto_dim_small_database_uses_full_descriptors_and_large_uses_pca():
    rng = np.random.default_rng(4)
    small = Index(low_rank(rng, 500), dim="auto")
    assert small.dim is None
    big_db = low_rank(rng, 4200, d=384, r=16, noise=0.01)
    big = Index(big_db, dim="auto")
    assert big.dim in (64, 128, 256)  # candidates below d = 384
    assert big.explained_variance >= 0.9
    q = big_db[:5] + 0.01
    ref_idx, _ = brute_force(q, big_db, 5)
    assert np.array_equal(big.search(q, 5).as_table(), ref_idx)
    # The index is much smaller than the descriptors it refers to.
    assert big.nbytes < big.db_nbytes


def test_search_clips_n_and_handles_one_query():
    rng = np.random.default_rng(5)
    db = rng.standard_normal((4, 8)).astype(np.float32)
    m = top_n(db[1], db, 10)
    assert len(m) == 4
    assert m.db_idx[0] == 1 and m.distance[0] == pytest.approx(0.0, abs=1e-6)
    assert m.of_query(0).rank.tolist() == [0, 1, 2, 3]


def test_errors_say_what_to_do():
    db = np.ones((10, 8), dtype=np.float32)
    with pytest.raises(DatabaseError, match="backbone"):
        Index(db).search(np.ones((1, 9)), 3)
    with pytest.raises(ConfigError, match="euclidean"):
        Index(db, metric="manhattan")
    with pytest.raises(DatabaseError, match="no descriptors"):
        Index(np.zeros((0, 8)))
    with pytest.raises(DatabaseError, match="zeros"):
        Index(np.zeros((3, 8)), metric="cosine")


def test_overlap_counts_shared_matches():
    a = Matches(np.array([0, 0, 1, 1]), np.array([1, 2, 3, 4]), np.zeros(4), np.array([0, 1, 0, 1]))
    b = Matches(np.array([0, 0, 1, 1]), np.array([2, 1, 3, 9]), np.zeros(4), np.array([0, 1, 0, 1]))
    assert overlap(a, b) == pytest.approx(0.75)
