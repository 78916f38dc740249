"""Top-N retrieval: 18 queries against 1k / 10k / 100k database descriptors (2048-D).

Ours: ``vprtool.core.retrieval.Index`` built once (as at database load; build time and
memory reported apart), then ``Index.search(queries, 5)`` timed. Default configuration
(``dim="auto"``, ``exact=True``): a PCA lower bound picks candidates and every row that
could beat the 5th exact distance is checked, so the result is exactly brute force's (the
script checks that). ``exact=False`` (shortlist re-rank only) is reported too, with its
recall against the exact answer.

Baseline: the thesis' per-row loop, ``for q in queries: for row in db: np.linalg.norm(q -
row)`` then a sort. It is slow, so it is timed on a subset and scaled linearly: on 3 of the
18 queries at 1k/10k under ``--quick``, and on the first 10 000 database rows at 100k (the
output says which). A plain float32 matrix product + argpartition ("the obvious
vectorisation") is timed as well.

Data: descriptors are synthetic but shaped like CNN place descriptors of a mapping run: a
smooth random path in a 256-D latent space (AR(1), correlation 0.97 between consecutive
frames), mapped through a random linear layer and a ReLU to 2048-D with a decaying spectrum,
plus a little noise; queries are revisits of random frames with a different viewpoint
(latent correlation 0.8 with the frame). How fast the exact mode is depends on how much of
the variance the PCA captures, so the worst case, isotropic Gaussian data (nothing to
capture), is reported as well.

    python benchmarks/bench_retrieval.py           # 1k, 10k, 100k
    python benchmarks/bench_retrieval.py --quick   # 10k and 1k
    python benchmarks/bench_retrieval.py --blas-threads 1   # pin BLAS to one thread

On a 2-core machine shared with other work, multi-threaded BLAS products can stall for
whole scheduler slices (8-16 ms); ``--blas-threads 1`` gives steadier numbers there.

RESULT lines (first = headline):
    retrieval_10k            ours = exact Index.search ms, baseline = thesis loop ms
    retrieval_10k_approx     exact=False, same baseline
    retrieval_10k_vs_matmul  ours vs plain float32 matmul + argpartition
    retrieval_10k_random     ours (exact) on isotropic random data vs the loop
    retrieval_<n>, ...       the other sizes
    retrieval_index_mb_<n>   value = memory of the index itself (MB; the descriptors are not copied)
    retrieval_recall_approx_<n>  value = recall@5 of exact=False against the exact result
"""

from __future__ import annotations

import argparse
import os
import sys
import time

if "--blas-threads" in sys.argv:  # must be set before numpy loads its BLAS
    _n = sys.argv[sys.argv.index("--blas-threads") + 1]
    for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_v] = _n

import numpy as np
from _common import machine_line, result_line, smoke, time_it, value_line

D = 2048
N_QUERIES = 18
TOP_N = 5


def make_descriptors(n: int, rng: np.random.Generator, r: int = 256, rho: float = 0.97, view: float = 0.6):
    """(db (n, D) float32, queries (18, D) float32): see the module docstring."""
    scale = np.arange(1, r + 1) ** -0.7
    w = (rng.standard_normal((r, D)) / np.sqrt(r)).astype(np.float32)
    e = rng.standard_normal((n, r)).astype(np.float32)
    z = np.empty((n, r), dtype=np.float32)
    z[0] = e[0]
    k = np.float32(np.sqrt(1 - rho**2))
    for i in range(1, n):
        z[i] = rho * z[i - 1] + k * e[i]
    src = rng.integers(0, n, N_QUERIES)
    zq = np.sqrt(1 - view**2) * z[src] + view * rng.standard_normal((N_QUERIES, r))

    def feat(zz: np.ndarray) -> np.ndarray:
        out = np.empty((zz.shape[0], D), dtype=np.float32)
        for s in range(0, zz.shape[0], 8192):
            f = (zz[s : s + 8192] * scale).astype(np.float32) @ w
            f += 0.05
            np.maximum(f, 0.0, out=f)
            f += 0.01 * rng.random(f.shape, dtype=np.float32)
            out[s : s + 8192] = f
        return out

    return feat(z), feat(zq)


def thesis_loop(queries: np.ndarray, db: np.ndarray, n: int) -> list[list[int]]:
    """The thesis' retrieval: a distance per database row, then the n smallest."""
    out = []
    for q in queries:
        d = [np.linalg.norm(q - row) for row in db]
        out.append(list(np.argsort(d)[:n]))
    return out


def matmul_topn(queries: np.ndarray, db: np.ndarray, db_n2: np.ndarray, n: int) -> np.ndarray:
    d2 = db_n2[None, :] - 2.0 * (queries @ db.T)
    idx = np.argpartition(d2, n, axis=1)[:, :n]
    return np.take_along_axis(idx, np.argsort(np.take_along_axis(d2, idx, axis=1), axis=1), axis=1)


