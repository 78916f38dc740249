"""The shared filter loop and the convergence rule (vprtool.core.filter_loop)."""

import numpy as np

from tests.core.test_particle_filter import ANGLES, MAX_RANGE, room
from vprtool.core.geometry import se2_compose
from vprtool.core.particle_filter import ParticleFilter
from vprtool.core.raycast import raycast
from vprtool.core.sensor import LikelihoodField


def test_convergence_rule_needs_a_streak():
    from vprtool.core.filter_loop import ConvergenceRule
    from vprtool.core.particle_filter import Estimate

    def est(score, spread):
        return Estimate(np.zeros(3), spread, 0.1, score, 100, 50.0)

    rule = ConvergenceRule(score=0.85, spread=0.3, updates=3)
    seq = [est(0.9, 0.1), est(0.9, 0.1), est(0.5, 0.1), est(0.9, 0.1), est(0.9, 0.2), est(0.9, 0.4)]
    assert [rule.observe(e) for e in seq] == [False, False, False, False, False, False]
    assert rule.streak == 0
    assert [rule.observe(est(0.86, 0.3)) for _ in range(3)] == [False, False, True]


def test_run_updates_is_steps_gated_like_amcl():
    """The shared loop gives exactly what calling step() by hand gives, and never prepares
    the beams of a scan the gate skips."""
    from vprtool.core.filter_loop import run_updates

    g = room()
    lf = LikelihoodField(g, max_range=MAX_RANGE, beams=60)
    truth = np.array([2.0, 1.0, 0.3])
    odoms = [np.array([0.0, 0.0, 0.02 * k]) for k in range(30)]  # 0.02 rad per scan
    prepared: list[int] = []

    def sample(k):
        def beams():
            prepared.append(k)
            r = raycast(g, se2_compose(truth, odoms[k]), ANGLES, MAX_RANGE)
            return r, ANGLES, 0.0, MAX_RANGE

        return k, odoms[k], beams

    a, b = ParticleFilter(lf), ParticleFilter(lf)
    for pf in (a, b):
        pf.init_gaussian([(*truth, 1.0)], 0.2, 0.2, 300, np.random.default_rng(0))
    got = list(run_updates(a, (sample(k) for k in range(30)), np.random.default_rng(5)))
    rng = np.random.default_rng(5)
    want = []
    for k in range(30):
        r = raycast(g, se2_compose(truth, odoms[k]), ANGLES, MAX_RANGE)
        if b.step(odoms[k], r, ANGLES, rng, 0.0, MAX_RANGE):
            want.append((k, b.estimate()))
    assert [t for t, _ in got] == [k for k, _ in want] == prepared
    assert len(prepared) < 30  # 0.02 rad steps: only every third scan passes the 0.05 rad gate
    for (_, e1), (_, e2) in zip(got, want, strict=True):
        assert np.allclose(e1.pose, e2.pose) and e1.score == e2.score
    # a sample without odometry is skipped
    assert list(run_updates(a, [(0, None, lambda: (_ for _ in ()).throw(AssertionError))], rng)) == []


def test_convergence_rule_with_dominance_reads_the_heaviest_mode():
    from vprtool.core.filter_loop import ConvergenceRule
    from vprtool.core.particle_filter import Estimate

    def est(mass, mode_spread, spread=5.0):
        return Estimate(np.zeros(3), spread, 0.1, 0.9, 100, 50.0, mass, mode_spread)

    rule = ConvergenceRule(score=0.85, spread=0.3, updates=1, dominance=0.9)
    assert rule.holds(est(0.95, 0.1))  # far-away light modes make the spread large: fine
    assert not rule.holds(est(0.6, 0.1))  # two modes share the weight: not converged
    assert not rule.holds(est(0.95, 0.5))  # the heavy mode itself is wide
    assert not ConvergenceRule(0.85, 0.3).holds(est(0.95, 0.1))  # without dominance: overall spread


def test_convergence_rule_tells_settled_from_converged():
    """Settled: one tight, dominant mode for ``updates`` updates in a row, whatever the score
    (a scan full of people scores low at the right place too); converged needs the score."""
    from vprtool.core.filter_loop import ConvergenceRule
    from vprtool.core.particle_filter import Estimate

    def est(score, mass=0.95, mode_spread=0.1):
        return Estimate(np.zeros(3), 5.0, 0.1, score, 100, 50.0, mass, mode_spread)

    rule = ConvergenceRule(score=0.85, spread=0.3, updates=3, dominance=0.9)
    seq = [est(0.8), est(0.8), est(0.8, mass=0.5), est(0.8), est(0.8)]
    flags = []
    for e in seq:
        assert not rule.observe(e)
        flags.append(rule.settled)
    assert flags == [False, False, False, False, False] and rule.settled_streak == 2
    assert not rule.observe(est(0.8)) and rule.settled and rule.streak == 0
    assert not rule.observe(est(0.8, mode_spread=0.4)) and not rule.settled  # the mode widened
    # the score alone never settles or converges a wide cloud
    wide = ConvergenceRule(score=0.85, spread=0.3, updates=1, dominance=0.9)
    assert not wide.observe(est(0.99, mass=0.6)) and not wide.settled
    assert wide.observe(est(0.99)) and wide.settled
