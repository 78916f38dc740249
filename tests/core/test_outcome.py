"""The honest outcome: converged only when one place beats every other by a margin."""

from __future__ import annotations

import math

import pytest

from vprtool.core.outcome import Candidate, decide, merge_modes


def cand(x, y, yaw=0.0, scan=0.99, app=None, w=0.5, src="cluster"):
    return Candidate(x, y, yaw, w, app, scan, src)


KW = {"min_fit": 0.9, "scan_margin": 0.02, "appearance_margin": 0.1}


def test_one_clear_winner_converges():
    out = decide([cand(1, 1, scan=0.99), cand(8, 1, scan=0.80)], **KW)
    assert out.status == "converged" and out.best is not None and (out.best.x, out.best.y) == (1, 1)
    assert [c.x for c in out.candidates] == [1, 8]


def test_twins_that_fit_and_look_alike_are_ambiguous():
    out = decide([cand(1, 1, scan=0.99, app=0.8), cand(12, 1, scan=0.985, app=0.75)], **KW)
    assert out.status == "ambiguous" and out.best is None
    assert len(out.candidates) == 2 and "11.0 m away" in out.reason


def test_appearance_breaks_a_geometric_tie_and_can_overrule_the_first_candidate():
    # the filter went to the left twin, but the spin's images agree with the right one
    out = decide([cand(1, 1, scan=0.99, app=0.3, src="filter"), cand(12, 1, scan=0.985, app=0.8)], **KW)
    assert out.status == "converged" and out.best is not None and out.best.x == 12
    # when the geometry clearly decides, appearance does not overrule it
    out = decide([cand(1, 1, scan=0.99, app=0.3), cand(12, 1, scan=0.90, app=0.9)], **KW)
    assert out.status == "converged" and out.best is not None and out.best.x == 1


def test_nothing_fits_is_failed_with_the_candidates_listed():
    out = decide([cand(1, 1, scan=0.85), cand(5, 5, scan=0.7)], **KW)
    assert out.status == "failed" and out.best is None and len(out.candidates) == 2
    assert "0.850 is below 0.900" in out.reason
    assert decide([], **KW).status == "failed"


def test_close_candidates_are_one_mode_and_weights_sum_to_one():
    modes = merge_modes(
        [cand(1, 1, w=0.2), cand(1.3, 1.2, yaw=0.1, w=0.3, scan=0.98), cand(1, 1, yaw=math.pi, w=0.5)]
    )
    assert len(modes) == 2  # same place, opposite heading: two modes
    assert sum(m.weight for m in modes) == pytest.approx(1.0)
    assert modes[0].weight == pytest.approx(0.5) and modes[0].scan_score == 0.99
    # a near-duplicate of the winner does not make the result ambiguous
    assert decide([cand(1, 1), cand(1.2, 1.1, scan=0.985)], **KW).status == "converged"
