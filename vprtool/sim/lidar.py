"""Planar lidar like the Slamtec RPLidar A1: 360 beams at 1°, 0.15–12 m, 5.5 Hz.

Each beam is cast from the laser pose at its own time (the head rotates during the scan, so a
scan of a moving robot is skewed, as with the real sensor; ``time_increment`` says so in the
message). Range noise is Gaussian with a standard deviation of ``noise_frac`` of the range;
beams drop out (inf) at random, more often at grazing incidence; returns outside
[range_min, range_max] are inf, like the ROS driver reports them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vprtool.sim.world import PERSON, Scene

F64 = NDArray[np.float64]


@dataclass
class LidarModel:
    """RPLidar-A1-like scanner mounted ``z`` metres above the floor."""

    beams: int = 360  # per revolution, evenly spaced
    angle_min: float = -np.pi  # rad, the first beam's bearing
    range_min: float = 0.15  # m
    range_max: float = 12.0  # m; further returns are lost
    rate_hz: float = 5.5  # revolutions per second
    noise_frac: float = 0.01  # range noise sigma as a fraction of the range ...
    noise_min: float = 0.003  # ... but at least this (m)
    dropout: float = 0.01  # chance a beam returns nothing
    grazing_dropout: float = 0.3  # extra chance at a grazing angle of incidence
    z: float = 0.38  # m above the floor

    @property
    def angle_increment(self) -> float:
        return 2.0 * np.pi / self.beams

    @property
    def scan_time(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def time_increment(self) -> float:
        return self.scan_time / self.beams

    def beam_angles(self) -> F64:
        return np.asarray(self.angle_min + self.angle_increment * np.arange(self.beams), dtype=np.float64)

    def true_ranges(
        self, scene: Scene, laser_poses: F64
    ) -> tuple[F64, F64, NDArray[np.int8], NDArray[np.int64]]:
        """Noise-free ranges per beam from per-beam laser poses (beams, 3) in ``map``.

        Returns (range m, inf = no return within range_max; |cos| incidence; hit kind; index).
        """
        p = np.asarray(laser_poses, dtype=np.float64).reshape(-1, 3)
        ang = p[:, 2] + self.beam_angles()
        dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        hits, kind = scene.cast_all(p[:, :2], dirs, self.range_max, min_height=self.z)
        return hits.t, hits.cos, kind, hits.index

    def static_ranges(
        self, scene: Scene, laser_poses: F64, chunk: int = 32
    ) -> tuple[F64, F64, NDArray[np.int8]]:
        """Noise-free ranges of many scans against structure and furniture (no people).

        ``laser_poses`` (scans, beams, 3); returns range, |cos| incidence and hit kind, each
        (scans, beams). Scans are cast ``chunk`` at a time: one vectorised call over many rays
        costs far less than one call per scan.
        """
        p = np.asarray(laser_poses, dtype=np.float64).reshape(-1, self.beams, 3)
        n = p.shape[0]
        rng_t = np.full((n, self.beams), np.inf)
        cos = np.ones((n, self.beams))
        kind = np.zeros((n, self.beams), dtype=np.int8)
        ang_off = self.beam_angles()
        for s in range(0, n, chunk):
            q = p[s : s + chunk].reshape(-1, 3)
            ang = q[:, 2] + np.tile(ang_off, q.shape[0] // self.beams)
            dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
            hits, k = scene.cast_static(q[:, :2], dirs, self.range_max, min_height=self.z)
            m = q.shape[0] // self.beams
            rng_t[s : s + m] = hits.t.reshape(m, self.beams)
            cos[s : s + m] = hits.cos.reshape(m, self.beams)
            kind[s : s + m] = k.reshape(m, self.beams)
        return rng_t, cos, kind

    def add_people(
        self, scene: Scene, laser_poses: F64, t: F64, cos: F64, kind: NDArray[np.int8]
    ) -> tuple[F64, F64, NDArray[np.int8]]:
        """Combine one scan's static ranges with the people in ``scene`` (nearest wins)."""
        if not scene.people:
            return t, cos, kind
        p = np.asarray(laser_poses, dtype=np.float64).reshape(-1, 3)
        ang = p[:, 2] + self.beam_angles()
        dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        ph = scene.cast_people(p[:, :2], dirs, self.range_max)
        closer = ph.t < t
        return (
            np.where(closer, ph.t, t),
            np.where(closer, ph.cos, cos),
            np.where(closer, PERSON, kind).astype(np.int8),
        )

    def measure(self, true_range: F64, cos_inc: F64, rng: np.random.Generator) -> NDArray[np.float32]:
        """Add range noise and dropouts. The same number of draws happens whatever the scene,
        so two scenes measured with equal generator states differ only where their geometry does."""
        n = true_range.size
        noise = rng.standard_normal(n)
        u = rng.random(n)
        with np.errstate(invalid="ignore"):
            sigma = np.maximum(self.noise_frac * true_range, self.noise_min)
            r = true_range + sigma * noise
            p_drop = self.dropout + self.grazing_dropout * (cos_inc < 0.12)
            bad = ~np.isfinite(r) | (r < self.range_min) | (r > self.range_max) | (u < p_drop)
        out = np.where(bad, np.inf, r).astype(np.float32)
        return out
