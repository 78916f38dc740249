"""Local-feature re-rank of retrieval candidates with geometric verification (OpenCV).

A global descriptor says "looks alike"; it cannot tell two similar-looking doors apart. For
each query the top ``rerank_top`` candidates of the global search are checked again with
local features: keypoints and descriptors (ORB or SIFT) of query and candidate are matched
(mutual nearest neighbours that pass Lowe's ratio test), and a RANSAC model (a homography,
or the fundamental matrix, which also holds for a 3-D scene seen from two places) is
fitted to the matches. The number of RANSAC inliers is the evidence: candidates with at
least ``min_inliers`` move ahead of the rest, most inliers first; the others keep their
global order behind them. Ties keep the global order too, so the re-rank never reorders
candidates it has no geometric evidence about. With ``weight > 0`` the evidence is fused
instead: score = cosine similarity of the global descriptors + ``weight`` x inliers (inliers
under ``min_inliers`` count 0), so a strong global match is not overturned by a couple of
chance inliers, and among near-equal global matches the verified one wins.

Database images are read lazily through a callable (``Database.read_rgb``) and their
features cached, so each database image is described at most once per process.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from vprtool.errors import ModelError

RerankName = Literal["none", "orb", "sift"]
RerankGeometry = Literal["homography", "fundamental"]
RERANKERS: tuple[str, ...] = ("orb", "sift")
GEOMETRIES: tuple[str, ...] = ("homography", "fundamental")


@dataclass
class LocalFeatures:
    """Keypoints of one image: ``xy`` (k, 2) float32 pixel coordinates of the *original*
    image (x right, y down), ``desc`` (k, D) their descriptors (uint8 ORB, float32 SIFT)."""

    xy: NDArray[np.float32]
    desc: NDArray[Any] | None

    def __len__(self) -> int:
        return int(self.xy.shape[0])


class FeatureExtractor:
    """ORB or SIFT keypoints of RGB uint8 images.

    Small images (VPR sets are often 160 x 120) give few keypoints: an image whose shorter
    side is under ``min_side`` pixels is upscaled (bilinear) to it first; keypoint positions
    are mapped back to the original pixels.
    """

    def __init__(self, kind: str = "sift", n_features: int = 1000, min_side: int = 240) -> None:
        if kind not in RERANKERS:
            raise ModelError(f"unknown retrieval.rerank '{kind}': use one of none, {', '.join(RERANKERS)}")
        self.kind = kind
        self.min_side = int(min_side)
        self._det: Any
        if kind == "orb":
            # Smaller edge threshold / patch than the defaults: keypoints near the border of
            # small images are kept.
            self._det = cv2.ORB_create(  # type: ignore[attr-defined]
                nfeatures=n_features, edgeThreshold=15, patchSize=15, fastThreshold=10
            )
            self.norm = cv2.NORM_HAMMING
        else:
            self._det = cv2.SIFT_create(nfeatures=n_features)  # type: ignore[attr-defined]
            self.norm = cv2.NORM_L2

    def __call__(self, rgb: NDArray[np.uint8]) -> LocalFeatures:
        """Keypoints and descriptors of one RGB uint8 image ``(H, W, 3)``."""
        a = np.asarray(rgb)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise ModelError(f"re-rank takes RGB uint8 images (H, W, 3), got {a.shape} {a.dtype}")
        gray = cv2.cvtColor(a, cv2.COLOR_RGB2GRAY)
        s = max(1.0, self.min_side / float(min(gray.shape)))
        if s > 1.0:
            gray = cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR)
        kps, desc = self._det.detectAndCompute(gray, None)
        if not kps or desc is None:
            return LocalFeatures(np.zeros((0, 2), np.float32), None)
        xy = np.array([k.pt for k in kps], dtype=np.float32) / np.float32(s)
        return LocalFeatures(xy, desc)


def match_features(
    a: LocalFeatures, b: LocalFeatures, norm: int, ratio: float = 0.8
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Putative correspondences ``(pa, pb)`` (m, 2) each: nearest neighbours in both directions
    whose best distance is under ``ratio`` times the second best (Lowe's test)."""
    empty = np.zeros((0, 2), np.float32)
    if a.desc is None or b.desc is None or len(a) < 2 or len(b) < 2:
        return empty, empty
    bf = cv2.BFMatcher(norm)
    fwd = bf.knnMatch(a.desc, b.desc, k=2)
    back = {m.queryIdx: m.trainIdx for m in bf.match(b.desc, a.desc)}
    ia, ib = [], []
    for pair in fwd:
        if len(pair) < 2:
            continue
        m, n = pair
        if m.distance < ratio * n.distance and back.get(m.trainIdx) == m.queryIdx:
            ia.append(m.queryIdx)
            ib.append(m.trainIdx)
    if not ia:
        return empty, empty
    return a.xy[ia], b.xy[ib]


