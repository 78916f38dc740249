"""Dynamic environment: furniture moved away from trial spots, people walking safely, and the
sensors see a difference exactly where the world changed."""

from __future__ import annotations

import numpy as np

from vprtool.sim.dynamic import make_walkers, rearrange_furniture, trial_positions
from vprtool.sim.lidar import LidarModel
from vprtool.sim.robot import PlanningGrid
from vprtool.sim.world import FURNITURE, PERSON, World


def test_trial_positions_spread_and_clear(lab: World) -> None:
    pg = PlanningGrid.from_grid(lab.truth_grid(), 0.1)
    pts = trial_positions(pg, 10, np.random.default_rng(0), clearance=0.5)
    assert pts.shape == (10, 2)
    assert np.all(pg.clearance_at(pts) >= 0.5)
    d = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
    assert d[np.triu_indices(10, 1)].min() > 1.5  # spread over the room, like Fig. 5.2


def test_rearrangement_moves_furniture_away_from_trial_spots(lab: World) -> None:
    keep = np.array([[0.0, 0.0], [5.0, 2.0], [8.0, 3.0]])
    r = rearrange_furniture(lab, keep, np.random.default_rng(1))
    assert len(r.moved) >= 2 and len(r.added) == 1
    static = {p.name: p for p in lab.furniture}
    for p in r.furniture:
        if p.name in r.moved:
            shift = np.hypot(*(p.centroid - static[p.name].centroid))
            assert 0.5 - 1e-9 <= shift <= 1.5 + 1e-9
            assert static[p.name].movable
        if p.name in r.moved or p.name in r.added:
            d = np.hypot(
                *(np.concatenate([p.polygon, p.centroid[None]])[:, None, :] - keep[None]).transpose(2, 0, 1)
            )
            assert d.min() >= 0.8
        else:
            np.testing.assert_array_equal(p.polygon, static[p.name].polygon)
    # The new layout still fits: moved pieces overlap neither walls nor each other.
    g = lab.truth_grid(furniture=r.furniture)
    assert g.is_free(keep).all()


def test_scans_differ_only_where_the_world_changed(lab: World) -> None:
    pose = np.array([5.0, 2.0, 0.3])
    r = rearrange_furniture(lab, pose[None, :2], np.random.default_rng(2))
    pg = PlanningGrid.from_grid(lab.truth_grid(furniture=r.furniture), 0.1)
    walkers = make_walkers(pg, pose[:2], 15.0, np.random.default_rng(3), lab.person_tex, 3)
    lid = LidarModel()
    changed = set(r.moved) | set(r.added)
    names_dyn = [p.name for p in r.furniture]
    names_sta = [p.name for p in lab.furniture]
    n_diff = 0
    for t in (0.0, 5.0, 10.0):
        s_static = lab.scene()
        s_dyn = lab.scene(furniture=r.furniture, people=[w.at(t) for w in walkers])
        laser = np.tile(pose, (lid.beams, 1))
        ang = pose[2] + lid.beam_angles()
        dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        hs, ks = s_static.cast_all(laser[:, :2], dirs, lid.range_max, lid.z)
        hd, kd = s_dyn.cast_all(laser[:, :2], dirs, lid.range_max, lid.z)
        explained = np.zeros(lid.beams, dtype=bool)
        explained |= kd == PERSON
        dyn_names = np.array(
            [names_dyn[i] if k == FURNITURE else "" for i, k in zip(hd.index, kd, strict=True)]
        )
        sta_names = np.array(
            [names_sta[i] if k == FURNITURE else "" for i, k in zip(hs.index, ks, strict=True)]
        )
        explained |= np.isin(dyn_names, list(changed)) | np.isin(sta_names, list(changed))
        same = np.isclose(np.nan_to_num(hs.t, posinf=99), np.nan_to_num(hd.t, posinf=99), rtol=0, atol=1e-12)
        # Only beams that meet a moved piece or a person change ...
        assert np.all(same | explained)
        # ... and beams that meet nothing changed are bit-identical.
        np.testing.assert_array_equal(hs.t[~explained], hd.t[~explained])
        n_diff += int((~same).sum())
    assert n_diff > 0


def test_walkers_keep_away_from_the_robot_and_walls(lab: World) -> None:
    pg = PlanningGrid.from_grid(lab.truth_grid(), 0.1)
    robot = np.array([4.5, 2.0])
    walkers = make_walkers(pg, robot, 20.0, np.random.default_rng(4), lab.person_tex, 3)
    assert len(walkers) == 3
    moved = 0.0
    for w in walkers:
        ts = np.arange(0.0, 20.0, 0.05)
        xy = np.array([[w.at(t).x, w.at(t).y] for t in ts])
        assert np.hypot(*(xy - robot).T).min() >= 0.7 - 1e-9
        assert pg.clearance_at(xy).min() >= 0.3 - 0.1  # coarse grid: within one planning cell
        moved += float(np.hypot(*np.diff(xy, axis=0).T).sum())
        speed = np.hypot(*np.diff(xy, axis=0).T) / 0.05
        assert speed.max() <= 1.1 + 1e-6
    assert moved > 5.0
