"""The guards applied to a converged outcome: core/vetoes."""

from __future__ import annotations

from dataclasses import replace

from vprtool.core.outcome import Candidate, decide
from vprtool.core.vetoes import beam_veto, mapped_veto


def test_beam_veto_withholds_an_answer_whose_beams_a_rival_explains_better():
    """procedural 923 pos. 6 (people round the robot), --mode scan: the submap fits a wrong
    room best (0.712 against 0.655) while 40 % of its beams pass through that room's walls;
    the true room explains the beams far better (-0.43 per beam against -2.47)."""
    wrong = Candidate(13.4, 3.5, 2.37, 0.5, None, 0.712, "scan", None, 0.40, None, -2.47)
    true = Candidate(15.1, 8.0, -2.38, 0.5, None, 0.655, "scan", None, 0.08, None, -0.43)
    out = decide([wrong, true], min_fit=0.45, margin=0.03)
    assert out.status == "converged" and out.best is not None and out.best.x == 13.4
    vetoed = beam_veto(out, lead=0.2, fit_trade=4.0)
    assert vetoed.status == "ambiguous" and vetoed.candidates == out.candidates
    assert "contradicted by its beams" in vetoed.reason and "-0.43 per beam against -2.47" in vetoed.reason
    # A rival whose beams are better by less than lead + trade x its fit deficit: kept.
    close = Candidate(15.1, 8.0, -2.38, 0.5, None, 0.655, "scan", None, 0.08, None, -2.1)
    assert beam_veto(decide([wrong, close], min_fit=0.45, margin=0.03), 0.2, 4.0).status == "converged"
    # Off (lead 0), unknown log-likelihoods, or not converged: unchanged.
    assert beam_veto(out, 0.0, 4.0) is out
    plain = decide([replace(wrong, scan_ll=None), true], min_fit=0.45, margin=0.03)
    assert beam_veto(plain, 0.2, 4.0) is plain
    tie = decide([wrong, replace(true, scan_score=0.70)], min_fit=0.45, margin=0.03)
    assert tie.status == "ambiguous" and beam_veto(tie, 0.2, 4.0) is tie


def test_mapped_veto_withholds_a_lead_that_rests_on_unmapped_cells():
    """Held-out procedural 931 pos. 5 (static), --mode scan: a look-alike room fitted the
    submap best (0.958 against the true room's 0.917) because the true room's map lacked part
    of a wall; over the points on mapped cells the two fitted alike (0.960 and 0.957)."""
    wrong = Candidate(12.34, 7.47, -2.29, 0.5, None, 0.958, "scan", mapped_fit=0.960)
    true = Candidate(7.75, 2.65, 0.84, 0.5, None, 0.917, "scan", mapped_fit=0.957)
    out = decide([wrong, true], min_fit=0.45, margin=0.03)
    assert out.status == "converged" and out.best is not None and out.best.x == 12.34
    vetoed = mapped_veto(out, 0.03)
    assert vetoed.status == "ambiguous" and vetoed.candidates == out.candidates
    assert "leads only where the map is blank" in vetoed.reason and "0.957 against 0.960" in vetoed.reason
    # The rival behind by more than the margin on mapped cells too: the answer stands.
    behind = replace(true, mapped_fit=0.92)
    kept = decide([wrong, behind], min_fit=0.45, margin=0.03)
    assert mapped_veto(kept, 0.03) is kept
    # Mapped fits unknown, or not converged: unchanged.
    plain = decide([replace(wrong, mapped_fit=None), true], min_fit=0.45, margin=0.03)
    assert mapped_veto(plain, 0.03) is plain
    tie = decide([wrong, replace(true, scan_score=0.95)], min_fit=0.45, margin=0.03)
    assert tie.status == "ambiguous" and mapped_veto(tie, 0.03) is tie
    # result.json carries it
    assert wrong.to_dict()["mapped_fit"] == 0.960
