"""Appearance evidence: recall of GAP vs GeM vs PCA-whitening vs a local-feature re-rank.

Part 1, the real VPR-Bench Corridor images (``../shared/datasets/corridor``; Milford, IJRR 2013;
111 references, 111 queries, ground truth = the reference frames that count as correct):
recall@1/5/10 of each variant and its time per query.

Part 2, the simulated lab (the data set and database ``accuracy.py --quick`` uses, from the
benchmark cache): queries are the trial spins' images at 2.5 Hz, the database the mapping
run's; a query counts as recognised when its top-1 match lies within 1.5 m and 30 degrees of
the query's true pose (the simulator's hidden map-frame truth, read here for scoring only).

Every variant uses the product code: the backbone's last feature map (``feature_maps``),
pooled by :func:`vprtool.models.pooling.pool_numpy` (equal to the backbone's own GeM/GAP,
tested), :func:`vprtool.core.whitening.fit_whitening` on the database only, exact cosine
search (:func:`vprtool.core.retrieval.top_n`), and :func:`vprtool.models.rerank.rerank_matches`.
The feature maps are computed once per image set and pooled several ways, so the embed time
per query is one number for all variants; ``ms/query`` = embed + pool + whiten + search +
re-rank (database keypoints computed once beforehand, as the re-ranker caches them).

Variants: ``gap`` (baseline, the thesis pooling), ``gem`` (p = 3), ``gem_wh`` (+ whitening),
``gap_wh``, and re-ranks ``<base>_<sift|orb><top>`` (hard: verified first) and
``<base>_<sift|orb><top>f`` (fused: cosine + weight x inliers, ``retrieval.rerank_weight``).

Output: a table, then ``RESULT corridor_recall1_<variant> value=<%>`` (the first is the
baseline), ``RESULT corridor_ms_per_query_<variant> value=<ms>`` and ``RESULT
sim_lab_recall1_<variant> value=<%>``. ``--quick``: fewer re-rank variants, 3 lab trials.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import DATASETS, machine_line, sim_database, sim_dataset, smoke, value_line  # noqa: E402

from vprtool.config import load_config  # noqa: E402
from vprtool.core.geometry import angle_diff  # noqa: E402
from vprtool.core.retrieval import Matches, top_n  # noqa: E402
from vprtool.core.whitening import fit_whitening, l2_normalize  # noqa: E402
from vprtool.models import load_backbone  # noqa: E402
from vprtool.models.pooling import pool_numpy  # noqa: E402
from vprtool.models.rerank import Reranker, rerank_matches  # noqa: E402

KS = (1, 5, 10)
SIM_DIST_M = 1.5
SIM_YAW_DEG = 30.0


def feature_maps(bb: Any, images: Sequence[np.ndarray], batch: int = 16) -> tuple[np.ndarray, float]:
    """Last feature maps of ``images`` and the seconds per image it took."""
    t = time.perf_counter()
    out = np.concatenate([bb.feature_maps(list(images[i : i + batch])) for i in range(0, len(images), batch)])
    return out, (time.perf_counter() - t) / max(1, len(images))


def variants(quick: bool, weight: float) -> list[dict[str, Any]]:
    """The variants measured: pooling, whitening, re-rank (kind, top, weight)."""
    base = [
        {"name": "gap", "pool": "gap", "wh": False},
        {"name": "gem", "pool": "gem", "wh": False},
        {"name": "gem_wh", "pool": "gem", "wh": True},
        {"name": "gap_wh", "pool": "gap", "wh": True},
    ]
    by = {v["name"]: v for v in base}
    rr: list[dict[str, Any]] = []
    kinds = ("sift",) if quick else ("sift", "orb")
    tops = (10,) if quick else (10, 20)
    for kind in kinds:
        for top in tops:
            for w in (0.0, weight):
                tag = f"gap_{kind}{top}{'f' if w > 0 else ''}"
                rr.append({**by["gap"], "name": tag, "rerank": kind, "top": top, "weight": w})
    if not quick:
        for b in ("gem", "gem_wh"):
            rr.append({**by[b], "name": f"{b}_sift20f", "rerank": "sift", "top": 20, "weight": weight})
    return base + rr


class MemoReranker(Reranker):
    """A :class:`Reranker` that remembers each (query image, candidate) inlier count, shared by
    the variants of one kind: only the orderings differ between them, not the geometry."""

    memo: dict[tuple[int, int], int]
    stats: dict[str, float]  # seconds spent computing pairs, pairs computed (shared too)

    def inliers(self, query: Any, candidates: Any) -> np.ndarray:
        cand = np.asarray(candidates, dtype=np.int64)
        todo = [int(c) for c in cand if (id(query), int(c)) not in self.memo]
        if todo:
            t = time.perf_counter()
            got = super().inliers(query, np.asarray(todo, dtype=np.int64))
            self.stats["s"] += time.perf_counter() - t
            self.stats["pairs"] += len(todo)
            for c, n in zip(todo, got.tolist(), strict=True):
                self.memo[(id(query), c)] = int(n)
        return np.array([self.memo[(id(query), int(c))] for c in cand], dtype=np.int64)

    def pair_s(self) -> float:
        """Mean seconds per (query, candidate) pair: query keypoints, matching, RANSAC."""
        return self.stats["s"] / max(1.0, self.stats["pairs"])


def run_variant(
    v: dict[str, Any],
    fm_db: np.ndarray,
    fm_q: np.ndarray,
    db_image: Callable[[int], np.ndarray],
    q_images: Sequence[np.ndarray],
    rcfg: Any,
    rerankers: dict[tuple[str, float], MemoReranker],
) -> tuple[np.ndarray, float]:
    """Ranked database indices ``(q, >= 10)`` of one variant and its seconds per query
    (without the network's forward pass)."""
    t = time.perf_counter()
    db = pool_numpy(fm_db, v["pool"], 3.0)
    q = pool_numpy(fm_q, v["pool"], 3.0)
    if v["wh"]:
        w = fit_whitening(db)
        db, q = (
            w.transform(db, rcfg.whiten_dim, rcfg.whiten_power),
            w.transform(q, rcfg.whiten_dim, rcfg.whiten_power),
        )
    else:
        db, q = l2_normalize(db).astype(np.float32), l2_normalize(q).astype(np.float32)
    k = min(len(db), max(max(KS), v.get("top", 0)))
    m: Matches = top_n(q, db, k, "cosine")
    if v.get("rerank"):
        key = (v["rerank"], float(v["weight"]))
        rr = rerankers[key]
        top = min(k, v["top"])
        head = Matches(*(np.asarray(a)[m.rank < top] for a in (m.query_idx, m.db_idx, m.distance, m.rank)))
        t_rr = time.perf_counter()
        new, _ = rerank_matches(rr, head, list(q_images), top, q, db)
        # Memoised pairs cost nothing here: charge every pair at the measured mean instead.
        t -= top * len(q_images) * rr.pair_s() - (time.perf_counter() - t_rr)
        ranked_head = new.db_idx.reshape(len(q_images), top)
        rest = m.db_idx.reshape(len(q_images), k)[:, top:]
        ranked = np.concatenate([ranked_head, rest], axis=1)
    else:
        ranked = m.db_idx.reshape(len(q_images), k)
    return ranked, (time.perf_counter() - t) / max(1, len(q_images))


def make_rerankers(
    db_image: Callable[[int], np.ndarray], n_db: int, rcfg: Any, weight: float
) -> tuple[dict[tuple[str, float], MemoReranker], dict[str, float]]:
    """Re-rankers by (kind, weight) sharing one warm keypoint cache per kind; seconds per DB image."""
    out: dict[tuple[str, float], MemoReranker] = {}
    per_img: dict[str, float] = {}
    for kind in ("sift", "orb"):
        first = MemoReranker(
            db_image,
            kind,
            rcfg.rerank_geometry,
            rcfg.rerank_min_inliers,
            rcfg.rerank_ratio,
            rcfg.rerank_threshold_px,
        )
        t = time.perf_counter()
        for i in range(n_db):
            first.db_features(i)
        per_img[kind] = (time.perf_counter() - t) / max(1, n_db)
        first.memo = {}
        first.stats = {"s": 0.0, "pairs": 0.0}
        for w in (0.0, weight):
            r = MemoReranker(
                db_image,
                kind,
                rcfg.rerank_geometry,
                rcfg.rerank_min_inliers,
                rcfg.rerank_ratio,
                rcfg.rerank_threshold_px,
                weight=w,
            )
            r._cache = first._cache  # same keypoints: computed once
            r.memo = first.memo
            r.stats = first.stats
            out[(kind, w)] = r
    return out, per_img


def corridor_recall(ranked: np.ndarray, gt: list[set[int]]) -> dict[int, float]:
    return {
        k: 100.0 * float(np.mean([bool(g & set(ranked[i, :k].tolist())) for i, g in enumerate(gt)]))
        for k in KS
    }


def part_corridor(bb: Any, quick: bool, rcfg: Any, weight: float) -> list[str]:
    from accuracy import load_corridor

    root = DATASETS / "corridor"
    if not (root / "ground_truth.csv").exists():
        print(f"Corridor skipped: {root} not found")
        return []
    refs, queries, gt = load_corridor(root, 16 if smoke() else None)
    fm_r, _ = feature_maps(bb, refs)
    fm_q, embed_s = feature_maps(bb, queries)
    rerankers, kp_s = make_rerankers(lambda i: refs[i], len(refs), rcfg, weight)
    print(
        f"\nCorridor: {len(refs)} references, {len(queries)} queries; forward {embed_s * 1e3:.0f} ms/image, "
        f"keypoints sift {kp_s['sift'] * 1e3:.0f} / orb {kp_s['orb'] * 1e3:.0f} ms/image"
    )
    print(f"{'variant':18s} {'R@1':>6s} {'R@5':>6s} {'R@10':>6s} {'ms/query':>9s}")
    lines: list[str] = []
    times: list[str] = []
    for v in variants(quick, weight):
        ranked, s = run_variant(v, fm_r, fm_q, lambda i: refs[i], queries, rcfg, rerankers)
        rec = corridor_recall(ranked, gt)
        ms = (embed_s + s) * 1e3
        print(f"{v['name']:18s} {rec[1]:6.1f} {rec[5]:6.1f} {rec[10]:6.1f} {ms:9.1f}", flush=True)
        lines.append(value_line(f"corridor_recall1_{v['name']}", rec[1], "%"))
        lines.append(value_line(f"corridor_recall5_{v['name']}", rec[5], "%"))
        lines.append(value_line(f"corridor_recall10_{v['name']}", rec[10], "%"))
        times.append(value_line(f"corridor_ms_per_query_{v['name']}", ms, "ms"))
    return lines + times


def part_sim(bb: Any, quick: bool, rcfg: Any, weight: float, db_dir: Path | None = None) -> list[str]:
    from vprtool.io.bags import IMAGE_TYPES, open_bag
    from vprtool.io.database import load_database
    from vprtool.io.groundtruth import read_trajectory
    from vprtool.pipeline.vpr import query_images

    trials = 1 if smoke() else 3 if quick else 5
    manifest, _ = sim_dataset("lab", 0, trials, "both", 2 if smoke() else None)
    cfg = load_config("default", ["database.rate_hz=1.0"] if smoke() else [])
    if db_dir is None:
        db_dir, _, _ = sim_database(manifest, cfg)
    db = load_database(db_dir)
    import json

    man = json.loads(manifest.read_text())
    root = manifest.parent
    q_imgs: list[np.ndarray] = []
    q_pose: list[np.ndarray] = []
    for tr in man["trials"][: 2 * trials]:
        truth = read_trajectory(
            root / "truth" / "trajectories" / f"{tr['name']}.csv", "timestamped", frame_id="map"
        )
        with open_bag(root / tr["bag"]) as bag:
            topic = bag.resolve_topic(None, IMAGE_TYPES, "image")
            s0 = bag.start_ns + int(tr["spin_start_s"] * 1e9)
            s1 = bag.start_ns + int(tr["spin_end_s"] * 1e9)
            ts, imgs = query_images(bag, topic, s0, s1, cfg.query.rate_hz)
        q_imgs += imgs
        q_pose.append(truth.interpolate(np.asarray(ts, dtype=np.int64)))
    poses = np.concatenate(q_pose)
    db_imgs = [db.read_rgb(i) for i in range(db.n)]
    fm_db, _ = feature_maps(bb, db_imgs)
    fm_q, embed_s = feature_maps(bb, q_imgs)
    rerankers, _ = make_rerankers(lambda i: db_imgs[i], db.n, rcfg, weight)
    print(
        f"\nSimulated lab: database {db.n} images, {len(q_imgs)} spin queries from {len(man['trials'][: 2 * trials])} trials; "
        f"a hit = top-1 within {SIM_DIST_M} m / {SIM_YAW_DEG:g} deg"
    )
    print(f"{'variant':18s} {'R@1':>6s} {'ms/query':>9s}")
    lines = []
    # the pooling/whitening variants and the fused SIFT re-rank of the top 20 (default.yaml's)
    chosen = [v for v in variants(False, weight) if "rerank" not in v or v["name"].endswith("sift20f")]
    for v in chosen:
        ranked, s = run_variant(v, fm_db, fm_q, lambda i: db_imgs[i], q_imgs, rcfg, rerankers)
        top1 = db.poses[ranked[:, 0]]
        ok = (np.hypot(*(top1[:, :2] - poses[:, :2]).T) <= SIM_DIST_M) & (
            np.abs(angle_diff(top1[:, 2], poses[:, 2])) <= np.radians(SIM_YAW_DEG)
        )
        r1 = 100.0 * float(ok.mean())
        print(f"{v['name']:18s} {r1:6.1f} {(embed_s + s) * 1e3:9.1f}", flush=True)
        lines.append(value_line(f"sim_lab_recall1_{v['name']}", r1, "%"))
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--quick", action="store_true", help="fewer variants, 3 lab trials")
    ap.add_argument("--no-sim", action="store_true", help="skip the simulated lab part")
    ap.add_argument("--no-corridor", action="store_true", help="skip the Corridor part")
    ap.add_argument("--db", type=Path, help="use this (GAP, efficientnet-lite0) database of the lab set")
    ap.add_argument(
        "--weight", type=float, default=None, help="fused re-rank weight (default: default.yaml's or 0.01)"
    )
    args = ap.parse_args()
    quick = args.quick or smoke()
    rcfg = load_config("default").retrieval
    weight = args.weight if args.weight is not None else (rcfg.rerank_weight or 0.01)
    print(machine_line())
    bb = load_backbone("efficientnet-lite0", device="cpu")
    lines = [] if args.no_corridor else part_corridor(bb, quick, rcfg, weight)
    if not args.no_sim:
        lines += part_sim(bb, quick, rcfg, weight, args.db)
    print()
    for ln in lines:
        print(ln)
    return 0


if __name__ == "__main__":
    sys.exit(main())
