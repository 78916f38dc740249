"""Top-N retrieval of database descriptors for query descriptors (thesis section 3.3).

Entry points:

- :func:`make_index` — what the product calls at database load: picks the backend by
  database size (``backend="auto"``) and returns an :class:`Index`.
- :class:`Index` — built once, searched per relocalization. Exact: one float32 matrix
  product of the queries with the database gives every row's approximate distance, an
  ``argpartition`` keeps the ``n`` best, those are re-ranked in float64, and a rigorous
  bound on the float32 rounding error proves no other row can enter the top ``n`` (rows the
  bound cannot rule out are computed in float64 too). The result is brute force's, with ties
  broken by the lower database index.
- ``backend="faiss"`` (optional extra ``vprtool[faiss]``): an inverted-file index (faiss
  ``IndexIVFFlat``) for very large databases; it shortlists candidates approximately (recall
  measured in ``benchmarks/bench_retrieval.py``), which are then re-ranked exactly.
- :func:`top_n` — exact top-N for a one-off search.

Distances: ``euclidean`` is the L2 distance between descriptors (thesis Eq. 3.12);
``cosine`` is ``1 - cos`` (Eq. 3.14 turned into a distance). Every match is kept with its
query index, rank and distance, so clustering can count votes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.choices import Metric
from vprtool.errors import ConfigError, DatabaseError

METRICS: tuple[str, ...] = get_args(Metric)
BACKENDS: tuple[str, ...] = ("auto", "numpy", "faiss")
# auto: faiss (when installed) from this many rows. Measured (bench_retrieval.py --big, loaded
# 2-core machine, 2026-12-15): at 100k × 1280-D the IVF search is 2.7x the exact one (0.37 s
# vs 0.98 s, recall@5 0.89) but building it at load takes 43 s, so below millions of rows the
# exact product wins for a process that loads a database and relocalizes a few times.
FAISS_MIN_ROWS = 2_000_000

# Unit roundoff of float32.
_U32 = float(np.finfo(np.float32).eps) / 2.0
# faiss: candidates re-ranked in float64 beyond the n asked for.
_EXTRA = 8
# Databases with more rows are multiplied in row blocks (bounded temporaries, float16 storage
# converted block by block).
_BLOCK = 65_536


@dataclass
class Matches:
    """Top-N matches of every query, flattened and sorted by (query, rank).

    ``query_idx``/``db_idx`` index the query and database arrays, ``rank`` is 0 for the best
    match of its query, ``distance`` is the metric's distance (L2 for ``euclidean``,
    ``1 - cos`` for ``cosine``) computed in float64 from the full descriptors.
    """

    query_idx: NDArray[np.int64]
    db_idx: NDArray[np.int64]
    distance: NDArray[np.float64]
    rank: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.db_idx.size)

    @property
    def n_queries(self) -> int:
        """Number of distinct queries that have at least one match."""
        return int(np.unique(self.query_idx).size)

    def of_query(self, i: int) -> Matches:
        """The matches of query ``i`` only (still sorted by rank)."""
        m = self.query_idx == i
        return Matches(self.query_idx[m], self.db_idx[m], self.distance[m], self.rank[m])

    def as_table(self) -> NDArray[np.int64]:
        """Database indices as a (q, n) table (row = query, column = rank); -1 where missing."""
        if len(self) == 0:
            return np.zeros((0, 0), dtype=np.int64)
        q = int(self.query_idx.max()) + 1
        n = int(self.rank.max()) + 1
        out = np.full((q, n), -1, dtype=np.int64)
        out[self.query_idx, self.rank] = self.db_idx
        return out


def _check_metric(metric: str) -> None:
    if metric not in METRICS:
        raise ConfigError(f"unknown retrieval metric '{metric}': use one of {', '.join(METRICS)}")


def _as_2d(a: ArrayLike, what: str) -> NDArray[np.floating]:
    arr = np.asarray(a)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise DatabaseError(f"{what} must be a 2-D (rows, dim) array, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float32)
    return arr


def _row_norms_sq(x: NDArray[np.floating]) -> NDArray[np.float64]:
    """Squared L2 norm of every row, in float64, in blocks (no full float64 copy)."""
    out = np.empty(x.shape[0], dtype=np.float64)
    for s in range(0, x.shape[0], 8192):
        c = x[s : s + 8192].astype(np.float64)
        out[s : s + 8192] = np.einsum("ij,ij->i", c, c)
    return out


def faiss_available() -> bool:
    """Whether the optional faiss backend can be used (``pip install 'vprtool[faiss]'``)."""
    try:
        import faiss  # noqa: F401
    except ImportError:
        return False
    return True


def choose_backend(rows: int, backend: str = "auto", faiss_min_rows: int = FAISS_MIN_ROWS) -> str:
    """The backend :func:`make_index` uses for a database of ``rows`` rows: ``numpy`` or ``faiss``.

    ``auto``: faiss from ``faiss_min_rows`` rows when it is installed, else numpy (exact).
    """
    if backend not in BACKENDS:
        raise ConfigError(f"unknown retrieval backend '{backend}': use one of {', '.join(BACKENDS)}")
    if backend == "auto":
        return "faiss" if rows >= faiss_min_rows and faiss_available() else "numpy"
    return backend


def make_index(
    db: ArrayLike,
    metric: Metric | str = "euclidean",
    backend: str = "auto",
    faiss_min_rows: int = FAISS_MIN_ROWS,
) -> Index:
    """The product's index for database descriptors ``db`` (n, d), backend chosen by size."""
    x = _as_2d(db, "database descriptors")
    return Index(x, metric=metric, backend=choose_backend(int(x.shape[0]), backend, faiss_min_rows))


