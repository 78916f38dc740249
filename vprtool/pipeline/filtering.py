"""The particle filter as every command builds it from the ``filter`` config section."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vprtool.config import FilterConfig
from vprtool.core.grid import OccupancyGrid
from vprtool.core.particle_filter import ParticleFilter
from vprtool.core.sensor import LikelihoodField


def make_filter(
    grid: OccupancyGrid, f: FilterConfig, laser_pose: Sequence[float] | np.ndarray
) -> ParticleFilter:
    """Likelihood-field sensor on ``grid`` + AMCL-like filter with the settings of ``f``.

    ``laser_pose``: (x, y, yaw) of the laser in ``base_link`` (metres, radians).
    """
    sensor = LikelihoodField(
        grid,
        z_hit=f.z_hit,
        z_rand=f.z_rand,
        sigma_hit=f.sigma_hit,
        max_range=f.laser_max_range,
        max_dist=f.likelihood_max_dist,
        beams=f.beams,
        laser_pose=tuple(float(v) for v in laser_pose),
    )
    return ParticleFilter(
        sensor,
        alphas=tuple(f.alphas),
        update_min_d=f.update_min_d,
        update_min_a=f.update_min_a,
        resample_ess=f.resample_ess,
        kld=f.kld,
        min_particles=f.min_particles,
        max_particles=f.max_particles,
        pf_err=f.pf_err,
        pf_z=f.pf_z,
        likelihood_scale=f.likelihood_scale,
        score_trim=f.score_trim,
        score_model=f.score_model,
        score_max_occluded=f.score_max_occluded,
        score_short_margin=f.score_short_margin,
        beam_skip=f.beam_skip,
        beam_skip_distance=f.beam_skip_distance,
        beam_skip_threshold=f.beam_skip_threshold,
        beam_skip_error_threshold=f.beam_skip_error_threshold,
        beam_skip_max_spread=f.beam_skip_max_spread,
    )