def count_inliers(
    pa: NDArray[np.float32],
    pb: NDArray[np.float32],
    geometry: str = "homography",
    threshold_px: float = 4.0,
    seed: int = 0,
) -> int:
    """RANSAC inliers of a homography or fundamental matrix between matched points (pixels).

    Fewer than the model's minimal sample (4 for a homography, 8 for the fundamental matrix)
    gives 0. ``seed`` fixes OpenCV's RANSAC sampling, so the count is repeatable.
    """
    if geometry not in GEOMETRIES:
        raise ModelError(
            f"unknown retrieval.rerank_geometry '{geometry}': use one of {', '.join(GEOMETRIES)}"
        )
    need = 4 if geometry == "homography" else 8
    if pa.shape[0] < need:
        return 0
    cv2.setRNGSeed(seed)
    if geometry == "homography":
        _, mask = cv2.findHomography(pa, pb, cv2.RANSAC, threshold_px, maxIters=2000, confidence=0.995)
    else:
        _, mask = cv2.findFundamentalMat(pa, pb, cv2.FM_RANSAC, threshold_px, 0.995, 2000)
    return 0 if mask is None else int(np.count_nonzero(mask))


class Reranker:
    """Re-ranks a query's global candidates by geometrically verified local matches.

    ``db_image(i)`` returns database image ``i`` (RGB uint8); its features are computed on
    first use and cached. ``kind``: ``orb`` | ``sift``; ``geometry``: ``homography`` |
    ``fundamental``; ``min_inliers``: fewer inliers is no evidence.
    """

    def __init__(
        self,
        db_image: Callable[[int], NDArray[np.uint8]],
        kind: str = "sift",
        geometry: str = "homography",
        min_inliers: int = 12,
        ratio: float = 0.8,
        threshold_px: float = 4.0,
        n_features: int = 1000,
        min_side: int = 240,
        weight: float = 0.0,
    ) -> None:
        if geometry not in GEOMETRIES:
            raise ModelError(
                f"unknown retrieval.rerank_geometry '{geometry}': use one of {', '.join(GEOMETRIES)}"
            )
        self.extract = FeatureExtractor(kind, n_features, min_side)
        self.db_image = db_image
        self.geometry = geometry
        self.min_inliers = int(min_inliers)
        self.ratio = float(ratio)
        self.threshold_px = float(threshold_px)
        self.weight = float(weight)
        self._cache: dict[int, LocalFeatures] = {}

    def db_features(self, i: int) -> LocalFeatures:
        """Features of database image ``i`` (cached)."""
        f = self._cache.get(int(i))
        if f is None:
            f = self.extract(self.db_image(int(i)))
            self._cache[int(i)] = f
        return f

    def inliers(
        self, query: LocalFeatures | NDArray[np.uint8], candidates: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """RANSAC inlier count of the query against each candidate database index."""
        qf = query if isinstance(query, LocalFeatures) else self.extract(query)
        out = np.zeros(len(candidates), dtype=np.int64)
        for j, c in enumerate(np.asarray(candidates, dtype=np.int64)):
            pa, pb = match_features(qf, self.db_features(int(c)), self.extract.norm, self.ratio)
            out[j] = count_inliers(pa, pb, self.geometry, self.threshold_px)
        return out

    def pair_inliers(
        self,
        queries: Sequence[NDArray[np.uint8]],
        pairs: NDArray[np.int64],
        threads: int | None = None,
    ) -> NDArray[np.int64]:
        """RANSAC inlier count for each ``(query index, db index)`` row of ``pairs`` (n, 2),
        the query index into ``queries`` (RGB images).

        The images are described and the pairs checked on ``threads`` threads (default
        ``cv2.getNumThreads()``, OpenCV's own setting): OpenCV lets go of the GIL while it
        works, and every count is the same as one at a time (each RANSAC draws from a
        generator seeded for it), only sooner. ``db_image`` is then called from those threads:
        it must be safe to call concurrently (``Database.read_rgb`` is: its decoding runs
        under the one lock that guards the captured stderr).
        """
        pr = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        out = np.zeros(pr.shape[0], dtype=np.int64)
        if pr.shape[0] == 0:
            return out
        n = max(1, int(cv2.getNumThreads() if threads is None else threads))
        qs = [int(j) for j in np.unique(pr[:, 0])]
        todo = [int(b) for b in np.unique(pr[:, 1]) if int(b) not in self._cache]

        def check(row: NDArray[np.int64]) -> int:  # every database image is in the cache by now
            return int(self.inliers(feats[int(row[0])], row[1:2])[0])

        with ThreadPoolExecutor(max_workers=n) as pool:
            feats = dict(zip(qs, pool.map(lambda j: self.extract(queries[j]), qs), strict=True))
            # database features go into the cache from this thread only
            for b, f in zip(todo, pool.map(lambda b: self.extract(self.db_image(b)), todo), strict=True):
                self._cache[b] = f
            out[:] = list(pool.map(check, pr))
        return out

    def rerank(
        self,
        query: NDArray[np.uint8],
        candidates: NDArray[np.int64],
        similarity: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """New order of ``candidates`` (given best first by the global search) and the inlier
        count of each, in that new order (see :func:`rerank_order`; ``similarity``: cosine
        similarity of each candidate's global descriptor to the query's, needed when
        ``weight > 0``)."""
        cand = np.asarray(candidates, dtype=np.int64)
        inl = self.inliers(query, cand)
        order = rerank_order(inl, self.min_inliers, similarity, self.weight)
        return cand[order], inl[order]


def rerank_order(
    inliers: NDArray[np.int64],
    min_inliers: int,
    similarity: NDArray[np.float64] | None = None,
    weight: float = 0.0,
) -> NDArray[np.int64]:
    """Permutation of candidates given in global order.

    ``weight == 0``: those with at least ``min_inliers`` inliers first, most inliers first; all
    others after, in their global order. ``weight > 0``: by ``similarity + weight * inliers``
    (inliers under ``min_inliers`` count 0), best first. Ties keep the global order (stable).
    """
    inl = np.asarray(inliers, dtype=np.int64)
    if weight > 0:
        if similarity is None or len(similarity) != len(inl):
            raise ValueError("a weighted re-rank needs the global similarity of every candidate")
        fused = np.asarray(similarity, dtype=np.float64) + weight * np.where(inl >= min_inliers, inl, 0)
        return np.argsort(-fused, kind="stable").astype(np.int64)
    score = np.where(inl >= min_inliers, inl, -1)
    return np.argsort(-score, kind="stable").astype(np.int64)


def cosine_similarity(query: NDArray[np.floating], db: NDArray[np.floating]) -> NDArray[np.float64]:
    """Cosine similarity of one query descriptor ``(d,)`` to database rows ``(k, d)``."""
    q = np.asarray(query, dtype=np.float64)
    d = np.asarray(db, dtype=np.float64)
    qn = np.linalg.norm(q)
    dn = np.linalg.norm(d, axis=1)
    out: NDArray[np.float64] = (d @ q) / np.maximum(dn * qn, 1e-300)
    return out


def rerank_matches(
    reranker: Reranker,
    matches: Any,
    query_images: list[NDArray[np.uint8]],
    keep: int,
    query_desc: NDArray[np.floating] | None = None,
    db_desc: NDArray[np.floating] | None = None,
) -> tuple[Any, NDArray[np.int64]]:
    """Re-rank every query's candidates in ``matches`` (a :class:`vprtool.core.retrieval.Matches`
    sorted by query and rank) and keep the best ``keep`` of each. ``query_desc`` (q, d) and
    ``db_desc`` (n, d), the searched global descriptors, are needed when ``reranker.weight > 0``.

    Returns the new Matches (each kept candidate with its global-search distance) and the RANSAC
    inlier count of every kept match, aligned with it.
    """
    from vprtool.core.retrieval import matches_from_lists

    per_q: list[list[int]] = []
    dists: list[list[float]] = []
    inl_all: list[int] = []
    for i, img in enumerate(query_images):
        sel = np.flatnonzero(np.asarray(matches.query_idx) == i)
        cand = np.asarray(matches.db_idx, dtype=np.int64)[sel]
        dist = np.asarray(matches.distance, dtype=np.float64)[sel]
        inl = reranker.inliers(img, cand)
        sim = None
        if reranker.weight > 0:
            if query_desc is None or db_desc is None:
                raise ValueError("a weighted re-rank needs the query and database descriptors")
            sim = cosine_similarity(np.asarray(query_desc)[i], np.asarray(db_desc)[cand])
        order = rerank_order(inl, reranker.min_inliers, sim, reranker.weight)[:keep]
        per_q.append(cand[order].tolist())
        dists.append(dist[order].tolist())
        inl_all.extend(inl[order].tolist())
    return matches_from_lists(per_q, dists), np.asarray(inl_all, dtype=np.int64)
