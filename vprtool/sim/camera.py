"""2.5-D ray-cast camera, like the RealSense D435 RGB stream (about 69° × 42° field of view).

One ray per image column finds the wall; per pixel row the wall's height at that depth picks
the texture row (walls run floor to ceiling). Floor and ceiling pixels are textured from their
world coordinates; furniture and people are painted in front with a z-buffer, up to their own
height. Light: a global gain and colour tint per run, incidence and distance shading,
vignetting, optional horizontal motion blur and Gaussian sensor noise. Vectorised numpy over
all pixels; no Python loop over pixels or columns.

Frames: the camera pose is ``(x, y, yaw)`` of the ``camera`` frame in ``map``, x forward, at
height ``z`` metres above the floor, looking horizontally.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from vprtool.sim import raycast
from vprtool.sim.textures import LEVELS, TEX_H, TEX_W, TextureAtlas
from vprtool.sim.world import Scene, SurfaceHits, World


@dataclass
class Light:
    """Global illumination of a run: ``gain`` multiplies all colours, ``tint`` per channel (RGB)."""

    gain: float = 1.0
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)


CEILING_PERIOD = 2.4  # metres: one ceiling tile with a light


def _level(footprint: NDArray[np.float64]) -> NDArray[np.int64]:
    """Blur level whose sigma (0, 1, 2, 4, 8 texels) matches a footprint of texels per pixel."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lv = np.floor(np.log2(np.maximum(footprint, 1e-9)))
    lv = np.where(np.isfinite(lv), lv, LEVELS - 1)
    return np.asarray(np.where(footprint < 1.5, 0, np.clip(lv, 1, LEVELS - 1)), dtype=np.int64)


def _attenuation(d: NDArray[np.float64]) -> NDArray[np.float64]:
    # Indoor light falls off gently with distance; far walls look darker and flatter.
    return np.asarray(0.5 + 0.5 * np.exp(-np.minimum(d, 1e3) / 9.0), dtype=np.float64)


@dataclass
class _Planes:
    """Per-pixel floor/ceiling geometry of one camera (depends on the world's heights only)."""

    below: NDArray[np.bool_]  # (H,) rows that look at the floor
    plane_z: NDArray[np.float64]  # (H,) perpendicular depth of the floor/ceiling point
    dist: NDArray[np.float32]  # (H, W) horizontal distance to it
    level: NDArray[np.int64]  # (H, W) texture blur level
    shade: NDArray[np.float32]  # (H, W) distance shading


