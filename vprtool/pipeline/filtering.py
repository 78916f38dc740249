"""The particle filter as every command builds it from the ``filter`` config section.

The section's keys are the constructor arguments of :class:`LikelihoodField` and
:class:`ParticleFilter` by name (two keys are renamed, see :data:`SENSOR_KEYS`); the rest
(seeding, convergence, recovery, time limit) belong to the loop that runs the filter.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vprtool.config import FilterConfig, section_kwargs
from vprtool.core.grid import OccupancyGrid
from vprtool.core.particle_filter import ParticleFilter
from vprtool.core.sensor import LikelihoodField

#: Config keys whose constructor argument has another name (the config says whose range).
SENSOR_KEYS = {"laser_max_range": "max_range", "likelihood_max_dist": "max_dist"}


def make_filter(
    grid: OccupancyGrid, f: FilterConfig, laser_pose: Sequence[float] | np.ndarray
) -> ParticleFilter:
    """Likelihood-field sensor on ``grid`` + AMCL-like filter with the settings of ``f``.

    ``laser_pose``: (x, y, yaw) of the laser in ``base_link`` (metres, radians).
    """
    sensor = LikelihoodField(
        grid,
        laser_pose=tuple(float(v) for v in laser_pose),
        **section_kwargs(LikelihoodField, f, SENSOR_KEYS),
    )
    return ParticleFilter(sensor, **section_kwargs(ParticleFilter, f))
