"""The filter loop every command shares, and when a filter counts as converged.

:func:`run_updates` runs AMCL's gated :meth:`ParticleFilter.step` over a stream of scans
(relocalize and detect both use it); :class:`ConvergenceRule` says when to stop.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vprtool.core.particle_filter import Estimate, ParticleFilter


@dataclass
class ConvergenceRule:
    """When a filter counts as converged: the best particle's convergence score at least
    ``score`` and the spread at most ``spread`` (m), for ``updates`` consecutive updates
    (thesis: 0.85, once). :meth:`observe` is fed every estimate and keeps the streak.

    ``dominance`` > 0 (a filter that keeps modes apart): the heaviest cluster must hold at
    least this share of the weight, and ``spread`` bounds that cluster's own spread; the
    far-away modes kept alive by the quota would otherwise keep the overall spread large
    even when their weight is negligible."""

    score: float = 0.85
    spread: float = 0.3
    updates: int = 1
    dominance: float = 0.0
    # State, not settings: consecutive updates the rule held / the cloud settled.
    streak: int = field(default=0, init=False)
    settled_streak: int = field(default=0, init=False)

    def settles(self, est: Estimate) -> bool:
        """The rule less its score: the cloud is tight (with ``dominance``: one mode holds
        that share of the weight and is tight itself). A filter can settle on a place whose
        best particle still scores under ``score``: people and moved furniture pull the score
        of a scan down at the right place too."""
        if self.dominance > 0.0:
            return est.mode_mass >= self.dominance and est.mode_spread <= self.spread
        return est.spread <= self.spread

    def holds(self, est: Estimate) -> bool:
        return est.score >= self.score and self.settles(est)

    def observe(self, est: Estimate) -> bool:
        """Count this update; True once the rule has held ``updates`` times in a row."""
        self.streak = self.streak + 1 if self.holds(est) else 0
        self.settled_streak = self.settled_streak + 1 if self.settles(est) else 0
        return self.streak >= max(1, self.updates)

    @property
    def settled(self) -> bool:
        """The last ``updates`` updates all settled (:meth:`settles`), whatever their score."""
        return self.settled_streak >= max(1, self.updates)


#: One scan for :func:`run_updates`: ``(t_ns, odom_pose, beams)`` where ``odom_pose`` is the
#: odometry pose at the scan (``odom`` frame; None: no odometry, the scan is skipped) and
#: ``beams()`` gives ``(ranges, angles, range_min, range_max)``, called only when the filter
#: updates (so deskewing is paid only for the scans that are used).
ScanSample = tuple[int, "NDArray[np.float64] | None", Callable[[], tuple[Any, Any, float, float]]]


def run_updates(
    pf: ParticleFilter, samples: Iterable[ScanSample], rng: np.random.Generator
) -> Iterator[tuple[int, Estimate]]:
    """The filter loop every command shares (relocalize, detect): AMCL's gated
    :meth:`ParticleFilter.step` over a stream of scans; yields ``(t_ns, estimate)`` after each
    update. The caller decides when to stop (a convergence rule) or what to record."""
    for t, odom, beams in samples:
        if odom is None or not pf.due(odom):
            continue
        ranges, angles, rmin, rmax = beams()
        pf.step(odom, ranges, angles, rng, rmin, rmax)
        yield t, pf.estimate()
