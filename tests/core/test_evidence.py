"""Whole-spin appearance evidence: the hypothesis whose predicted views the spin's images
match scores higher than a look-alike place that matches only some of them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprtool.core.evidence import query_similarity, spin_evidence, view_profiles
from vprtool.core.geometry import wrap_angle


def view_scores(*args, **kw):
    """Per-image view scores (k, q) from a one-column profile."""
    return view_profiles(*args, **kw, bins=1).scores


def spin_agreement(*args, **kw):
    """The appearance score alone (the first half of spin_evidence)."""
    return spin_evidence(view_scores(*args, **kw))[0]


def _db(rng):
    """Database: at each of two rooms' centres, 12 headings; room B looks like room A except
    for 4 headings (a different wall)."""
    poses, desc = [], []
    base = rng.normal(size=(12, 16))
    for cx, differ in ((2.0, ()), (12.0, (0, 1, 2, 3))):
        for k in range(12):
            poses.append((cx, 1.0, wrap_angle(k * math.pi / 6)))
            d = base[k].copy()
            if k in differ:
                d = rng.normal(size=16)
            desc.append(d)
    return np.array(poses), np.array(desc), base


def test_the_true_place_agrees_over_the_whole_spin():
    rng = np.random.default_rng(0)
    db_poses, db_desc, base = _db(rng)
    # the robot spins in room A starting at heading 0.3: query j taken at yaw 0.3 + j*pi/6
    rel = np.array([(0.0, 0.0, j * math.pi / 6) for j in range(12)])
    queries = base + rng.normal(scale=0.05, size=base.shape)  # what room A looks like
    sim = query_similarity(queries, db_desc, "euclidean")
    assert sim.shape == (12, 24) and sim.max(axis=1).tolist() == [1.0] * 12
    cands = np.array([[2.0, 1.0, 0.3], [12.0, 1.0, 0.3], [2.0, 1.0, 0.3 + math.pi]])
    s = spin_agreement(cands, rel, sim, db_poses, radius=1.0, yaw_tol=math.radians(20))
    assert s[0] > 0.95  # every view matches
    assert s[0] - s[1] > 0.25  # the look-alike room lacks 4 of the 12 views
    assert s[2] < 0.5  # the right place facing the wrong way predicts the wrong views


def test_a_place_the_database_never_saw_scores_zero_and_cosine_works():
    rng = np.random.default_rng(1)
    db_poses, db_desc, base = _db(rng)
    rel = np.array([(0.0, 0.0, j * math.pi / 6) for j in range(12)])
    sim = query_similarity(base, db_desc, "cosine")
    s = spin_agreement(
        np.array([[30.0, 30.0, 0.0], [2.0, 1.0, 0.0]]), rel, sim, db_poses, 1.0, math.radians(20)
    )
    assert s[0] == 0.0 and s[1] > 0.95


def _room_b_half_seen() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 12-image spin in room A, and a database in which room B lacks its views 0..5 (the
    mapping tour never looked that way there): ``(query_rel, similarity, db_poses)``."""
    db_poses, db_desc, base = _db(np.random.default_rng(2))
    rel = np.array([(0.0, 0.0, j * math.pi / 6) for j in range(12)])
    sim = query_similarity(base, db_desc, "euclidean")
    keep = ~((db_poses[:, 0] > 10) & (np.arange(len(db_poses)) % 12 < 6))
    return rel, sim[:, keep], db_poses[keep]


def test_coverage_is_the_share_of_the_spin_the_database_saw_from_there():
    rel, sim, db_poses = _room_b_half_seen()
    s, cover = spin_evidence(
        view_scores(
            np.array([[2.0, 1.0, 0.0], [12.0, 1.0, 0.0], [30.0, 0.0, 0.0]]),
            rel,
            sim,
            db_poses,
            1.0,
            math.radians(20),
        )
    )
    np.testing.assert_allclose(cover, [1.0, 0.5, 0.0])
    assert s[0] > 0.95 and s[2] == 0.0


