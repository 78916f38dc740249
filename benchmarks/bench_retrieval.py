"""Top-N retrieval on the product's own path: 18 queries against 1k / 10k / 100k descriptors.

Ours is exactly what ``relocalize`` does: ``make_index(descriptors, metric, backend,
faiss_min_rows)`` with the effective config's ``retrieval`` keys (``configs/default.yaml``
unless ``--config``; metric cosine, backend auto), built once (as at database load; build time
and memory reported apart), then ``index.search(queries, top_n)`` timed. The script checks that
the result is exactly brute force's (float64, ties to the lower index).

Baselines, timed in turns with ours in one process (load hits both alike; median of the turns):

- the thesis' per-row loop, ``for q in queries: for row in db: distance(q, row)`` then a sort;
  slow, so it is timed on a subset and scaled linearly (3 of the 18 queries under ``--quick``,
  the first 10 000 rows at 100k; the output says which);
- the obvious vectorisation: one float32 ``queries @ db.T`` (on normalised rows for cosine,
  with precomputed squared norms for euclidean) + ``argpartition`` + a sort of the n kept.

Big databases (``--big``: 100k and 1M rows of 1280-D, EfficientNet's size, about 5 GB at 1M):
our exact path against the faiss backend (``IndexIVFFlat``, sqrt(n) lists, nprobe 16, exact
re-rank of its shortlist), with each one's build time, memory and faiss' recall@5.

Data: synthetic descriptors shaped like CNN place descriptors of a mapping run: a smooth random
path in a 256-D latent space (AR(1), correlation 0.97 between consecutive frames), mapped
through a random linear layer and a ReLU with a decaying spectrum, plus a little noise;
queries are revisits of random frames from another viewpoint (latent correlation 0.8).
Isotropic Gaussian data, where every distance is nearly the same, is reported as well.

    python benchmarks/bench_retrieval.py                    # 1k, 10k, 100k (2048-D)
    python benchmarks/bench_retrieval.py --quick            # 10k and 1k
    python benchmarks/bench_retrieval.py --blas-threads 1   # pin BLAS to one thread
    python benchmarks/bench_retrieval.py --big              # + exact vs faiss at 100k and 1M
    python benchmarks/bench_retrieval.py --quick --big 100000   # + exact vs faiss at 100k only

RESULT lines (first = headline; each carries ``blas_threads=``):
    retrieval_10k            ours (product path) ms vs the thesis loop ms
    retrieval_10k_vs_matmul  ours vs the plain float32 matmul + argpartition
    retrieval_1k_vs_matmul   the same at 1k (the product's database size)
    retrieval_1k, retrieval_10k_random, retrieval_100k ...
    retrieval_faiss_<n>      faiss backend ms vs our exact path ms (--big)
    retrieval_index_mb_<n>, retrieval_faiss_recall_<n>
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

import statistics

import numpy as np
from _common import machine_line, result_line, smoke, value_line

D = 2048
N_QUERIES = 18


def blas_threads() -> int:
    """Threads numpy's BLAS uses now (threadpoolctl), or -1 when unknown."""
    try:
        from threadpoolctl import threadpool_info

        info = [i for i in threadpool_info() if i.get("user_api") == "blas"]
        return int(info[0]["num_threads"]) if info else -1
    except Exception:
        return -1


def make_descriptors(
    n: int, rng: np.random.Generator, d: int = D, r: int = 256, rho: float = 0.97, view: float = 0.6
) -> tuple[np.ndarray, np.ndarray]:
    """(db (n, d) float32, queries (18, d) float32): see the module docstring."""
    scale = np.arange(1, r + 1) ** -0.7
    w = (rng.standard_normal((r, d)) / np.sqrt(r)).astype(np.float32)
    e = rng.standard_normal((n, r)).astype(np.float32)
    z = np.empty((n, r), dtype=np.float32)
    z[0] = e[0]
    k = np.float32(np.sqrt(1 - rho**2))
    for i in range(1, n):
        z[i] = rho * z[i - 1] + k * e[i]
    src = rng.integers(0, n, N_QUERIES)
    zq = np.sqrt(1 - view**2) * z[src] + view * rng.standard_normal((N_QUERIES, r))

    def feat(zz: np.ndarray) -> np.ndarray:
        out = np.empty((zz.shape[0], d), dtype=np.float32)
        for s in range(0, zz.shape[0], 8192):
            f = (zz[s : s + 8192] * scale).astype(np.float32) @ w
            f += 0.05
            np.maximum(f, 0.0, out=f)
            f += 0.01 * rng.random(f.shape, dtype=np.float32)
            out[s : s + 8192] = f
        return out

    return feat(z), feat(zq)


