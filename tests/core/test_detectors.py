import math

import numpy as np
import pytest

from vprtool.core.detectors import (
    DETECTORS,
    extract_events,
    max_weight_score,
    normalised_max_weight,
    score_series,
    weight_entropy,
    wfast_wslow,
)

P_MAX = 0.5 + 0.5 / 12.0
P_MIN = 0.5 * math.exp(-(2.0**2) / (2 * 0.2**2)) + 0.5 / 12.0


def kidnap_run(rng, n_steps=200, kidnap_at=100, recover_at=150, n_beams=60):
    """Per-update best-particle log-likelihoods: good fit, then a kidnap, then recovery."""
    per_beam = np.full(n_steps, 0.9 * P_MAX)
    per_beam[kidnap_at:recover_at] = 0.25 * P_MAX
    per_beam *= np.exp(0.03 * rng.standard_normal(n_steps))
    return n_beams * np.log(per_beam)


def test_max_weight_score_is_independent_of_counts():
    # The same per-beam fit with 30 or 180 beams gives the same score.
    for nb in (30, 60, 180):
        assert max_weight_score(nb * math.log(P_MAX), nb, P_MAX, P_MIN) == pytest.approx(1.0)
        assert max_weight_score(nb * math.log(P_MIN), nb, P_MAX, P_MIN) == pytest.approx(0.0)
        mid = 0.5 * (P_MAX + P_MIN)
        assert max_weight_score(nb * math.log(mid), nb, P_MAX, P_MIN) == pytest.approx(0.5)
    assert max_weight_score(-5.0, 0, P_MAX, P_MIN) == 0.0


def test_normalised_max_weight_and_entropy_limits():
    for n in (10, 1000, 5000):
        uniform = np.zeros(n)
        one = np.full(n, -1e9)
        one[3] = 0.0
        assert normalised_max_weight(uniform) == pytest.approx(0.0, abs=1e-12)
        assert normalised_max_weight(one) == pytest.approx(1.0)
        assert weight_entropy(uniform) == pytest.approx(1.0)
        assert weight_entropy(one) == pytest.approx(0.0, abs=1e-9)
    # Half the particles share all the weight: entropy log(n/2)/log(n).
    lw = np.r_[np.zeros(500), np.full(500, -np.inf)]
    assert weight_entropy(lw) == pytest.approx(math.log(500) / math.log(1000))


def test_wfast_wslow_drops_after_a_sudden_change():
    ev = np.r_[np.full(100, -60.0), np.full(50, -150.0)]
    ratio = wfast_wslow(ev, np.full(150, 60), alpha_fast=0.1, alpha_slow=0.001)
    assert ratio[:100] == pytest.approx(1.0)
    assert ratio[110] < 0.5
    # Per-beam normalisation: the same fit with 3x the beams gives the same ratio.
    ratio3 = wfast_wslow(3 * ev, np.full(150, 180), alpha_fast=0.1, alpha_slow=0.001)
    np.testing.assert_allclose(ratio3, ratio)


def test_one_kidnap_is_one_event_despite_noise():
    rng = np.random.default_rng(0)
    t = np.arange(200) * 0.1
    score = max_weight_score(kidnap_run(rng), 60, P_MAX, P_MIN)
    spec = DETECTORS["max-weight"]
    # A noisy score hovering around the threshold within the hysteresis band.
    score[120:140] = spec.threshold + 0.05 * np.sin(np.arange(20))
    events = extract_events(t, score, spec.threshold, below=True, release=spec.release, min_duration_s=0.5)
    assert len(events) == 1
    e = events[0]
    assert e.t_start == pytest.approx(10.0)
    assert e.t_detect == pytest.approx(10.5)
    assert e.t_end == pytest.approx(15.0)
    assert e.peak < 0.3


def test_short_dips_are_not_events_and_open_events_are_reported():
    t = np.arange(100) * 0.1
    s = np.ones(100)
    s[20:23] = 0.1  # 0.3 s dip: shorter than min_duration
    s[80:] = 0.1  # kidnapped until the end of the run
    events = extract_events(t, s, 0.5, below=True, release=0.6, min_duration_s=0.5)
    assert len(events) == 1
    assert events[0].t_start == pytest.approx(8.0) and events[0].t_end is None


def test_entropy_detector_fires_above_threshold():
    n = 1000
    rng = np.random.default_rng(1)
    lws = []
    for k in range(60):
        if 20 <= k < 40:
            lws.append(0.01 * rng.standard_normal(n))  # flat weights: nothing fits
        else:
            lws.append(-0.5 * (rng.standard_normal(n) * 10) ** 2)  # a few particles dominate
    t = np.arange(60) * 0.2
    s = score_series("entropy", log_weights=lws)
    assert s[:20].max() < 0.8 and s[20:40].min() > 0.99
    spec = DETECTORS["entropy"]
    ev = extract_events(t, s, spec.threshold, below=spec.below, release=spec.release, min_duration_s=0.5)
    assert len(ev) == 1 and ev[0].t_start == pytest.approx(4.0) and ev[0].t_end == pytest.approx(8.0)


def test_score_series_dispatch_and_errors():
    ll = np.array([60 * math.log(P_MAX), 60 * math.log(P_MIN)])
    np.testing.assert_allclose(
        score_series("max-weight", max_log_likelihood=ll, n_beams=60, p_max=P_MAX, p_min=P_MIN), [1.0, 0.0]
    )
    assert score_series("wfast-wslow", log_evidence=[-1.0, -1.0]).tolist() == pytest.approx([1.0, 1.0])
    with pytest.raises(ValueError, match="max-weight"):
        score_series("nope")
    with pytest.raises(ValueError, match="n_beams"):
        score_series("max-weight", max_log_likelihood=ll)
