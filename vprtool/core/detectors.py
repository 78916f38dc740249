"""Kidnap detectors on the particle filter's per-update statistics (thesis section 3.2).

Each detector maps per-update inputs to a score series, and :func:`extract_events` turns a
series into events with hysteresis and a minimum duration, so one kidnap is one event.

- ``max-weight`` (Eq. 3.11, made independent of the particle and beam counts): the best
  particle's geometric-mean beam likelihood ``exp(max_log_likelihood / n_beams)`` mapped
  linearly from ``[p_min, p_max]`` (every endpoint ``max_dist`` away / on an obstacle) to
  [0, 1]. Fires when it drops *below* the threshold. The thesis' raw normalised max weight
  depends on N (its 0.00051 threshold cannot fire at 1000 particles);
  :func:`normalised_max_weight` gives that raw quantity rescaled to [0, 1] for reference.
- ``entropy`` (Eq. 3.9-3.10): weight entropy divided by ``log N`` (in [0, 1]). Fires when it
  rises *above* the threshold.
- ``wfast-wslow`` (AMCL): fast and slow exponential averages of the per-beam log evidence;
  the score is ``w_fast / w_slow`` (1 when steady). Fires when it drops *below* the
  threshold (AMCL injects random particles with probability ``1 - w_fast / w_slow``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TypedDict

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class DetectorSpec:
    """How a detector's score fires: below or above ``threshold``; release at ``release``."""

    name: str
    below: bool
    threshold: float
    release: float


# Default thresholds: scores in [0, 1] (ratio for wfast-wslow).
DETECTORS: dict[str, DetectorSpec] = {
    "max-weight": DetectorSpec("max-weight", below=True, threshold=0.5, release=0.6),
    "entropy": DetectorSpec("entropy", below=False, threshold=0.9, release=0.8),
    "wfast-wslow": DetectorSpec("wfast-wslow", below=True, threshold=0.8, release=0.9),
}


#: Their firing rules: the core ones plus ``scan-fit``, the filter's own convergence score of
#: the best particle (mean over beams of exp(-d²/2σ²): the soft fraction of the scan that
#: lands on the map). Unlike ``max-weight`` (a geometric mean, which a few beams on unmapped
#: objects drag down) it degrades gracefully in a changed world.
SPECS: dict[str, DetectorSpec] = {
    "scan-fit": DetectorSpec("scan-fit", below=True, threshold=0.5, release=0.6),
    **DETECTORS,
}


@dataclass
class Event:
    """One detected kidnap: ``t_start`` when the score first crossed the threshold,
    ``t_detect`` when it had stayed there ``min_duration_s``, ``t_end`` when it recovered
    past the release level (None if it never did); ``peak`` the most extreme score."""

    t_start: float
    t_detect: float
    t_end: float | None
    peak: float


