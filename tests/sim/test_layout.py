"""Trial positions and the mapping route of a simulated data set (vprtool.sim.layout)."""

from __future__ import annotations

import numpy as np
import pytest

from vprtool.errors import SimError
from vprtool.sim.layout import mapping_route, route_params, trial_poses
from vprtool.sim.robot import PlanningGrid
from vprtool.sim.world import RouteParams, World


def test_trial_poses_are_free_and_seeded(lab: World) -> None:
    pg = PlanningGrid.from_grid(lab.truth_grid(), 0.1)
    xy, yaw = trial_poses(lab, pg, 4, np.random.default_rng(2), "lab")
    again, _ = trial_poses(lab, pg, 4, np.random.default_rng(2), "lab")
    np.testing.assert_array_equal(xy, again)
    assert xy.shape == (4, 2) and yaw.shape == (4,) and np.all(np.abs(yaw) <= np.pi)
    assert np.all(lab.truth_grid().near_free(xy, 0.0))
    none, no_yaw = trial_poses(lab, pg, 0, np.random.default_rng(2), "lab")
    assert none.shape == (0, 2) and no_yaw.size == 0


def test_route_params_overrides_and_a_route_that_cannot_plan(lab: World) -> None:
    given = RouteParams(spacing=5.0, spin_every=0)
    assert route_params(lab, given, 1.0, 3) is given  # a given route wins over the overrides
    assert route_params(lab, None, None, None) == lab.route
    rp = route_params(lab, None, 3.5, None)
    assert rp.spacing == 3.5 and rp.spin_every == lab.route.spin_every
    pg = PlanningGrid.from_grid(lab.truth_grid(), 0.1)
    paths = mapping_route(lab, pg, RouteParams(spacing=3.0, max_waypoints=2), np.random.default_rng(0), "lab")
    assert len(paths) == 2 and all(p.shape[1] == 2 for p in paths)
    with pytest.raises(SimError, match="clearance"):
        mapping_route(lab, pg, RouteParams(spacing=3.0, clearance=50.0), np.random.default_rng(0), "lab")
