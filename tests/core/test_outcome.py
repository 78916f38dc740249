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
