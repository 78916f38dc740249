"""The particle filter as every command builds it from the ``filter`` config section.

The section's keys are the constructor arguments of :class:`LikelihoodField` and
:class:`ParticleFilter` by name (two keys are renamed, see :data:`SENSOR_KEYS`); the rest
(seeding, convergence, recovery, time limit) belong to the loop that runs the filter.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from vprtool.config import FilterConfig
from vprtool.core.grid import OccupancyGrid
from vprtool.core.particle_filter import ParticleFilter
from vprtool.core.sensor import LikelihoodField

#: Config keys whose constructor argument has another name (the config says whose range).
SENSOR_KEYS = {"laser_max_range": "max_range", "likelihood_max_dist": "max_dist"}


def _kwargs(ctor: Callable[..., Any], section: Any, renames: dict[str, str]) -> dict[str, Any]:
    """The constructor's keyword arguments taken from a config section by name."""
    params = inspect.signature(ctor).parameters
    out: dict[str, Any] = {}
    for f in dataclasses.fields(section):
        name = renames.get(f.name, f.name)
        if name in params:
            value = getattr(section, f.name)
            out[name] = tuple(value) if isinstance(value, list) else value
    return out


def make_filter(
    grid: OccupancyGrid, f: FilterConfig, laser_pose: Sequence[float] | np.ndarray
) -> ParticleFilter:
    """Likelihood-field sensor on ``grid`` + AMCL-like filter with the settings of ``f``.

    ``laser_pose``: (x, y, yaw) of the laser in ``base_link`` (metres, radians).
    """
    sensor = LikelihoodField(
        grid, laser_pose=tuple(float(v) for v in laser_pose), **_kwargs(LikelihoodField, f, SENSOR_KEYS)
    )
    return ParticleFilter(sensor, **_kwargs(ParticleFilter, f, {}))
