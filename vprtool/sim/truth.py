"""The simulator's hidden truth, as written to ``truth/`` next to a simulated data set (never
read by the pipeline, only by tests and benchmarks): the world's furniture before and after
the dynamic env's rearrangement, the people's walks, the rig, lidar and camera models, and
the Vicon→map offset. Poses and polygons in ``map``, metres and radians; ``t_s`` seconds from
the run's start.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypedDict

from vprtool.sim.camera import CameraModel
from vprtool.sim.dynamic import Rearrangement, Walker
from vprtool.sim.lidar import LidarModel
from vprtool.sim.record import Rig, ViconSetup
from vprtool.sim.world import World

__all__ = ["WalkerTruth", "WorldTruth", "vicon_truth", "walker_truth", "world_truth"]


class WalkerTruth(TypedDict):
    """One person's walk: knot times (s), positions (m), radius and height (m)."""

    t_s: list[float]
    xy: list[list[float]]
    radius: float
    height: float


class WorldTruth(TypedDict, total=False):
    """``truth/world.json``; the ``*_dynamic``, ``moved``, ``added`` and ``people`` keys only
    when the data set has dynamic trials (``people``: trial name → its walkers)."""

    world: str
    start_pose: list[float]
    furniture_static: list[dict[str, Any]]
    rig: dict[str, Any]
    lidar: dict[str, Any]
    camera: dict[str, float]
    furniture_dynamic: list[dict[str, Any]]
    moved: dict[str, list[float]]
    added: list[str]
    people: dict[str, list[WalkerTruth]]


def walker_truth(walkers: list[Walker]) -> list[WalkerTruth]:
    """The walks of one dynamic trial, rounded to the µm/µs the truth files keep."""
    return [
        {
            "t_s": wk.t_s.round(6).tolist(),
            "xy": wk.xy.round(6).tolist(),
            "radius": wk.radius,
            "height": wk.height,
        }
        for wk in walkers
    ]


def world_truth(
    world: World,
    rig: Rig,
    lidar: LidarModel,
    camera: CameraModel,
    rearr: Rearrangement | None,
    people: dict[str, list[WalkerTruth]],
) -> WorldTruth:
    """``truth/world.json`` of a data set simulated in ``world`` with this rig and sensors;
    ``rearr``: the dynamic env's furniture (None without dynamic trials)."""
    info: WorldTruth = {
        "world": world.name,
        "start_pose": list(world.start_pose),
        "furniture_static": [
            {"name": p.name, "polygon": p.polygon.round(6).tolist(), "height": p.height, "movable": p.movable}
            for p in world.furniture
        ],
        "rig": {"laser": list(rig.laser), "camera": list(rig.camera), "odom_rate_hz": rig.odom_rate_hz},
        "lidar": dataclasses.asdict(lidar),
        "camera": {
            "width": camera.width,
            "height": camera.height,
            "hfov_deg": camera.hfov_deg,
            "vfov_deg": camera.vfov_deg,
            "z": camera.z,
        },
    }
    if rearr is not None:
        info["furniture_dynamic"] = [
            {"name": p.name, "polygon": p.polygon.round(6).tolist(), "height": p.height}
            for p in rearr.furniture
        ]
        info["moved"] = {k: list(v) for k, v in rearr.moved.items()}
        info["added"] = rearr.added
        info["people"] = people
    return info


def vicon_truth(vicon: ViconSetup) -> dict[str, float | str]:
    """``truth/vicon_to_map.json``: the pose of the Vicon frame in ``map`` and its convention."""
    return {
        "x": vicon.vicon_to_map[0],
        "y": vicon.vicon_to_map[1],
        "yaw": vicon.vicon_to_map[2],
        "convention": "pose of the vicon frame in map: p_map = se2_compose((x, y, yaw), p_vicon)",
    }
