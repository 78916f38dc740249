"""Local-feature re-rank: a homography-warped view of a database image is verified and moved
to the top; unrelated images get (almost) no inliers; the ordering rules hold."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vprtool.core.retrieval import matches_from_lists
from vprtool.errors import ModelError
from vprtool.models.rerank import (
    FeatureExtractor,
    Reranker,
    count_inliers,
    match_features,
    rerank_matches,
    rerank_order,
)


def _scene(seed: int, h: int = 120, w: int = 160) -> np.ndarray:
    """A textured RGB image: random rectangles and circles (many corners and blobs)."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w, 3), 128, np.uint8)
    for _ in range(40):
        c = tuple(int(v) for v in rng.integers(0, 256, 3))
        x, y = (int(v) for v in rng.integers(0, [w, h]))
        if rng.random() < 0.5:
            cv2.rectangle(img, (x, y), (x + int(rng.integers(5, 30)), y + int(rng.integers(5, 30))), c, -1)
        else:
            cv2.circle(img, (x, y), int(rng.integers(3, 12)), c, -1)
    return img


def _warp(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h, w = img.shape[:2]
    src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    dst = np.float32([[8, 5], [w - 4, 0], [w - 10, h - 6], [3, h - 2]])
    H = cv2.getPerspectiveTransform(src, dst)
    return cv2.warpPerspective(img, H, (w, h), borderMode=cv2.BORDER_REFLECT), H


@pytest.mark.parametrize("kind", ["sift", "orb"])
def test_verified_true_match_goes_first(kind: str) -> None:
    db = [_scene(s) for s in range(5)]
    query, H = _warp(db[3])
    rr = Reranker(lambda i: db[i], kind, "homography", min_inliers=12)
    cand = np.array([0, 1, 3, 2, 4], dtype=np.int64)  # the global search put the truth third
    order, inl = rr.rerank(query, cand)
    assert order[0] == 3
    assert inl[0] >= 25  # a real homography: many inliers
    assert np.all(inl[1:] < 12)  # unrelated scenes: no geometric evidence
    assert order[1:].tolist() == [0, 1, 2, 4]  # unverified keep their global order
    # the inliers really follow the warp: matched points map by H within a few pixels
    f = FeatureExtractor(kind)
    pa, pb = match_features(f(db[3]), f(query), f.norm, 0.8)
    proj = cv2.perspectiveTransform(pa.reshape(-1, 1, 2), H).reshape(-1, 2)
    assert np.mean(np.linalg.norm(proj - pb, axis=1) < 3.0) > 0.6
    # features of each database image are computed once
    assert set(rr._cache) == {0, 1, 2, 3, 4}
    rr.rerank(query, cand)
    assert len(rr._cache) == 5


def test_fundamental_geometry_also_verifies() -> None:
    db = [_scene(s) for s in (10, 11)]
    query, _ = _warp(db[1])
    rr = Reranker(lambda i: db[i], "sift", "fundamental", min_inliers=12)
    order, inl = rr.rerank(query, np.array([0, 1]))
    assert order.tolist() == [1, 0] and inl[0] >= 20


def test_order_rules_and_weighted_fusion() -> None:
    inl = np.array([3, 40, 15, 0, 15])
    assert rerank_order(inl, 12).tolist() == [1, 2, 4, 0, 3]  # ties: global order
    assert rerank_order(np.zeros(4, np.int64), 12).tolist() == [0, 1, 2, 3]
    sim = np.array([0.90, 0.70, 0.80, 0.89, 0.60])
    # fused: 0.9, 0.7 + 0.4, 0.8 + 0.15, 0.89, 0.6 + 0.15
    assert rerank_order(inl, 12, sim, 0.01).tolist() == [1, 2, 0, 3, 4]
    # a tiny weight cannot overturn a clear global lead
    assert rerank_order(inl, 12, sim, 1e-4).tolist()[0] == 0
    with pytest.raises(ValueError, match="global similarity"):
        rerank_order(inl, 12, None, 0.01)


def test_rerank_matches_keeps_top_n_with_distances() -> None:
    db = [_scene(s) for s in range(4)]
    q0, _ = _warp(db[2])
    q1, _ = _warp(db[0])
    m = matches_from_lists([[1, 3, 2], [0, 1, 2]], [[0.1, 0.2, 0.3], [0.15, 0.25, 0.35]])
    rr = Reranker(lambda i: db[i], "sift", min_inliers=12)
    out, inl = rerank_matches(rr, m, [q0, q1], keep=2)
    assert out.of_query(0).db_idx.tolist() == [2, 1] and out.of_query(1).db_idx.tolist() == [0, 1]
    np.testing.assert_allclose(out.of_query(0).distance, [0.3, 0.1])  # global distances travel along
    assert out.rank.tolist() == [0, 1, 0, 1] and inl.shape == (4,) and inl[0] >= 25


def test_bad_choices_and_degenerate_input() -> None:
    with pytest.raises(ModelError, match="retrieval.rerank 'surf'"):
        FeatureExtractor("surf")
    with pytest.raises(ModelError, match="retrieval.rerank_geometry 'affine'"):
        Reranker(lambda i: _scene(0), "orb", "affine")
    with pytest.raises(ModelError, match="RGB uint8"):
        FeatureExtractor("orb")(np.zeros((10, 10), np.uint8))
    flat = np.full((60, 80, 3), 100, np.uint8)
    f = FeatureExtractor("sift")(flat)
    assert len(f) == 0 and f.desc is None
    assert count_inliers(np.zeros((3, 2), np.float32), np.zeros((3, 2), np.float32)) == 0
    rr = Reranker(lambda i: flat, "sift")
    assert rr.inliers(_scene(1), np.array([0])).tolist() == [0]


@pytest.mark.parametrize("threads", [1, 3])
def test_pair_inliers_in_parallel_give_the_counts_one_at_a_time_gives(threads: int) -> None:
    db = [_scene(s) for s in range(5)]
    queries = [_warp(db[k])[0] for k in (1, 3, 4)]
    read: list[int] = []

    def image(i: int) -> np.ndarray:
        read.append(i)
        return db[i]

    pairs = np.array([[0, 1], [0, 2], [1, 3], [1, 0], [2, 4], [2, 1], [0, 4]])
    serial = Reranker(lambda i: db[i], "orb")
    want = [int(serial.inliers(queries[j], np.array([b]))[0]) for j, b in pairs]
    rr = Reranker(image, "orb")
    got = rr.pair_inliers(queries, pairs, threads=threads)
    assert got.tolist() == want
    assert got[0] >= 25 and got[2] >= 25 and got[4] >= 25 and got[1] < 12  # true views verify
    assert sorted(read) == [0, 1, 2, 3, 4]  # each database image described once
    assert rr.pair_inliers(queries, pairs[:2]).tolist() == want[:2] and len(read) == 5  # from the cache
    assert rr.pair_inliers(queries, np.zeros((0, 2), np.int64)).shape == (0,)
