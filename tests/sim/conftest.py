"""Shared fixtures for the simulator tests (built once per session: they are deterministic)."""

from __future__ import annotations

import numpy as np
import pytest

from vprtool.sim.world import World
from vprtool.sim.worlds import lab_world


@pytest.fixture(scope="session")
def lab() -> World:
    return lab_world(np.random.default_rng(7))