def thesis_loop(queries: np.ndarray, db: np.ndarray, n: int, metric: str) -> list[list[int]]:
    """The thesis' retrieval: a distance per database row, then the n smallest."""
    out = []
    for q in queries:
        if metric == "cosine":
            d = [1.0 - float(q @ row) / (np.linalg.norm(q) * np.linalg.norm(row)) for row in db]
        else:
            d = [np.linalg.norm(q - row) for row in db]
        out.append(list(np.argsort(d, kind="stable")[:n]))
    return out


class Matmul:
    """The obvious code: float32 product with the (normalised) database + argpartition."""

    def __init__(self, db: np.ndarray, metric: str) -> None:
        self.metric = metric
        if metric == "cosine":
            self.db = db / np.linalg.norm(db, axis=1, keepdims=True)
        else:
            self.db = db
            self.n2 = np.einsum("ij,ij->i", db, db)

    def __call__(self, queries: np.ndarray, n: int) -> np.ndarray:
        if self.metric == "cosine":
            d2 = -(queries / np.linalg.norm(queries, axis=1, keepdims=True)) @ self.db.T
        else:
            d2 = self.n2[None, :] - 2.0 * (queries @ self.db.T)
        idx = np.argpartition(d2, n, axis=1)[:, :n]
        return np.take_along_axis(idx, np.argsort(np.take_along_axis(d2, idx, axis=1), axis=1), axis=1)


def interleaved(fns: dict[str, object], reps: int) -> dict[str, float]:
    """Median seconds of each callable, timed in turns (one warm-up call each)."""
    runs: dict[str, list[float]] = {k: [] for k in fns}
    for f in fns.values():
        f()  # type: ignore[operator]
    for _ in range(reps):
        for k, f in fns.items():
            t = time.perf_counter()
            f()  # type: ignore[operator]
            runs[k].append(time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in runs.items()}


def brute_table(q: np.ndarray, db: np.ndarray, n: int, metric: str) -> np.ndarray:
    """float64 brute force, ties to the lower index (blocks, so 100k rows fit)."""
    q64 = q.astype(np.float64)
    if metric == "cosine":
        q64 = q64 / np.linalg.norm(q64, axis=1, keepdims=True)
    parts = []
    for s in range(0, db.shape[0], 8192):
        x = db[s : s + 8192].astype(np.float64)
        if metric == "cosine":
            parts.append(-(q64 @ (x / np.linalg.norm(x, axis=1, keepdims=True)).T))
        else:
            parts.append(np.einsum("ij,ij->i", x, x)[None, :] - 2.0 * (q64 @ x.T))
    d = np.concatenate(parts, axis=1)
    return np.argsort(d, axis=1, kind="stable")[:, :n]


