"""The simulator's hidden truth records (vprtool.sim.truth)."""

from __future__ import annotations

import numpy as np

from vprtool.sim.camera import CameraModel
from vprtool.sim.dynamic import Rearrangement, Walker
from vprtool.sim.lidar import LidarModel
from vprtool.sim.record import ViconSetup, rig_for_profile
from vprtool.sim.truth import vicon_truth, walker_truth, world_truth
from vprtool.sim.world import World


def test_world_truth_has_the_dynamic_keys_only_with_a_rearrangement(lab: World) -> None:
    rig, lidar, cam = rig_for_profile("default"), LidarModel(), CameraModel(64, 48)
    static = world_truth(lab, rig, lidar, cam, None, {})
    assert static["world"] == "lab" and len(static["furniture_static"]) == len(lab.furniture)
    assert "people" not in static and static["camera"]["width"] == 64
    moved = Rearrangement(list(lab.furniture), {"sofa": (0.5, 0.0, 0.1)}, ["box-9"])
    walk = Walker(np.array([0.0, 1.0]), np.array([[1.0, 2.0], [1.5, 2.0000004]]), 0.2, 1.7, 0)
    people = {"trial_01_dynamic": walker_truth([walk])}
    dyn = world_truth(lab, rig, lidar, cam, moved, people)
    assert dyn["moved"] == {"sofa": [0.5, 0.0, 0.1]} and dyn["added"] == ["box-9"]
    assert dyn["people"]["trial_01_dynamic"][0]["xy"] == [[1.0, 2.0], [1.5, 2.0]]  # rounded to µm


def test_vicon_truth_is_the_offset_with_its_convention() -> None:
    v = vicon_truth(ViconSetup((1.0, -2.0, 0.5)))
    assert (v["x"], v["y"], v["yaw"]) == (1.0, -2.0, 0.5) and "p_map" in str(v["convention"])
