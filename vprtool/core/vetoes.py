"""Guards applied to a converged outcome after :func:`vprtool.core.outcome.decide`.

Each takes an :class:`~vprtool.core.outcome.Outcome` and returns it unchanged, or withholds
its answer (``ambiguous``, the same candidates, a reason naming the rival) when evidence the
scan fit does not weigh says a rival place is as good:

- :func:`beam_veto`: the ray-cast beam model prefers a rival (a crowd can make a wrong
  place's walls catch the beam end points the likelihood field looks at);
- :func:`mapped_veto`: the answer leads only over scan points on cells the map leaves blank.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from vprtool.core.geometry import yaw_gap
from vprtool.core.outcome import Candidate, Outcome

__all__ = ["beam_veto", "mapped_veto"]


def beam_veto(out: Outcome, lead: float, fit_trade: float = 0.0) -> Outcome:
    """A converged answer withheld when the ray-cast beam model prefers a rival: one whose
    ``scan_ll`` beats the answer's by more than ``lead`` plus ``fit_trade`` times the
    likelihood-field fit by which the answer fits better. The likelihood field looks only at
    beam end points, and a crowd around the robot can make a wrong place's walls catch them;
    the beams that pass through that place's walls (low log-likelihood, high ``see_through``)
    say so. The outcome is then ``ambiguous`` with the same candidates; otherwise (not
    converged, ``lead`` <= 0, or log-likelihoods unknown) it is returned as it is."""
    best = out.best
    if not out.converged or best is None or lead <= 0.0 or best.scan_ll is None:
        return out
    rivals = [c for c in out.candidates if c is not best and c.scan_ll is not None]
    over = [
        r
        for r in rivals
        if float(r.scan_ll or 0.0) - best.scan_ll
        > lead + fit_trade * max(0.0, best.scan_score - r.scan_score)
    ]
    ll = best.scan_ll
    return _withheld(
        out,
        over,
        lambda c: float(c.scan_ll or 0.0),
        "is contradicted by its beams: ray-cast along every beam,",
        lambda r: (
            f"explains the scan better ({float(r.scan_ll or 0.0):.2f} per beam against {ll:.2f}, "
            f"fit {r.scan_score:.3f}; lead allowed {lead:.2f} + {fit_trade:g} x the fit lead)"
        ),
    )


def mapped_veto(out: Outcome, margin: float) -> Outcome:
    """A converged answer withheld when its lead rests on where the map is blank: a rival
    whose scan fit over the points that fall on mapped cells (``mapped_fit``) comes within
    ``margin`` of the answer's. A room the mapping run saw only in part loses fit at its true
    pose for every point on a wall the map lacks, and a look-alike room mapped whole can then
    lead by more than the margin on the full fit while leading on nothing the map knows. The
    outcome is then ``ambiguous`` with the same candidates; otherwise (not converged, or
    mapped fits unknown) it is returned as it is."""
    best = out.best
    if not out.converged or best is None or best.mapped_fit is None or not math.isfinite(best.mapped_fit):
        return out
    close = [
        c
        for c in out.candidates
        if c is not best
        and c.mapped_fit is not None
        and math.isfinite(c.mapped_fit)
        and c.mapped_fit >= best.mapped_fit - margin
    ]
    mine = best.mapped_fit
    return _withheld(
        out,
        close,
        lambda c: float(c.mapped_fit or 0.0),
        "leads only where the map is blank: over the scan points on mapped cells,",
        lambda r: f"fits as well ({float(r.mapped_fit or 0.0):.3f} against {mine:.3f}, within {margin:g})",
    )


def _withheld(
    out: Outcome,
    rivals: list[Candidate],
    key: Callable[[Candidate], float],
    head: str,
    tail: Callable[[Candidate], str],
) -> Outcome:
    """``out`` as it is when no rival objects; else its answer withheld for the strongest of
    ``rivals`` by ``key``: ``ambiguous``, the same candidates, and the reason "the best fit
    (f) <head> a place <d> m and <a> deg away <tail(rival)>"."""
    best = out.best
    if not rivals or best is None:
        return out
    rival = max(rivals, key=key)
    gap = math.hypot(rival.x - best.x, rival.y - best.y)
    deg = math.degrees(yaw_gap(rival.yaw, best.yaw))
    return Outcome(
        "ambiguous",
        best,
        out.candidates,
        f"the best fit ({best.scan_score:.3f}) {head} a place {gap:.2f} m and {deg:.0f} deg away {tail(rival)}",
    )