def bench_size(n: int, quick: bool, tiny: bool, rng: np.random.Generator) -> tuple[list[str], list[str]]:
    from vprtool.core.retrieval import Index, overlap, top_n

    t = time.perf_counter()
    db, q = make_descriptors(n, rng)
    print(f"{n // 1000}k: data {db.nbytes / 2**20:.0f} MB made in {time.perf_counter() - t:.1f} s")
    reps = 3 if tiny else (10 if quick else 30)

    t = time.perf_counter()
    index = Index(db)
    build = time.perf_counter() - t
    ours = time_it(lambda: index.search(q, TOP_N), repeat=reps).median
    m = index.search(q, TOP_N)
    ref = top_n(q, db, TOP_N)
    exact_ok = bool(np.array_equal(m.as_table(), ref.as_table()))
    # The same index searched without the exactness check (shortlist re-rank only).
    index.exact = False
    ours_a = time_it(lambda: index.search(q, TOP_N), repeat=reps).median
    recall = overlap(index.search(q, TOP_N), ref)
    index.exact = True
    print(
        f"  index: dim={index.dim}, explained variance {index.explained_variance:.3f}, built in {build:.2f} s, "
        f"{index.nbytes / 2**20:.1f} MB (+ the {index.db_nbytes / 2**20:.0f} MB "
        f"descriptors it refers to)"
    )
    print(f"  ours exact: {1e3 * ours:.2f} ms, identical to brute force: {exact_ok}")
    print(f"  ours approx: {1e3 * ours_a:.2f} ms, recall@{TOP_N} vs exact {recall:.3f}")

    db_n2 = np.einsum("ij,ij->i", db, db)
    mm = time_it(lambda: matmul_topn(q, db, db_n2, TOP_N), repeat=reps).median
    print(f"  plain float32 matmul + argpartition: {1e3 * mm:.2f} ms")

    # Thesis loop: time a subset, scale linearly.
    if n > 10_000:
        rows, nq, note = 10_000, N_QUERIES, f"first 10000 of {n} rows, x{n / 10_000:g}"
    elif quick:
        rows, nq, note = n, 3, "3 of 18 queries, x6"
    else:
        rows, nq, note = n, N_QUERIES, "all 18 queries"
    if tiny:
        rows, nq = min(rows, 2000), 1
        note = f"1 query on {rows} rows, scaled"
    t = time.perf_counter()
    loop_top = thesis_loop(q[:nq], db[:rows], TOP_N)
    loop = (time.perf_counter() - t) * (N_QUERIES / nq) * (n / rows)
    if rows == n:
        assert [list(r) for r in ref.as_table()[:nq]] == [list(map(int, r)) for r in loop_top]
    print(f"  thesis loop: {1e3 * loop:.0f} ms ({note})")

    key = f"{n // 1000}k"  # the smoke run (2k) keeps the names' pattern
    lines = [
        result_line(f"retrieval_{key}", 1e3 * ours, 1e3 * loop, "ms"),
        result_line(f"retrieval_{key}_approx", 1e3 * ours_a, 1e3 * loop, "ms"),
        result_line(f"retrieval_{key}_vs_matmul", 1e3 * ours, 1e3 * mm, "ms"),
    ]
    extra = [
        value_line(f"retrieval_index_mb_{key}", index.nbytes / 2**20, "MB"),
        value_line(f"retrieval_recall_approx_{key}", recall),
    ]
    if n == 10_000 and not tiny:
        iso = rng.standard_normal((n, D)).astype(np.float32)
        qi = rng.standard_normal((N_QUERIES, D)).astype(np.float32)
        iso_index = Index(iso)
        iso_t = time_it(lambda: iso_index.search(qi, TOP_N), repeat=max(3, reps // 3)).median
        iso_ok = bool(
            np.array_equal(iso_index.search(qi, TOP_N).as_table(), top_n(qi, iso, TOP_N).as_table())
        )
        print(f"  isotropic random data (worst case), exact: {1e3 * iso_t:.2f} ms, identical: {iso_ok}")
        lines.append(result_line(f"retrieval_{key}_random", 1e3 * iso_t, 1e3 * loop, "ms"))
    return lines, extra


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick", action="store_true", help="10k and 1k only, loop on 3 queries (under a minute)"
    )
    ap.add_argument(
        "--blas-threads", type=int, default=None, help="BLAS threads (default: the library's own)"
    )
    args = ap.parse_args()
    tiny = smoke()
    quick = args.quick or tiny
    print(machine_line() + (f"; BLAS threads {args.blas_threads}" if args.blas_threads else ""))
    sizes = [10_000, 1_000] if quick else [10_000, 1_000, 100_000]
    if tiny:
        sizes = [2_000]
    rng = np.random.default_rng(0)
    lines: list[str] = []
    extra: list[str] = []
    for n in sizes:
        a, b = bench_size(n, quick, tiny, rng)
        lines += a
        extra += b
    for line in lines + extra:
        print(line)


if __name__ == "__main__":
    main()
