"""Where a simulated data set's trials stand and the route its mapping run drives: kidnap
positions spread over the free space (over the named rooms where the world has them) with
uniform headings, and a tour through a lattice of waypoints. Positions in ``map``, metres
and radians.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from vprtool.errors import SimError
from vprtool.sim.dynamic import trial_positions
from vprtool.sim.robot import PlanningGrid, lattice_waypoints, plan_tour
from vprtool.sim.world import RouteParams, World
from vprtool.sim.worlds import place_positions

__all__ = ["mapping_route", "route_params", "trial_poses"]

F64 = NDArray[np.float64]


def trial_poses(
    world: World, pg: PlanningGrid, n: int, rng: np.random.Generator, world_name: str
) -> tuple[F64, F64]:
    """``n`` kidnap positions (n × 2, m) at least 0.5 m from obstacles and their headings (rad);
    SimError when the world has no such free space (``world_name``: as the user gave it)."""
    if not n:
        return np.zeros((0, 2)), np.zeros(0)
    try:
        # Worlds that name their rooms spread the positions over the rooms.
        positions = (
            place_positions(pg, world.places, n, rng, clearance=0.5)
            if world.places
            else trial_positions(pg, n, rng, clearance=0.5)
        )
    except ValueError:
        raise SimError(
            f"world {world_name!r} has no free space 0.5 m from obstacles for trial positions"
        ) from None
    return positions, rng.uniform(-np.pi, np.pi, size=n)


def route_params(
    world: World, route: RouteParams | None, spacing: float | None, spin_every: int | None
) -> RouteParams:
    """The mapping route's parameters: ``route`` when given, else the world's with the
    ``sim.mapping_spacing`` / ``sim.mapping_spin_every`` overrides (None = the world's)."""
    if route is not None:
        return route
    if spacing is None and spin_every is None:
        return world.route
    return dataclasses.replace(
        world.route,
        spacing=world.route.spacing if spacing is None else spacing,
        spin_every=world.route.spin_every if spin_every is None else spin_every,
    )


def mapping_route(
    world: World, pg: PlanningGrid, rp: RouteParams, rng: np.random.Generator, world_name: str
) -> list[F64]:
    """The mapping run's tour from the world's start: one planned path per waypoint of a
    lattice ``rp.spacing`` apart (at most ``rp.max_waypoints``); SimError when none plans."""
    waypoints = lattice_waypoints(pg, rp.spacing, rp.clearance, rng)
    start = np.asarray(world.start_pose[:2], dtype=np.float64)
    paths = plan_tour(pg, start, waypoints, path_clear=0.3)
    if rp.max_waypoints is not None:
        paths = paths[: max(1, rp.max_waypoints)]
    if not paths:
        raise SimError(f"world {world_name!r}: no route through the free space could be planned")
    return paths
