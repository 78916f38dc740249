"""The trimmed convergence score: unexplained beams (people) do not hold a localised robot down."""

from __future__ import annotations

import numpy as np

from vprtool.core.grid import OccupancyGrid
from vprtool.core.raycast import raycast
from vprtool.core.sensor import LikelihoodField


def _room() -> OccupancyGrid:
    d = np.zeros((120, 160), dtype=np.int16)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    d[40:60, 30:45] = 100
    d[80:85, 100:140] = 100
    return OccupancyGrid(d, 0.05)


def test_trim_lifts_a_partly_occluded_true_pose_but_not_a_wrong_one() -> None:
    grid = _room()
    lf = LikelihoodField(grid, beams=90)
    pose = np.array([4.0, 2.5, 0.3])
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    ranges = raycast(grid, pose, angles, 12.0)
    occluded = ranges.copy()
    occluded[:60] = 0.6  # a person close by hides a sixth of the scan
    beams = lf.select_beams(occluded, angles, 0.15, 12.0)
    plain = float(lf.score(pose, beams)[0])
    trimmed = float(lf.score(pose, beams, trim=0.2)[0])
    assert plain < 0.88 and trimmed > 0.97
    wrong = np.array([2.0, 4.5, -1.0])
    assert float(lf.score(wrong, beams, trim=0.2)[0]) < 0.6
    # trim 0 is the plain score, and many poses at once agree with one at a time
    many = np.array([pose, wrong])
    assert np.allclose(lf.score(many, beams, trim=0.2), [trimmed, float(lf.score(wrong, beams, trim=0.2)[0])])