def bench_size(
    n: int, cfg, quick: bool, tiny: bool, rng: np.random.Generator, threads: int, iso: bool
) -> list[str]:
    from vprtool.core.retrieval import make_index

    r = cfg.retrieval
    metric, top = r.metric, r.top_n
    t = time.perf_counter()
    db, q = make_descriptors(n, rng)
    key = f"{n // 1000}k"
    print(f"{key}: data {db.nbytes / 2**20:.0f} MB made in {time.perf_counter() - t:.1f} s")
    # Small sizes take milliseconds: many more turns there, so the median is not one burst of load.
    reps = 3 if tiny else max(15 if quick else 30, min(200, 100_000 // n))

    t = time.perf_counter()
    index = make_index(db, r.metric, r.backend, r.faiss_min_rows)  # what relocalize.load_vpr does
    build = time.perf_counter() - t
    mm = Matmul(db, metric)
    times = interleaved({"ours": lambda: index.search(q, top), "matmul": lambda: mm(q, top)}, reps)
    ours, plain = times["ours"], times["matmul"]
    exact_ok = bool(np.array_equal(index.search(q, top).as_table(), brute_table(q, db, top, metric)))
    print(
        f"  product path: make_index(metric={metric}, backend={r.backend} -> {index.backend}) built in "
        f"{build * 1e3:.1f} ms, {index.nbytes / 2**20:.2f} MB of its own (+ the {index.db_nbytes / 2**20:.0f} MB "
        f"descriptors, not copied); search(top_n={top}) {1e3 * ours:.2f} ms, identical to brute force: {exact_ok}"
    )
    print(f"  plain float32 matmul + argpartition: {1e3 * plain:.2f} ms")
    if not exact_ok:
        raise SystemExit(f"{key}: the product's search differs from brute force")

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
    thesis_loop(q[:nq], db[:rows], top, metric)
    loop = (time.perf_counter() - t) * (N_QUERIES / nq) * (n / rows)
    print(f"  thesis loop: {1e3 * loop:.0f} ms ({note})")

    bt = f" blas_threads={threads}"
    lines = [
        result_line(f"retrieval_{key}", 1e3 * ours, 1e3 * loop, "ms") + bt,
        result_line(f"retrieval_{key}_vs_matmul", 1e3 * ours, 1e3 * plain, "ms") + bt,
        value_line(f"retrieval_index_mb_{key}", index.nbytes / 2**20, "MB"),
    ]
    if iso:
        x = rng.standard_normal((n, D)).astype(np.float32)
        qi = rng.standard_normal((N_QUERIES, D)).astype(np.float32)
        ix = make_index(x, r.metric, r.backend, r.faiss_min_rows)
        mi = Matmul(x, metric)
        ti = interleaved(
            {"ours": lambda: ix.search(qi, top), "matmul": lambda: mi(qi, top)}, max(3, reps // 3)
        )
        ok = bool(np.array_equal(ix.search(qi, top).as_table(), brute_table(qi, x, top, metric)))
        print(
            f"  isotropic random data: ours {1e3 * ti['ours']:.2f} ms, matmul {1e3 * ti['matmul']:.2f} ms, "
            f"identical: {ok}"
        )
        lines.append(
            result_line(f"retrieval_{key}_random_vs_matmul", 1e3 * ti["ours"], 1e3 * ti["matmul"], "ms") + bt
        )
    return lines


def bench_big(n: int, metric: str, rng: np.random.Generator, threads: int, d: int = 1280) -> list[str]:
    """Our exact path vs the faiss backend on ``n`` rows of ``d``-D: build, search, memory, recall."""
    from _common import rss_mb

    from vprtool.core.retrieval import Index, overlap

    key = f"{n // 1000}k" if n < 1_000_000 else f"{n // 1_000_000}M"
    t = time.perf_counter()
    db, q = make_descriptors(n, rng, d=d)
    print(f"{key} ({d}-D): data {db.nbytes / 2**20:.0f} MB made in {time.perf_counter() - t:.1f} s")
    m0 = rss_mb()
    t = time.perf_counter()
    exact = Index(db, metric, backend="numpy")
    b_exact = time.perf_counter() - t
    m1 = rss_mb()
    t = time.perf_counter()
    fx = Index(db, metric, backend="faiss")
    b_faiss = time.perf_counter() - t
    m2 = rss_mb()
    times = interleaved({"exact": lambda: exact.search(q, 5), "faiss": lambda: fx.search(q, 5)}, 5)
    recall = overlap(fx.search(q, 5), exact.search(q, 5))
    print(
        f"  exact: built {b_exact:.2f} s, +{m1 - m0:.0f} MB, search {1e3 * times['exact']:.1f} ms; "
        f"faiss IVF: built {b_faiss:.1f} s, +{m2 - m1:.0f} MB, search {1e3 * times['faiss']:.1f} ms, "
        f"recall@5 vs exact {recall:.3f}"
    )
    bt = f" blas_threads={threads}"
    return [
        result_line(f"retrieval_faiss_{key}", 1e3 * times["faiss"], 1e3 * times["exact"], "ms") + bt,
        value_line(f"retrieval_faiss_recall_{key}", recall),
        value_line(f"retrieval_faiss_build_s_{key}", b_faiss, "s"),
        value_line(f"retrieval_exact_mb_{key}", m1 - m0, "MB"),
        value_line(f"retrieval_faiss_mb_{key}", m2 - m1, "MB"),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick", action="store_true", help="10k and 1k only, loop on 3 queries (under a minute)"
    )
    ap.add_argument(
        "--blas-threads", type=int, default=None, help="BLAS threads (default: the library's own)"
    )
    ap.add_argument(
        "--config", default="default", help="config whose retrieval keys are used (default: default)"
    )
    ap.add_argument(
        "--big",
        nargs="?",
        const="100000,1000000",
        default=None,
        metavar="ROWS,...",
        help="also exact vs faiss at these sizes (default 100k and 1M rows of 1280-D, ~12 GB at 1M)",
    )
    args = ap.parse_args()
    from vprtool.config import load_config

    cfg = load_config(args.config)
    tiny = smoke()
    quick = args.quick or tiny
    threads = blas_threads()
    print(machine_line() + f"; BLAS threads {threads}" + (" (--blas-threads)" if args.blas_threads else ""))
    sizes = [10_000, 1_000] if quick else [10_000, 1_000, 100_000]
    if tiny:
        sizes = [2_000]
    rng = np.random.default_rng(0)
    lines: list[str] = []
    for n in sizes:
        lines += bench_size(n, cfg, quick, tiny, rng, threads, iso=n == 10_000 and not tiny)
    if args.big:
        for n in (int(v) for v in args.big.split(",")):
            lines += bench_big(n, cfg.retrieval.metric, rng, threads)
    head = [ln for ln in lines if ln.startswith("RESULT retrieval_10k ")]
    for line in head + [ln for ln in lines if ln not in head]:
        print(line)


if __name__ == "__main__":
    main()