def max_weight_score(
    max_log_likelihood: ArrayLike, n_beams: ArrayLike, p_max: float, p_min: float
) -> NDArray[np.float64]:
    """Particle- and beam-count-independent max-weight score in [0, 1] (vectorised).

    ``max_log_likelihood``: the best particle's log-likelihood (sum over ``n_beams`` beams);
    ``p_max``/``p_min``: the sensor model's per-beam likelihood of a perfect hit and of a
    complete miss (``LikelihoodField.p_max``/``p_min``). 0 where there is no beam.
    """
    ll = np.asarray(max_log_likelihood, dtype=np.float64)
    nb = np.asarray(n_beams, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.exp(ll / nb)
    s = (g - p_min) / (p_max - p_min)
    return np.asarray(np.where(nb > 0, np.clip(s, 0.0, 1.0), 0.0), dtype=np.float64)


def normalised_max_weight(log_weights: ArrayLike) -> float:
    """The thesis' max current weight: ``max w`` of the normalised weights, rescaled from
    [1/N, 1] to [0, 1] (0 = uniform weights, 1 = one particle holds all the weight)."""
    lw = np.asarray(log_weights, dtype=np.float64).ravel()
    n = lw.size
    if n <= 1:
        return 1.0
    w = np.exp(lw - lw.max())
    w /= w.sum()
    return float((n * w.max() - 1.0) / (n - 1.0))


def weight_entropy(log_weights: ArrayLike) -> float:
    """Entropy of the normalised weights divided by ``log N`` (Eq. 3.9), in [0, 1].

    1 = uniform weights; 0 = one particle holds all the weight.
    """
    lw = np.asarray(log_weights, dtype=np.float64).ravel()
    n = lw.size
    if n <= 1:
        return 0.0
    m = lw.max()
    lse = m + math.log(float(np.sum(np.exp(lw - m))))
    ln = lw - lse
    w = np.exp(ln)
    pos = w > 0
    h = float(-np.sum(w[pos] * ln[pos]))
    return min(max(h / math.log(n), 0.0), 1.0)


def entropy_series(log_weights: Sequence[ArrayLike]) -> NDArray[np.float64]:
    """:func:`weight_entropy` of each update's log-weights."""
    return np.asarray([weight_entropy(lw) for lw in log_weights], dtype=np.float64)


def wfast_wslow(
    log_evidence: ArrayLike,
    n_beams: ArrayLike | None = None,
    alpha_fast: float = 0.1,
    alpha_slow: float = 0.001,
) -> NDArray[np.float64]:
    """AMCL's ``w_fast / w_slow`` for each update (1 while the fit is steady).

    ``log_evidence``: log of the weighted mean likelihood per update (``UpdateStats``);
    divided by ``n_beams`` when given, so the ratio does not depend on the beam count.
    Both averages start at the first value and are updated in the log domain
    (``w += alpha (w_avg - w)``).
    """
    le = np.asarray(log_evidence, dtype=np.float64).ravel()
    if n_beams is not None:
        le = le / np.maximum(np.asarray(n_beams, dtype=np.float64).ravel(), 1.0)
    out = np.ones(le.size)
    if le.size == 0:
        return out
    lf = ls = float(le[0])
    la_f, la_s = math.log(alpha_fast), math.log(alpha_slow)
    lk_f, lk_s = math.log1p(-alpha_fast), math.log1p(-alpha_slow)
    for i, v in enumerate(le):
        lf = float(np.logaddexp(lk_f + lf, la_f + v))
        ls = float(np.logaddexp(lk_s + ls, la_s + v))
        out[i] = math.exp(lf - ls)
    return out


def extract_events(
    t_s: ArrayLike,
    score: ArrayLike,
    threshold: float,
    below: bool = True,
    release: float | None = None,
    min_duration_s: float = 0.5,
) -> list[Event]:
    """Kidnap events in a score series (times in seconds, ascending).

    An event starts when the score crosses ``threshold`` (below it when ``below``, else
    above) and is reported once it stayed past the threshold for ``min_duration_s``. It
    ends only when the score recovers past ``release`` (default: the threshold itself), so
    a noisy score that hovers near the threshold gives one event, not many.
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    s = np.asarray(score, dtype=np.float64).ravel()
    if t.shape != s.shape:
        raise ValueError("t_s and score must have the same length")
    rel = threshold if release is None else float(release)
    sign = 1.0 if below else -1.0
    # In "below" form: fire when sign*s < sign*threshold; release when sign*s >= sign*rel.
    thr, rl = sign * threshold, sign * rel
    events: list[Event] = []
    start: float | None = None
    detect: float | None = None
    peak = 0.0
    for ti, si in zip(t.tolist(), s.tolist(), strict=True):
        v = sign * si
        if start is None:
            if v >= thr:
                continue
            start, detect, peak = ti, None, si
        elif v >= rl:
            # Released: a pending crossing shorter than min_duration_s is dropped.
            if detect is not None:
                events.append(Event(start, detect, ti, peak))
            start, detect = None, None
            continue
        peak = min(peak, si) if below else max(peak, si)
        if detect is None and ti - start >= min_duration_s:
            detect = ti
    if start is not None and detect is not None:
        events.append(Event(start, detect, None, peak))
    return events


def score_series(
    detector: str,
    *,
    max_log_likelihood: ArrayLike | None = None,
    n_beams: ArrayLike | None = None,
    log_evidence: ArrayLike | None = None,
    log_weights: Sequence[ArrayLike] | None = None,
    p_max: float = 1.0,
    p_min: float = 0.0,
    alpha_fast: float = 0.1,
    alpha_slow: float = 0.001,
) -> NDArray[np.float64]:
    """The score series of a named detector (see :data:`DETECTORS`) from per-update inputs."""
    if detector == "max-weight":
        if max_log_likelihood is None or n_beams is None:
            raise ValueError("max-weight needs max_log_likelihood and n_beams")
        return max_weight_score(max_log_likelihood, n_beams, p_max, p_min)
    if detector == "entropy":
        if log_weights is None:
            raise ValueError("entropy needs the log-weights of each update")
        return entropy_series(log_weights)
    if detector == "wfast-wslow":
        if log_evidence is None:
            raise ValueError("wfast-wslow needs log_evidence")
        return wfast_wslow(log_evidence, n_beams, alpha_fast, alpha_slow)
    raise ValueError(f"unknown detector '{detector}': use one of {', '.join(DETECTORS)}")


@dataclass
class TrackTrace:
    """Per-update statistics of a tracking run (arrays of equal length, one per update).

    ``t_s``: seconds from the bag's first message; ``pose`` (n, 3) the filter estimate in
    ``map``; the score columns are the three detectors' scores and the thesis' raw
    normalised max weight (rescaled from [1/N, 1] to [0, 1]).
    """

    t_s: NDArray[np.float64]
    max_weight: NDArray[np.float64]
    entropy: NDArray[np.float64]
    wfast_wslow: NDArray[np.float64]
    thesis_max_weight: NDArray[np.float64]
    ess: NDArray[np.float64]
    particles: NDArray[np.int64]
    pose: NDArray[np.float64]
    spread: NDArray[np.float64]
    fit: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    log_evidence: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    n_beams: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    scans: int = 0
    skipped_scans: int = 0

    def series(self, detector: str) -> NDArray[np.float64]:
        """The score series of ``detector`` (a key of :data:`vprtool.core.detectors.DETECTORS`)."""
        if detector == "max-weight":
            return self.max_weight
        if detector == "entropy":
            return self.entropy
        if detector == "wfast-wslow":
            return self.wfast_wslow
        if detector == "scan-fit":
            return self.fit
        raise ValueError(f"unknown detector '{detector}': use one of {', '.join(SPECS)}")


def events_from_trace(
    trace: TrackTrace,
    detector: str,
    threshold: float | None = None,
    release: float | None = None,
    min_duration_s: float = 0.5,
) -> tuple[list[Event], float, float, bool, float | None]:
    """Events of ``detector`` in a trace with hysteresis; returns (events, threshold,
    release, below, armed_at_s). None threshold/release: the detector's defaults."""
    if detector not in SPECS:
        raise ValueError(f"unknown detector '{detector}': use one of {', '.join(SPECS)}")
    spec = SPECS[detector]
    thr = spec.threshold if threshold is None else float(threshold)
    if release is not None:
        rel = float(release)
    elif threshold is None:
        rel = spec.release
    else:
        # Keep the default hysteresis gap when only the threshold is given.
        rel = thr + (spec.release - spec.threshold)
    s = trace.series(detector)
    good = s >= rel if spec.below else s <= rel
    idx = np.nonzero(good)[0]
    if idx.size == 0:
        return [], thr, rel, spec.below, None
    a = int(idx[0])
    ev = extract_events(
        trace.t_s[a:], s[a:], thr, below=spec.below, release=rel, min_duration_s=min_duration_s
    )
    return ev, thr, rel, spec.below, float(trace.t_s[a])


def _event_time(e: Any) -> tuple[float, float]:
    """(t_detect, t_start) of an Event or a dict from events.json."""
    if isinstance(e, Event):
        return e.t_detect, e.t_start
    if isinstance(e, dict):
        t = float(e["t_s"])
        return t, float(e.get("t_start_s", t))
    t = float(e)
    return t, t


class DetectionScore(TypedDict):
    """:func:`score_detection`'s counts, per-kidnap delays (s; None: missed) and false alarms."""

    kidnaps: int
    detected: int
    missed: int
    delays_s: list[float | None]
    late_s: list[float | None]
    mean_delay_s: float | None
    max_delay_s: float | None
    false_alarms: int
    false_alarm_times_s: list[float]
    false_alarms_per_hour: float
    repeats: int
    duration_s: float
    tolerance_s: float


def score_detection(
    events: Sequence[Any],
    true_kidnap_times_s: Sequence[float],
    duration_s: float,
    tolerance_s: float = 2.0,
) -> DetectionScore:
    """Score detected events against the true kidnap times (seconds, same time base).

    A kidnap is detected by the first event whose detection time lies in
    ``[t_kidnap, t_kidnap + tolerance_s]``; its delay is ``t_detect - t_kidnap``. Otherwise it
    is missed (``late_s`` gives the delay of a later event before the next kidnap, if any; that
    event is neither a repeat nor a false alarm).
    Other events after a kidnap and before the next are ``repeats`` (the tracking filter is
    not re-initialised, so it stays lost); every remaining event is a false alarm, counted
    per hour of ``duration_s``.
    """
    times = sorted(_event_time(e) for e in events)
    kid = sorted(float(k) for k in true_kidnap_times_s)
    used = [False] * len(times)
    delays: list[float | None] = []
    late: list[float | None] = []
    for i, k in enumerate(kid):
        nxt = kid[i + 1] if i + 1 < len(kid) else math.inf
        match = None
        later = None
        for j, (td, _) in enumerate(times):
            if used[j] or td < k:
                continue
            if td <= k + tolerance_s and match is None:
                match = j
            elif td > k + tolerance_s and td < nxt and later is None:
                later = j
        if match is not None:
            used[match] = True
            delays.append(times[match][0] - k)
            late.append(None)
        else:
            delays.append(None)
            late.append(None if later is None else times[later][0] - k)
            if later is not None:
                used[later] = True
    repeats = 0
    false_alarms = 0
    fa_times: list[float] = []
    for j, (td, _) in enumerate(times):
        if used[j]:
            continue
        if any(k <= td for k in kid):
            repeats += 1
        else:
            false_alarms += 1
            fa_times.append(td)
    got = [x for x in delays if x is not None]
    hours = max(float(duration_s), 1e-9) / 3600.0
    return {
        "kidnaps": len(kid),
        "detected": len(got),
        "missed": len(kid) - len(got),
        "delays_s": delays,
        "late_s": late,
        "mean_delay_s": float(np.mean(got)) if got else None,
        "max_delay_s": float(np.max(got)) if got else None,
        "false_alarms": false_alarms,
        "false_alarm_times_s": fa_times,
        "false_alarms_per_hour": false_alarms / hours,
        "repeats": repeats,
        "duration_s": float(duration_s),
        "tolerance_s": float(tolerance_s),
    }
