"""The judge's map-twin search (vprtool.pipeline.judge.map_twins): the places where the map
looks as it does around a pose, found from the map alone."""

from __future__ import annotations

import math

import numpy as np

from vprtool.config import load_config
from vprtool.core.geometry import angle_diff
from vprtool.core.grid import OccupancyGrid
from vprtool.pipeline.judge import map_twins
from vprtool.pipeline.reloc_scan import pyramid_for

RES = 0.05


def _floor() -> OccupancyGrid:
    """Three 4 x 3 m rooms in a row, each with a door to a corridor below: rooms 0 and 1 are
    identical (a cupboard in the same corner), room 2 has its cupboard in the other corner."""
    W, H = int(14 / RES), int(7 / RES)
    d = np.full((H, W), 0, dtype=np.int16)
    d[0, :] = d[-1, :] = 100
    d[:, 0] = d[:, -1] = 100
    wall_y = int(3 / RES)  # corridor below y = 3 m, rooms above
    d[wall_y, :] = 100
    for k in range(3):
        x0 = int((1 + 4.2 * k) / RES)
        d[wall_y:, x0] = 100  # the room's west wall
        d[wall_y, x0 + 20 : x0 + 36] = 0  # its door
        if k < 2:
            d[-21:-1, x0 + 1 : x0 + 15] = 100  # cupboard in the north-west corner
        else:
            d[-21:-1, x0 + 60 : x0 + 74] = 100  # ... in the north-east corner
    d[wall_y:, int(13.6 / RES)] = 100
    return OccupancyGrid(d, RES)


def test_map_twins_finds_the_identical_room_and_not_the_different_one() -> None:
    grid = _floor()
    cfg = load_config("default", [])
    pyr = pyramid_for(grid, cfg)
    here = np.array([1.0 + 2.0, 5.0, 0.4])  # in room 0
    twins, scores = map_twins(pyr, grid, here, cfg)
    assert twins.shape == (scores.size, 3) and scores.size >= 2

    def at(q: np.ndarray) -> int:
        hits = [
            i
            for i, t in enumerate(twins)
            if math.hypot(t[0] - q[0], t[1] - q[1]) < 0.2 and abs(angle_diff(t[2], q[2])) < math.radians(5)
        ]
        assert len(hits) == 1, (q, twins)
        return hits[0]

    me, twin = at(here), at(here + np.array([4.2, 0.0, 0.0]))  # itself, and one room east
    assert abs(scores[twin] - scores[me]) < 0.01
    # the third room (its cupboard in the other corner) fits the map's view clearly worse
    third = [i for i, t in enumerate(twins) if 1.0 + 8.4 <= t[0] <= 13.6 and t[1] > 3.0]
    assert all(scores[i] < scores[me] - 0.03 for i in third)
    # from the third room: no place in rooms 0 and 1 fits as well as itself
    t3, s3 = map_twins(pyr, grid, np.array([1.0 + 8.4 + 2.0, 5.0, 0.4]), cfg)
    best = int(np.argmax(s3))
    assert t3[best][0] > 1.0 + 8.4
    assert all(s3[i] < s3[best] - 0.03 for i, t in enumerate(t3) if t[1] > 3.0 and t[0] < 1.0 + 8.4)


def test_map_twins_of_a_pose_inside_a_wall_is_empty_or_well_formed() -> None:
    grid = _floor()
    cfg = load_config("default", [])
    poses, scores = map_twins(pyramid_for(grid, cfg), grid, np.array([0.0, 0.0, 0.0]), cfg)
    assert poses.ndim == 2 and poses.shape == (scores.size, 3)