class Index:
    """A searchable descriptor database (built once, searched per relocalization).

    Args:
        db: (n, d) database descriptors (float16/32/64). Kept by reference when float32 and
            C-contiguous (else one float32 copy for the product).
        metric: ``euclidean`` (thesis) or ``cosine``.
        backend: ``numpy`` (exact) or ``faiss`` (IVF shortlist, exact re-rank; approximate).
        nprobe: faiss only: inverted lists visited per query (more: better recall, slower).

    Memory (:attr:`nbytes`): one float64 and one float32 norm per row (plus the float32
    copy for non-float32 storage, or the faiss index's own copy of the vectors).
    """

    def __init__(
        self,
        db: ArrayLike,
        metric: Metric | str = "euclidean",
        backend: str = "numpy",
        nprobe: int = 16,
    ) -> None:
        _check_metric(metric)
        if backend not in ("numpy", "faiss"):
            raise ConfigError(f"unknown retrieval backend '{backend}': use numpy or faiss")
        x = _as_2d(db, "database descriptors")
        if x.shape[0] == 0:
            raise DatabaseError("the database holds no descriptors: rebuild it with build-db")
        if not np.all(np.isfinite(x[:: max(1, x.shape[0] // 1000)])):
            raise DatabaseError("database descriptors contain NaN or inf: rebuild the database")
        self.metric: str = metric
        self.backend = backend
        self.size = int(x.shape[0])
        self.dim_in = int(x.shape[1])
        self._db = x
        self._db32: NDArray[np.float32] = (
            x if x.dtype == np.float32 and x.flags.c_contiguous else np.ascontiguousarray(x, dtype=np.float32)
        )
        xn2 = _row_norms_sq(x)
        if metric == "cosine":
            if np.any(xn2 <= 0.0):
                raise DatabaseError("a database descriptor is all zeros: cosine distance is undefined")
            self._inv_norm: NDArray[np.float64] | None = 1.0 / np.sqrt(xn2)
            self._inv32: NDArray[np.float32] | None = self._inv_norm.astype(np.float32)
            self._xn2 = np.ones_like(xn2)
        else:
            self._inv_norm = None
            self._inv32 = None
            self._xn2 = xn2
        self._xn2_32 = self._xn2.astype(np.float32)
        # Cosine keys leave out ||x||² (= 1): add it back to turn a key into a distance.
        self._key_offset = 1.0 if metric == "cosine" else 0.0
        self._xn2_max = float(self._xn2.max())
        # Rigorous bound on the float32 error of a row's key, relative to ||x||² + ||q||²:
        # a d-term dot product summed in any order errs by at most d·u·sum|q_i x_i| <=
        # d·u·|q||x| (u = 2^-24); the -2 scaling is exact; rounding q (and a non-float32 x)
        # to float32, the stored norm and the final addition add a few u more. 10 % slack.
        self._eps = 1.1 * (self.dim_in + 8) * _U32
        self._faiss: Any = None
        self.nprobe = int(nprobe)
        if backend == "faiss":
            self._build_faiss()

    # --- faiss ----------------------------------------------------------------------------
    def _build_faiss(self) -> None:
        try:
            import faiss
        except ImportError:
            raise ConfigError(
                "retrieval.backend=faiss needs faiss: pip install 'vprtool[faiss]', or use retrieval.backend=numpy"
            ) from None
        d = self.dim_in
        data = self._db32 if self._inv32 is None else self._db32 * self._inv32[:, None]
        # sqrt(n) lists: k-means training stays seconds at 100k rows (4·sqrt(n) took ~50 s on
        # one core) and nprobe = 16 then scans ~16/sqrt(n) of the rows.
        nlist = max(1, min(self.size // 39, int(math.sqrt(self.size))))
        quant = faiss.IndexFlatL2(d)
        ivf = faiss.IndexIVFFlat(quant, d, nlist, faiss.METRIC_L2)
        # k-means on an evenly spaced sample (faiss wants at least 39 points per list).
        step = max(1, self.size // (40 * nlist))
        ivf.train(np.ascontiguousarray(data[::step]))
        ivf.add(np.ascontiguousarray(data))
        ivf.nprobe = min(self.nprobe, nlist)
        self._faiss = ivf

    # --- searching ------------------------------------------------------------------------
    @property
    def nbytes(self) -> int:
        """Bytes held by the index itself (norms, float32 copy or faiss vectors; not ``db``)."""
        b = self._xn2.nbytes + self._xn2_32.nbytes
        if self._db32 is not self._db:
            b += self._db32.nbytes
        if self._inv_norm is not None and self._inv32 is not None:
            b += self._inv_norm.nbytes + self._inv32.nbytes
        if self._faiss is not None:
            b += int(self._faiss.ntotal) * self.dim_in * 4
        return int(b)

    @property
    def db_nbytes(self) -> int:
        """Bytes of the database descriptors the index refers to."""
        return int(self._db.nbytes)

    def search(self, query: ArrayLike, n: int) -> Matches:
        """Top-``n`` database rows for each query row (q, d) → :class:`Matches` (q·n rows).

        ``n`` is clipped to the database size. Exact for the numpy backend; ties go to the
        lower database index.
        """
        q = _as_2d(query, "query descriptors")
        if q.shape[1] != self.dim_in:
            raise DatabaseError(
                f"query descriptors have dimension {q.shape[1]} but the database has {self.dim_in}: "
                "embed the queries with the database's own backbone"
            )
        if n < 1:
            raise ValueError("n must be >= 1")
        q64 = np.asarray(q, dtype=np.float64)
        nq = q64.shape[0]
        n = min(int(n), self.size)
        if nq == 0:
            e = np.zeros(0, dtype=np.int64)
            return Matches(e, e.copy(), np.zeros(0), e.copy())
        qn2 = np.einsum("ij,ij->i", q64, q64)
        if self._inv_norm is not None:
            if np.any(qn2 <= 0.0):
                raise DatabaseError("a query descriptor is all zeros: cosine distance is undefined")
            q64 = q64 / np.sqrt(qn2)[:, None]
            qn2 = np.ones(nq)
        if self._faiss is not None:
            top_idx, top_d = self._search_faiss(q64, qn2, n)
        else:
            top_idx, top_d = self._search_exact(q64, qn2, n)
        sq = top_d.ravel()
        dist = sq / 2.0 if self.metric == "cosine" else np.sqrt(sq)
        return Matches(
            query_idx=np.repeat(np.arange(nq, dtype=np.int64), n),
            db_idx=top_idx.ravel().astype(np.int64),
            distance=dist,
            rank=np.tile(np.arange(n, dtype=np.int64), nq),
        )

    def _keys_t(self, q64: NDArray[np.float64], s: int = 0, e: int | None = None) -> NDArray[np.float32]:
        """float32 ``||x||² - 2 q·x`` (euclidean) or ``-2 q·x/|x|`` (cosine) of rows s..e, (rows, q).

        Adding ``||q||²`` (and 1 for cosine) gives the squared distance; ranking does not
        need it. (rows, q) because BLAS streams the row-major database faster that way
        (about 1.4x ``q @ db.T`` on one thread).
        """
        # -2q is exact in binary floating point: the product gives -2 q·x directly.
        qt = np.ascontiguousarray((-2.0 * q64).astype(np.float32).T)
        keys: NDArray[np.float32] = self._db32[s:e] @ qt
        if self._inv32 is None:
            keys += self._xn2_32[s:e, None]
        else:
            keys *= self._inv32[s:e, None]
        return keys

    def _all_keys(self, q64: NDArray[np.float64]) -> NDArray[np.float32]:
        """Keys of every row, (q, rows) C-contiguous; in row blocks for large databases."""
        if self.size <= _BLOCK:
            return np.ascontiguousarray(self._keys_t(q64).T)
        out = np.empty((q64.shape[0], self.size), dtype=np.float32)
        for s in range(0, self.size, _BLOCK):
            out[:, s : s + _BLOCK] = self._keys_t(q64, s, s + _BLOCK).T
        return out

    def _search_exact(
        self, q64: NDArray[np.float64], qn2: NDArray[np.float64], n: int
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        keys = self._all_keys(q64)
        if n == self.size:
            return self._rerank(q64, qn2, np.broadcast_to(np.arange(self.size), keys.shape), n)
        part = np.argpartition(keys, n, axis=1)
        top_idx, top_d = self._rerank(q64, qn2, part[:, :n], n)
        # Every row but the n candidates has a key >= the (n+1)-th smallest; its squared
        # distance is at least that key + ||q||² (+ 1 for cosine) - err. Where that cannot
        # reach the n-th exact distance (ties included) the answer is proven; else every row
        # the bound keeps is computed in float64 as well.
        kth = np.take_along_axis(keys, part[:, n : n + 1], axis=1)[:, 0].astype(np.float64)
        err = self._eps * (self._xn2_max + qn2)
        base = qn2 + self._key_offset
        dn = top_d[:, -1]
        unsafe = np.nonzero(kth + base - err <= dn)[0]
        if unsafe.size:
            limit = (dn[unsafe] - base[unsafe] + err[unsafe]).astype(np.float32)
            sub = keys[unsafe]
            # The rows under each query's limit are among its ``most`` smallest keys; one
            # more partition takes them, and the extra rows cost nothing but a re-rank.
            most = int(np.count_nonzero(sub <= limit[:, None], axis=1).max())
            most = min(self.size, max(most, n))
            cand = np.argpartition(sub, most - 1, axis=1)[:, :most] if most < self.size else None
            if cand is None:
                cand = np.broadcast_to(np.arange(self.size), sub.shape)
            ids, d = self._rerank(q64[unsafe], qn2[unsafe], cand, n)
            top_idx[unsafe], top_d[unsafe] = ids, d
        return top_idx, top_d

    def _search_faiss(
        self, q64: NDArray[np.float64], qn2: NDArray[np.float64], n: int
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        m = min(self.size, n + _EXTRA)
        _, ids = self._faiss.search(np.ascontiguousarray(q64, dtype=np.float32), m)
        out_i = np.empty((q64.shape[0], n), dtype=np.int64)
        out_d = np.empty((q64.shape[0], n), dtype=np.float64)
        for i in range(q64.shape[0]):
            cand = ids[i][ids[i] >= 0]
            if cand.size < n:  # the probed lists hold too few rows: search exactly
                a, b = self._search_exact(q64[i : i + 1], qn2[i : i + 1], n)
                out_i[i], out_d[i] = a[0], b[0]
                continue
            a, b = self._rerank(q64[i : i + 1], qn2[i : i + 1], cand[None, :], n)
            out_i[i], out_d[i] = a[0], b[0]
        return out_i, out_d

    def _rerank(
        self, q64: NDArray[np.float64], qn2: NDArray[np.float64], cand: NDArray[np.intp], n: int
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Exact float64 squared distances of each query to its candidate rows, best ``n``.

        For ``cosine`` the squared distance of unit vectors, ``2 (1 - cos)``. Candidates are
        sorted by index first, so the stable sort breaks ties by the lower index.
        """
        ids = np.sort(cand, axis=1)
        rows = self._db[ids].astype(np.float64)
        dots = np.matmul(rows, q64[:, :, None])[:, :, 0]
        if self._inv_norm is not None:
            d2 = np.maximum(2.0 - 2.0 * dots * self._inv_norm[ids], 0.0)
        else:
            d2 = np.maximum(self._xn2[ids] + qn2[:, None] - 2.0 * dots, 0.0)
        order = np.argsort(d2, axis=1, kind="stable")[:, :n]
        return np.take_along_axis(ids, order, axis=1).astype(np.int64), np.take_along_axis(d2, order, axis=1)


def top_n(query: ArrayLike, db: ArrayLike, n: int, metric: Metric | str = "euclidean") -> Matches:
    """Exact top-``n`` database rows (n_db, d) for every query row (q, d).

    For repeated searches against the same database build an :class:`Index` once instead.
    """
    return Index(db, metric=metric).search(query, n)


def overlap(a: Matches, b: Matches) -> float:
    """Mean over queries of |top-n(a) ∩ top-n(b)| / n (recall of ``a`` against ``b``)."""
    ta, tb = a.as_table(), b.as_table()
    if tb.size == 0:
        return 1.0
    hits = 0
    total = 0
    for i in range(tb.shape[0]):
        ref = set(tb[i][tb[i] >= 0].tolist())
        got = set(ta[i][ta[i] >= 0].tolist()) if i < ta.shape[0] else set()
        hits += len(ref & got)
        total += len(ref)
    return hits / total if total else 1.0


def matches_from_lists(per_query: Sequence[Sequence[int]], distances: Sequence[Sequence[float]]) -> Matches:
    """Build :class:`Matches` from per-query lists (rank order); handy for tests and imports."""
    qi: list[int] = []
    di: list[int] = []
    dd: list[float] = []
    rk: list[int] = []
    for i, (ids, ds) in enumerate(zip(per_query, distances, strict=True)):
        for r, (j, d) in enumerate(zip(ids, ds, strict=True)):
            qi.append(i)
            di.append(int(j))
            dd.append(float(d))
            rk.append(r)
    return Matches(
        np.asarray(qi, dtype=np.int64),
        np.asarray(di, dtype=np.int64),
        np.asarray(dd, dtype=np.float64),
        np.asarray(rk, dtype=np.int64),
    )
