"""The SLAM-like map: walls occupied where they are, seen space free, the rest unknown."""

from __future__ import annotations

import numpy as np

from vprtool.core.grid import OCCUPIED
from vprtool.sim.lidar import LidarModel
from vprtool.sim.mapbuild import OccupancyMapper
from vprtool.sim.world import World


def test_map_from_scans_matches_the_true_walls(lab: World) -> None:
    lid = LidarModel()
    rng = np.random.default_rng(0)
    sc = lab.scene()
    mapper = OccupancyMapper(0.05)
    poses = [(x, y, a) for x in (0.0, 1.5, 3.0, 6.0, 9.0) for y in (0.0, 1.5, 3.5) for a in (0.0, 1.0, 2.0)]
    laser = np.array([np.tile(p, (lid.beams, 1)) for p in poses])
    t, cos, _ = lid.static_ranges(sc, laser)
    for i in range(len(poses)):
        mapper.add_scan(laser[i], lid.beam_angles(), lid.measure(t[i], cos[i], rng), lid.range_max)
    g = mapper.to_grid()
    truth = lab.truth_grid()
    assert g.origin[2] == 0.0 and g.resolution == 0.05
    # Nearly every occupied cell of the map lies within 2 cells of a true obstacle ...
    occ_xy = g.cell_to_world(np.argwhere(g.data == OCCUPIED)[:, ::-1])
    d = truth.distance_at(occ_xy, 1.0)
    assert np.mean(d <= 0.1) > 0.97
    # ... the scan origins are free, and the space outside the lab is unknown.
    assert g.is_free(np.array([p[:2] for p in poses])).all()
    assert g.value_at(np.array([[-2.4, 3.0]]))[0] in (-1,)
    # Walls are mapped: the west wall is occupied wherever no furniture hides it.
    ys = np.concatenate([np.arange(-1.0, 2.4, 0.05), np.arange(4.0, 7.0, 0.05)])
    wall = np.max(
        [g.value_at(np.column_stack([np.full(ys.size, x), ys])) for x in (-1.57, -1.52, -1.47)], axis=0
    )
    assert np.mean(wall == OCCUPIED) > 0.9
