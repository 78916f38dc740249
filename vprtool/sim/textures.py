"""Procedural textures for the camera: a deterministic family per seed.

Wall panels (posters, doors, shelves, whiteboards, windows, brick/noise, colour fields,
stripes, pinboards), furniture sides, people's clothes, floor and ceiling materials. Every
texture is drawn with numpy/OpenCV from a ``numpy.random.Generator``, so one seed gives one
family. Each texture covers a physical patch: ``width_m`` metres along the surface and the
surface's full height (walls 2.5 m; furniture and people their own height).

The atlas keeps pre-blurred copies (a mip-map at full size) so a renderer can pick the copy
whose blur matches a pixel's footprint; distant walls then look stable from nearby poses
instead of aliasing into noise.
"""

from __future__ import annotations

import string
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

TEX_H = 160  # pixels over the surface height
TEX_W = 128  # pixels over width_m
LEVELS = 5  # blur levels: sigma 0, 1, 2, 4, 8 texture pixels

Color = tuple[float, ...] | NDArray[np.float64] | NDArray[np.float32]

WALL_H_M = 2.5
WALL_W_M = 2.0

# Muted paint colours (RGB 0..1) and stronger accent colours.
PAINTS = np.array(
    [
        [0.86, 0.84, 0.78],
        [0.80, 0.82, 0.84],
        [0.88, 0.86, 0.80],
        [0.74, 0.78, 0.72],
        [0.82, 0.76, 0.70],
        [0.70, 0.76, 0.82],
        [0.90, 0.90, 0.88],
        [0.78, 0.72, 0.66],
        [0.66, 0.70, 0.66],
        [0.84, 0.80, 0.62],
    ]
)
ACCENTS = np.array(
    [
        [0.80, 0.15, 0.12],
        [0.12, 0.35, 0.75],
        [0.95, 0.75, 0.10],
        [0.10, 0.55, 0.30],
        [0.55, 0.20, 0.60],
        [0.95, 0.45, 0.10],
        [0.10, 0.60, 0.65],
        [0.20, 0.20, 0.25],
        [0.90, 0.35, 0.55],
        [0.45, 0.30, 0.15],
    ]
)

WALL_KINDS = (
    "plain",
    "poster",
    "door",
    "shelf",
    "whiteboard",
    "window",
    "brick",
    "stripes",
    "pinboard",
    "colour",
    "cabinets",
)
FURNITURE_KINDS = ("desk", "cabinet", "bookcase", "box", "rack", "sofa", "locker")


@dataclass
class TextureAtlas:
    """All textures of a world: ``levels[l, k]`` is texture k blurred to level l (uint8 RGB).

    ``width_m[k]``: metres of surface one texture repeat covers; ``kind[k]``: what it shows.
    """

    levels: NDArray[np.uint8]  # (LEVELS, n, TEX_H, TEX_W, 3)
    width_m: NDArray[np.float64]
    kind: list[str]

    @property
    def count(self) -> int:
        return int(self.levels.shape[1])


class TextureBuilder:
    """Accumulates textures, then freezes them into a :class:`TextureAtlas`."""

    def __init__(self) -> None:
        self._tex: list[NDArray[np.float32]] = []
        self._w: list[float] = []
        self._kind: list[str] = []

    def add(self, img: NDArray[np.float32], width_m: float, kind: str) -> int:
        if img.shape != (TEX_H, TEX_W, 3):
            img = np.asarray(cv2.resize(img, (TEX_W, TEX_H), interpolation=cv2.INTER_AREA), dtype=np.float32)
        self._tex.append(np.clip(img, 0.0, 1.0).astype(np.float32))
        self._w.append(float(width_m))
        self._kind.append(kind)
        return len(self._tex) - 1

    def build(self) -> TextureAtlas:
        base = np.stack(self._tex) if self._tex else np.zeros((0, TEX_H, TEX_W, 3), np.float32)
        out = np.empty((LEVELS,) + base.shape, dtype=np.uint8)
        for lvl in range(LEVELS):
            if lvl == 0:
                blurred = base
            else:
                sigma = float(2 ** (lvl - 1))
                # Wrap horizontally: textures tile along walls.
                blurred = np.stack([_blur_wrap(t, sigma) for t in base])
            out[lvl] = np.clip(np.rint(blurred * 255.0), 0, 255).astype(np.uint8)
        return TextureAtlas(out, np.asarray(self._w, dtype=np.float64), list(self._kind))


