"""Camera: deterministic, geometrically right, nearby poses look alike, far ones do not."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from vprtool.sim.camera import CameraModel, Light
from vprtool.sim.textures import TextureBuilder
from vprtool.sim.world import FloorModel, SegmentStructure, World

TEX_H, TEX_W = 160, 128


def solid_world(d: float) -> World:
    """A long corridor ending in a white wall ``d`` m ahead of the origin; black floor/ceiling."""
    tb = TextureBuilder()
    white = tb.add(np.ones((TEX_H, TEX_W, 3), np.float32), 2.0, "white")
    black = tb.add(np.zeros((TEX_H, TEX_W, 3), np.float32), 2.0, "black")
    grey = tb.add(np.full((TEX_H, TEX_W, 3), 0.5, np.float32), 1.0, "grey")
    p0 = np.array([[d, -50.0], [-1.0, 50.0], [-1.0, -50.0], [d, 50.0]])
    p1 = np.array([[d, 50.0], [-1.0, -50.0], [d, -50.0], [-1.0, 50.0]])
    st = SegmentStructure(p0, p1, np.array([white, black, black, black]), np.zeros(4))
    floor = FloorModel(np.full((1, 1), black, dtype=np.int64), 1000.0, (-500.0, -500.0))
    return World("solid", st, [], tb.build(), floor, black, [grey], {"box": [grey]}, (0.0, 0.0, 0.0))


@pytest.mark.parametrize("d", [2.0, 5.0])
def test_wall_projects_to_the_right_rows(d: float) -> None:
    cam = CameraModel(160, 120, noise_sigma=0.0)
    w = solid_world(d)
    img = cam.render(w, w.scene(), (0.0, 0.0, 0.0), Light(), None)
    col = img[:, 80, 0].astype(float)
    rows = np.nonzero(col > 40)[0]
    # Wall from the floor (camera 0.30 m up) to 2.5 m: rows cy - fy (2.2 / d) .. cy + fy (0.3 / d).
    top = cam.cy - cam.fy * (2.5 - cam.z) / d
    bottom = cam.cy + cam.fy * cam.z / d
    assert rows.min() == pytest.approx(max(top, 0.0), abs=1.0)
    assert rows.max() + 1 == pytest.approx(min(bottom, 120), abs=1.0)
    # The wall spans the whole width (the FOV is 69°, the wall is 100 m wide).
    assert np.all(img[int(cam.cy), :, 0] > 40)


def test_same_pose_and_seed_same_image_any_size(lab: World) -> None:
    sc = lab.scene()
    for w, h in ((160, 120), (320, 240), (640, 480)):
        cam = CameraModel(w, h)
        a = cam.render(lab, sc, (3.0, 2.0, 0.4), Light(), np.random.default_rng(5))
        b = cam.render(lab, sc, (3.0, 2.0, 0.4), Light(), np.random.default_rng(5))
        assert a.shape == (h, w, 3) and a.dtype == np.uint8
        np.testing.assert_array_equal(a, b)
    # Different noise draws differ slightly, not much.
    c = CameraModel(160, 120).render(lab, sc, (3.0, 2.0, 0.4), Light(), np.random.default_rng(6))
    a = CameraModel(160, 120).render(lab, sc, (3.0, 2.0, 0.4), Light(), np.random.default_rng(5))
    mad = np.abs(a.astype(float) - c).mean()
    assert 0.5 < mad < 3.0


def test_sizes_render_the_same_scene(lab: World) -> None:
    sc = lab.scene()
    small = CameraModel(160, 120, noise_sigma=0).render(lab, sc, (1.0, 1.0, 2.0), Light(), None).astype(float)
    big = CameraModel(640, 480, noise_sigma=0).render(lab, sc, (1.0, 1.0, 2.0), Light(), None)
    down = big.reshape(120, 4, 160, 4, 3).mean(axis=(1, 3))
    assert np.abs(down - small).mean() < 8.0


def _mad(a: np.ndarray, b: np.ndarray) -> float:
    # A little blur first: place recognition should not hinge on pixel-exact alignment.
    fa = ndimage.uniform_filter(a.astype(float), size=(5, 5, 1))
    fb = ndimage.uniform_filter(b.astype(float), size=(5, 5, 1))
    return float(np.abs(fa - fb).mean())


def test_nearby_poses_look_alike_far_poses_do_not(lab: World) -> None:
    cam = CameraModel(160, 120)
    sc = lab.scene()
    g = lab.truth_grid()
    clr = ndimage.distance_transform_edt(g.free_mask()) * g.resolution
    rng = np.random.default_rng(11)
    cells = np.argwhere(clr > 0.7)
    poses = []
    for r, c in cells[rng.choice(cells.shape[0], 16, replace=False)]:
        x, y = g.cell_to_world(np.array([c, r]))
        poses.append((float(x), float(y), float(rng.uniform(-np.pi, np.pi))))
    near, far = [], []
    for i, p in enumerate(poses):
        img = cam.render(lab, sc, p, Light(), rng)
        nb = (p[0] + 0.1 * np.cos(p[2] + 1.0), p[1] + 0.1 * np.sin(p[2] + 1.0), p[2] + np.radians(3.0))
        near.append(_mad(img, cam.render(lab, sc, nb, Light(), rng)))
        q = poses[(i + 5) % len(poses)]
        if np.hypot(q[0] - p[0], q[1] - p[1]) > 2.0 or abs(np.angle(np.exp(1j * (q[2] - p[2])))) > 1.5:
            far.append(_mad(img, cam.render(lab, sc, q, Light(), rng)))
    near_a, far_a = np.array(near), np.array(far)
    assert len(far_a) >= 10
    # Every nearby pair is closer than the median far pair, and on average far more alike.
    assert np.max(near_a) < np.median(far_a)
    assert near_a.mean() < 0.5 * far_a.mean()


def test_light_gain_scales_brightness(lab: World) -> None:
    cam = CameraModel(160, 120, noise_sigma=0)
    sc = lab.scene()
    a = cam.render(lab, sc, (2.0, 2.0, 1.0), Light(1.0), None).astype(float)
    b = cam.render(lab, sc, (2.0, 2.0, 1.0), Light(0.7), None).astype(float)
    assert b.mean() / a.mean() == pytest.approx(0.7, abs=0.02)


def test_people_and_furniture_occlude() -> None:
    from vprtool.sim.world import Person, Prism

    cam = CameraModel(160, 120, noise_sigma=0)
    w = solid_world(10.0)
    a = cam.render(w, w.scene(), (0.0, 0.0, 0.0), Light(), None).astype(float)
    b = cam.render(
        w, w.scene(people=[Person(2.0, 0.0, 0.25, 1.75, w.person_tex[0])]), (0.0, 0.0, 0.0), Light(), None
    ).astype(float)
    diff = np.abs(a - b).sum(axis=2) > 10
    cols = np.nonzero(diff.any(axis=0))[0]
    # A 0.5 m wide person 2 m ahead covers about fx * 0.5 / 2 columns around the centre.
    assert abs(cols.mean() - 79.5) < 2
    assert abs(cols.size - cam.fx * 0.5 / 1.9) < 4
    # Rows: from the floor up to 1.75 m (above the image top at 2 m: the whole column).
    assert diff[:, 80].sum() >= int(cam.cy + cam.fy * cam.z / 2.0) - 2
    # A 0.6 m high box 3 m ahead hides the wall only up to 0.6 m: rows below the horizon.
    box = Prism.box("b", 3.0, 0.0, 0.4, 0.4, 0.0, 0.6, w.furniture_tex["box"][0])
    c = cam.render(w, w.scene(furniture=[box]), (0.0, 0.0, 0.0), Light(), None).astype(float)
    dc = np.abs(a - c).sum(axis=2)[:, 80] > 10
    top = cam.cy - cam.fy * (0.6 - cam.z) / 2.8
    assert np.nonzero(dc)[0].min() == pytest.approx(top, abs=1.5)
