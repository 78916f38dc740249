"""Top-N retrieval of database descriptors for query descriptors (thesis section 3.3).

Two entry points:

- :func:`top_n` — exact top-N for a one-off search (builds a throw-away :class:`Index`).
- :class:`Index` — built once when a database is loaded, then searched many times. It keeps
  a PCA projection of the database (float32, ``dim`` columns) plus, per row, the norm of the
  part PCA throws away. From those two it gets, for every database row, a *lower bound* on
  the true distance with one small matrix product (``||q-x||² ≥ ||P(q-x)||² + (|r_q|-|r_x|)²``,
  minus a margin that covers float32 rounding). The rows with the smallest bounds are then
  re-ranked with the full descriptors in float64. In ``exact`` mode every row whose bound
  does not exceed the N-th exact distance is also checked, which makes the result provably
  the same as brute force (up to float64 rounding); with ``exact=False`` only the shortlist
  is re-ranked (near-exact, measured by :func:`overlap`).

Distances: ``euclidean`` is the L2 distance between descriptors (thesis Eq. 3.12);
``cosine`` is ``1 - cos`` (Eq. 3.14 turned into a distance). Every match is kept with its
query index, rank and distance, so clustering can count votes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.errors import ConfigError, DatabaseError

Metric = Literal["euclidean", "cosine"]
METRICS: tuple[str, ...] = ("euclidean", "cosine")

# Unit roundoff of float32: the margin on the lower bounds is a multiple of it.
_U32 = float(np.finfo(np.float32).eps) / 2.0
# The PCA is fitted on at most this many evenly spaced database rows (keeps build time flat).
_PCA_FIT_ROWS = 4096
_DB_CHUNK = 8192
_COARSE_BLOCK = 2048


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
    """Squared L2 norm of every row, in float64, in chunks (no full float64 copy)."""
    out = np.empty(x.shape[0], dtype=np.float64)
    for s in range(0, x.shape[0], _DB_CHUNK):
        c = x[s : s + _DB_CHUNK].astype(np.float64)
        out[s : s + _DB_CHUNK] = np.einsum("ij,ij->i", c, c)
    return out


def _orthonormal(y: NDArray[np.floating]) -> NDArray[np.floating]:
    """Columns of ``y`` made orthonormal through the eigen-decomposition of their Gram matrix
    (matrix products only; apply twice in float64 for orthonormality to rounding level)."""
    g = (y.T @ y).astype(np.float64)
    w, v = np.linalg.eigh(g)
    w = np.maximum(w, max(float(w.max()), 1e-300) * 1e-14)
    return np.asarray(y @ (v / np.sqrt(w)).astype(y.dtype))


class Index:
    """A searchable descriptor database (built once, searched per relocalization).

    Args:
        db: (n, d) database descriptors (float16/32/64). Kept by reference (the re-rank
            reads its rows), not copied.
        metric: ``euclidean`` (thesis) or ``cosine``.
        dim: PCA dimension of the coarse stage; ``None`` = no PCA (the coarse stage is a
            float32 product with the full descriptors); ``"auto"`` = no PCA for small
            databases (< 4096 rows), else the smallest of 64, 128, 256 that explains
            >= ``auto_variance`` of the variance *and* whose shortlist keeps
            >= ``auto_recall`` recall@``auto_n`` with database rows used as queries (that
            recall alone is optimistic: a database row's neighbours are its own trajectory).
        exact: if True, results equal brute force (bound-checked); else shortlist only.
        shortlist: candidates re-ranked per query = ``shortlist * n`` (times
            ``ceil(sqrt(rows / 10 000))`` for databases larger than 10 000 rows).
        auto_n, auto_recall, auto_variance: what ``dim="auto"`` must keep.
        rng: only seeds the randomized PCA (results are exact whatever the basis);
            default ``numpy.random.default_rng(0)``.

    The index itself (:attr:`nbytes`) holds a float32 coarse table — (n, k+3) with PCA:
    projection, residual norm and two bookkeeping columns; (n, d+2) without, i.e. a copy of
    the descriptors, so prefer PCA for large databases — plus the PCA mean and basis
    (float64) and one float64 norm per row.
    """

    def __init__(
        self,
        db: ArrayLike,
        metric: Metric | str = "euclidean",
        dim: int | Literal["auto"] | None = "auto",
        exact: bool = True,
        shortlist: int = 4,
        auto_n: int = 5,
        auto_recall: float = 0.99,
        auto_variance: float = 0.9,
        rng: np.random.Generator | None = None,
    ) -> None:
        _check_metric(metric)
        x = _as_2d(db, "database descriptors")
        if x.shape[0] == 0:
            raise DatabaseError("the database holds no descriptors: rebuild it with build-db")
        if not np.all(np.isfinite(x[:: max(1, x.shape[0] // 1000)])):
            raise DatabaseError("database descriptors contain NaN or inf: rebuild the database")
        if shortlist < 1:
            raise ValueError("shortlist must be >= 1")
        self.metric: str = metric
        self.exact = bool(exact)
        self.shortlist = int(shortlist)
        self._db = x
        self.size = int(x.shape[0])
        self.dim_in = int(x.shape[1])
        self.explained_variance = 1.0
        self._rng = rng if rng is not None else np.random.default_rng(0)
        xn2 = _row_norms_sq(x)
        if metric == "cosine":
            if np.any(xn2 <= 0.0):
                raise DatabaseError("a database descriptor is all zeros: cosine distance is undefined")
            self._inv_norm: NDArray[np.float64] | None = 1.0 / np.sqrt(xn2)
            self._xn2 = np.ones_like(xn2)
        else:
            self._inv_norm = None
            self._xn2 = xn2
        self.dim: int | None = None
        self._basis: NDArray[np.float64] | None = None
        self._mean = np.zeros(self.dim_in, dtype=np.float64)
        self._coarse: NDArray[np.float32] = np.zeros((0, 0), dtype=np.float32)
        self._k_cols = 0
        self._eps = 0.0
        if dim == "auto":
            cands = [k for k in (64, 128, 256) if k < self.dim_in]
            if self.size < 4096 or not cands:
                self._set_full()
            else:
                self._auto(cands, auto_n, auto_recall, auto_variance)
        elif dim is None or dim >= self.dim_in:
            self._set_full()
        else:
            if dim < 1:
                raise ValueError("dim must be >= 1 (or None / 'auto')")
            self._pca(int(dim))
            self._set_pca(int(dim))
            self._drop_pca_work()

    # --- building -----------------------------------------------------------------------
    def _rows64(self, s: int, e: int) -> NDArray[np.float64]:
        """Database rows s..e in float64, normalised for the cosine metric."""
        c = self._db[s:e].astype(np.float64)
        if self._inv_norm is not None:
            c *= self._inv_norm[s:e, None]
        return c

    def _set_full(self) -> None:
        """No PCA: the coarse stage is a float32 product with the centred (normalised) rows.

        Centring keeps ||x - mu||² small next to the distances, and with it the margin.
        """
        n, d = self.size, self.dim_in
        self.dim = None
        self._basis = None
        mean = np.zeros(d, dtype=np.float64)
        for s in range(0, n, _DB_CHUNK):
            mean += self._rows64(s, s + _DB_CHUNK).sum(axis=0)
        mean /= n
        self._mean = mean
        coarse = np.empty((n, d + 2), dtype=np.float32)
        a = np.empty(n, dtype=np.float64)
        for s in range(0, n, _DB_CHUNK):
            c = self._rows64(s, s + _DB_CHUNK) - mean
            coarse[s : s + _DB_CHUNK, :d] = c
            a[s : s + _DB_CHUNK] = np.einsum("ij,ij->i", c, c)
        self._set_coarse(coarse, a, d)

    def _set_coarse(self, coarse: NDArray[np.float32], a: NDArray[np.float64], k: int) -> None:
        """Fill the last two columns of the coarse table ``[y, a', 1]`` (``y`` has k columns).

        With the query row ``[-2 y_q, 1, b']`` one float32 product then gives every bound.
        """
        # Generous bound of that product's float32 error (k + 2 terms, each stored with one
        # rounding), relative to ||x-mu||² + ||q-mu||², which bounds the sum of |terms| / 2.
        self._eps = 4.0 * (k + 8) * _U32
        coarse[:, k] = ((1.0 - self._eps) * a).astype(np.float32)
        coarse[:, k + 1] = 1.0
        self._coarse = coarse
        self._k_cols = k

    def _pca(self, kmax: int) -> None:
        """Top-``kmax`` principal directions (orthonormal in float64) and projections."""
        n, d = self.size, self.dim_in
        step = max(1, n // _PCA_FIT_ROWS)
        idx = np.arange(0, n, step)[:_PCA_FIT_ROWS]
        fit = self._db[idx].astype(np.float64)
        if self._inv_norm is not None:
            fit *= self._inv_norm[idx, None]
        mean = fit.mean(axis=0)
        fc = (fit - mean).astype(np.float32)
        # Randomized subspace iteration on the centred rows (float32, no covariance matrix),
        # then float64 orthonormalisation: the basis only has to be orthonormal for the
        # bound to hold; how well it fits the data affects speed only.
        kk = min(d, kmax + 16)
        y = fc.T @ (fc @ self._rng.standard_normal((d, kk)).astype(np.float32))
        for _ in range(2):
            y = fc.T @ (fc @ _orthonormal(y))
        qd = _orthonormal(_orthonormal(y.astype(np.float64)))
        bq = fc.astype(np.float64) @ qd
        evals, evecs = np.linalg.eigh(bq.T @ bq)
        basis = np.ascontiguousarray((qd @ evecs[:, ::-1])[:, :kmax])
        total = float(np.einsum("ij,ij->", fc, fc, dtype=np.float64))
        self._ev_cum = np.cumsum(evals[::-1][:kmax]) / max(total, 1e-300)
        self._mean = mean
        self._basis_full = basis
        proj = np.empty((n, kmax), dtype=np.float32)
        cn2 = np.empty(n, dtype=np.float64)
        ycum = np.empty((n, kmax), dtype=np.float32)
        for s in range(0, n, _DB_CHUNK):
            c = self._rows64(s, s + _DB_CHUNK) - mean
            y64 = c @ basis
            proj[s : s + _DB_CHUNK] = y64
            cn2[s : s + _DB_CHUNK] = np.einsum("ij,ij->i", c, c)
            # Residual norms for every k need the cumulative energy; keep the float64
            # remainder (not the energy) so small residuals do not cancel out.
            ycum[s : s + _DB_CHUNK] = np.maximum(
                cn2[s : s + _DB_CHUNK, None] - np.cumsum(y64 * y64, axis=1), 0.0
            )
        self._proj = proj
        self._cn2 = cn2
        self._res2 = ycum

    def _set_pca(self, k: int) -> None:
        coarse = np.empty((self.size, k + 3), dtype=np.float32)
        coarse[:, :k] = self._proj[:, :k]
        coarse[:, k] = np.sqrt(self._res2[:, k - 1])
        self._basis = self._basis_full[:, :k]
        self.dim = k
        self.explained_variance = float(self._ev_cum[k - 1])
        # The residual norm is one more "coordinate": its product with |r_q| enters the bound.
        self._set_coarse(coarse, self._cn2, k + 1)

    def _drop_pca_work(self) -> None:
        for name in ("_proj", "_res2", "_basis_full"):
            if hasattr(self, name):
                delattr(self, name)

    def _auto(self, cands: list[int], n: int, target: float, variance: float) -> None:
        self._pca(max(cands))
        rows = np.linspace(0, self.size - 1, min(200, self.size)).astype(np.int64)
        q = np.asarray(self._db[rows], dtype=np.float64)
        ref: Matches | None = None
        chosen = max(cands)
        for k in cands:
            if self._ev_cum[k - 1] < variance:
                continue
            if ref is None:
                self._set_pca(max(cands))
                ref = self._search(q, n, exact=True)
            self._set_pca(k)
            if overlap(self._search(q, n, exact=False), ref) >= target:
                chosen = k
                break
        self._set_pca(chosen)
        self._drop_pca_work()

    # --- searching ----------------------------------------------------------------------
    @property
    def nbytes(self) -> int:
        """Bytes held by the index itself (coarse table, norms, basis; not the database)."""
        b = self._coarse.nbytes + self._xn2.nbytes + self._mean.nbytes
        if self._basis is not None:
            b += self._basis.nbytes
        if self._inv_norm is not None:
            b += self._inv_norm.nbytes
        return int(b)

    @property
    def db_nbytes(self) -> int:
        """Bytes of the database descriptors the index refers to (used for re-ranking)."""
        return int(self._db.nbytes)

    def search(self, query: ArrayLike, n: int) -> Matches:
        """Top-``n`` database rows for each query row (q, d) → :class:`Matches` (q·n rows).

        ``n`` is clipped to the database size. Exact when the index was built with
        ``exact=True``.
        """
        q = _as_2d(query, "query descriptors")
        if q.shape[1] != self.dim_in:
            raise DatabaseError(
                f"query descriptors have dimension {q.shape[1]} but the database has {self.dim_in}: "
                "embed the queries with the database's own backbone"
            )
        if n < 1:
            raise ValueError("n must be >= 1")
        return self._search(q.astype(np.float64), n, exact=self.exact)

    def _search(self, q: NDArray[np.float64], n: int, exact: bool) -> Matches:
        nq = q.shape[0]
        n = min(int(n), self.size)
        if nq == 0:
            e = np.zeros(0, dtype=np.int64)
            return Matches(e, e.copy(), np.zeros(0), e.copy())
        qn2 = np.einsum("ij,ij->i", q, q)
        if self._inv_norm is not None:
            if np.any(qn2 <= 0.0):
                raise DatabaseError("a query descriptor is all zeros: cosine distance is undefined")
            qs = q / np.sqrt(qn2)[:, None]
        else:
            qs = q
        qc = qs - self._mean
        b = np.einsum("ij,ij->i", qc, qc)
        k = self._k_cols
        qa = np.empty((nq, k + 2), dtype=np.float32)
        if self._basis is None:
            qa[:, :k] = -2.0 * qc
        else:
            yq = qc @ self._basis
            rq = np.sqrt(np.maximum(b - np.einsum("ij,ij->i", yq, yq), 0.0))
            qa[:, : k - 1] = -2.0 * yq
            qa[:, k - 1] = -2.0 * rq
        qa[:, k] = 1.0
        qa[:, k + 1] = (1.0 - self._eps) * b
        # One product gives a lower bound on the squared distance to every database row,
        # ||x-mu||² + ||q-mu||² - 2 (y_x·y_q + |r_x||r_q|), shrunk by the rounding margin.
        # (n_db, q) then transposed: the row-major table streams once through the product.
        # In blocks of rows: on a busy 2-core machine one big threaded product stalls.
        lbt = np.empty((self.size, nq), dtype=np.float32)
        qat = np.ascontiguousarray(qa.T)
        for s in range(0, self.size, _COARSE_BLOCK):
            np.matmul(self._coarse[s : s + _COARSE_BLOCK], qat, out=lbt[s : s + _COARSE_BLOCK])
        lb = np.ascontiguousarray(lbt.T)

        # Larger databases hold more near-misses of the bound: grow the shortlist with
        # sqrt(size) past 10 000 rows (measured: 4 x n keeps recall 1.0 at 10k, not at 100k).
        grow = max(1, math.ceil(math.sqrt(self.size / 10_000)))
        m = min(self.size, max(n + 1 if exact else n, self.shortlist * n * grow))
        if m < self.size:
            part = np.argpartition(lb, m - 1, axis=1)[:, :m]
        else:
            part = np.broadcast_to(np.arange(self.size), (nq, self.size)).copy()
        cand_d = self._exact_sq(qs, qn2, part)
        order = np.argsort(cand_d, axis=1, kind="stable")[:, :n]
        top_idx = np.take_along_axis(part, order, axis=1)
        top_d = np.take_along_axis(cand_d, order, axis=1)
        if exact and m < self.size:
            # Rows outside the shortlist have bounds >= the m-th smallest bound; if that is
            # not above the n-th exact distance some of them might be closer: check them all.
            dn = top_d[:, -1]
            bound_m = np.max(np.take_along_axis(lb, part, axis=1), axis=1).astype(np.float64)
            unsafe = np.nonzero(bound_m <= dn)[0]
            if unsafe.size:
                ub = lb[unsafe]
                dn_u = dn[unsafe].copy()
                counts = np.count_nonzero(ub <= dn_u[:, None].astype(np.float32), axis=1)
                # Where the PCA bound is loose (little variance captured) and would leave
                # many rows to check, a float32 bound from the full descriptors (one
                # product over the database) is far tighter. Re-pick the shortlist from it
                # first, so the n-th distance, and with it the check, is tight too.
                loose = np.nonzero(counts > max(8 * m, self.size // 8))[0]
                if loose.size and self._basis is not None:
                    ql = unsafe[loose]
                    full = self._full_bound(qs[ql], qn2[ql])
                    p2 = np.argpartition(full, m - 1, axis=1)[:, :m]
                    d2 = self._exact_sq(qs[ql], qn2[ql], p2)
                    dn_u[loose] = np.minimum(dn_u[loose], np.partition(d2, n - 1, axis=1)[:, n - 1])
                    ub[loose] = full
                # Every row whose bound does not exceed the n-th distance found so far.
                qi, rows = np.nonzero(ub.astype(np.float64) <= dn_u[:, None])
                ids_u, d_u = self._pairs_top_n(qs[unsafe], qn2[unsafe], qi, rows, n)
                top_idx[unsafe] = ids_u
                top_d[unsafe] = d_u
        sq = top_d.ravel()
        dist = sq / 2.0 if self.metric == "cosine" else np.sqrt(sq)
        return Matches(
            query_idx=np.repeat(np.arange(nq, dtype=np.int64), n),
            db_idx=top_idx.ravel().astype(np.int64),
            distance=dist,
            rank=np.tile(np.arange(n, dtype=np.int64), nq),
        )

    def _full_bound(self, qs: NDArray[np.float64], qn2: NDArray[np.float64]) -> NDArray[np.float32]:
        """Lower bounds (q, n_db) on the squared distance from one float32 product with the
        full descriptors, shrunk by a margin that covers its rounding."""
        d = self.dim_in
        eps = 4.0 * (d + 8) * _U32
        q32 = qs.astype(np.float32)
        out = np.empty((qs.shape[0], self.size), dtype=np.float32)
        for s in range(0, self.size, _DB_CHUNK):
            dots = (np.asarray(self._db[s : s + _DB_CHUNK], dtype=np.float32) @ q32.T).T.astype(np.float64)
            if self._inv_norm is not None:
                dots *= self._inv_norm[None, s : s + _DB_CHUNK]
                xn2 = np.ones(dots.shape[1])
                qq = np.ones(qs.shape[0])
            else:
                xn2 = self._xn2[s : s + _DB_CHUNK]
                qq = qn2
            tot = xn2[None, :] + qq[:, None]
            out[:, s : s + _DB_CHUNK] = tot - 2.0 * dots - eps * tot
        return out

    def _pairs_top_n(
        self,
        qs: NDArray[np.float64],
        qn2: NDArray[np.float64],
        qi: NDArray[np.intp],
        rows: NDArray[np.intp],
        n: int,
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Exact top-``n`` among (query, row) candidate pairs, (q, n) ids and distances.

        ``qi`` must be ascending (as ``np.nonzero`` gives it) and every query must have at
        least ``n`` pairs. A float32 pass with a rigorous error bound first drops the pairs
        that cannot reach the top n; only the others are computed in float64.
        """
        nq = qs.shape[0]
        starts = np.searchsorted(qi, np.arange(nq + 1))
        q32 = qs.astype(np.float32)
        out_i = np.empty((nq, n), dtype=np.int64)
        out_d = np.empty((nq, n), dtype=np.float64)
        slack = 4.0 * (self.dim_in + 8) * _U32
        for i in range(nq):
            r = rows[starts[i] : starts[i + 1]]
            dots = (np.asarray(self._db[r], dtype=np.float32) @ q32[i]).astype(np.float64)
            if self._inv_norm is not None:
                approx = 2.0 - 2.0 * dots * self._inv_norm[r]
                err = np.full(r.size, slack)
            else:
                approx = self._xn2[r] + qn2[i] - 2.0 * dots
                err = slack * np.sqrt(self._xn2[r] * qn2[i])
            # The n-th smallest upper bound caps the n-th distance: drop what lies above it.
            kth = np.partition(approx + err, n - 1)[n - 1]
            rk = r[approx - err <= kth]
            d64 = np.asarray(self._db[rk], dtype=np.float64) @ qs[i]
            if self._inv_norm is not None:
                d64 = np.maximum(2.0 - 2.0 * d64 * self._inv_norm[rk], 0.0)
            else:
                d64 = np.maximum(self._xn2[rk] + qn2[i] - 2.0 * d64, 0.0)
            o = np.argsort(d64, kind="stable")[:n]
            out_i[i] = rk[o]
            out_d[i] = d64[o]
        return out_i, out_d

    def _exact_sq(
        self, qs: NDArray[np.float64], qn2: NDArray[np.float64], ids: NDArray[np.intp]
    ) -> NDArray[np.float64]:
        """Exact squared distances (float64) of queries to their candidate rows (q, m).

        For ``cosine`` this is ``2 (1 - cos)``, the squared distance of unit vectors.
        """
        rows = self._db[ids.ravel()].astype(np.float64).reshape(ids.shape[0], ids.shape[1], -1)
        dots = np.einsum("qmd,qd->qm", rows, qs)
        if self._inv_norm is not None:
            out = np.maximum(2.0 - 2.0 * dots * self._inv_norm[ids], 0.0)
        else:
            out = np.maximum(self._xn2[ids] + qn2[:, None] - 2.0 * dots, 0.0)
        return np.asarray(out, dtype=np.float64)


def top_n(query: ArrayLike, db: ArrayLike, n: int, metric: Metric | str = "euclidean") -> Matches:
    """Exact top-``n`` database rows (n_db, d) for every query row (q, d).

    Vectorised (one float32 product plus an exact float64 re-rank); for repeated searches
    against the same database build an :class:`Index` once instead.
    """
    return Index(db, metric=metric, dim=None, exact=True).search(query, n)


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
