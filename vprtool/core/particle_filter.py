"""AMCL-like particle filter on an occupancy grid (thesis section 3.5).

State: ``particles`` (n, 3) poses of ``base_link`` in ``map`` (metres, radians) and their
normalised ``log_weights`` (n,). One cycle is

1. :meth:`ParticleFilter.predict` — odometry motion model (:mod:`vprtool.core.motion`);
2. :meth:`ParticleFilter.update` — likelihood-field weights (:mod:`vprtool.core.sensor`),
   gated like AMCL by ``update_min_d`` / ``update_min_a`` (only after the robot moved that
   much since the last update; the first update always runs);
3. low-variance (systematic) resampling when the effective sample size falls below
   ``resample_ess * n``, optionally with Fox's KLD-adaptive particle count.

:meth:`ParticleFilter.step` runs the three AMCL-style from one odometry pose and one scan.
:meth:`ParticleFilter.estimate` gives the pose of the heaviest particle cluster, the spread
of all particles and the convergence score (:meth:`LikelihoodField.score` of the best
particle), and :meth:`ParticleFilter.converged` applies the thesis rule (score >= 0.85)
plus a bound on the spread.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.choices import ScoreModel
from vprtool.core.geometry import circular_mean, transform_points, wrap_angle
from vprtool.core.motion import sample_motion_odometry, wrap_scalar
from vprtool.core.pf_modes import cluster_labels, heaviest_modes, resample_modes, systematic_resample
from vprtool.core.pf_modes import logsumexp as _logsumexp
from vprtool.core.sensor import Beams, LikelihoodField

SCORE_MODELS: tuple[str, ...] = get_args(ScoreModel)


@dataclass
class UpdateStats:
    """What one sensor update saw (before resampling). Inputs of the kidnap detectors.

    ``max_log_likelihood``: best particle's scan log-likelihood (nats, sum over beams);
    ``log_evidence``: log of the weighted mean likelihood ``sum_i w_i p(z | x_i)`` (AMCL's
    ``w_avg``); ``entropy``: weight entropy normalised by ``log n`` (Eq. 3.9); ``max_weight``:
    largest normalised weight (Eq. 3.11); ``score``: convergence score of the best particle.
    """

    n_particles: int
    n_beams: int
    ess: float
    max_log_likelihood: float
    log_evidence: float
    entropy: float
    max_weight: float
    score: float
    resampled: bool


@dataclass
class Estimate:
    """Filter estimate: ``pose`` (x, y, yaw) in ``map``; ``spread`` = sqrt(var x + var y) of
    all particles (m, weighted); ``yaw_std`` their circular std (rad); ``score`` in [0, 1];
    ``mode_mass`` / ``mode_spread``: the heaviest cluster's weight share and spread."""

    pose: NDArray[np.float64]
    spread: float
    yaw_std: float
    score: float
    n_particles: int
    ess: float
    #: weight share of the heaviest cluster (the one ``pose`` is the mean of), in [0, 1]
    mode_mass: float = 1.0
    #: sqrt(var x + var y) of that cluster alone (m, weighted)
    mode_spread: float = 0.0


def kld_bound(k: ArrayLike, pf_err: float, pf_z: float) -> NDArray[np.float64]:
    """Fox's KLD sample bound for ``k`` occupied bins (vectorised).

    ``n = (k-1)/(2 err) * (1 - 2/(9(k-1)) + sqrt(2/(9(k-1))) z)^3``. Like Nav2 AMCL,
    ``pf_z`` is used as the normal quantile ``z`` as given (default 0.99). k <= 1 gives 0.
    """
    kk = np.asarray(k, dtype=np.float64)
    km1 = np.maximum(kk - 1.0, 1e-12)
    b = 2.0 / (9.0 * km1)
    x = 1.0 - b + np.sqrt(b) * pf_z
    n = km1 / (2.0 * pf_err) * x**3
    return np.asarray(np.where(kk <= 1.0, 0.0, np.ceil(n)), dtype=np.float64)


