"""The shared converged / ambiguous / failed rule."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from vprtool.core.outcome import Candidate, decide, merge_modes, normalise_weights


def cand(x: float, y: float, yaw: float, score: float, weight: float = 1.0) -> Candidate:
    return Candidate(x, y, yaw, weight, None, score, "scan")


def test_one_clear_place_converges_and_weights_sum_to_one() -> None:
    out = decide([cand(1, 2, 0.1, 0.9, 3), cand(8, 2, 0.0, 0.6, 1)], min_fit=0.5, margin=0.1)
    assert out.status == "converged" and out.converged
    assert out.best is not None and (out.best.x, out.best.y) == (1, 2)
    assert [c.scan_score for c in out.candidates] == [0.9, 0.6]
    assert math.isclose(sum(c.weight for c in out.candidates), 1.0)
    assert math.isclose(out.candidates[0].weight, 0.75)


def test_two_places_within_the_margin_are_ambiguous() -> None:
    out = decide([cand(0, 0, 0, 0.80), cand(10, 0, math.pi, 0.78)], min_fit=0.5, margin=0.05)
    assert out.status == "ambiguous" and not out.converged
    assert out.best is not None and out.best.scan_score == 0.80
    assert "10.00 m" in out.reason
    # just outside the margin it converges
    assert decide([cand(0, 0, 0, 0.80), cand(10, 0, 0, 0.74)], min_fit=0.5, margin=0.05).status == "converged"


def test_a_near_duplicate_is_merged_not_counted_as_a_rival() -> None:
    # 0.3 m and 5 degrees apart: the same peak twice
    out = decide([cand(0, 0, 0, 0.80), cand(0.3, 0, math.radians(5), 0.79)], min_fit=0.5, margin=0.05)
    assert out.status == "converged" and len(out.candidates) == 1
    assert math.isclose(out.candidates[0].weight, 1.0)


def test_same_position_reversed_yaw_is_a_distinct_mode() -> None:
    modes = merge_modes([cand(0, 0, 0, 0.8), cand(0, 0, math.pi, 0.8)], 1.0, math.radians(30))
    assert len(modes) == 2
    assert (
        decide([cand(0, 0, 0, 0.8), cand(0, 0, math.pi, 0.8)], min_fit=0.5, margin=0.01).status == "ambiguous"
    )


def test_a_poor_best_fit_fails_and_no_candidate_fails() -> None:
    out = decide([cand(0, 0, 0, 0.3)], min_fit=0.5, margin=0.05)
    assert out.status == "failed" and out.best is not None and "below min_fit" in out.reason
    empty = decide([], min_fit=0.5, margin=0.05)
    assert empty.status == "failed" and empty.best is None and empty.candidates == ()


def test_weights_normalise_and_bad_parameters_raise() -> None:
    assert [c.weight for c in normalise_weights([cand(0, 0, 0, 1, 0), cand(5, 0, 0, 1, 0)])] == [0.5, 0.5]
    with pytest.raises(ValueError):
        decide([cand(0, 0, 0, 1)], min_fit=0.5, margin=-0.1)
    d = cand(1, 2, 3, 0.5).to_dict()
    assert d["appearance_score"] is None and d["source"] == "scan" and d["scan_score"] == 0.5


# --- with appearance evidence (VPR)
def vcand(x, y, yaw=0.0, scan=0.99, app=None, w=0.5, src="cluster"):
    return Candidate(x, y, yaw, w, app, scan, src)


KW = {"min_fit": 0.9, "margin": 0.02, "appearance_min": 0.65, "appearance_lead": 0.15}


def test_vpr_one_clear_winner_converges():
    out = decide([vcand(1, 1, scan=0.99), vcand(8, 1, scan=0.80)], **KW)
    assert out.status == "converged" and out.best is not None and (out.best.x, out.best.y) == (1, 1)
    assert [c.x for c in out.candidates] == [1, 8]


def test_vpr_twins_that_fit_and_look_alike_are_ambiguous():
    out = decide([vcand(1, 1, scan=0.99, app=0.8), vcand(12, 1, scan=0.985, app=0.75)], **KW)
    assert out.status == "ambiguous" and not out.converged
    assert len(out.candidates) == 2 and "11.00 m" in out.reason and "do not tell them apart" in out.reason


def test_vpr_appearance_breaks_a_geometric_tie_and_can_overrule_the_first_candidate():
    # the filter went to the left twin, but the spin's images agree with the right one
    out = decide([vcand(1, 1, scan=0.99, app=0.3, src="filter"), vcand(12, 1, scan=0.985, app=0.8)], **KW)
    assert out.status == "converged" and out.best is not None and out.best.x == 12
    # when the geometry clearly decides, appearance does not overrule it
    out = decide([vcand(1, 1, scan=0.99, app=0.3), vcand(12, 1, scan=0.90, app=0.9)], **KW)
    assert out.status == "converged" and out.best is not None and out.best.x == 1


def test_vpr_a_weak_or_close_appearance_lead_stays_ambiguous():
    # the best-looking twin scores too low to be trusted (look-alike rooms also look alike)
    assert decide([vcand(1, 1, app=0.55), vcand(12, 1, app=0.2)], **KW).status == "ambiguous"
    # high, but not clearly ahead of the rival
    assert decide([vcand(1, 1, app=0.80), vcand(12, 1, app=0.70)], **KW).status == "ambiguous"
    assert decide([vcand(1, 1, app=0.80), vcand(12, 1, app=0.64)], **KW).status == "converged"


def test_vpr_nothing_fits_is_failed_with_the_candidates_listed():
    out = decide([vcand(1, 1, scan=0.85), vcand(5, 5, scan=0.7)], **KW)
    assert out.status == "failed" and len(out.candidates) == 2
    assert "0.850 is below min_fit 0.900" in out.reason
    assert decide([], **KW).status == "failed"


def test_vpr_close_candidates_are_one_mode_and_weights_sum_to_one():
    modes = normalise_weights(
        merge_modes(
            [vcand(1, 1, w=0.2), vcand(1.3, 1.2, yaw=0.1, w=0.3, scan=0.98), vcand(1, 1, yaw=math.pi, w=0.5)],
            1.0,
            math.radians(30),
        )
    )
    assert len(modes) == 2  # same place, opposite heading: two modes
    assert sum(m.weight for m in modes) == pytest.approx(1.0)
    assert modes[0].weight == pytest.approx(0.5) and modes[0].scan_score == 0.99
    # a near-duplicate of the winner does not make the result ambiguous
    assert decide([vcand(1, 1), vcand(1.2, 1.1, scan=0.985)], **KW).status == "converged"


def test_vpr_a_rival_the_database_barely_saw_keeps_the_tie_when_coverage_is_required():
    """A low appearance score for want of database views is no evidence against a place."""
    lead = [
        Candidate(1, 1, 0.0, 0.5, 0.85, 0.99, "filter", 1.0),
        Candidate(12, 1, 0.0, 0.5, 0.2, 0.99, "scan", 0.25),
    ]
    assert decide(lead, **KW).status == "converged"  # coverage not asked for: as before
    out = decide(lead, **KW, coverage_min=0.5)
    assert out.status == "ambiguous" and "few views from 1 of them" in out.reason
    well_seen = [lead[0], Candidate(12, 1, 0.0, 0.5, 0.2, 0.99, "scan", 0.75)]
    assert decide(well_seen, **KW, coverage_min=0.5).status == "converged"
    # unknown coverage (older result files, scan mode) does not block
    unknown = [lead[0], Candidate(12, 1, 0.0, 0.5, 0.2, 0.99, "scan")]
    assert decide(unknown, **KW, coverage_min=0.5).status == "converged"
    assert lead[1].to_dict()["appearance_coverage"] == 0.25


def test_a_place_whose_scan_passes_through_walls_cannot_be_the_answer():
    seen = [
        Candidate(1, 1, 0.0, 0.5, None, 0.99, "filter", None, 0.4),
        Candidate(9, 1, 0.0, 0.5, None, 0.95, "scan", None, 0.02),
    ]
    out = decide(seen, min_fit=0.9, margin=0.02, max_see_through=0.15)
    assert out.status == "converged" and out.best is not None and out.best.x == 9
    assert [c.x for c in out.candidates] == [9, 1]  # the contradicted place is still listed
    assert decide(seen, min_fit=0.9, margin=0.02).best.x == 1  # off by default
    both = [seen[0], Candidate(9, 1, 0.0, 0.5, None, 0.95, "scan", None, 0.3)]
    out = decide(both, min_fit=0.9, margin=0.02, max_see_through=0.15)
    assert (
        out.status == "failed"
        and "passes through the map's walls" in out.reason
        and "right map" not in out.reason
    )


def _viewed(x: float, app: float, views: list[float], yaw: float = 0.0) -> Candidate:
    return Candidate(x, 1, yaw, 0.5, app, 0.99, "scan", None, None, tuple(views))


NAN = math.nan


def test_vpr_tied_places_are_compared_on_the_views_both_have():
    """Views the database lacks for one place neither rule it out nor count against it."""
    # The true place looks right on all 8 views; the rival has views for the last 6 only,
    # where it looks clearly worse: the images decide (its missing views are not needed).
    true = _viewed(1, 0.8, [0.8] * 8)
    rival = _viewed(12, 0.3, [NAN, NAN] + [0.4] * 6)
    out = decide([true, rival], **KW, coverage_min=0.5)
    assert out.status == "converged" and out.best is not None and out.best.x == 1
    assert "at least 0.80 against at most 0.40 on the views both places have" in out.reason
    # The same rival, but on its 6 views it looks just as right: ambiguous, whatever the
    # whole-spin means (0.8 against 0.6) say.
    twin = _viewed(12, 0.6, [NAN, NAN] + [0.8] * 6)
    out = decide([true, twin], **KW, coverage_min=0.5)
    assert out.status == "ambiguous" and "do not tell them apart (0.80 against 0.80" in out.reason
    # Too few shared views (2 of 8 < coverage_min): no comparison, ambiguous, and it says why.
    thin = _viewed(12, 0.1, [NAN] * 6 + [0.1, 0.1])
    out = decide([true, thin], **KW, coverage_min=0.5)
    assert out.status == "ambiguous" and "for only 25 % of the spin (need 50 %" in out.reason
    assert out.best is not None and out.best.to_dict()["view_scores"] == [0.8] * 8
    assert thin.to_dict()["view_scores"] == [None] * 6 + [0.1, 0.1]


def test_vpr_the_answer_must_beat_every_tied_place_not_only_the_runner_up():
    a = _viewed(1, 0.7, [0.7] * 8)
    b = _viewed(12, 0.4, [0.4] * 8)
    # c has a lower whole-spin score (fewer views) but on the views it shares with a it is as good
    c = _viewed(24, 0.35, [NAN] * 4 + [0.7] * 4)
    assert decide([a, b], **KW, coverage_min=0.5).status == "converged"
    out = decide([a, b, c], **KW, coverage_min=0.5)
    assert out.status == "ambiguous"
    # a later place in the appearance order can be the answer when it beats every other one
    low = _viewed(30, 0.65, [0.2] * 8)
    out = decide([low, _viewed(2, 0.6, [0.9] * 8), _viewed(40, 0.2, [0.2] * 8)], **KW, coverage_min=0.5)
    assert out.status == "converged" and out.best is not None and out.best.x == 2


def test_vpr_a_place_the_scan_prefers_is_overruled_only_by_clearer_images():
    looks = Candidate(1, 1, 0.0, 0.5, 0.7, 0.96, "scan", None, None, (0.7,) * 8)
    fits = Candidate(5, 1, 0.0, 0.5, 0.5, 0.99, "scan", None, None, (0.5,) * 8)  # 0.03 better fit
    kw = {"min_fit": 0.9, "margin": 0.04, "appearance_min": 0.5, "appearance_lead": 0.15, "coverage_min": 0.5}
    assert decide([looks, fits], **kw).status == "converged"  # fit not weighed: a 0.2 lead suffices
    out = decide([looks, fits], **kw, fit_trade=4.0)  # needs 0.15 + 4 x 0.03 = 0.27
    assert out.status == "ambiguous"
    # the place that fits better needs only the plain lead
    fits_looks = Candidate(5, 1, 0.0, 0.5, 0.9, 0.99, "scan", None, None, (0.9,) * 8)
    out = decide([looks, fits_looks], **kw, fit_trade=4.0)
    assert out.status == "converged" and out.best is not None and out.best.x == 5


def _beamed(x: float, ll: float | None, views: float = 0.6, fit: float = 0.99) -> Candidate:
    return Candidate(x, 1, 0.0, 0.5, views, fit, "scan", None, None, (views,) * 8, ll)


def test_a_tied_place_the_beam_model_rules_out_leaves_the_others_to_decide():
    kw = {"min_fit": 0.9, "margin": 0.04, "appearance_min": 0.5, "appearance_lead": 0.2, "coverage_min": 0.5}
    # three rooms tie on the likelihood field and look alike; along the beams one fits clearly
    # better than both others (and it is not the one with the best likelihood-field fit)
    rooms = [_beamed(1, 0.40, fit=0.985), _beamed(6, 0.05), _beamed(11, -0.2, fit=0.98)]
    assert decide(rooms, **kw).status == "ambiguous"  # off by default: the rule as before
    out = decide(rooms, **kw, scan_lead=0.3)
    assert out.status == "converged" and out.best is not None and out.best.x == 1
    assert "rules out the others (log-likelihood 0.40 per beam against at most 0.05" in out.reason
    assert out.candidates[0] is out.best and len(out.candidates) == 3
    # within the lead of each other: both stay tied, and then the images decide between them
    near = [_beamed(1, 0.40, 0.9), _beamed(6, 0.2, 0.4), _beamed(11, -0.5, 0.95)]
    out = decide(near, **kw, scan_lead=0.3)
    assert (
        out.status == "converged" and out.best is not None and out.best.x == 1
    )  # room 11 looked best, ruled out
    assert "2 places fit alike" in out.reason and "the spin's images pick this one" in out.reason
    near[1] = _beamed(6, 0.2, 0.85)
    assert decide(near, **kw, scan_lead=0.3).status == "ambiguous"
    # twins: equal along the beams too
    assert decide([_beamed(1, 0.4), _beamed(6, 0.38)], **kw, scan_lead=0.3).status == "ambiguous"
    # one place without the beam evidence: the scan cannot rule on them, the rule as before
    assert decide([_beamed(1, 0.4), _beamed(6, None)], **kw, scan_lead=0.3).status == "ambiguous"
    # a scan the map explains poorly everywhere rules on nothing
    poor = [_beamed(1, -0.2), _beamed(6, -1.3)]
    assert decide(poor, **kw, scan_lead=0.3).status == "converged"
    assert decide(poor, **kw, scan_lead=0.3, beam_min=0.5).status == "ambiguous"
    # a place that fits clearly better on the likelihood field is ruled out only by a larger
    # beam lead: fit_trade x its better fit (here 4 x 0.02 = 0.08 more)
    fits = [_beamed(1, 0.65, fit=0.97), _beamed(6, 0.40, fit=0.99)]
    assert decide(fits, **kw, scan_lead=0.2).status == "converged"
    assert decide(fits, **kw, scan_lead=0.2, fit_trade=4.0).status == "ambiguous"
    # the images overrule a place the beams prefer only with a larger lead: beam_trade x d
    beams = [_beamed(1, 0.9, 0.85), _beamed(6, 1.05, 0.6)]  # lead 0.25 on looks, 0.15 behind on beams
    assert decide(beams, **kw, scan_lead=0.3).status == "converged"
    out = decide(beams, **kw, scan_lead=0.3, beam_trade=2.0)  # needs 0.2 + 2 x 0.15 = 0.5
    assert out.status == "ambiguous" and "do not tell them apart" in out.reason
    # the candidate's beam score is written to result.json
    assert rooms[0].to_dict()["scan_ll"] == 0.40


def test_beam_keeps_is_the_rule_the_judge_and_decide_share():
    from vprtool.core.outcome import beam_keeps

    fits, lls = [0.99, 0.99, 0.97], [0.9, 0.6, 0.8]
    assert beam_keeps(fits, lls, 0.2, 0.0, 0.5) == [True, False, True]
    assert beam_keeps(fits, lls, 0.0, 0.0, 0.5) == [True, True, True]  # off
    assert beam_keeps(fits, lls, 0.2, 0.0, 0.95) == [True, True, True]  # the best explains its beams poorly
    # the second fits better than the best-on-beams by 0.02: it needs 4 x 0.02 more to be ruled out
    assert beam_keeps([0.97, 0.99], [0.9, 0.65], 0.2, 4.0, 0.5) == [True, True]
    assert beam_keeps([0.97, 0.99], [0.9, 0.6], 0.2, 4.0, 0.5) == [True, False]


def test_a_scan_the_map_explains_poorly_widens_the_tie() -> None:
    from vprtool.core.outcome import tie_margin

    kw = {"min_fit": 0.85, "margin": 0.04, "appearance_min": 0.5, "appearance_lead": 0.2, "coverage_min": 0.4}
    weak = {"weak_beams": -0.2, "weak_margin": 0.1}
    # a crowd: the best place leads the next distinct one by 0.06 on the fit, but explains its
    # beams poorly (-1.4 per beam); the images cannot tell the two apart
    best = _beamed(1, -1.4, 0.46, fit=0.927)
    other = _beamed(6, None, 0.27, fit=0.863)
    assert decide([best, other], **kw).status == "converged"  # off by default: the rule as before
    out = decide([best, other], **kw, **weak)
    assert out.status == "ambiguous" and out.best is not None and out.best.x == 1
    assert "the tie widened to 0.100" in out.reason and "-1.40 per beam, below -0.20" in out.reason
    # beams the map explains well: the same 0.06 lead names the place
    assert decide([_beamed(1, 0.9, 0.46, fit=0.927), other], **kw, **weak).status == "converged"
    # beyond the wider margin the best place is still the answer
    assert decide([best, _beamed(6, None, 0.27, fit=0.82)], **kw, **weak).status == "converged"
    # widened, the images can still name it when they are clear (and say nothing of widening)
    clear = [_beamed(1, -1.4, 0.8, fit=0.927), _beamed(6, -1.9, 0.3, fit=0.863)]
    out = decide(clear, **kw, **weak)
    assert out.status == "converged" and out.best is not None and out.best.x == 1
    assert "widened" not in out.reason and "images pick this one" in out.reason
    # the margin itself
    assert tie_margin(0.04, -1.4, -0.2, 0.1) == 0.1
    assert tie_margin(0.04, 0.3, -0.2, 0.1) == 0.04
    assert tie_margin(0.04, None, -0.2, 0.1) == 0.04  # unknown beams: as before
    assert tie_margin(0.04, -1.4, -0.2, 0.0) == 0.04  # never narrower than margin


def _profiled(x: float, views: list[list[tuple[float, float]]], yaw: float = 0.0) -> Candidate:
    """A tied place with, per spin image, its predicted database views as (distance m,
    score): the view profile of evidence.view_profiles, built by hand."""
    near = tuple(min(d for d, _ in v) if v else NAN for v in views)
    far = tuple(
        tuple(max((sc for d, sc in v if d >= b * 0.1 - 1e-9), default=NAN) for b in range(16)) for v in views
    )
    raw = tuple(far_q[0] for far_q in far)
    app = sum(r for r in raw if math.isfinite(r)) / len(raw)
    return Candidate(x, 1, yaw, 0.5, app, 0.99, "scan", 1.0, None, raw, None, near, far)


def test_vpr_twins_photographed_nearer_do_not_win_for_it():
    """Exact twin rooms (held-out procedural 922): the mapping run took most of the wrong
    room's pictures 0.1 m from where it predicts the robot and the true room's 1 m away, so
    the wrong room's views look more alike (0.95 against 0.6) for that alone. On the views
    taken at like distances (here both rooms have some at 1 m) they are the same room:
    ambiguous, never the nearer-photographed twin."""
    twin = _profiled(1, [[(0.1, 0.95), (1.0, 0.6)]] * 5 + [[(0.1, 0.95)]] * 3)
    true = _profiled(12, [[(1.0, 0.6)]] * 8)
    raw = [replace(c, view_near=None, view_far=None) for c in (twin, true)]
    out = decide(raw, **KW, coverage_min=0.5)
    assert out.status == "converged" and out.best is not None and out.best.x == 1  # the old, wrong answer
    out = decide([twin, true], **KW, coverage_min=0.5)
    assert out.status == "ambiguous", out.reason
    assert "do not tell them apart (0.60 against 0.60 on the views both have at like distances" in out.reason
    # A slack as wide as the gap in distance compares the near views again: the old answer.
    out = decide([twin, true], **KW, coverage_min=0.5, view_match_slack=1.0)
    assert out.status == "converged" and out.best is not None and out.best.x == 1
    # Rooms that look different, photographed at like distances, are still told apart.
    other = _profiled(12, [[(0.2, 0.3)]] * 8)
    out = decide([_profiled(1, [[(0.1, 0.9)]] * 8), other], **KW, coverage_min=0.5)
    assert out.status == "converged" and out.best is not None and out.best.x == 1
    assert (
        "at least 0.90 against at most 0.30 on the views both places have, and on those taken at like"
        in out.reason
    )
    # The other way round (held-out procedural 901): the true room's views are nearer and it
    # wins on all of them, the twin wins on those at like distances; the two comparisons
    # disagree, so neither is named.
    near_true = _profiled(1, [[(0.7, 0.9), (0.9, 0.4)]] * 8)
    far_twin = _profiled(12, [[(1.0, 0.7)]] * 8)
    out = decide([near_true, far_twin], **KW, coverage_min=0.5)
    assert (
        out.status == "ambiguous"
        and "(0.40 against 0.70 on the views both have at like distances" in out.reason
    )
    out = decide([far_twin, near_true], **KW, coverage_min=0.5)
    assert out.status == "ambiguous"
    # Too few views at like distances (under coverage_min of the spin; held-out procedural
    # 926): if the better-looking place's views were taken nearer, its lead may be nothing
    # but that, so no answer, and the reason says why ...
    far_rival = _profiled(12, [[(1.2, 0.3)]] * 8)
    out = decide([_profiled(1, [[(0.1, 0.9)]] * 8), far_rival], **KW, coverage_min=0.5)
    assert out.status == "ambiguous" and "views were taken nearer to it than a rival's" in out.reason
    assert "cover only 0 % of the spin (need 50 %)" in out.reason
    # ... if they were taken farther, its lead is no artefact of that: compared on all views.
    out = decide(
        [_profiled(1, [[(1.2, 0.9)]] * 8), _profiled(12, [[(0.1, 0.3)]] * 8)], **KW, coverage_min=0.5
    )
    assert out.status == "converged" and out.best is not None and out.best.x == 1
    assert "against at most 0.30 on the views both places have)" in out.reason
    # The profile stays out of result.json and out of equality.
    assert "view_near" not in twin.to_dict() and "view_far" not in twin.to_dict()
    assert twin == replace(twin, view_near=None, view_far=None)


def test_a_beam_ruling_the_images_clearly_contradict_is_ambiguous():
    """Held-out procedural 928 pos. 1 (dynamic): people round the robot made a wrong room
    explain the beams best (0.90 per beam against 0.44 for the true room), while the spin's
    images favoured the true room by 0.3 and more. Beams and images disagree: no answer."""
    wrong = Candidate(12.6, 1.2, 2.66, 0.5, 0.26, 0.991, "scan", 1.0, 0.02, (0.26,) * 8, 0.90)
    true = Candidate(16.6, 1.2, 2.64, 0.5, 0.58, 0.990, "scan", 1.0, 0.09, (0.58,) * 8, 0.44)
    kw = {**KW, "coverage_min": 0.4, "scan_lead": 0.2, "beam_min": 0.7, "appearance_min": 0.5}
    out = decide([wrong, true], **kw)
    assert out.status == "converged" and out.best is not None and out.best.x == 12.6  # off by default
    out = decide([wrong, true], **kw, beam_contradict=0.3)
    assert out.status == "ambiguous" and out.best is not None and out.best.x == 12.6
    assert "the beams pick one place (log-likelihood 0.90 per beam against 0.44)" in out.reason
    assert "images pick another (0.58 against 0.26" in out.reason
    # A smaller disagreement, or a rival under appearance_min, leaves the beams' ruling.
    mild = replace(true, view_scores=(0.5,) * 8)
    assert decide([wrong, mild], **kw, beam_contradict=0.3).status == "converged"
    dim = replace(wrong, view_scores=(0.0,) * 8)
    low = replace(true, view_scores=(0.45,) * 8)
    assert decide([dim, low], **kw, beam_contradict=0.3).status == "converged"


def test_weak_beams_also_spare_the_images_the_rivals_better_beams() -> None:
    """outcome.weak_beam_trade: when the best place explains its beams poorly (the tie is
    widened), a rival's slightly better beams are as unsure as a fit lead, so the images pay
    weak_beam_trade for them, not beam_trade (fresh lab 934 position 4: a crowd, the truth
    0.79 against 0.53 on the views, the rival's beams 0.09 per beam better)."""
    kw = {
        "min_fit": 0.85,
        "margin": 0.04,
        "appearance_min": 0.5,
        "appearance_lead": 0.15,
        "coverage_min": 0.4,
        "weak_beams": -0.2,
        "weak_margin": 0.1,
        "beam_trade": 2.0,
    }
    truth, rival = _beamed(1, -0.85, 0.79, fit=0.946), _beamed(6, -0.76, 0.53, fit=0.908)
    out = decide([truth, rival], **kw)  # the lead 0.26 must reach 0.15 + 2 x 0.09 = 0.33
    assert out.status == "ambiguous" and "the tie widened to 0.100" in out.reason
    out = decide([truth, rival], **kw, weak_beam_trade=0.0)
    assert out.status == "converged" and out.best is not None and out.best.x == 1
    assert "images pick this one" in out.reason
    # a scan the map explains well: beam_trade applies as before
    good = [_beamed(1, 0.85, 0.79, fit=0.946), _beamed(6, 0.94, 0.53, fit=0.935)]
    assert decide(good, **kw, weak_beam_trade=0.0).status == "ambiguous"
