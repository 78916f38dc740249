import numpy as np
import pytest

from vprtool.core.retrieval import Index, Matches, choose_backend, make_index, overlap, top_n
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
def test_index_equals_brute_force_on_random_and_structured_data(metric):
    # Isotropic random data: distances crowd together, so the rounding check has to compute
    # extra rows exactly; descriptor-like data: far apart neighbours, the bound proves it.
    rng = np.random.default_rng(1)
    for db in (rng.standard_normal((3000, 96)).astype(np.float32), low_rank(rng, 3000)):
        q = (db[rng.integers(0, 3000, 18)] + 0.3 * rng.standard_normal((18, db.shape[1]))).astype(np.float32)
        m = Index(db, metric=metric).search(q, 10)
        ref_idx, ref_d = brute_force(q, db, 10, metric)
        assert np.array_equal(m.as_table(), ref_idx)
        np.testing.assert_allclose(m.distance.reshape(18, 10), ref_d, rtol=1e-9, atol=1e-12)


def test_rounding_check_catches_near_ties():
    # Rows whose distances differ by less than float32 can resolve: the float32 keys alone
    # cannot order them, the float64 check must (without its allowance the answer is wrong).
    rng = np.random.default_rng(7)
    d = 512
    base = np.abs(rng.standard_normal(d)) + 10.0
    db = np.repeat(base[None, :], 40, axis=0).astype(np.float64)
    # Row j differs from base by (39 - j)·1e-4 in one coordinate: the distance to base
    # shrinks with j, by steps far below float32's resolution at these norms.
    db[np.arange(40), rng.permutation(d)[:40]] += np.linspace(4e-3, 0.0, 40)
    db = np.vstack([db, base[None, :] + 5.0])
    q = base[None, :]
    ref_idx, _ = brute_force(q, db, 5)
    assert ref_idx[0].tolist() == [39, 38, 37, 36, 35]
    idx = Index(db)
    assert np.array_equal(idx.search(q, 5).as_table(), ref_idx)
    idx._eps = 0.0  # no rounding allowance: the float32 order is trusted, and it is wrong
    assert not np.array_equal(idx.search(q, 5).as_table(), ref_idx)


def test_ties_go_to_the_lower_index():
    rng = np.random.default_rng(8)
    rows = rng.standard_normal((50, 32)).astype(np.float32)
    db = np.repeat(rows, 4, axis=0)  # every row four times: 4 exact ties each
    for metric in ("euclidean", "cosine"):
        t = Index(db, metric=metric).search(rows[[3, 10]], 6).as_table()
        assert t[0, :4].tolist() == [12, 13, 14, 15]
        assert t[1, :4].tolist() == [40, 41, 42, 43]
        # The next group is also taken in index order.
        assert t[0, 4] + 1 == t[0, 5] and t[0, 4] % 4 == 0


def test_float16_storage_and_large_database_blocks(monkeypatch):
    import vprtool.core.retrieval as retrieval

    rng = np.random.default_rng(2)
    db = low_rank(rng, 5000, dtype=np.float16)
    q = (db[rng.integers(0, 5000, 18)].astype(np.float32) + 0.3 * rng.standard_normal((18, 256))).astype(
        np.float32
    )
    ref_idx, ref_d = brute_force(q, db, 5)
    monkeypatch.setattr(retrieval, "_BLOCK", 1024)  # five row blocks
    idx = Index(db)
    m = idx.search(q, 5)
    assert np.array_equal(m.as_table(), ref_idx)
    np.testing.assert_allclose(m.distance.reshape(18, 5), ref_d, rtol=1e-9)
    # float16 storage is multiplied from one float32 copy; float32 storage is not copied.
    assert idx.nbytes >= db.size * 4
    assert Index(db.astype(np.float32)).nbytes < 5000 * 16 + 1


def test_backend_choice_by_size(monkeypatch):
    import vprtool.core.retrieval as retrieval

    assert choose_backend(1000) == "numpy"
    assert choose_backend(10_000, "numpy") == "numpy"
    monkeypatch.setattr(retrieval, "faiss_available", lambda: True)
    assert choose_backend(999, faiss_min_rows=1000) == "numpy"
    assert choose_backend(1000, faiss_min_rows=1000) == "faiss"
    monkeypatch.setattr(retrieval, "faiss_available", lambda: False)
    assert choose_backend(10**7) == "numpy"  # not installed: the exact search
    with pytest.raises(ConfigError, match="auto, numpy, faiss"):
        choose_backend(10, "annoy")
    rng = np.random.default_rng(3)
    db = rng.standard_normal((300, 16)).astype(np.float32)
    idx = make_index(db, "cosine", "auto")
    assert idx.backend == "numpy" and idx.metric == "cosine"


def test_faiss_backend_reranks_exactly():
    pytest.importorskip("faiss")
    rng = np.random.default_rng(4)
    db = low_rank(rng, 4000, d=64)
    src = rng.integers(0, 4000, 20)
    q = db[src] + 0.05 * rng.standard_normal((20, 64)).astype(np.float32)
    exact = top_n(q, db, 5)
    for metric in ("euclidean", "cosine"):
        idx = make_index(db, metric, "faiss")
        assert idx.backend == "faiss"
        got = idx.search(q, 5)
        assert overlap(got, top_n(q, db, 5, metric)) >= 0.9
        # Whatever faiss shortlisted is re-ranked with exact float64 distances.
        ref_idx, ref_d = brute_force(q, db, 4000, metric)
        pos = np.argsort(ref_idx, axis=1)
        rows = got.db_idx.reshape(20, 5)
        np.testing.assert_allclose(
            got.distance.reshape(20, 5),
            np.take_along_axis(ref_d, np.take_along_axis(pos, rows, 1), 1),
            rtol=1e-9,
        )
    assert top_n(q, db, 5).as_table().shape == exact.as_table().shape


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