class ParticleFilter:
    """Monte Carlo localisation with explicit parameters (no config object).

    Args:
        sensor: the likelihood-field model (map, z_hit, z_rand, sigma_hit, beams, laser pose).
        alphas: odometry noise alpha1..alpha4 (Nav2 default 0.2 each).
        update_min_d: metres of travel between sensor updates (thesis 0.05).
        update_min_a: radians of rotation between sensor updates (thesis 0.05).
        resample_ess: resample when ESS < this fraction of the particle count.
        kld: adapt the particle count when resampling (Fox's KLD sampling).
        min_particles, max_particles, pf_err, pf_z: KLD settings (Nav2: 500, 2000, 0.05, 0.99).
        kld_bin_xy, kld_bin_yaw: KLD histogram bins, metres and radians (0.5 m, 10 deg).
        score_trim: share of the worst-fitting beams left out of the convergence score.
        score_model: ``field`` (:meth:`LikelihoodField.score`) or ``occlusion``
            (:meth:`LikelihoodField.score_occluded`: beams stopped short by people or moved
            furniture are excused) for the convergence score of the best particle.
        score_max_occluded: with ``occlusion``, the largest share of the beams excused.
        score_short_margin: with ``occlusion``, metres a beam must end short of the map to be
            excused (None: 1.5 sigma_hit).
        beam_skip, beam_skip_distance, beam_skip_threshold, beam_skip_error_threshold: Nav2
            AMCL's beam skipping (:meth:`LikelihoodField.log_likelihood_beamskip`; Nav2
            defaults 0.5 m, 0.3, 0.9): beams most particles cannot explain are left out of
            the weights. ``UpdateStats.n_beams`` counts the beams used.
        beam_skip_max_spread: skip beams only while the cloud's spread (m) is at most this
            (0: always). "Most particles cannot explain it" speaks of people only when the
            particles are one hypothesis; over a global cloud it throws away the informative
            beams (lab, 60 global runs: success 90/70 % without skipping, 73/43 % with it).
        likelihood_scale: exponent on the scan likelihood (1 = the plain product over beams;
            smaller values temper it for correlated beams, so fewer particles collapse).
        mode_quota: share of the particles each of the ``mode_max`` heaviest clusters keeps
            at resampling, whatever its weight (0: plain AMCL resampling). Look-alike places
            fit a scan equally well; plain resampling lets chance empty one of them after a
            few cycles, and the cloud then "converges" on whichever got the first lucky
            scan. With a quota every mode keeps enough particles to be tracked, and the
            particles' weights keep each mode's true posterior share (a mode given more
            particles than its share gets lighter particles), so the estimate, the spread
            and the convergence rule still read the real posterior. Clusters below
            ``mode_min_mass`` of the weight get no quota (they are resampled as usual).
    """

    def __init__(
        self,
        sensor: LikelihoodField,
        alphas: Sequence[float] = (0.2, 0.2, 0.2, 0.2),
        update_min_d: float = 0.05,
        update_min_a: float = 0.05,
        resample_ess: float = 0.5,
        kld: bool = False,
        min_particles: int = 500,
        max_particles: int = 2000,
        pf_err: float = 0.05,
        pf_z: float = 0.99,
        kld_bin_xy: float = 0.5,
        kld_bin_yaw: float = math.radians(10.0),
        likelihood_scale: float = 1.0,
        score_trim: float = 0.0,
        score_model: str = "field",
        score_max_occluded: float = 0.35,
        score_short_margin: float | None = None,
        beam_skip: bool = False,
        beam_skip_distance: float = 0.5,
        beam_skip_threshold: float = 0.3,
        beam_skip_error_threshold: float = 0.9,
        beam_skip_max_spread: float = 1.0,
        mode_quota: float = 0.0,
        mode_max: int = 8,
        mode_min_mass: float = 1e-3,
    ) -> None:
        if len(alphas) != 4:
            raise ValueError("alphas must hold four values (alpha1..alpha4)")
        if kld and not 1 <= min_particles <= max_particles:
            raise ValueError("need 1 <= min_particles <= max_particles for KLD sampling")
        self.sensor = sensor
        self.alphas = tuple(float(a) for a in alphas)
        self.update_min_d = float(update_min_d)
        self.update_min_a = float(update_min_a)
        self.resample_ess = float(resample_ess)
        self.kld = bool(kld)
        self.min_particles = int(min_particles)
        self.max_particles = int(max_particles)
        self.pf_err = float(pf_err)
        self.pf_z = float(pf_z)
        self.kld_bin_xy = float(kld_bin_xy)
        self.kld_bin_yaw = float(kld_bin_yaw)
        self.likelihood_scale = float(likelihood_scale)
        self.score_trim = float(score_trim)
        if score_model not in SCORE_MODELS:
            raise ValueError(f"score_model must be one of {', '.join(SCORE_MODELS)}, not {score_model!r}")
        self.score_model = score_model
        self.score_max_occluded = float(score_max_occluded)
        self.score_short_margin = score_short_margin
        self.beam_skip = bool(beam_skip)
        self.beam_skip_distance = float(beam_skip_distance)
        self.beam_skip_threshold = float(beam_skip_threshold)
        self.beam_skip_error_threshold = float(beam_skip_error_threshold)
        self.beam_skip_max_spread = float(beam_skip_max_spread)
        if not 0.0 <= mode_quota < 1.0 or mode_max < 1 or not 0.0 <= mode_min_mass < 1.0:
            raise ValueError("need 0 <= mode_quota < 1, mode_max >= 1 and 0 <= mode_min_mass < 1")
        self.mode_quota = float(mode_quota)
        self.mode_max = int(mode_max)
        self.mode_min_mass = float(mode_min_mass)
        self.particles: NDArray[np.float64] = np.zeros((0, 3))
        self.log_weights: NDArray[np.float64] = np.zeros(0)
        self.updates = 0
        self.last_stats: UpdateStats | None = None
        self._moved_d = 0.0
        self._moved_a = 0.0
        self._last_odom: NDArray[np.float64] | None = None
        self._force_next = False
        self._best = 0
        self._score = 0.0
        self._free_xy: NDArray[np.float64] | None = None

    # --- state --------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Current number of particles."""
        return int(self.particles.shape[0])

    @property
    def weights(self) -> NDArray[np.float64]:
        """Normalised weights (n,)."""
        return np.asarray(np.exp(self.log_weights), dtype=np.float64)

    def ess(self) -> float:
        """Effective sample size 1 / sum w² (n when uniform, 1 when degenerate)."""
        w = self.weights
        return float(1.0 / np.sum(w * w)) if w.size else 0.0

    def set_particles(self, particles: ArrayLike, log_weights: ArrayLike | None = None) -> None:
        """Replace the particle set (n, 3) (and its log-weights; uniform if None)."""
        p = np.asarray(particles, dtype=np.float64).reshape(-1, 3).copy()
        if p.shape[0] == 0:
            raise ValueError("the particle set must not be empty")
        p[:, 2] = wrap_angle(p[:, 2])
        if log_weights is None:
            lw = np.full(p.shape[0], -math.log(p.shape[0]))
        else:
            lw = np.asarray(log_weights, dtype=np.float64).ravel().copy()
            lw -= _logsumexp(lw)
        self.particles = p
        self.log_weights = lw
        self.updates = 0
        self._moved_d = 0.0
        self._moved_a = 0.0
        self._last_odom = None
        self._force_next = False
        self._best = int(np.argmax(lw))
        self._score = 0.0
        self.last_stats = None

    # --- initialisation -----------------------------------------------------------------
    def _free_cells(self) -> NDArray[np.float64]:
        if self._free_xy is None:
            self._free_xy = self.sensor.grid.free_cells_world()
        return self._free_xy

    def init_gaussian(
        self,
        hypotheses: Sequence[Any],
        sigma_xy: float,
        sigma_yaw: float,
        n: int,
        rng: np.random.Generator,
        free_only: bool = True,
    ) -> None:
        """Draw ``n`` particles around weighted pose hypotheses.

        ``hypotheses``: (x, y, yaw, weight) tuples (``map``, metres, radians) or objects with
        ``as_tuple()`` (``clustering.Hypothesis``); each gets particles in proportion to its
        weight. Positions ~ N(hypothesis, sigma_xy²) per axis; yaw ~ N(yaw, sigma_yaw²), or
        uniform when ``sigma_yaw >= pi`` (the thesis could not estimate yaw). With
        ``free_only`` particles that land outside free space are drawn again (a few tries).
        """
        rows = [h.as_tuple() if hasattr(h, "as_tuple") else tuple(h) for h in hypotheses]
        if not rows or n < 1:
            raise ValueError("need at least one hypothesis and n >= 1")
        hyp = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
        w = np.clip(hyp[:, 3], 0.0, None)
        w = w / w.sum() if w.sum() > 0 else np.full(w.size, 1.0 / w.size)
        which = rng.choice(hyp.shape[0], size=int(n), p=w)
        centre = hyp[which]

        def draw(m: NDArray[np.int64]) -> NDArray[np.float64]:
            k = m.size
            out = np.empty((k, 3))
            out[:, :2] = centre[m, :2] + sigma_xy * rng.standard_normal((k, 2))
            if sigma_yaw >= math.pi:
                out[:, 2] = rng.uniform(-math.pi, math.pi, k)
            else:
                out[:, 2] = wrap_angle(centre[m, 2] + sigma_yaw * rng.standard_normal(k))
            return out

        allidx = np.arange(int(n))
        p = draw(allidx)
        if free_only:
            for _ in range(10):
                bad = np.nonzero(~self.sensor.grid.is_free(p[:, :2]))[0]
                if bad.size == 0:
                    break
                p[bad] = draw(bad)
        self.set_particles(p)

    def init_uniform(self, n: int, rng: np.random.Generator) -> None:
        """``n`` particles uniform over the free cells of the map, yaw uniform (global mode)."""
        free = self._free_cells()
        if free.shape[0] == 0:
            raise ValueError("the map has no free cell to spread particles over")
        res = self.sensor.grid.resolution
        cells = free[rng.integers(0, free.shape[0], int(n))]
        p = np.empty((int(n), 3))
        # Jitter inside the cell (origin yaw ignored for the jitter: at most half a cell).
        p[:, :2] = cells + rng.uniform(-0.5 * res, 0.5 * res, (int(n), 2))
        p[:, 2] = rng.uniform(-math.pi, math.pi, int(n))
        self.set_particles(p)

    # --- the filter ---------------------------------------------------------------------
    def _require(self) -> None:
        if self.n == 0:
            raise ValueError("initialise the filter first (init_gaussian, init_uniform or set_particles)")

    def predict(self, odom_prev: ArrayLike, odom_now: ArrayLike, rng: np.random.Generator) -> None:
        """Move the particles by the odometry step ``odom_prev -> odom_now`` (``odom`` poses)."""
        self._require()
        a = np.asarray(odom_prev, dtype=np.float64).reshape(3)
        b = np.asarray(odom_now, dtype=np.float64).reshape(3)
        self.particles = sample_motion_odometry(self.particles, a, b, self.alphas, rng)
        self._moved_d += math.hypot(float(b[0] - a[0]), float(b[1] - a[1]))
        self._moved_a += abs(wrap_scalar(float(b[2] - a[2])))

    def update(
        self,
        ranges: ArrayLike,
        angles: ArrayLike,
        rng: np.random.Generator,
        range_min: float = 0.0,
        range_max: float | None = None,
        force: bool = False,
    ) -> bool:
        """Weight the particles by a scan (``ranges`` m, ``angles`` rad in the laser frame).

        Runs only the first time, with ``force``, or when the motion since the last update
        exceeds ``update_min_d`` or ``update_min_a``; returns whether it ran. Resamples when
        ESS < ``resample_ess * n``.
        """
        self._require()
        moved = self._moved_d > self.update_min_d or self._moved_a > self.update_min_a
        if not (force or moved or self.updates == 0):
            return False
        beams = self.sensor.select_beams(ranges, angles, range_min, range_max)
        self.weigh(beams, rng)
        return True

    def weigh(self, beams: Beams, rng: np.random.Generator) -> UpdateStats:
        """The ungated sensor update with already-selected beams, then maybe resampling."""
        self._require()
        used = len(beams)
        if self.beam_skip and (
            self.beam_skip_max_spread <= 0 or self._spread_xy() <= self.beam_skip_max_spread
        ):
            ll, skipped = self.sensor.log_likelihood_beamskip(
                self.particles,
                beams,
                self.beam_skip_distance,
                self.beam_skip_threshold,
                self.beam_skip_error_threshold,
            )
            used -= int(skipped.sum())
        else:
            ll = self.sensor.log_likelihood(self.particles, beams)
        lw = self.log_weights + self.likelihood_scale * ll
        log_ev = _logsumexp(lw)
        lw -= log_ev
        w = np.exp(lw)
        n = self.n
        # Log-likelihoods are bounded below (log p_min per beam), so lw is finite and the
        # dot products need no masking (w * lw is -0.0 where w underflows).
        ess = float(1.0 / np.dot(w, w))
        ent = float(-np.dot(w, lw))
        best = int(np.argmax(ll))
        score = self.pose_score(self.particles[best], beams)
        self.log_weights = lw
        self._best = best
        self._score = score
        resampled = ess < self.resample_ess * n
        stats = UpdateStats(
            n_particles=n,
            n_beams=used,
            ess=ess,
            max_log_likelihood=float(ll[best]),
            log_evidence=log_ev,
            entropy=ent / math.log(n) if n > 1 else 0.0,
            max_weight=float(w[int(np.argmax(lw))]),
            score=score,
            resampled=resampled,
        )
        if resampled:
            self.resample(rng)
        self.updates += 1
        self._moved_d = 0.0
        self._moved_a = 0.0
        self.last_stats = stats
        return stats

    def _spread_xy(self) -> float:
        """sqrt(var x + var y) of the weighted particle positions (m)."""
        w = self.weights
        p = self.particles
        mx = float(w @ p[:, 0])
        my = float(w @ p[:, 1])
        return math.sqrt(max(float(w @ ((p[:, 0] - mx) ** 2 + (p[:, 1] - my) ** 2)), 0.0))

    def resample(self, rng: np.random.Generator) -> None:
        """Low-variance resampling to uniform weights (KLD-adaptive count if enabled); with
        ``mode_quota`` > 0, per-mode resampling that keeps look-alike modes apart
        (:func:`vprtool.core.pf_modes.resample_modes`)."""
        self._require()
        w = self.weights
        if not self.kld:
            m = self.n
            idx = None
        else:
            cand = systematic_resample(w, self.max_particles, rng)
            cand = cand[rng.permutation(cand.size)]
            m = self._kld_count(self.particles[cand])
            idx = cand[:m]
        log_w: NDArray[np.float64] | None = None
        if self.mode_quota > 0.0:
            idx, log_w = resample_modes(
                self.particles, self.log_weights, m, self.mode_quota, self.mode_max, self.mode_min_mass, rng
            )
        elif idx is None:
            idx = systematic_resample(w, m, rng)
        # Keep pointing at a copy of the best particle for the score / estimate.
        copies = np.nonzero(idx == self._best)[0]
        if copies.size:
            new_best = int(copies[0])
        else:
            d = np.abs(self.particles[idx] - self.particles[self._best]).sum(axis=1)
            new_best = int(np.argmin(d))
        self.particles = self.particles[idx]
        self.log_weights = log_w if log_w is not None else np.full(idx.size, -math.log(idx.size))
        self._best = new_best

    def _kld_count(self, cand: NDArray[np.float64]) -> int:
        """Smallest prefix of ``cand`` whose size meets the KLD bound of its occupied bins."""
        bx = np.floor(cand[:, 0] / self.kld_bin_xy).astype(np.int64)
        by = np.floor(cand[:, 1] / self.kld_bin_xy).astype(np.int64)
        bt = np.floor((cand[:, 2] + math.pi) / self.kld_bin_yaw).astype(np.int64)
        key = (bx + (1 << 20)) * (1 << 42) + (by + (1 << 20)) * (1 << 21) + bt
        _, first = np.unique(key, return_index=True)
        new = np.zeros(cand.shape[0], dtype=np.int64)
        new[first] = 1
        k = np.cumsum(new)
        m = np.arange(1, cand.shape[0] + 1)
        need = np.maximum(kld_bound(k, self.pf_err, self.pf_z), self.min_particles)
        ok = np.nonzero(m >= need)[0]
        return int(ok[0] + 1) if ok.size else int(cand.shape[0])

    def step(
        self,
        odom_pose: ArrayLike,
        ranges: ArrayLike,
        angles: ArrayLike,
        rng: np.random.Generator,
        range_min: float = 0.0,
        range_max: float | None = None,
    ) -> bool:
        """AMCL's cycle for one scan and the odometry pose at its time (``odom`` frame).

        The first call only weighs. Later calls do nothing until the odometry moved more
        than ``update_min_d`` / ``update_min_a`` since the last update; then the whole motion
        since then is applied in one motion-model step (so its noise does not depend on the
        odometry rate), and the scan is weighed. Returns whether the filter was updated.
        """
        self._require()
        now = np.asarray(odom_pose, dtype=np.float64).reshape(3)
        if self._last_odom is None:
            self._last_odom = now.copy()
            self.update(ranges, angles, rng, range_min, range_max, force=True)
            return True
        if not self.due(now):
            return False
        last = self._last_odom
        self._force_next = False
        self.predict(last, now, rng)
        self._last_odom = now.copy()
        self.update(ranges, angles, rng, range_min, range_max, force=True)
        return True

    def anchor(self, odom_pose: ArrayLike) -> None:
        """Tie the current particles to the odometry pose ``odom_pose`` (``odom`` frame).

        For a cloud that describes the robot at a known time (a relocalization seed): the
        next :meth:`step` applies the whole motion since then and weighs its scan, however
        small the motion. Call it after the particles are initialised.
        """
        self._last_odom = np.asarray(odom_pose, dtype=np.float64).reshape(3).copy()
        self._force_next = True

    def due(self, odom_pose: ArrayLike) -> bool:
        """Whether :meth:`step` at this odometry pose would update (AMCL's motion gate), so
        a caller can skip preparing a scan (e.g. deskewing it) that would not be used."""
        if self._last_odom is None or self._force_next:
            return True
        now = np.asarray(odom_pose, dtype=np.float64).reshape(3)
        last = self._last_odom
        d = math.hypot(float(now[0] - last[0]), float(now[1] - last[1]))
        a = abs(wrap_scalar(float(now[2] - last[2])))
        return not (d <= self.update_min_d and a <= self.update_min_a)

    def respread(self, fraction: float, rng: np.random.Generator) -> None:
        """AMCL-style recovery: replace the lightest ``fraction`` of the particles by
        particles uniform over the free space (weights reset to uniform). The odometry
        anchor of :meth:`step` is kept, so tracking goes on from the same odometry pose."""
        self._require()
        n = self.n
        k = int(round(min(max(fraction, 0.0), 1.0) * n))
        if k == 0:
            return
        anchor = self._last_odom
        keep = self.particles[np.argsort(self.log_weights)[k:]]
        self.init_uniform(k, rng)
        self.set_particles(np.vstack([keep, self.particles]))
        self._last_odom = anchor

    def pose_score(self, pose: ArrayLike, beams: Beams) -> float:
        """Convergence score of one pose with the filter's ``score_model``."""
        if self.score_model == "occlusion":
            return self.sensor.score_occluded(pose, beams, self.score_max_occluded, self.score_short_margin)
        return float(self.sensor.score(pose, beams, self.score_trim)[0])

    def scan_points(
        self,
        pose: ArrayLike,
        ranges: ArrayLike,
        angles: ArrayLike,
        range_min: float = 0.0,
        range_max: float | None = None,
    ) -> NDArray[np.float64]:
        """Map-frame (x, y) of every valid scan endpoint seen from ``pose`` (for plots)."""
        beams = self.sensor.select_beams(ranges, angles, range_min, range_max, count=np.asarray(ranges).size)
        return transform_points(pose, beams.points)

    # --- output -------------------------------------------------------------------------
    def estimate(self) -> Estimate:
        """Pose of the heaviest particle cluster (weighted mean x, y; circular mean yaw),
        spread of all particles, and the convergence score of the best particle.

        Clusters: particles binned on a 0.5 m grid, 8-connected bins form a cluster (like
        AMCL's kd-tree clusters, without yaw).
        """
        self._require()
        p = self.particles
        w = self.weights
        mx = float(np.sum(w * p[:, 0]))
        my = float(np.sum(w * p[:, 1]))
        var = float(np.sum(w * ((p[:, 0] - mx) ** 2 + (p[:, 1] - my) ** 2)))
        spread = math.sqrt(max(var, 0.0))
        c = float(np.sum(w * np.cos(p[:, 2])))
        s = float(np.sum(w * np.sin(p[:, 2])))
        r = min(max(math.hypot(c, s), 1e-12), 1.0)
        yaw_std = math.sqrt(-2.0 * math.log(r))
        members = self._best_cluster(p, w)
        wm = w[members]
        tot = float(wm.sum())
        pose = np.array(
            [
                float(np.sum(wm * p[members, 0]) / tot),
                float(np.sum(wm * p[members, 1]) / tot),
                circular_mean(p[members, 2], wm),
            ]
        )
        d2 = (p[members, 0] - pose[0]) ** 2 + (p[members, 1] - pose[1]) ** 2
        mode_spread = math.sqrt(max(float(np.sum(wm * d2) / tot), 0.0))
        return Estimate(
            pose,
            spread,
            yaw_std,
            self._score,
            self.n,
            self.ess(),
            min(tot / float(w.sum()), 1.0),
            mode_spread,
        )

    def modes(self, k: int = 8, min_mass: float = 1e-3) -> list[tuple[NDArray[np.float64], float]]:
        """The ``k`` heaviest particle clusters holding at least ``min_mass`` of the weight,
        heaviest first: each its weighted mean pose (x, y, yaw in ``map``) and weight share
        (:func:`vprtool.core.pf_modes.heaviest_modes`)."""
        self._require()
        return heaviest_modes(self.particles, self.weights, k, min_mass)

    def _best_cluster(self, p: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.int64]:
        pl = cluster_labels(p)
        mass = np.bincount(pl, weights=w)
        return np.nonzero(pl == int(np.argmax(mass)))[0].astype(np.int64)

    @property
    def score(self) -> float:
        """Convergence score of the best particle at the last update (0 before any)."""
        return self._score

    def converged(self, score_threshold: float = 0.85, spread_max: float = 0.3) -> bool:
        """Thesis rule plus a spread bound: score >= threshold and spread <= spread_max (m)."""
        if self.n == 0 or self.updates == 0:
            return False
        from vprtool.core.filter_loop import ConvergenceRule  # filter_loop imports this module

        return ConvergenceRule(score_threshold, spread_max).holds(self.estimate())