def test_view_scores_mark_unseen_views_and_paired_lead_compares_on_shared_ones():
    from vprtool.core.evidence import paired_lead

    rel, sim, db_poses = _room_b_half_seen()
    cands = np.array([[2.0, 1.0, 0.0], [12.0, 1.0, 0.0]])
    v = view_scores(cands, rel, sim, db_poses, 1.0, math.radians(20))
    assert v.shape == (2, 12)
    assert np.isfinite(v[0]).all() and np.isnan(v[1, :6]).all() and np.isfinite(v[1, 6:]).all()
    s, cover = spin_evidence(v)
    np.testing.assert_allclose(s, np.where(np.isfinite(v), v, 0.0).mean(axis=1))
    np.testing.assert_allclose(cover, [1.0, 0.5])
    a, b, share = paired_lead(v[0], v[1])
    assert share == 0.5  # only views 6..11 exist for both
    assert a == pytest.approx(v[0, 6:].mean()) and b == pytest.approx(v[1, 6:].mean())
    assert paired_lead([np.nan, 1.0], [0.5, np.nan]) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="different spins"):
        paired_lead([1.0], [1.0, 2.0])


def test_verified_views_count_inliers_of_the_predicted_views_only():
    from vprtool.core.evidence import verified_views

    rng = np.random.default_rng(3)
    db_poses, db_desc, base = _db(rng)
    rel = np.array([(0.0, 0.0, j * math.pi / 6) for j in range(12)])
    sim = query_similarity(base, db_desc, "euclidean")
    asked: list[tuple[int, int]] = []
    calls: list[int] = []

    def inliers(pairs: np.ndarray) -> np.ndarray:
        calls.append(len(pairs))
        asked.extend((int(j), int(b)) for j, b in pairs)
        # room A's images (index < 12) verify with 60 inliers when they show the same view
        return np.array([60 if b < 12 and b == j else 6 for j, b in pairs])

    v = verified_views(
        np.array([[2.0, 1.0, 0.0], [12.0, 1.0, 0.0], [40.0, 0.0, 0.0]]),
        rel,
        sim,
        db_poses,
        inliers,
        radius=1.0,
        yaw_tol=math.radians(20),
        queries=4,
        views=1,
        full=30,
    )
    qs = sorted({j for j, _ in asked})
    assert qs == [0, 4, 7, 11]  # 4 queries evenly over the 12-image spin
    assert v.shape == (3, 12)
    # capped at 1; 6/30; NaN: not checked, or no view predicted (candidate 3 stands nowhere seen)
    np.testing.assert_allclose(v[0, qs], 1.0)
    np.testing.assert_allclose(v[1, qs], 0.2)
    assert np.isnan(v[2]).all()
    assert np.isnan(np.delete(v[:2], qs, axis=1)).all()
    assert all(len([a for a in asked if a[0] == j]) == 2 for j in qs)  # one view per candidate with views
    assert calls == [len(asked)] and len(set(asked)) == len(asked)  # all pairs at once, each once
    with pytest.raises(ValueError, match="counts for"):
        verified_views(
            np.array([[2.0, 1.0, 0.0]]), rel, sim, db_poses, lambda pairs: [1], radius=1.0, queries=4
        )


