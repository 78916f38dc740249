"""The honest outcome of a global relocalization: converged, ambiguous or failed.

Shared by VPR mode (hypotheses from retrieval + clustering, checked against the scan) and scan
mode (poses from global scan matching). Both produce *candidates* — poses in ``map`` with a
scan fit — and the same rule turns them into a status:

1. Candidates closer than ``min_separation_m`` in position **and** ``min_separation_rad`` in
   yaw to a better one are the same place seen twice (a peak of the score is several
   neighbouring poses): they are merged into the better one, adding their weight.
2. ``failed`` when there is no candidate or the best scan fit is below ``min_fit``: the scan
   does not match the map anywhere well enough to name a pose.
3. ``ambiguous`` when the best *other* distinct mode fits within ``margin`` of the best: the
   data cannot tell the places apart (a symmetric corridor, two identical rooms). No answer is
   named; a guess there is a confident wrong answer half the time. The margin widens to
   ``weak_margin`` when the best place explains the scan's beams poorly (:func:`tie_margin`).
4. ``converged`` otherwise: one place fits clearly best.

``scan_score`` is the comparison key (the likelihood-field convergence score in [0, 1] of
:meth:`vprtool.core.sensor.LikelihoodField.score`), so ``min_fit`` and ``margin`` are in
score units. Between places tied on it, ``scan_ll`` (a ray-cast beam model,
:func:`vprtool.core.evidence.beam_evidence`) rules out those whose beams the map explains
clearly worse (``scan_lead``, :func:`beam_keeps`) — the likelihood field forgives furniture
half a metre off, the beam model does not. With a camera, ``appearance_score`` (the whole spin's agreement with the
database views a candidate predicts, :func:`vprtool.core.evidence.spin_evidence`) adds to the
deciding vote between places that the scan cannot tell apart — only when it is clear (a high
score that leads the rivals by a margin), because look-alike rooms also look alike. With
per-image ``view_scores`` the lead is taken pair by pair, on the spin images both places have
database views for, and a rival that fits the scan better needs a larger lead
(``fit_trade``, and ``beam_trade`` for better beams).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.evidence import matched_views, paired_lead
from vprtool.core.geometry import yaw_gap

Status = Literal["converged", "ambiguous", "failed"]

__all__ = [
    "Candidate",
    "Outcome",
    "Status",
    "beam_keeps",
    "decide",
    "merge_modes",
    "normalise_weights",
    "same_mode",
    "tie_margin",
]


@dataclass(frozen=True)
class Candidate:
    """One pose hypothesis of the robot's ``base_link`` in ``map`` (metres, radians).

    ``weight``: its share among the candidates of one outcome (they sum to 1).
    ``appearance_score``: the VPR evidence (None when there is none, e.g. scan mode).
    ``scan_score``: how well the scan fits the map there, in [0, 1] (higher is better).
    ``source``: what produced it (``"vpr"``, ``"scan"``, ``"matches"`` ...).
    ``appearance_coverage``: the share of the spin's images for which the database holds a
    view from this pose (:func:`vprtool.core.evidence.spin_evidence`; None: not known).
    ``see_through``: the share of the scan's beams that pass through the map's walls from
    this pose (:func:`vprtool.core.evidence.beam_evidence`; None: not known).
    ``view_scores``: per spin image, how well it agrees with the view this pose predicts
    (:attr:`vprtool.core.evidence.ViewProfile.scores`, verified where checked; NaN: the database
    has no view from there that way; None: not known). Tied places are compared on the
    images both have views for.
    ``scan_ll``: the scan's mean log-likelihood per beam under a ray-cast beam model
    (:func:`vprtool.core.evidence.beam_evidence`, over the same scans for every candidate
    of one outcome; None: not known). Places the likelihood-field fit ties can differ here.
    ``mapped_fit``: the scan fit over only the scan points that fall on mapped cells
    (:meth:`vprtool.core.sensor.LikelihoodField.score_mapped`; None: not known, or the fit
    that decides is another, e.g. ``--mode scan``'s tracked fit). A place
    whose fit lead comes from points the map has no cell for (a wall the mapping run never
    saw) is not ahead on anything the map knows.
    ``view_near`` / ``view_far``: the same per-image agreement by the distance its database
    views were taken at (:func:`vprtool.core.evidence.view_profiles`: the nearest view's
    distance, and the best score among views at least 0, 0.1, 0.2 ... m away); with them,
    two tied places are compared on views taken at like distances (None: not known; not
    written to result.json).
    """

    x: float
    y: float
    yaw: float
    weight: float
    appearance_score: float | None
    scan_score: float
    source: str = ""
    appearance_coverage: float | None = None
    see_through: float | None = None
    view_scores: tuple[float, ...] | None = None
    scan_ll: float | None = None
    view_near: tuple[float, ...] | None = field(default=None, repr=False, compare=False)
    view_far: tuple[tuple[float, ...], ...] | None = field(default=None, repr=False, compare=False)
    mapped_fit: float | None = None

    @property
    def pose(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, self.yaw], dtype=np.float64)

    def to_dict(self) -> dict[str, float | str | list[float | None] | None]:
        """The result.json form (``x, y, yaw, weight, appearance_score, scan_score, source,
        appearance_coverage, see_through, view_scores, scan_ll, mapped_fit``; a NaN view score
        is null)."""
        return {
            "x": self.x,
            "y": self.y,
            "yaw": self.yaw,
            "weight": self.weight,
            "appearance_score": self.appearance_score,
            "scan_score": self.scan_score,
            "source": self.source,
            "appearance_coverage": self.appearance_coverage,
            "see_through": self.see_through,
            "view_scores": None
            if self.view_scores is None
            else [float(v) if math.isfinite(v) else None for v in self.view_scores],
            "scan_ll": self.scan_ll,
            "mapped_fit": self.mapped_fit,
        }


@dataclass(frozen=True)
class Outcome:
    """The decision: ``status``, the best candidate (None only when there is none), the
    distinct modes best first (weights summing to 1) and a one-line ``reason``."""

    status: Status
    best: Candidate | None
    candidates: tuple[Candidate, ...]
    reason: str

    @property
    def converged(self) -> bool:
        return self.status == "converged"


def normalise_weights(cands: Iterable[Candidate]) -> tuple[Candidate, ...]:
    """The same candidates with weights rescaled to sum to 1 (equal shares when all are 0)."""
    cs = tuple(cands)
    total = sum(max(c.weight, 0.0) for c in cs)
    if not cs:
        return cs
    if total <= 0.0 or not math.isfinite(total):
        return tuple(replace(c, weight=1.0 / len(cs)) for c in cs)
    return tuple(replace(c, weight=max(c.weight, 0.0) / total) for c in cs)


def same_mode(a: ArrayLike, b: ArrayLike, min_separation_m: float, min_separation_rad: float) -> bool:
    """Poses ``a`` and ``b`` (x, y, yaw) are one mode: closer than ``min_separation_m`` (m)
    *and* ``min_separation_rad`` (rad)."""
    p, q = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    return (
        math.hypot(float(p[0] - q[0]), float(p[1] - q[1])) < min_separation_m
        and yaw_gap(float(p[2]), float(q[2])) < min_separation_rad
    )


def merge_modes(
    candidates: Iterable[Candidate], min_separation_m: float, min_separation_rad: float
) -> tuple[Candidate, ...]:
    """Distinct modes, best scan fit first: each candidate within ``min_separation_m`` (m)
    *and* ``min_separation_rad`` (rad) of a better one is absorbed by it (weights add)."""
    ordered = sorted(candidates, key=lambda c: (-c.scan_score, -c.weight))
    modes: list[Candidate] = []
    for c in ordered:
        for i, m in enumerate(modes):
            if same_mode((c.x, c.y, c.yaw), (m.x, m.y, m.yaw), min_separation_m, min_separation_rad):
                modes[i] = replace(m, weight=m.weight + c.weight)
                break
        else:
            modes.append(c)
    return tuple(modes)


def decide(
    candidates: Iterable[Candidate],
    *,
    min_fit: float,
    margin: float,
    appearance_min: float | None = None,
    appearance_lead: float = 0.15,
    min_separation_m: float = 1.0,
    min_separation_rad: float = math.radians(30.0),
    coverage_min: float = 0.0,
    max_see_through: float = 1.0,
    fit_trade: float = 0.0,
    scan_lead: float = 0.0,
    beam_min: float = -math.inf,
    beam_trade: float = 0.0,
    weak_beams: float = -math.inf,
    weak_margin: float = 0.0,
    view_match_slack: float = 0.2,
    beam_contradict: float = 0.0,
    weak_beam_trade: float | None = None,
) -> Outcome:
    """Turn candidates into ``converged`` / ``ambiguous`` / ``failed`` (see the module docstring).

    ``min_fit``: the lowest best ``scan_score`` that names a pose. Modes whose fit is within
    ``margin`` of the best fit are tied on geometry. One tied mode: converged. Several: with
    appearance evidence (``appearance_min`` given and the tied modes scored), the best-looking
    one is the answer when its appearance score is at least ``appearance_min`` and leads every
    other tied mode by ``appearance_lead``, and every tied mode's ``appearance_coverage`` (when
    known) is at least ``coverage_min`` — a rival the database never saw from where it stands
    scores low for want of pictures, not because it looks different; otherwise, and without
    appearance, ambiguous. When every tied mode carries per-image ``view_scores``, the
    comparison is made pair by pair on the spin images both places have database views for
    instead: the answer must score ``appearance_min`` and lead by ``appearance_lead`` against
    each other tied mode on the views they share, and share at least ``coverage_min`` of
    the spin with each (fewer shared views: those two cannot be compared, ambiguous), and
    a rival that fits the scan better by d needs a lead ``fit_trade`` × d larger. A mode
    whose ``see_through`` exceeds ``max_see_through`` is contradicted by the scan (its beams pass through walls the map has there): it is listed
    but can neither be the answer nor tie with it; when every mode is, the run fails (the
    wrong map, most often). With ``scan_lead`` > 0 and every tied mode's ``scan_ll`` known,
    a tied mode whose scan log-likelihood per beam trails the best tied one by more than
    ``scan_lead`` (plus ``fit_trade`` × the likelihood-field fit by which it fits better) is
    ruled out by the scan before the images are asked (one left:
    converged) — provided the best of them explains the beams well (``scan_ll`` at least
    ``beam_min``; a scan the map explains poorly everywhere rules on nothing); in the
    pairwise image comparison a rival whose ``scan_ll`` is better by d then needs a lead
    ``beam_trade`` × d larger. When the best place explains its beams poorly (``scan_ll``
    below ``weak_beams``: people or moved furniture the map lacks fill the scan), fit
    differences are less sure and the tie widens to ``weak_margin`` (:func:`tie_margin`); so
    are beam differences, and the images then pay ``weak_beam_trade`` (None: ``beam_trade``)
    for a rival's better beams.
    When two tied modes both carry ``view_near``/``view_far``, the answer must also win the
    comparison on the views taken at least (the farther of the two nearest) −
    ``view_match_slack`` m from each (:func:`vprtool.core.evidence.matched_views`), for a
    place the mapping run passed closer to looks more alike for that alone (see
    :func:`_pair_leads`). With ``beam_contradict`` > 0, a beam ruling stands only if no tied
    place it ruled out leads the chosen one on appearance by that much (scoring
    ``appearance_min``, on shared views covering ``coverage_min`` of the spin): when beams
    and images clearly disagree, ambiguous. Separations in metres and radians. The returned
    candidates are the distinct modes, best first, weights summing to 1; ``best`` is the first of them (also for ambiguous/failed:
    for plots, never an answer).
    """
    if not math.isfinite(min_fit) or not math.isfinite(margin) or margin < 0:
        raise ValueError("min_fit must be finite and margin finite and >= 0")
    modes = normalise_weights(merge_modes(candidates, min_separation_m, min_separation_rad))
    if not modes:
        return Outcome("failed", None, (), "no candidate pose")
    clear = [m for m in modes if m.see_through is None or m.see_through <= max_see_through]
    if not clear:
        worst = min(float(m.see_through or 0.0) for m in modes)
        return Outcome(
            "failed",
            modes[0],
            modes,
            f"the scan passes through the map's walls from every candidate (at best {100 * worst:.0f} % of its "
            f"beams, more than {100 * max_see_through:.0f} %): is this the map of the building the bag was recorded in?",
        )
    if len(clear) < len(modes):
        modes = (*clear, *[m for m in modes if m not in clear])
    top = modes[0]
    if top.scan_score < min_fit:
        return Outcome(
            "failed",
            top,
            modes,
            f"best scan fit {top.scan_score:.3f} is below min_fit {min_fit:.3f}: the scan matches the map nowhere",
        )
    wide = tie_margin(margin, top.scan_ll, weak_beams, weak_margin)
    note = (
        ""
        if wide == margin
        else f"; the tie widened to {wide:.3f}, for the best place explains the scan's beams poorly "
        f"({float(top.scan_ll or 0.0):.2f} per beam, below {weak_beams:.2f}: people or furniture the map lacks)"
    )
    if wide > margin and weak_beam_trade is not None:
        beam_trade = weak_beam_trade  # a poorly explained scan: its beams' preference is as unsure
    margin = wide

    def settle() -> Outcome:
        tied = [m for m in clear if m.scan_score >= top.scan_score - margin]
        if len(tied) > 1 and all(m.scan_ll is not None for m in tied):
            was_tied = tied
            tied, by_beams = _by_beams(tied, modes, scan_lead, fit_trade, beam_min)
            if by_beams is not None:
                against = (
                    _images_against(by_beams.best, was_tied, beam_contradict, appearance_min, coverage_min)
                    if by_beams.best is not None and appearance_min is not None and beam_contradict > 0.0
                    else None
                )
                if against is None:
                    return by_beams
                assert by_beams.best is not None
                w, (r, sw, sr) = by_beams.best, against
                return _ambiguous_by_look(
                    was_tied,
                    by_beams.candidates,
                    w,
                    r,
                    margin,
                    f"the beams pick one place (log-likelihood {float(w.scan_ll or 0.0):.2f} per beam against "
                    f"{float(r.scan_ll or 0.0):.2f}) while the images pick another ({sr:.2f} against {sw:.2f} on the "
                    f"views both have, at least {beam_contradict:.2f} apart)",
                )
        if len(tied) == 1:
            second = f"; next distinct place {modes[1].scan_score:.3f}" if len(modes) > 1 else ""
            return Outcome("converged", top, modes, f"best scan fit {top.scan_score:.3f}{second}")
        scored = appearance_min is not None and all(m.appearance_score is not None for m in tied)
        if scored and all(m.view_scores is not None for m in tied):
            assert appearance_min is not None
            return _by_paired_views(
                tied,
                modes,
                margin,
                appearance_min,
                appearance_lead,
                coverage_min,
                fit_trade,
                beam_trade,
                view_match_slack,
            )
        if scored:
            by_look = sorted(tied, key=lambda m: -(m.appearance_score or 0.0))
            w, r = by_look[0], by_look[1]
            wa, ra = float(w.appearance_score or 0.0), float(r.appearance_score or 0.0)
            ranked = (w, *[m for m in modes if m is not w])
            assert appearance_min is not None
            thin = [
                m for m in tied if m.appearance_coverage is not None and m.appearance_coverage < coverage_min
            ]
            if wa >= appearance_min and wa - ra >= appearance_lead and not thin:
                return Outcome(
                    "converged",
                    w,
                    ranked,
                    f"{len(tied)} places fit alike (scan {w.scan_score:.3f}); the spin's images pick this one "
                    f"({wa:.2f} against {ra:.2f})",
                )
            why = (
                f"the database holds few views from {len(thin)} of them (coverage below {coverage_min:.2f}; "
                "a mapping run that turns around in those rooms lets the images decide)"
                if thin and wa >= appearance_min and wa - ra >= appearance_lead
                else f"the images do not tell them apart ({wa:.2f} against {ra:.2f})"
            )
            return _ambiguous_by_look(tied, ranked, w, r, margin, why)
        r = tied[1]
        gap = math.hypot(r.x - top.x, r.y - top.y)
        return Outcome(
            "ambiguous",
            top,
            modes,
            f"two places fit alike: {top.scan_score:.3f} and {r.scan_score:.3f} (margin {margin:.3f}), "
            f"{gap:.2f} m and {math.degrees(yaw_gap(r.yaw, top.yaw)):.0f} deg apart",
        )

    out = settle()
    return replace(out, reason=out.reason + note) if note and out.status == "ambiguous" else out


def tie_margin(margin: float, best_ll: float | None, weak_beams: float, weak_margin: float) -> float:
    """The scan-fit margin within which places are tied: ``margin``, or ``weak_margin`` if
    larger when the best place's beam log-likelihood per beam ``best_ll`` (None: not known)
    is below ``weak_beams`` — a scan the map explains poorly there (a crowd, moved
    furniture) makes a small fit lead a weak reason to name one place over another."""
    if best_ll is not None and best_ll < weak_beams:
        return max(margin, weak_margin)
    return margin


def beam_keeps(
    fits: Sequence[float], lls: Sequence[float], scan_lead: float, fit_trade: float, beam_min: float
) -> list[bool]:
    """Which of the places tied on the fit the beam model keeps (scan fits and log-likelihoods
    per beam, one each per place): all when ``scan_lead`` is 0 or the best explains its beams
    worse than ``beam_min``; else those whose log-likelihood trails the best one's by at most
    ``scan_lead`` — plus ``fit_trade`` times the likelihood-field fit by which they fit
    better, if they do: the two scan scores are weighed together, as with the images."""
    if scan_lead <= 0.0 or len(lls) < 2 or max(lls) < beam_min:
        return [True] * len(lls)
    w = max(range(len(lls)), key=lambda i: lls[i])
    return [
        i == w or lls[i] >= lls[w] - scan_lead - fit_trade * max(0.0, fits[i] - fits[w])
        for i in range(len(lls))
    ]


def _by_beams(
    tied: list[Candidate], modes: tuple[Candidate, ...], scan_lead: float, fit_trade: float, beam_min: float
) -> tuple[list[Candidate], Outcome | None]:
    """The tied places the beam model keeps (:func:`beam_keeps`), and the outcome when it
    keeps one."""
    lls = [float(m.scan_ll or 0.0) for m in tied]
    keeps = beam_keeps([m.scan_score for m in tied], lls, scan_lead, fit_trade, beam_min)
    kept = [m for m, k in zip(tied, keeps, strict=True) if k]
    if len(kept) > 1:
        return kept, None
    w = kept[0]
    best = float(w.scan_ll or 0.0)
    nxt = max(float(m.scan_ll or 0.0) for m in tied if m is not w)
    return kept, Outcome(
        "converged",
        w,
        (w, *[m for m in modes if m is not w]),
        f"{len(tied)} places fit alike (scan {w.scan_score:.3f}); ray-cast along every beam, the scan rules out "
        f"the others (log-likelihood {best:.2f} per beam against at most {nxt:.2f}, lead needed {scan_lead:.2f})",
    )


def _images_against(
    w: Candidate, tied: Sequence[Candidate], lead: float, appearance_min: float, coverage_min: float
) -> tuple[Candidate, float, float] | None:
    """The tied place whose images clearly contradict the beams' choice ``w``: it scores at
    least ``appearance_min`` and leads ``w`` by at least ``lead`` on the views both have (at
    least ``coverage_min`` of the spin); ``(rival, w's score, rival's score)`` of the one
    leading most, or None."""
    if w.view_scores is None:
        return None
    worst: tuple[Candidate, float, float] | None = None
    for r in tied:
        if r is w or r.view_scores is None:
            continue
        sw, sr, share = paired_lead(w.view_scores, r.view_scores)
        if share >= max(coverage_min, 1e-9) and sr >= appearance_min and sr - sw >= lead:
            if worst is None or sr - sw > worst[2] - worst[1]:
                worst = (r, sw, sr)
    return worst


def _scan_edge(w: Candidate, r: Candidate, fit_trade: float, beam_trade: float) -> float:
    """The extra appearance lead ``w`` needs over ``r`` for the scan preferring ``r``:
    ``fit_trade`` × its better likelihood-field fit plus ``beam_trade`` × its better beam
    log-likelihood per beam (when both are known)."""
    edge = fit_trade * max(0.0, r.scan_score - w.scan_score)
    if w.scan_ll is not None and r.scan_ll is not None:
        edge += beam_trade * max(0.0, r.scan_ll - w.scan_ll)
    return edge


def _ambiguous_by_look(
    tied: list[Candidate],
    ranked: tuple[Candidate, ...],
    w: Candidate,
    r: Candidate,
    margin: float,
    why: str,
) -> Outcome:
    gap = math.hypot(r.x - w.x, r.y - w.y)
    return Outcome(
        "ambiguous",
        w,
        ranked,
        f"{len(tied)} places fit alike (scan {w.scan_score:.3f} and {r.scan_score:.3f}, margin {margin:.3f}) "
        f"and {why}; the nearest rival is "
        f"{gap:.2f} m and {math.degrees(yaw_gap(r.yaw, w.yaw)):.0f} deg away",
    )


def _by_paired_views(
    tied: list[Candidate],
    modes: tuple[Candidate, ...],
    margin: float,
    appearance_min: float,
    appearance_lead: float,
    coverage_min: float,
    fit_trade: float,
    beam_trade: float,
    view_match_slack: float = 0.2,
) -> Outcome:
    """Places tied on geometry, told apart by their per-image view scores: the answer is the
    one that, against *every* other tied place and on the spin images both have database
    views for (at least ``coverage_min`` of the spin), scores at least ``appearance_min``
    and leads by ``appearance_lead`` — plus ``fit_trade`` times the scan fit by which the
    rival fits better, if it does: appearance and scan fit are weighed together, so a
    place the scan prefers is overruled only by clearer images. Comparing on shared views
    only means a place the mapping tour saw from fewer headings is neither ruled out nor
    favoured for it; a pair with too few shared views cannot be told apart, so it stays
    ambiguous. Where both carry view profiles, it must also win on the views taken at like
    distances (:func:`_pair_leads`)."""
    by_look = sorted(tied, key=lambda m: -(m.appearance_score or 0.0))
    first_failure: tuple[Candidate, float, float, float, bool] | None = None
    profiled = all(m.view_near is not None and m.view_far is not None for m in tied)
    for w in by_look:
        rivals = [
            (r, *lead)
            for r in tied
            if r is not w
            for lead in _pair_leads(w, r, profiled, view_match_slack, coverage_min)
        ]
        failing = [
            f
            for f in rivals
            if f[3] < coverage_min
            or f[1] < appearance_min
            or f[1] - f[2] < appearance_lead + _scan_edge(w, f[0], fit_trade, beam_trade)
        ]
        if not failing:
            plain = [f for f in rivals if not f[4]]
            also = ", and on those taken at like distances" if len(plain) < len(rivals) else ""
            return Outcome(
                "converged",
                w,
                (w, *[m for m in modes if m is not w]),
                f"{len(tied)} places fit alike (scan {w.scan_score:.3f}); the spin's images pick this one "
                f"(at least {min(f[1] for f in plain):.2f} against at most {max(f[2] for f in plain):.2f} "
                f"on the views both places have{also})",
            )
        if first_failure is None:
            first_failure = min(failing, key=lambda f: (f[3] >= coverage_min, f[1] - f[2]))
    assert first_failure is not None
    w = by_look[0]
    r, sw, sr, share, like = first_failure
    if share < coverage_min and like:
        why = (
            f"the best-looking place's database views were taken nearer to it than a rival's to the rival, and "
            f"views at like distances cover only {100 * share:.0f} % of the spin (need {100 * coverage_min:.0f} %): "
            "its better look may be no more than that"
        )
    elif share < coverage_min:
        why = (
            f"the database has views of both the best-looking place and a rival for only {100 * share:.0f} % "
            f"of the spin (need {100 * coverage_min:.0f} %; a mapping run that turns around in those rooms "
            "lets the images decide)"
        )
    else:
        why = f"the images do not tell them apart ({sw:.2f} against {sr:.2f} on the views both have{_like(like)})"
    return _ambiguous_by_look(tied, (w, *[m for m in modes if m is not w]), w, r, margin, why)


def _like(matched: bool) -> str:
    return " at like distances" if matched else ""


def _pair_leads(
    w: Candidate, r: Candidate, profiled: bool, slack: float, coverage_min: float
) -> list[tuple[float, float, float, bool]]:
    """The comparisons ``w`` must pass against ``r``, each ``(mean w, mean r, shared share,
    at like distances)`` (:func:`paired_lead`): on all the views both places have, and —
    when both carry view profiles and their views taken at like distances cover at least
    ``coverage_min`` of the spin — on those too (:func:`vprtool.core.evidence.matched_views`);
    when they cover less and ``w``'s views were taken nearer than ``r``'s (by more than
    ``slack``, the median over the spin), a comparison that fails for want of shared views.
    The images name a place only when both comparisons agree: the nearer-photographed of
    two twins wins the first for that alone, and the second, which sets a place's nearest
    views against the other's farther ones, can favour the farther place for as little
    reason (held-out procedural 901: the true room's views 0.75 m away, its twin's 1.03 m)."""
    leads = [(*paired_lead(w.view_scores or (), r.view_scores or ()), False)]
    if profiled:
        assert w.view_near is not None and w.view_far is not None
        assert r.view_near is not None and r.view_far is not None
        sw, sr, share = paired_lead(*matched_views(w.view_near, w.view_far, r.view_near, r.view_far, slack))
        if (share >= coverage_min and share > 0.0) or _nearer(w.view_near, r.view_near, slack):
            # Too few views at like distances, and w's were taken nearer: its lead on all
            # views may be nothing but that (held-out procedural 926: a twin photographed
            # 0.1 m from its predicted spot, the true room 0.6-0.8 m); this one fails.
            leads.append((sw, sr, share, True))
    return leads


def _nearer(near_w: Sequence[float], near_r: Sequence[float], slack: float) -> bool:
    """``w``'s nearest predicted views were taken nearer than ``r``'s by more than ``slack`` m
    (the median over the spin images both have views for)."""
    a, b = np.asarray(near_w, dtype=np.float64), np.asarray(near_r, dtype=np.float64)
    both = np.isfinite(a) & np.isfinite(b)
    return bool(both.any() and float(np.median(a[both] - b[both])) < -slack)
