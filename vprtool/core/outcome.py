"""An honest outcome for a relocalization: ``converged`` to one pose, ``ambiguous`` between
several, or ``failed`` — never a wrong pose reported with confidence.

Every method (VPR seeding, the uniform cloud, the lidar-only global matcher) ends with a few
:class:`Candidate` poses, each with the evidence for it: how well the scan fits there
(``scan_score``, the filter's convergence score in [0, 1]) and, with a camera, how well the
whole spin's images agree with what the database saw there (``appearance_score``,
:func:`vprtool.core.evidence.spin_agreement`). :func:`decide` merges candidates closer than
the separation into distinct modes and calls the result:

- ``failed``: no candidate's scan fits the map (best ``scan_score`` < ``min_fit``): a wrong
  map or database, a robot outside the mapped area, or a filter that never settled;
- ``ambiguous``: another distinct mode is not clearly worse than the best — its scan fit is
  within ``scan_margin`` of the best and (when both have one) its appearance score within
  ``appearance_margin``: look-alike places the data cannot tell apart. No pose is named;
- ``converged``: the best mode beats every other by a margin.

The best mode is the one with the highest scan fit among those within ``scan_margin`` of the
top fit, ranked by appearance when there is one (geometry decides first, appearance breaks
geometric ties).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from vprtool.core.geometry import angle_diff

Status = Literal["converged", "ambiguous", "failed"]


@dataclass(frozen=True)
class Candidate:
    """A distinct pose hypothesis in ``map`` (metres, radians) at the time the outcome refers
    to. ``weight``: its share among the candidates (sum 1); ``appearance_score`` None when the
    method has no camera; ``source``: filter | cluster | matches | scan."""

    x: float
    y: float
    yaw: float
    weight: float
    appearance_score: float | None
    scan_score: float
    source: str

    @property
    def pose(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, self.yaw], dtype=np.float64)

    def to_dict(self) -> dict[str, float | str | None]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Outcome:
    """``status``, the answer (``best``: None unless converged), every distinct mode best
    first, and one line saying why."""

    status: Status
    best: Candidate | None
    candidates: tuple[Candidate, ...]
    reason: str


def _close(a: Candidate, b: Candidate, sep_m: float, sep_rad: float) -> bool:
    return math.hypot(a.x - b.x, a.y - b.y) < sep_m and abs(float(angle_diff(a.yaw, b.yaw))) < sep_rad


def merge_modes(
    candidates: Sequence[Candidate], sep_m: float = 1.0, sep_rad: float = math.radians(30.0)
) -> list[Candidate]:
    """Distinct modes: candidates closer than ``sep_m`` AND ``sep_rad`` to a better one are
    folded into it (their weight added). Ordered by scan fit, best first; weights sum to 1."""
    order = sorted(candidates, key=lambda c: (-c.scan_score, -(c.appearance_score or 0.0)))
    modes: list[Candidate] = []
    for c in order:
        for i, m in enumerate(modes):
            if _close(c, m, sep_m, sep_rad):
                modes[i] = dataclasses.replace(m, weight=m.weight + c.weight)
                break
        else:
            modes.append(c)
    total = sum(m.weight for m in modes)
    if total > 0:
        modes = [dataclasses.replace(m, weight=m.weight / total) for m in modes]
    return modes


def decide(
    candidates: Sequence[Candidate],
    *,
    min_fit: float,
    scan_margin: float,
    appearance_margin: float,
    min_separation_m: float = 1.0,
    min_separation_rad: float = math.radians(30.0),
) -> Outcome:
    """The outcome from the candidates' evidence (see the module docstring)."""
    modes = merge_modes(candidates, min_separation_m, min_separation_rad)
    if not modes:
        return Outcome("failed", None, (), "no candidate pose")
    top_fit = modes[0].scan_score
    if top_fit < min_fit:
        return Outcome(
            "failed",
            None,
            tuple(modes),
            f"the best scan fit {top_fit:.3f} is below {min_fit:.3f}: no pose fits the map",
        )
    tied = [m for m in modes if m.scan_score >= top_fit - scan_margin]
    best = max(
        tied, key=lambda m: (m.appearance_score if m.appearance_score is not None else -1.0, m.scan_score)
    )
    ranked = (best, *[m for m in modes if m is not best])
    for m in ranked[1:]:
        if m.scan_score < best.scan_score - scan_margin:
            continue
        if best.appearance_score is not None and m.appearance_score is not None:
            if m.appearance_score < best.appearance_score - appearance_margin:
                continue
        d = math.hypot(m.x - best.x, m.y - best.y)
        return Outcome(
            "ambiguous",
            None,
            ranked,
            f"{len([1 for r in ranked[1:] if r.scan_score >= best.scan_score - scan_margin])} other place(s) fit "
            f"as well (one {d:.1f} m away: scan {m.scan_score:.3f} vs {best.scan_score:.3f}"
            + (
                f", appearance {m.appearance_score:.2f} vs {best.appearance_score:.2f})"
                if m.appearance_score is not None and best.appearance_score is not None
                else ")"
            ),
        )
    return Outcome("converged", best, ranked, "")