def test_see_through_counts_beams_that_pass_through_the_maps_walls():
    from vprtool.core.evidence import beam_evidence

    def see_through(*args: object) -> np.ndarray:
        return beam_evidence(*args).through  # type: ignore[arg-type]

    from vprtool.core.grid import OccupancyGrid
    from vprtool.core.raycast import raycast

    res = 0.05
    d = np.zeros((120, 160), np.int16)  # 8 m x 6 m room
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    grid = OccupancyGrid(d, res, (0.0, 0.0, 0.0))
    angles = np.linspace(-math.pi, math.pi, 180, endpoint=False)
    pose = np.array([4.0, 3.0, 0.0])
    r = raycast(grid, pose, angles, 20.0)
    assert see_through(grid, pose[None], (0, 0, 0), r, angles, 0.1, 20.0)[0] == 0.0
    # people only shorten beams: still nothing seen through
    short = np.where(np.arange(r.size) % 3 == 0, r * 0.5, r)
    assert see_through(grid, pose[None], (0, 0, 0), short, angles, 0.1, 20.0)[0] == 0.0
    # the same scan placed 1.5 m to the right: its beams to the right pass through the right wall
    moved = see_through(grid, np.array([[5.5, 3.0, 0.0]]), (0, 0, 0), r, angles, 0.1, 20.0)[0]
    assert 0.15 < moved < 0.6
    # beams at or beyond the range limit are not evidence
    assert see_through(grid, pose[None], (0, 0, 0), np.full(180, 20.0), angles, 0.1, 20.0)[0] == 0.0


def test_in_sight_drops_database_images_behind_a_wall():
    from vprtool.core.evidence import in_sight
    from vprtool.core.grid import OccupancyGrid

    res = 0.05
    d = np.zeros((80, 160), np.int16)  # 8 m x 4 m, a wall at x = 4 m splits two rooms
    d[:, 80] = 100
    grid = OccupancyGrid(d, res, (0.0, 0.0, 0.0))
    db = np.array([[3.0, 2.0, 0.0], [5.0, 2.0, 0.0], [3.5, 3.0, 1.0], [7.5, 2.0, 0.0]])
    vis = in_sight(grid, np.array([[3.2, 2.0, 0.0], [4.6, 2.0, 0.0]]), db, 1.5)
    # left place: its own room's two images; right place: only the image in its room
    np.testing.assert_array_equal(vis, [[True, False, True, False], [False, True, False, False]])
    # a predicted view through the wall no longer counts: no view there, not a bad one
    sim = np.array([[0.1, 0.9, 0.0, 0.0]])
    rel = np.zeros((1, 3))
    v = view_scores(np.array([[3.9, 2.0, 0.0]]), rel, sim, db, 1.5, math.radians(30))
    assert v[0, 0] == pytest.approx(0.9)  # the image through the wall scores it
    vis = in_sight(grid, np.array([[3.9, 2.0, 0.0]]), db, 1.5)
    v = view_scores(np.array([[3.9, 2.0, 0.0]]), rel, sim, db, 1.5, math.radians(30), vis)
    assert v[0, 0] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="visible must be"):
        view_scores(np.array([[3.9, 2.0, 0.0]]), rel, sim, db, 1.5, math.radians(30), vis[:, :2])


def _two_rooms_with_a_cabinet(cabinet_x: float) -> np.ndarray:
    """Two rooms side by side, each 3.95 m x 2.9 m inside and 4 m apart; each has a 0.5 m
    cabinet on its back wall, the left one at x = 1.0 m, the right one at ``cabinet_x`` + 4 m."""
    d = np.zeros((60, 161), np.int16)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = d[:, 80] = 100
    res = 0.05
    for x0 in (1.0, 4.0 + cabinet_x):
        c0 = int(x0 / res)
        d[50:59, c0 : c0 + 10] = 100
    return d


