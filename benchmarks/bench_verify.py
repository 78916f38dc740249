"""The judge's ORB + RANSAC verification: all (query, view) pairs on OpenCV's threads vs one at a time.

Data: the real VPR-Bench Corridor images (``../shared/datasets/corridor``; 111 references, 111
queries). Pairs as the judge makes them, at its sizes and larger: for each of ``--queries``
query images spread over the set, the ``--views`` references most alike in pixels (a cheap
stand-in for the global descriptor, as predicted views are the most alike ones) plus its true
reference — true matches and look-alikes, the mix a tied place's check meets.

- ``ours``: :meth:`vprtool.models.rerank.Reranker.pair_inliers` as the judge calls it (ORB,
  homography, the default settings): every image described once, the pairs checked on
  ``cv2.getNumThreads()`` threads.
- ``baseline``: the same Reranker, one pair at a time on this thread (what the judge did before
  2026-12-20: ``Reranker.inliers`` per pair, query features cached).

Both start with an empty feature cache, in turns (``--rounds``), in one process; the counts must
be equal pair for pair (``verify_same`` = 1), else the speed-up means nothing.

    python benchmarks/bench_verify.py            # 3 rounds, 16 queries x 3 views
    python benchmarks/bench_verify.py --quick    # 1 round, 8 queries

RESULT lines (first = headline):
    verify_pairs   ours=<s> baseline=<s> ratio=<speed-up>
    verify_same    value=1 when every count agreed
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import SHARED, machine_line, result_line, smoke, value_line  # noqa: E402


def make_pairs(
    refs: list[np.ndarray], queries: list[np.ndarray], gt: list[set[int]], n_q: int, views: int
) -> np.ndarray:
    """(n, 2) distinct (query, reference) pairs: per picked query its true reference and the
    ``views`` references closest in a 16 x 12 grey thumbnail."""
    import cv2

    def thumb(img: np.ndarray) -> np.ndarray:
        g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        return cv2.resize(g, (16, 12), interpolation=cv2.INTER_AREA).astype(np.float32).ravel()

    rt = np.stack([thumb(r) for r in refs])
    picked = np.unique(np.linspace(0, len(queries) - 1, n_q).round().astype(np.int64))
    rows: list[tuple[int, int]] = []
    for j in picked:
        d = np.linalg.norm(rt - thumb(queries[int(j)]), axis=1)
        near = [int(b) for b in np.argsort(d, kind="stable")[:views]]
        truth = sorted(gt[int(j)])[:1]
        rows += [(int(j), b) for b in dict.fromkeys(truth + near)]
    return np.unique(np.array(rows, dtype=np.int64), axis=0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="1 round, 8 queries")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--queries", type=int, default=16)
    ap.add_argument("--views", type=int, default=3)
    args = ap.parse_args()
    from accuracy import load_corridor

    from vprtool.models.rerank import Reranker

    root = SHARED / "datasets" / "corridor"
    if not (root / "ground_truth.csv").exists():
        print(f"bench_verify: the Corridor images are not at {root} (see ../shared/datasets/README.md)")
        return 1
    refs, queries, gt = load_corridor(root, 24 if smoke() else None)
    quick = args.quick or smoke()
    rounds = 1 if quick else max(1, args.rounds)
    pairs = make_pairs(refs, queries, gt, 8 if quick else args.queries, args.views)
    print(machine_line())
    print(
        f"{len(pairs)} pairs, {len(np.unique(pairs[:, 0]))} queries, {len(np.unique(pairs[:, 1]))} references"
    )

    def ours() -> np.ndarray:
        rr = Reranker(lambda i: refs[i], "orb")
        return rr.pair_inliers(queries, pairs)

    def baseline() -> np.ndarray:
        rr = Reranker(lambda i: refs[i], "orb")
        feats: dict[int, object] = {}
        out = np.zeros(len(pairs), dtype=np.int64)
        for k, (j, b) in enumerate(pairs):
            if int(j) not in feats:
                feats[int(j)] = rr.extract(queries[int(j)])
            out[k] = rr.inliers(feats[int(j)], np.array([b], dtype=np.int64))[0]  # type: ignore[arg-type]
        return out

    t_ours: list[float] = []
    t_base: list[float] = []
    same = True
    for _ in range(rounds):
        t = time.perf_counter()
        want = baseline()
        t_base.append(time.perf_counter() - t)
        t = time.perf_counter()
        got = ours()
        t_ours.append(time.perf_counter() - t)
        same &= bool(np.array_equal(got, want))
    a, b = float(np.median(t_ours)), float(np.median(t_base))
    print(f"ours {a:.3f} s, one at a time {b:.3f} s (median of {rounds}); counts equal: {same}")
    print(result_line("verify_pairs", a, b, "s"))
    print(value_line("verify_same", 1.0 if same else 0.0))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
