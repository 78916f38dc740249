import math

import numpy as np
import pytest

from vprtool.core.clustering import (
    cluster_matches,
    dbscan_labels,
    hypotheses,
    hypotheses_default,
    initial_pose_thesis,
    neighbour_counts,
    thesis_initial_pose,
    yaw_from_rotation,
    yaws_from_rotation,
)
from vprtool.core.geometry import angle_diff, wrap_angle


def brute_dbscan(p: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """Textbook DBSCAN (thesis Algorithm 6), O(n²), clusters numbered in discovery order."""
    n = p.shape[0]
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    nbrs = [np.nonzero(d[i] <= eps)[0] for i in range(n)]
    core = np.array([len(nb) >= min_samples for nb in nbrs])
    labels = np.full(n, -1)
    c = -1
    for i in range(n):
        if labels[i] != -1 or not core[i]:
            continue
        c += 1
        labels[i] = c
        stack = [i]
        while stack:
            j = stack.pop()
            if not core[j]:
                continue
            for k in nbrs[j]:
                if labels[k] == -1:
                    labels[k] = c
                    stack.append(k)
    return labels


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal up to renumbering of the clusters (noise must match exactly)."""
    if not np.array_equal(a == -1, b == -1):
        return False
    pairs = {(int(x), int(y)) for x, y in zip(a, b, strict=True) if x >= 0}
    return len(pairs) == len({x for x, _ in pairs}) == len({y for _, y in pairs})


def blobs(rng, centres, counts, sigma):
    pts = [c + sigma * rng.standard_normal((k, 2)) for c, k in zip(centres, counts, strict=True)]
    return np.concatenate(pts)


def test_dbscan_is_sklearn_and_matches_textbook_algorithm():
    from sklearn.cluster import DBSCAN

    rng = np.random.default_rng(0)
    p = np.concatenate(
        [blobs(rng, np.array([[0, 0], [5, 5], [10, 0]]), [40, 25, 12], 0.4), rng.uniform(-3, 13, (30, 2))]
    )
    for eps, ms in [(0.9, 15), (0.9, 5), (0.5, 3), (1.5, 10)]:
        ours = dbscan_labels(p, eps, ms)
        assert np.array_equal(ours, DBSCAN(eps=eps, min_samples=ms).fit(p).labels_)
        ref = brute_dbscan(p, eps, ms)
        # Border points reachable from two clusters may go either way; there are none here
        # unless core sets touch, so require the same partition.
        assert same_partition(ours, ref)
        assert (ours >= 0).sum() == (ref >= 0).sum()


def test_dbscan_gives_sklearns_labels_on_many_random_sets():
    """Our DBSCAN (scipy's k-d tree, no scikit-learn import on the product path) against the
    reference, label for label: touching clusters with shared border points, duplicates,
    lattices at exactly eps, noise only, one point."""
    from sklearn.cluster import DBSCAN

    rng = np.random.default_rng(7)
    sets = [np.zeros((1, 2)), np.zeros((6, 2)), np.c_[np.arange(10.0), np.zeros(10)] * 0.5]
    for _ in range(150):
        k = int(rng.integers(1, 6))
        centres = rng.uniform(0, 6, (k, 2))
        counts = rng.integers(1, 40, k)
        pts = blobs(rng, centres, counts, float(rng.uniform(0.1, 0.8)))
        noise = rng.uniform(-1, 7, (int(rng.integers(0, 30)), 2))
        pts = np.concatenate([pts, noise, pts[: int(rng.integers(0, 5))]])  # some duplicates
        sets.append(pts[rng.permutation(len(pts))])
    for p in sets:
        for eps, ms in [(0.5, 3), (0.9, 15), (0.9, 5), (0.5, 1), (1.5, 10)]:
            assert np.array_equal(dbscan_labels(p, eps, ms), DBSCAN(eps=eps, min_samples=ms).fit(p).labels_)


def test_clusters_carry_votes_queries_and_distance():
    rng = np.random.default_rng(1)
    p = np.concatenate(
        [blobs(rng, np.array([[1.0, 2.0]]), [30], 0.2), blobs(rng, np.array([[8.0, 8.0]]), [20], 0.2)]
    )
    qi = np.concatenate([np.arange(30) % 15, np.arange(20) % 4])
    dist = np.concatenate([np.full(30, 0.5), np.full(20, 0.3)])
    res = cluster_matches(p, qi, dist, eps=0.9, min_samples=15)
    assert res.min_samples_used == 15
    assert [c.size for c in res.clusters] == [30, 20]
    best = res.clusters[0]
    assert best.votes == 30 and best.queries == 15
    assert best.mean_distance == pytest.approx(0.5)
    assert (best.x, best.y) == pytest.approx(tuple(p[:30].mean(axis=0)))
    assert np.array_equal(np.sort(best.members), np.arange(30))


def test_ranking_puts_distinct_queries_before_votes():
    rng = np.random.default_rng(2)
    p = np.concatenate(
        [blobs(rng, np.array([[0.0, 0.0]]), [30], 0.1), blobs(rng, np.array([[9.0, 0.0]]), [20], 0.1)]
    )
    # 30 votes from only 2 queries (one look-alike view repeated) vs 20 votes from 12 queries.
    qi = np.concatenate([np.arange(30) % 2, np.arange(20) % 12])
    res = cluster_matches(p, qi, np.ones(50), eps=0.9, min_samples=5)
    assert res.clusters[0].x == pytest.approx(9.0, abs=0.1)
    assert res.largest() is not None and res.largest().x == pytest.approx(0.0, abs=0.1)


def test_fallback_equals_the_thesis_loop():
    rng = np.random.default_rng(3)
    for trial in range(20):
        p = np.concatenate(
            [blobs(rng, rng.uniform(0, 10, (3, 2)), [4, 6, 3], 0.3), rng.uniform(0, 10, (8, 2))]
        )
        res = cluster_matches(p, np.arange(p.shape[0]), np.ones(p.shape[0]), eps=0.9, min_samples=15)
        # The thesis loop: lower min_samples by one until DBSCAN finds a cluster.
        ms = 15
        while ms > 1 and (dbscan_labels(p, 0.9, ms) < 0).all():
            ms -= 1
        assert res.min_samples_used == ms, trial
        assert np.array_equal(res.labels, dbscan_labels(p, 0.9, ms))
        assert len(res.clusters) >= 1
        assert ms == neighbour_counts(p, 0.9).max() or ms == 15


def test_fallback_respects_floor_and_can_be_disabled():
    p = np.array([[0.0, 0.0], [5.0, 5.0], [10.0, 0.0]])
    res = cluster_matches(p, [0, 1, 2], [1, 1, 1], eps=0.9, min_samples=15, min_samples_floor=2)
    assert res.min_samples_used == 2 and res.clusters == []
    res1 = cluster_matches(p, [0, 1, 2], [1, 1, 1], eps=0.9, min_samples=15)
    assert res1.min_samples_used == 1 and len(res1.clusters) == 3
    off = cluster_matches(p, [0, 1, 2], [1, 1, 1], eps=0.9, min_samples=15, lower_min_samples=False)
    assert off.min_samples_used == 15 and off.clusters == []
    empty = cluster_matches(np.zeros((0, 2)), [], [], eps=0.9, min_samples=15)
    assert empty.clusters == [] and empty.largest() is None
    assert thesis_initial_pose(empty, []) is None


def test_yaw_from_rotation_is_exact_without_noise():
    rng = np.random.default_rng(4)
    yaw_ref = 2.7  # robot yaw in map at the reference time (unknown to VPR)
    odom_ref = -1.1  # odometry yaw at the reference time (any offset from map)
    # 18 queries during one turn; each query sees the database image taken facing the same
    # way (db_yaw = robot yaw in map when the query was taken).
    spin = np.linspace(0.0, 2 * math.pi, 18, endpoint=False) + 0.05 * rng.standard_normal(18)
    odom_q = wrap_angle(odom_ref + spin)
    db_yaw = wrap_angle(yaw_ref + spin)
    per = yaws_from_rotation(db_yaw, odom_q, odom_ref)
    np.testing.assert_allclose(angle_diff(per, yaw_ref), 0.0, atol=1e-12)
    assert float(angle_diff(yaw_from_rotation(db_yaw, odom_q, odom_ref), yaw_ref)) == pytest.approx(
        0.0, abs=1e-12
    )
    # The thesis yaw (circular mean of db yaws over a full turn) carries no information.
    p = np.tile([[3.0, 4.0]], (18, 1)) + 0.01 * rng.standard_normal((18, 2))
    res = cluster_matches(p, np.arange(18), np.ones(18), eps=0.9, min_samples=15)
    hyp = hypotheses(res, per, top_k=3)
    assert len(hyp) == 1 and hyp[0].weight == pytest.approx(1.0)
    assert float(angle_diff(hyp[0].yaw, yaw_ref)) == pytest.approx(0.0, abs=1e-12)
    assert hyp[0].yaw_std == pytest.approx(0.0, abs=1e-5)
    x, y, _ = thesis_initial_pose(res, db_yaw)
    assert (x, y) == pytest.approx((3.0, 4.0), abs=0.01)


def test_hypotheses_weights_follow_votes():
    rng = np.random.default_rng(5)
    p = np.concatenate(
        [
            blobs(rng, np.array([[0.0, 0.0]]), [30], 0.1),
            blobs(rng, np.array([[6.0, 0.0]]), [10], 0.1),
            blobs(rng, np.array([[0.0, 6.0]]), [5], 0.1),
        ]
    )
    qi = np.concatenate([np.arange(30) % 10, np.arange(10) % 5, np.arange(5)])
    yaw = np.concatenate([np.full(30, 0.5), np.full(10, -1.0), np.full(5, 3.0)])
    res = cluster_matches(p, qi, np.ones(45), eps=0.9, min_samples=4)
    hyp = hypotheses(res, yaw, top_k=2)
    assert [h.votes for h in hyp] == [30, 10]
    assert [h.weight for h in hyp] == pytest.approx([0.75, 0.25])
    assert hyp[0].yaw == pytest.approx(0.5) and hyp[1].yaw == pytest.approx(-1.0)
    assert hyp[0].as_tuple() == (hyp[0].x, hyp[0].y, hyp[0].yaw, hyp[0].weight)


def test_dict_helpers_for_the_pipeline():
    rng = np.random.default_rng(6)
    yaw_ref, odom_ref = -0.4, 0.9
    spin = np.linspace(0.0, 2 * math.pi, 18, endpoint=False)
    matched = np.column_stack(
        [
            3.0 + 0.05 * rng.standard_normal(18),
            4.0 + 0.05 * rng.standard_normal(18),
            wrap_angle(yaw_ref + spin),
        ]
    )
    res = cluster_matches(matched[:, :2], np.arange(18), np.ones(18), eps=0.9, min_samples=15)
    assert len(res) == 1 and [c.label for c in res] == [0]
    assert res.clusters[0].to_dict()["votes"] == 18
    (h,) = hypotheses_default(res, matched, wrap_angle(odom_ref + spin), odom_ref, top_k=2)
    assert h.weight == 1.0 and float(angle_diff(h.yaw, yaw_ref)) == pytest.approx(0.0, abs=1e-9)
    t = initial_pose_thesis(res, matched)
    assert t is not None and (t.x, t.y) == pytest.approx((3.0, 4.0), abs=0.05)


def test_hypothesis_is_frozen_and_round_trips_through_its_dict():
    import dataclasses as dc

    from vprtool.core.clustering import Hypothesis

    h = Hypothesis(1.0, 2.0, 0.5, 0.7, 3, 12, 9, 0.1, (0.5, 1.5, 1.5, 2.5))
    assert (h.vpr_x, h.vpr_y, h.vpr_yaw) == (1.0, 2.0, 0.5) and h.kept and h.source == "cluster"
    with pytest.raises(dc.FrozenInstanceError):
        h.x = 3.0  # type: ignore[misc]
    moved = dc.replace(h, x=1.4, scan_score=0.97, kept=False)
    assert (moved.vpr_x, moved.x) == (1.0, 1.4)
    d = moved.to_dict()
    assert d["extent"] == [0.5, 1.5, 1.5, 2.5] and d["scan_score"] == 0.97 and d["kept"] is False
    assert Hypothesis.from_dict({**d, "unknown": 1}) == moved
    found = Hypothesis(0.5, 0.5, 1.0, 0.1, -1, 2, 0, source="matches")
    assert found.vpr_yaw is None and found.vpr_x == 0.5  # retrieval gave no yaw for it