def test_beam_evidence_tells_alike_rooms_apart_by_their_furniture_not_twins():
    from vprtool.core.evidence import beam_evidence
    from vprtool.core.grid import OccupancyGrid
    from vprtool.core.raycast import raycast

    def ll(grid: OccupancyGrid, poses: np.ndarray, r: np.ndarray, a: np.ndarray = ANGLES) -> np.ndarray:
        return beam_evidence(grid, poses, (0, 0, 0), r, a, 0.1, 20.0, max_beams=360).ll

    here, there = np.array([2.0, 1.2, 0.3]), np.array([6.0, 1.2, 0.3])
    # the cabinet of the right room stands 0.6 m further along its wall
    grid = OccupancyGrid(_two_rooms_with_a_cabinet(1.6), 0.05, (0.0, 0.0, 0.0))
    r = raycast(grid, here, ANGLES, 20.0)
    both = ll(grid, np.array([here, there]), r)
    assert both[0] - both[1] > 0.3  # per beam: the right room is ruled out
    # twin rooms (cabinets at the same place): the scan cannot tell them apart
    twins = OccupancyGrid(_two_rooms_with_a_cabinet(1.0), 0.05, (0.0, 0.0, 0.0))
    r = raycast(twins, here, ANGLES, 20.0)
    both = ll(twins, np.array([here, there]), r)
    assert abs(both[0] - both[1]) < 0.03
    # people in front of the robot shorten beams: forgiven at the true place, which still
    # loses far less than a pose 0.4 m off does
    crowd = np.where(np.abs(ANGLES) < 0.5, 0.6, r)
    in_crowd = ll(twins, here[None], crowd)[0]
    off = ll(twins, np.array([[2.4, 1.2, 0.3]]), crowd)[0]
    assert both[0] - in_crowd < 0.4 * (both[0] - off)
    # a beam that ends beyond a wall the map has costs more than one stopped short
    one = ANGLES[:1]
    far, near, on = (ll(twins, here[None], r[:1] + d, one)[0] for d in (1.0, -1.0, 0.0))
    assert far < near < on
    # no usable beam: no evidence
    assert ll(twins, here[None], np.full(360, 20.0))[0] == 0.0


ANGLES = np.linspace(-math.pi, math.pi, 360, endpoint=False)


def test_mean_beam_evidence_averages_the_scans_and_keeps_the_first_ones_see_through():
    from vprtool.core.evidence import beam_evidence, mean_beam_evidence
    from vprtool.core.grid import OccupancyGrid
    from vprtool.core.raycast import raycast

    grid = OccupancyGrid(_two_rooms_with_a_cabinet(1.6), 0.05, (0.0, 0.0, 0.0))
    here = np.array([2.0, 1.2, 0.3])
    poses = np.array([here, [6.0, 1.2, 0.3]])
    turned = poses + np.array([0.0, 0.0, 0.5])  # the same places a little later in the turn
    s1 = (raycast(grid, here, ANGLES, 20.0), ANGLES, 0.1, 20.0)
    s2 = (raycast(grid, turned[0], ANGLES, 20.0) + 0.8, ANGLES, 0.1, 20.0)  # every beam too long
    one, two = (beam_evidence(grid, p, (0, 0, 0), *s, max_dist=1.0) for p, s in ((poses, s1), (turned, s2)))
    both = mean_beam_evidence(grid, (0, 0, 0), [(poses, s1), (turned, s2)], max_dist=1.0)
    np.testing.assert_allclose(both.ll, (one.ll + two.ll) / 2)
    np.testing.assert_array_equal(both.through, one.through)  # the first (latest) scan's
    assert two.through[0] > 0.5 and both.through[0] == one.through[0] < 0.05
    none = mean_beam_evidence(grid, (0, 0, 0), [])
    assert none.ll.shape == (0,) and none.through.shape == (0,)