@dataclass
class CameraModel:
    """Pinhole camera: ``width`` × ``height`` pixels over ``hfov_deg`` × ``vfov_deg``, mounted
    ``z`` metres above the floor."""

    width: int = 160  # pixels
    height: int = 120  # pixels
    hfov_deg: float = 69.4  # horizontal field of view
    vfov_deg: float = 42.5  # vertical field of view
    z: float = 0.30  # m above the floor
    noise_sigma: float = 2.0  # image noise, 8-bit grey levels
    max_range: float = 80.0  # m; nothing further is drawn
    exposure_s: float = 1.0 / 60.0  # motion blur over this time

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise ValueError("camera image must be at least 8 × 8 pixels")
        w, h = self.width, self.height
        self.fx = (w / 2.0) / np.tan(np.radians(self.hfov_deg) / 2.0)
        self.fy = (h / 2.0) / np.tan(np.radians(self.vfov_deg) / 2.0)
        self.cx, self.cy = w / 2.0, h / 2.0
        # Leftmost column looks furthest to the left (positive angle, ROS yaw convention).
        self.col_off = np.arctan((self.cx - (np.arange(w) + 0.5)) / self.fx)
        self.cos_off = np.cos(self.col_off)
        self.k = (self.cy - (np.arange(h) + 0.5)) / self.fy  # tan of each row's elevation
        yy, xx = np.mgrid[0:h, 0:w]
        r2 = ((xx + 0.5 - self.cx) / self.cx) ** 2 + ((yy + 0.5 - self.cy) / self.cy) ** 2
        self.vignette = (1.0 - 0.12 * r2).astype(np.float32)[..., None]
        self._planes: dict[tuple[float, float, float], _Planes] = {}
        # Sensor noise comes from a fixed bank of Gaussian samples read at a random offset per
        # frame: drawing 3·W·H normals per frame would cost more than the rendering.
        n = w * h * 3
        self._noise = np.random.default_rng(0x5EED).standard_normal(4 * n, dtype=np.float32)

    def blur_px(self, yaw_rate: float) -> float:
        """Horizontal motion blur (pixels) at a yaw rate (rad/s) over one exposure."""
        return float(abs(yaw_rate) * self.exposure_s * self.fx)

    def _plane_scales(self, floor_period: float) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Texels per metre along world x and y for each row (floor rows, then ceiling rows)."""
        below = self.k < 0
        per = np.where(below, floor_period, CEILING_PERIOD)[:, None]
        return (TEX_W / per).astype(np.float32), (TEX_H / per).astype(np.float32)

    def _plane_geometry(self, wall_h: float, floor_period: float, ceil_period: float) -> _Planes:
        """Per-pixel floor/ceiling depth, distance, blur level and shading (cached per world)."""
        key = (wall_h, floor_period, ceil_period)
        g = self._planes.get(key)
        if g is not None:
            return g
        cz = self.z
        below = self.k < 0
        plane_z = np.where(below, cz / np.maximum(-self.k, 1e-9), (wall_h - cz) / np.maximum(self.k, 1e-9))
        dist = plane_z[:, None] / self.cos_off[None, :]
        zrow = np.broadcast_to(plane_z[:, None], dist.shape)
        hgt = np.where(below, cz, wall_h - cz)[:, None]
        per = np.where(below, floor_period, ceil_period)[:, None]
        fp = (TEX_W / per) * np.maximum(zrow * zrow / (hgt * self.fy), zrow / self.fx)
        lvl = _level(fp)
        shade = (np.where(below, 0.95, 1.0)[:, None] * _attenuation(dist)).astype(np.float32)
        g = _Planes(below, plane_z, dist.astype(np.float32), lvl, shade)
        self._planes[key] = g
        return g

    # ------------------------------------------------------------------ rendering

    def render(
        self,
        world: World,
        scene: Scene,
        pose: tuple[float, float, float] | NDArray[np.float64],
        light: Light,
        rng: np.random.Generator | None,
        blur_px: float = 0.0,
        wall_hits: SurfaceHits | None = None,
    ) -> NDArray[np.uint8]:
        """RGB uint8 image (height, width, 3) seen from ``pose`` (camera in ``map``).

        ``rng`` draws the sensor noise (None: noise-free); ``blur_px``: motion blur length;
        ``wall_hits``: the structure hits of this pose's columns from :meth:`cast_walls`.
        """
        atlas = world.atlas
        flat = atlas.levels.reshape(-1, 3)
        x, y, yaw = (float(v) for v in pose)
        hw = float(scene.wall_height)
        cz = self.z
        ang = yaw + self.col_off
        ca, sa = np.cos(ang), np.sin(ang)
        dirs = np.stack([ca, sa], axis=1)
        origin = np.array([x, y])
        pg = self._plane_geometry(hw, world.floor.period_m, CEILING_PERIOD)
        below, plane_z, dist, lvl, shade = pg.below, pg.plane_z, pg.dist, pg.level, pg.shade

        # --- floor and ceiling from world coordinates of each pixel
        px = np.float32(x) + dist * ca.astype(np.float32)[None, :]
        py = np.float32(y) + dist * sa.astype(np.float32)[None, :]
        su, sv = self._plane_scales(world.floor.period_m)
        # Integer texel coordinates; the offset keeps them positive so truncation is floor.
        tu = ((px + np.float32(4096.0)) * su).astype(np.int64) % TEX_W
        tv = ((py + np.float32(4096.0)) * sv).astype(np.int64) % TEX_H
        if world.floor.tex.size == 1:
            tex = np.where(below, int(world.floor.tex.flat[0]), world.ceiling_tex)[:, None]
        else:
            tex = np.full(px.shape, world.ceiling_tex, dtype=np.int64)
            tex[below] = world.floor.lookup(px[below].astype(np.float64), py[below].astype(np.float64))
        n_tex = atlas.count
        idx = ((lvl * n_tex + tex) * TEX_H + tv) * TEX_W + tu
        img = flat[idx].astype(np.float32)
        img *= shade[..., None] * np.float32(1.0 / 255.0)

        # --- walls over floor/ceiling
        hs = scene.structure.cast(origin, dirs, self.max_range) if wall_hits is None else wall_hits
        zs = hs.t * self.cos_off
        with np.errstate(invalid="ignore"):
            hpix = cz + self.k[:, None] * zs[None, :]
        wall = np.isfinite(zs)[None, :] & (hpix >= 0.0) & (hpix <= hw)
        zbuf = np.where(wall, zs[None, :], plane_z[:, None])
        if np.any(wall):
            self._paint(img, wall, atlas, hs, zs, hpix, hw, np.arange(self.width))

        # --- furniture and people, nearest wins per pixel
        self._paint_objects(img, zbuf, atlas, scene, origin, dirs, hs.t)

        # --- light, lens, sensor
        gain = np.float32(light.gain) * np.asarray(light.tint, dtype=np.float32)
        img *= gain[None, None, :] * np.float32(255.0)
        img *= self.vignette
        if blur_px >= 1.5:
            kw = int(round(blur_px))
            img = cv2.blur(img, (kw, 1), borderType=cv2.BORDER_REPLICATE)
        if rng is not None and self.noise_sigma > 0:
            n = img.size
            off = int(rng.integers(0, self._noise.size - n + 1))
            img += (self._noise[off : off + n] * np.float32(self.noise_sigma)).reshape(img.shape)
        np.clip(img, 0.0, 255.0, out=img)
        return np.asarray(np.rint(img), dtype=np.uint8)

    def cast_walls(self, scene: Scene, poses: NDArray[np.float64], chunk: int = 64) -> list[SurfaceHits]:
        """Structure hits of every column for many camera poses (n, 3), ``chunk`` poses per call."""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        out: list[SurfaceHits] = []
        w = self.width
        for s in range(0, p.shape[0], chunk):
            q = p[s : s + chunk]
            ang = (q[:, 2:3] + self.col_off[None, :]).ravel()
            org = np.repeat(q[:, :2], w, axis=0)
            h = scene.structure.cast(org, np.stack([np.cos(ang), np.sin(ang)], axis=1), self.max_range)
            for i in range(q.shape[0]):
                out.append(h.take(slice(i * w, (i + 1) * w)))
        return out

    # ------------------------------------------------------------------ helpers

    def _paint(
        self,
        img: NDArray[np.float32],
        mask: NDArray[np.bool_],
        atlas: TextureAtlas,
        hits: SurfaceHits,
        zcol: NDArray[np.float64],
        hpix: NDArray[np.float64],
        height: float,
        cols: NDArray[np.int64],
    ) -> None:
        """Paint a surface of ``height`` m seen in columns ``cols`` where ``mask`` (H, len(cols))."""
        tex = np.maximum(hits.tex, 0)
        wm = atlas.width_m[tex]
        fp = np.maximum((TEX_W / wm) / self.fx, (TEX_H / height) / self.fy) * np.where(
            np.isfinite(zcol), zcol, 1e3
        )
        lvl = _level(fp)
        tu = np.clip((np.mod(hits.u / wm, 1.0) * TEX_W).astype(np.int64), 0, TEX_W - 1)
        rr, cc = np.nonzero(mask)
        tv = np.clip(((height - hpix[rr, cc]) * (TEX_H / height)).astype(np.int64), 0, TEX_H - 1)
        base = (lvl * atlas.count + tex) * (TEX_H * TEX_W) + tu  # per column
        col = atlas.levels.reshape(-1, 3)[base[cc] + tv * TEX_W].astype(np.float32)
        shade = ((0.55 + 0.45 * hits.cos) * _attenuation(hits.t) * (1.0 / 255.0)).astype(np.float32)
        col *= shade[cc, None]
        img[rr, cols[cc]] = col

    def _paint_objects(
        self,
        img: NDArray[np.float32],
        zbuf: NDArray[np.float64],
        atlas: TextureAtlas,
        scene: Scene,
        origin: NDArray[np.float64],
        dirs: NDArray[np.float64],
        wall_t: NDArray[np.float64],
    ) -> None:
        k = self.k[:, None]
        jobs: list[tuple[float, SurfaceHits]] = []
        if scene.furniture:
            # One ray/segment matrix for all furniture, then the nearest face per piece.
            t_all, s_all = raycast.segment_matrix(origin, dirs, scene._fp0, scene._fp1, self.max_range)
            # Walls are full height: a piece behind the wall in every column is hidden.
            seen = np.any(t_all < wall_t[:, None], axis=0)
            owners = np.unique(scene._fown[seen])
            for i in owners.tolist():
                a, b = scene._fstart[i], scene._fstart[i + 1]
                sub = t_all[:, a:b]
                j = np.argmin(sub, axis=1)
                rows = np.arange(sub.shape[0])
                t = sub[rows, j]
                seg = a + j
                u = scene._fu0[seg] + s_all[rows, seg] * scene._flen[seg]
                cos = np.abs(dirs[:, 0] * scene._fnorm[seg, 0] + dirs[:, 1] * scene._fnorm[seg, 1])
                hit = np.isfinite(t)
                tex = np.where(hit, scene._ftex[i], -1)
                jobs.append((scene.furniture[i].height, SurfaceHits(t, tex, u, cos, np.where(hit, i, -1))))
        for i, q in enumerate(scene.people):
            jobs.append((q.height, scene.cast_people(origin, dirs, self.max_range, only=i)))
        for height, h in jobs:
            cols = np.nonzero(np.isfinite(h.t))[0]
            if cols.size == 0:
                continue
            seen = h.take(cols)
            zc = seen.t * self.cos_off[cols]
            hp = self.z + k * zc[None, :]
            mask = (hp >= 0.0) & (hp <= height) & (zc[None, :] < zbuf[:, cols])
            if not np.any(mask):
                continue
            self._paint(img, mask, atlas, seen, zc, hp, height, cols)
            zsub = zbuf[:, cols]
            zsub[mask] = np.broadcast_to(zc[None, :], mask.shape)[mask]
            zbuf[:, cols] = zsub
