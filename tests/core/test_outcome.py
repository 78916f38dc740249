"""The shared converged / ambiguous / failed rule."""

from __future__ import annotations

import math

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