def _near_and_far_db() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Two twin rooms that look exactly alike. The mapping run took room A's pictures 0.1 m
    from its centre, room B's 1.0 m from it; a picture's likeness to what a camera at the
    centre sees falls off with the distance it was taken at (1 - 0.4 d). ``(query_rel,
    similarity, db_poses, centres)`` for a 12-image spin at either centre."""
    poses, sims = [], []
    for cx, off in ((2.0, 0.1), (12.0, 1.0)):
        for k in range(12):
            yaw = wrap_angle(k * math.pi / 6)
            poses.append((cx + off * math.cos(yaw + math.pi), 1.0 + off * math.sin(yaw + math.pi), yaw))
            sims.append(1.0 - 0.4 * off)
    db = np.array(poses)
    rel = np.array([(0.0, 0.0, j * math.pi / 6) for j in range(12)])
    # query j looks like heading j's pictures of either room, by their distance
    sim = np.zeros((12, 24))
    for j in range(12):
        sim[j, j] = sims[j]
        sim[j, 12 + j] = sims[12 + j]
    return rel, sim, db, np.array([[2.0, 1.0, 0.0], [12.0, 1.0, 0.0]])


def test_view_profiles_sort_the_predicted_views_by_the_distance_they_were_taken_at():
    from vprtool.core.evidence import PROFILE_STEP, view_profiles

    rel, sim, db, cands = _near_and_far_db()
    prof = view_profiles(cands, rel, sim, db, 1.5, math.radians(20))
    assert prof.near.shape == (2, 12) and prof.far.shape == (2, 12, 16)
    np.testing.assert_allclose(prof.near[0], 0.1, atol=1e-9)
    np.testing.assert_allclose(prof.near[1], 1.0, atol=1e-9)
    # column 0 is view_scores; room A has nothing taken 0.2 m or farther, room B until 1.0 m
    np.testing.assert_allclose(prof.far[:, :, 0], view_scores(cands, rel, sim, db, 1.5, math.radians(20)))
    np.testing.assert_allclose(prof.far[0, :, 1], 0.96)
    assert np.isnan(prof.far[0, :, 2:]).all()
    b_cols = int(round(1.0 / PROFILE_STEP))
    np.testing.assert_allclose(prof.far[1, :, : b_cols + 1], 0.6)
    assert np.isnan(prof.far[1, :, b_cols + 1 :]).all()
    # nothing in view: NaN everywhere
    none = view_profiles(np.array([[40.0, 40.0, 0.0]]), rel, sim, db, 1.5, math.radians(20))
    assert np.isnan(none.near).all() and np.isnan(none.far).all()
    with pytest.raises(ValueError, match="similarity must be"):
        view_profiles(cands, rel, sim[:, :3], db)


def test_matched_views_compare_twins_on_views_taken_at_like_distances():
    from vprtool.core.evidence import matched_views, paired_lead, view_profiles

    rel, sim, db, cands = _near_and_far_db()
    # The robot stands in room B. Every view agrees with B's prediction as well as its
    # distance allows, yet room A, photographed closer, scores higher on the raw views:
    v = view_scores(cands, rel, sim, db, 1.5, math.radians(20))
    a, b, _ = paired_lead(v[0], v[1])
    assert a - b > 0.3
    # Matched: A's pictures are all nearer than B's nearest minus the slack, so no view of A
    # is comparable; the two rooms cannot be told apart by these pictures (no shared view).
    prof = view_profiles(cands, rel, sim, db, 1.5, math.radians(20))
    va, vb = matched_views(prof.near[0], prof.far[0], prof.near[1], prof.far[1], slack=0.2)
    assert np.isnan(va).all() and np.isfinite(vb).all()
    assert paired_lead(va, vb) == (0.0, 0.0, 0.0)
    # With a slack wider than the gap in distance, A's near views count again.
    va, vb = matched_views(prof.near[0], prof.far[0], prof.near[1], prof.far[1], slack=1.0)
    np.testing.assert_allclose(va, 0.96)
    np.testing.assert_allclose(vb, 0.6)
    # The same place against itself: matched = raw.
    va, vb = matched_views(prof.near[1], prof.far[1], prof.near[1], prof.far[1], slack=0.2)
    np.testing.assert_allclose(va, v[1]) and np.testing.assert_allclose(vb, v[1])
    with pytest.raises(ValueError, match="different shapes"):
        matched_views(prof.near[0], prof.far[0], prof.near[1][:3], prof.far[1][:3], 0.2)