def _blur_wrap(t: NDArray[np.float32], sigma: float) -> NDArray[np.float32]:
    pad = int(3 * sigma) + 1
    padded = np.concatenate([t[:, -pad:], t, t[:, :pad]], axis=1)
    b = cv2.GaussianBlur(padded, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    return np.asarray(b[:, pad:-pad], dtype=np.float32)


# ----------------------------------------------------------------------------- helpers


def _canvas(color: NDArray[np.float64] | tuple[float, float, float]) -> NDArray[np.float32]:
    img = np.empty((TEX_H, TEX_W, 3), dtype=np.float32)
    img[:] = np.asarray(color, dtype=np.float32)
    return img


def _grain(rng: np.random.Generator, img: NDArray[np.float32], amount: float, scale: int = 1) -> None:
    """Add low-amplitude noise (paint/plaster grain); ``scale`` > 1 gives blotchier noise.

    The noise is periodic over the texture (low-pass filtered in the Fourier domain), so
    tiled floors and long walls show no seams.
    """
    white = rng.normal(0.0, 1.0, size=(TEX_H, TEX_W))
    if scale > 1:
        fy = np.fft.fftfreq(TEX_H)[:, None]
        fx = np.fft.fftfreq(TEX_W)[None, :]
        sigma = 1.0 / (2.0 * np.pi * scale / 2.0)
        lp = np.exp(-(fx * fx + fy * fy) / (2.0 * sigma * sigma))
        white = np.real(np.fft.ifft2(np.fft.fft2(white) * lp))
        white /= max(float(white.std()), 1e-12)
    img += (amount * white).astype(np.float32)[..., None]


def _ypx(h_m: float, height_m: float = WALL_H_M) -> int:
    """Texture row of a height above the floor (row 0 = top of the surface)."""
    return int(round(TEX_H * (1.0 - h_m / height_m)))


def _xpx(x_m: float, width_m: float = WALL_W_M) -> int:
    return int(round(TEX_W * x_m / width_m))


def _rect(
    img: NDArray[np.float32],
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    color: Color,
    width_m: float = WALL_W_M,
    height_m: float = WALL_H_M,
    thick: int = -1,
) -> None:
    """Rectangle given in metres (x along the surface, y height above the floor)."""
    cv2.rectangle(
        img,
        (_xpx(x0, width_m), _ypx(y1, height_m)),
        (_xpx(x1, width_m) - 1, _ypx(y0, height_m) - 1),
        tuple(float(c) for c in color),
        thick,
    )


def _skirting(img: NDArray[np.float32], color: NDArray[np.float64]) -> None:
    _rect(img, 0.0, 0.0, WALL_W_M, 0.09, color * 0.55)


def _text(
    rng: np.random.Generator, img: NDArray[np.float32], x: int, y: int, n: int, scale: float, color: Color
) -> None:
    letters = "".join(rng.choice(list(string.ascii_uppercase + string.digits), size=n))
    # OpenCV draws text only into 8-bit images: draw a mask, then blend the colour in.
    mask = np.zeros(img.shape[:2], dtype=np.uint8)
    cv2.putText(mask, letters, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, 255, 1, cv2.LINE_AA)
    a = (mask.astype(np.float32) / 255.0)[..., None]
    img[:] = img * (1.0 - a) + np.asarray(color, dtype=np.float32) * a


def _paint(rng: np.random.Generator) -> NDArray[np.float64]:
    return np.asarray(PAINTS[rng.integers(len(PAINTS))] * rng.uniform(0.92, 1.05), dtype=np.float64)


def _accent(rng: np.random.Generator) -> NDArray[np.float64]:
    return np.asarray(ACCENTS[rng.integers(len(ACCENTS))] * rng.uniform(0.8, 1.1), dtype=np.float64)


def _poster_art(rng: np.random.Generator, w: int, h: int) -> NDArray[np.float32]:
    """Content of a poster: gradient background + shapes + text lines."""
    c0, c1 = _accent(rng), _accent(rng)
    g = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    art = (c0[None, None, :] * (1 - g) + c1[None, None, :] * g).astype(np.float32)
    art = np.repeat(art, w, axis=1).copy()
    for _ in range(int(rng.integers(2, 6))):
        col = tuple(float(v) for v in _accent(rng))
        kind = int(rng.integers(3))
        cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
        size = int(rng.integers(max(2, w // 8), max(3, w // 2)))
        if kind == 0:
            cv2.circle(art, (cx, cy), size // 2, col, -1, cv2.LINE_AA)
        elif kind == 1:
            cv2.rectangle(art, (cx - size // 2, cy - size // 3), (cx + size // 2, cy + size // 3), col, -1)
        else:
            pts = rng.integers(0, [w, h], size=(3, 2)).astype(np.int32)
            cv2.fillPoly(art, [pts], col, cv2.LINE_AA)
    white = (0.95, 0.95, 0.95) if rng.random() < 0.5 else (0.1, 0.1, 0.1)
    y = int(h * 0.15)
    for _ in range(int(rng.integers(1, 4))):
        _text(rng, art, 2, y, int(rng.integers(3, 7)), 0.25, white)
        y += max(6, h // 6)
    return art


# ------------------------------------------------------------------------ wall panels


def wall_texture(rng: np.random.Generator, kind: str) -> NDArray[np.float32]:
    """One 2.0 m × 2.5 m wall panel of the given kind (float RGB 0..1, row 0 at the top)."""
    base = _paint(rng)
    img = _canvas(base)
    _grain(rng, img, 0.012)
    _grain(rng, img, 0.02, scale=16)
    if kind == "plain":
        if rng.random() < 0.5:  # a light switch / socket / sign
            x = rng.uniform(0.2, 1.7)
            _rect(img, x, 1.05, x + 0.09, 1.18, (0.95, 0.95, 0.93))
        if rng.random() < 0.5:
            x = rng.uniform(0.1, 1.6)
            _rect(img, x, 0.25, x + 0.08, 0.33, (0.96, 0.96, 0.96))
    elif kind == "poster":
        for _ in range(int(rng.integers(1, 3))):
            pw, ph = rng.uniform(0.5, 0.9), rng.uniform(0.6, 1.0)
            x0 = rng.uniform(0.05, WALL_W_M - pw - 0.05)
            y0 = rng.uniform(1.0, 1.55)
            px0, py1 = _xpx(x0), _ypx(y0)
            # a tall poster hung high is cut at the top of the wall (a negative row would
            # slice from the bottom: the willow world of seed 911 crashed on it)
            px1, py0 = _xpx(x0 + pw), max(0, _ypx(y0 + ph))
            art = _poster_art(rng, px1 - px0, py1 - py0)
            img[py0:py1, px0:px1] = art
            cv2.rectangle(img, (px0, py0), (px1 - 1, py1 - 1), (0.1, 0.1, 0.1), 1)
    elif kind == "door":
        wood = np.array([0.55, 0.36, 0.20]) * rng.uniform(0.7, 1.2)
        if rng.random() < 0.35:
            wood = _accent(rng) * 0.8
        x0 = rng.uniform(0.35, 0.75)
        _rect(img, x0 - 0.06, 0.0, x0 + 0.96, 2.13, base * 0.6)
        _rect(img, x0, 0.0, x0 + 0.9, 2.07, wood)
        door = img[_ypx(2.07) : _ypx(0.0), _xpx(x0) : _xpx(x0 + 0.9)]
        _grain(rng, img, 0.01)
        door += rng.normal(0, 0.03, size=(1, door.shape[1], 1)).astype(np.float32)
        side = x0 + (0.78 if rng.random() < 0.5 else 0.08)
        _rect(img, side, 0.95, side + 0.05, 1.02, (0.85, 0.85, 0.8))
        if rng.random() < 0.7:  # name plate beside the door
            sx = x0 + 0.95
            if sx + 0.25 < WALL_W_M:
                _rect(img, sx, 1.45, sx + 0.22, 1.6, (0.95, 0.95, 0.95))
                _text(rng, img, _xpx(sx) + 1, _ypx(1.48), 3, 0.22, (0.1, 0.1, 0.3))
        if rng.random() < 0.5:  # window in the door
            _rect(img, x0 + 0.25, 1.3, x0 + 0.65, 1.85, (0.65, 0.75, 0.85))
    elif kind == "shelf":
        frame = np.array([0.5, 0.35, 0.2]) * rng.uniform(0.6, 1.3)
        _rect(img, 0.0, 0.0, WALL_W_M, 2.1, frame)
        levels = np.linspace(0.1, 2.0, int(rng.integers(5, 7)))
        for ya, yb in zip(levels[:-1], levels[1:], strict=True):
            x = 0.05
            while x < WALL_W_M - 0.05:
                bw = rng.uniform(0.02, 0.08)
                bh = rng.uniform(0.5, 0.95) * (yb - ya - 0.03)
                col = _accent(rng) * rng.uniform(0.5, 1.0) if rng.random() < 0.8 else frame * 0.3
                if rng.random() < 0.1:
                    x += rng.uniform(0.1, 0.3)  # a gap on the shelf
                    continue
                _rect(img, x, ya + 0.03, min(x + bw, WALL_W_M - 0.05), ya + 0.03 + bh, col)
                x += bw + 0.004
            _rect(img, 0.0, ya, WALL_W_M, ya + 0.03, frame * 0.7)
    elif kind == "whiteboard":
        _rect(img, 0.15, 0.85, 1.85, 1.95, (0.55, 0.55, 0.58))
        _rect(img, 0.18, 0.88, 1.82, 1.92, (0.97, 0.97, 0.97))
        for _ in range(int(rng.integers(3, 9))):
            ink = tuple(float(v) for v in ACCENTS[rng.integers(4)] * 0.8)
            n = int(rng.integers(3, 8))
            pts = np.stack(
                [rng.uniform(_xpx(0.25), _xpx(1.75), n), rng.uniform(_ypx(1.85), _ypx(0.95), n)], axis=1
            ).astype(np.int32)
            cv2.polylines(img, [pts], False, ink, 1, cv2.LINE_AA)
        for k in range(int(rng.integers(0, 3))):
            _text(rng, img, _xpx(0.3), _ypx(1.75 - 0.2 * k), int(rng.integers(3, 8)), 0.3, (0.1, 0.2, 0.6))
    elif kind == "window":
        sky_top = np.array([0.70, 0.80, 0.95]) * rng.uniform(0.9, 1.1)
        sky_bot = np.array([0.85, 0.88, 0.90])
        y0, y1 = _ypx(2.25), _ypx(0.85)
        g = np.linspace(0, 1, y1 - y0, dtype=np.float32)[:, None, None]
        img[y0:y1, _xpx(0.1) : _xpx(1.9)] = (sky_top * (1 - g) + sky_bot * g).astype(np.float32)
        if rng.random() < 0.6:  # a building / tree outside
            outside = np.array([0.45, 0.55, 0.40]) if rng.random() < 0.5 else np.array([0.6, 0.55, 0.5])
            _rect(img, rng.uniform(0.1, 1.0), 0.85, rng.uniform(1.1, 1.9), rng.uniform(1.2, 1.8), outside)
        wframe = (0.92, 0.92, 0.92) if rng.random() < 0.6 else (0.3, 0.3, 0.32)
        _rect(img, 0.1, 0.85, 1.9, 2.25, wframe, thick=2)
        cv2.line(img, (_xpx(1.0), _ypx(2.25)), (_xpx(1.0), _ypx(0.85)), wframe, 2)
        if rng.random() < 0.5:
            cv2.line(img, (_xpx(0.1), _ypx(1.6)), (_xpx(1.9), _ypx(1.6)), wframe, 1)
        _rect(img, 0.2, 0.3, 1.8, 0.75, np.array([0.85, 0.85, 0.85]) * rng.uniform(0.8, 1.0))  # radiator
        for k in range(16):
            x = 0.22 + k * 0.1
            _rect(img, x, 0.3, x + 0.02, 0.75, (0.6, 0.6, 0.6))
    elif kind == "brick":
        mortar = np.array([0.75, 0.73, 0.70])
        brick = np.array([0.62, 0.30, 0.22]) * rng.uniform(0.7, 1.2)
        if rng.random() < 0.4:
            brick = np.array([0.55, 0.55, 0.55]) * rng.uniform(0.7, 1.3)  # concrete blocks
        img[:] = mortar.astype(np.float32)
        bh, bw = rng.uniform(0.07, 0.2), rng.uniform(0.2, 0.4)
        y, row = 0.0, 0
        while y < WALL_H_M:
            x = -bw / 2 if row % 2 else 0.0
            while x < WALL_W_M:
                col = brick * rng.uniform(0.85, 1.15)
                _rect(img, max(x, 0) + 0.01, y + 0.01, min(x + bw, WALL_W_M) - 0.01, y + bh - 0.01, col)
                x += bw
            y += bh
            row += 1
        _grain(rng, img, 0.03)
    elif kind == "stripes":
        c1, c2 = _accent(rng) * 0.9, base
        if rng.random() < 0.5:
            n = int(rng.integers(3, 9))
            for k in range(n):
                if k % 2 == 0:
                    _rect(img, k * WALL_W_M / n, 0.0, (k + 1) * WALL_W_M / n, WALL_H_M, c1)
        else:
            y0 = rng.uniform(0.6, 1.4)
            _rect(img, 0.0, y0, WALL_W_M, y0 + rng.uniform(0.1, 0.5), c1)
            if rng.random() < 0.6:
                _rect(img, 0.0, y0 + 0.6, WALL_W_M, y0 + 0.7, _accent(rng))
        _skirting(img, c2)
    elif kind == "pinboard":
        cork = np.array([0.70, 0.55, 0.35])
        _rect(img, 0.2, 0.9, 1.8, 1.9, (0.35, 0.25, 0.15))
        _rect(img, 0.23, 0.93, 1.77, 1.87, cork)
        _grain(rng, img, 0.02)
        for _ in range(int(rng.integers(4, 12))):
            x, y = rng.uniform(0.25, 1.6), rng.uniform(0.95, 1.7)
            note = (0.96, 0.96, 0.94) if rng.random() < 0.6 else tuple(float(v) for v in _accent(rng))
            _rect(img, x, y, x + rng.uniform(0.1, 0.22), y + rng.uniform(0.1, 0.2), note)
    elif kind == "colour":
        img[:] = (_accent(rng) * rng.uniform(0.6, 0.9)).astype(np.float32)
        _grain(rng, img, 0.015)
        if rng.random() < 0.5:
            cv2.circle(
                img,
                (_xpx(rng.uniform(0.5, 1.5)), _ypx(1.5)),
                int(rng.integers(10, 30)),
                tuple(float(v) for v in base),
                -1,
                cv2.LINE_AA,
            )
    elif kind == "cabinets":
        c = np.array([0.75, 0.75, 0.75]) * rng.uniform(0.7, 1.1)
        if rng.random() < 0.4:
            c = np.array([0.55, 0.4, 0.25]) * rng.uniform(0.8, 1.2)
        _rect(img, 0.0, 0.0, WALL_W_M, 0.9, c)
        _rect(img, 0.0, 0.88, WALL_W_M, 0.92, c * 0.6)
        for k in range(4):
            x = k * 0.5
            _rect(img, x + 0.01, 0.05, x + 0.49, 0.85, c * 0.92, thick=1)
            _rect(img, x + 0.22, 0.72, x + 0.28, 0.75, (0.2, 0.2, 0.2))
        if rng.random() < 0.7:  # things standing on the cabinets
            for _ in range(int(rng.integers(1, 4))):
                x = rng.uniform(0.05, 1.7)
                _rect(img, x, 0.92, x + rng.uniform(0.1, 0.3), 0.92 + rng.uniform(0.1, 0.4), _accent(rng))
    else:
        raise ValueError(f"unknown wall texture kind {kind!r}")
    if kind not in ("brick", "shelf", "stripes"):
        _skirting(img, base)
    return img


def furniture_texture(rng: np.random.Generator, kind: str) -> NDArray[np.float32]:
    """Side of a piece of furniture, 1 m wide, covering the object's full height (row 0 = top)."""
    H = 1.0
    W = 1.0
    if kind == "desk":
        wood = np.array([0.6, 0.45, 0.3]) * rng.uniform(0.7, 1.3)
        img = _canvas(wood * 0.6)
        _rect(img, 0.0, 0.9, W, 1.0, wood, W, H)
        _rect(img, 0.02, 0.0, 0.12, 0.9, wood * 0.8, W, H)
        _rect(img, 0.88, 0.0, 0.98, 0.9, wood * 0.8, W, H)
        _rect(img, 0.12, 0.3, 0.88, 0.88, wood * 0.7, W, H)
    elif kind == "cabinet":
        c = np.array([0.72, 0.72, 0.74]) * rng.uniform(0.7, 1.15)
        if rng.random() < 0.3:
            c = _accent(rng) * 0.7
        img = _canvas(c)
        n = int(rng.integers(2, 5))
        for k in range(n):
            y0 = k / n
            _rect(img, 0.04, y0 + 0.02, 0.96, y0 + 1 / n - 0.02, c * 0.85, W, H, thick=1)
            _rect(img, 0.42, y0 + 0.5 / n, 0.58, y0 + 0.5 / n + 0.03, (0.25, 0.25, 0.25), W, H)
    elif kind == "bookcase":
        frame = np.array([0.5, 0.35, 0.2]) * rng.uniform(0.6, 1.3)
        img = _canvas(frame)
        levels = np.linspace(0.03, 0.97, int(rng.integers(4, 6)))
        for ya, yb in zip(levels[:-1], levels[1:], strict=True):
            x = 0.04
            while x < 0.94:
                bw = rng.uniform(0.03, 0.08)
                col = _accent(rng) * rng.uniform(0.5, 1.0)
                _rect(
                    img, x, ya + 0.01, min(x + bw, 0.96), ya + rng.uniform(0.5, 0.95) * (yb - ya), col, W, H
                )
                x += bw + 0.005
    elif kind == "box":
        card = np.array([0.72, 0.58, 0.38]) * rng.uniform(0.8, 1.15)
        img = _canvas(card)
        _grain(rng, img, 0.02, scale=8)
        _rect(img, 0.0, 0.46, W, 0.54, card * 0.8, W, H)
        if rng.random() < 0.7:
            _text(rng, img, _xpx(0.2, W), _ypx(0.7, H), 3, 0.4, (0.15, 0.15, 0.15))
    elif kind == "rack":
        img = _canvas((0.12, 0.12, 0.14))
        for k in range(10):
            y = 0.05 + k * 0.09
            _rect(img, 0.05, y, 0.95, y + 0.07, (0.2, 0.2, 0.23), W, H)
            for _ in range(3):
                x = rng.uniform(0.1, 0.9)
                led = (0.1, 0.9, 0.2) if rng.random() < 0.7 else (0.95, 0.5, 0.1)
                _rect(img, x, y + 0.02, x + 0.015, y + 0.035, led, W, H)
    elif kind == "sofa":
        fab = _accent(rng) * rng.uniform(0.45, 0.8)
        img = _canvas(fab)
        _grain(rng, img, 0.03)
        _rect(img, 0.0, 0.0, W, 0.12, (0.15, 0.12, 0.1), W, H)
        _rect(img, 0.03, 0.45, 0.97, 0.55, fab * 0.8, W, H)
    elif kind == "locker":
        c = _accent(rng) * 0.6 + 0.25
        img = _canvas(c)
        for k in range(3):
            x = k / 3
            _rect(img, x + 0.02, 0.02, x + 1 / 3 - 0.02, 0.98, c * 0.85, W, H, thick=1)
            for j in range(4):
                _rect(img, x + 0.06, 0.8 + 0.03 * j, x + 0.26, 0.81 + 0.03 * j, c * 0.5, W, H)
    else:
        raise ValueError(f"unknown furniture texture kind {kind!r}")
    _grain(rng, img, 0.01)
    return img


def person_texture(rng: np.random.Generator) -> NDArray[np.float32]:
    """Clothes of a person around a 1.75 m cylinder (row 0 = top of the head)."""
    H = 1.75
    W = 1.0
    shirt = _accent(rng) * rng.uniform(0.5, 1.0) if rng.random() < 0.7 else np.array([0.9, 0.9, 0.9])
    trousers = np.array([0.15, 0.18, 0.3]) * rng.uniform(0.6, 1.4)
    skin = np.array([0.85, 0.65, 0.5]) * rng.uniform(0.55, 1.05)
    hair = np.array([0.2, 0.15, 0.1]) * rng.uniform(0.5, 2.5)
    img = _canvas(shirt)
    _rect(img, 0.0, 0.0, W, 0.85, trousers, W, H)
    _rect(img, 0.0, 0.0, W, 0.08, (0.1, 0.1, 0.1), W, H)
    _rect(img, 0.0, 1.48, W, 1.75, skin, W, H)
    _rect(img, 0.0, 1.65, W, 1.75, hair, W, H)
    _rect(img, 0.6, 1.5, W, 1.72, hair, W, H)  # back of the head
    if rng.random() < 0.4:  # stripes on the shirt
        for k in range(5):
            y = 0.9 + k * 0.11
            _rect(img, 0.0, y, W, y + 0.04, shirt * 0.5, W, H)
    _grain(rng, img, 0.02)
    return img


def floor_texture(rng: np.random.Generator, kind: str) -> NDArray[np.float32]:
    """A 2 m × 2 m floor tile (row/col along world y/x)."""
    if kind == "lino":
        base = np.array([0.55, 0.55, 0.52]) * rng.uniform(0.8, 1.1)
        img = _canvas(base)
        _grain(rng, img, 0.03, scale=6)
        _grain(rng, img, 0.015)
    elif kind == "tiles":
        base = np.array([0.72, 0.70, 0.66]) * rng.uniform(0.85, 1.1)
        img = _canvas(base)
        _grain(rng, img, 0.02, scale=4)
        n = 4
        for k in range(n + 1):
            p = int(round(k * TEX_W / n)) % TEX_W
            img[:, max(p - 1, 0) : p + 1] *= 0.7
            q = int(round(k * TEX_H / n)) % TEX_H
            img[max(q - 1, 0) : q + 1, :] *= 0.7
    elif kind == "carpet":
        base = _accent(rng) * 0.35 + 0.2
        img = _canvas(base)
        _grain(rng, img, 0.04)
        _grain(rng, img, 0.03, scale=10)
    else:
        raise ValueError(f"unknown floor kind {kind!r}")
    return img


def ceiling_texture(rng: np.random.Generator) -> NDArray[np.float32]:
    """A 2.4 m × 2.4 m ceiling tile with one light panel (periodic)."""
    img = _canvas(np.array([0.82, 0.82, 0.80]) * rng.uniform(0.9, 1.05))
    for k in range(4):
        p = int(round(k * TEX_W / 4))
        img[:, p : p + 1] *= 0.85
        q = int(round(k * TEX_H / 4))
        img[q : q + 1, :] *= 0.85
    img[int(TEX_H * 0.25) : int(TEX_H * 0.5), int(TEX_W * 0.25) : int(TEX_W * 0.75)] = 1.0
    return img
