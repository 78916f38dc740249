"""Read and write ROS map_server maps (YAML + PGM/PNG), exactly as map_server defines them.

YAML keys: ``image`` (relative to the YAML), ``resolution`` (m/cell), ``origin`` [x, y, yaw]
(pose of the lower-left pixel in ``map``; yaw honoured, as in Nav2), ``negate``,
``occupied_thresh``, ``free_thresh``, ``mode`` (trinary | scale | raw). The image's top row is
the map's last row: cell (0, 0) is the lower-left corner.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from vprtool.core.grid import OccupancyGrid
from vprtool.errors import MapError
from vprtool.io.files import atomic_write_bytes, atomic_write_text, require_file, require_regular
from vprtool.io.quiet import captured_stderr

MODES = ("trinary", "scale", "raw")


def _number(meta: dict[str, Any], key: str, path: Path, default: float | None = None) -> float:
    if key not in meta:
        if default is None:
            raise MapError(f"map {path}: YAML has no '{key}' key; add it (map_server format)")
        return default
    v = meta[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise MapError(f"map {path}: '{key}' must be a finite number, got {v!r}")
    return float(v)


def read_map_yaml(yaml_path: str | Path) -> dict[str, Any]:
    """Parse and validate the YAML of a map_server map; returns the normalised metadata."""
    path = Path(yaml_path)
    require_file(path, "map file", MapError, "give the path of a map_server .yaml file")
    try:
        meta = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError):
        raise MapError(f"map {path} is not valid YAML; give a map_server .yaml file") from None
    if not isinstance(meta, dict):
        raise MapError(f"map {path} is not a map_server YAML (expected keys image, resolution, origin)")
    if "image" not in meta or not isinstance(meta["image"], str):
        raise MapError(f"map {path}: YAML has no 'image' key naming the PGM/PNG file")
    resolution = _number(meta, "resolution", path)
    if resolution <= 0:
        raise MapError(f"map {path}: 'resolution' must be positive, got {resolution}")
    origin = meta.get("origin")
    if origin is None:
        raise MapError(f"map {path}: YAML has no 'origin' key; add origin: [x, y, yaw]")
    if not isinstance(origin, (list, tuple)) or len(origin) != 3:
        raise MapError(f"map {path}: 'origin' must be a list [x, y, yaw], got {origin!r}")
    try:
        ox, oy, oyaw = (float(v) for v in origin)
        if any(isinstance(v, bool) or not math.isfinite(float(v)) for v in origin):
            raise ValueError
    except (TypeError, ValueError):
        raise MapError(f"map {path}: 'origin' must hold three numbers [x, y, yaw], got {origin!r}") from None
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise MapError(f"map {path}: unknown mode {mode!r}; use one of {', '.join(MODES)}")
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise MapError(f"map {path}: 'negate' must be 0 or 1, got {negate!r}")
    occ = _number(meta, "occupied_thresh", path, 0.65)
    free = _number(meta, "free_thresh", path, 0.196)
    if not 0.0 <= free < occ <= 1.0:
        raise MapError(f"map {path}: need 0 <= free_thresh < occupied_thresh <= 1, got {free} and {occ}")
    return {
        "image": (path.parent / meta["image"]),
        "resolution": resolution,
        "origin": (ox, oy, oyaw),
        "mode": mode,
        "negate": bool(negate),
        "occupied_thresh": occ,
        "free_thresh": free,
    }


def pixels_to_occupancy(
    img: np.ndarray, mode: str, negate: bool, occupied_thresh: float, free_thresh: float
) -> np.ndarray:
    """Convert image pixels (top row first) to occupancy values (row 0 = bottom), map_server rules."""
    alpha = None
    a = np.asarray(img)
    if a.ndim == 3:
        if a.shape[2] == 4:
            alpha = a[:, :, 3]
            a = a[:, :, :3]
        a = a.mean(axis=2)
    maxval = 65535.0 if np.asarray(img).dtype == np.uint16 else 255.0
    v = a.astype(np.float64)
    if mode == "raw":
        out = np.asarray(v, dtype=np.int16)
    else:
        p = v / maxval if negate else (maxval - v) / maxval
        out = np.full(p.shape, -1, dtype=np.int16)
        out[p > occupied_thresh] = 100
        out[p < free_thresh] = 0
        if mode == "scale":
            mid = (p >= free_thresh) & (p <= occupied_thresh)
            out[mid] = np.rint(99.0 * (p[mid] - free_thresh) / (occupied_thresh - free_thresh)).astype(
                np.int16
            )
            if alpha is not None:
                out[alpha < 255] = -1
    return out[::-1].copy()


def load_map(yaml_path: str | Path) -> OccupancyGrid:
    """Load a map_server map; raises MapError with a fix-it message on any problem."""
    meta = read_map_yaml(yaml_path)
    image: Path = meta["image"]
    if not image.exists():
        raise MapError(f"map {yaml_path}: image file {image} does not exist; fix 'image' in the YAML")
    require_regular(image, f"map {yaml_path}: map image", MapError)
    # OpenCV prints "imread_(...): can't read data" for a truncated PGM on fd 2; the MapError
    # below says it once, in our words.
    with captured_stderr():
        img = cv2.imread(str(image), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise MapError(f"map {yaml_path}: cannot decode image {image}; it must be a PGM or PNG file")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA if img.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    data = pixels_to_occupancy(
        img, meta["mode"], meta["negate"], meta["occupied_thresh"], meta["free_thresh"]
    )
    return OccupancyGrid(data=data, resolution=meta["resolution"], origin=meta["origin"])


def occupancy_to_pixels(data: np.ndarray) -> np.ndarray:
    """map_saver convention: occupied 0, free 254, unknown 205; partial values scaled (top row first)."""
    d = np.asarray(data)
    out = np.full(d.shape, 205, dtype=np.uint8)
    out[d == 0] = 254
    out[d >= 100] = 0
    mid = (d > 0) & (d < 100)
    out[mid] = np.rint(255.0 * (1.0 - d[mid] / 100.0)).astype(np.uint8)
    return out[::-1].copy()


def save_map(grid: OccupancyGrid, yaml_path: str | Path, image_name: str | None = None) -> Path:
    """Write ``grid`` as map_server YAML + PGM next to it (atomically). Returns the YAML path."""
    yp = Path(yaml_path)
    name = image_name or (yp.stem + ".pgm")
    pix = occupancy_to_pixels(grid.data)
    partial = bool(np.any((grid.data > 0) & (grid.data < 100)))
    ok, buf = cv2.imencode(".pgm" if name.endswith(".pgm") else ".png", pix)
    if not ok:
        raise MapError(f"cannot encode map image {name}")
    atomic_write_bytes(yp.parent / name, buf.tobytes())
    meta = {
        "image": name,
        "mode": "scale" if partial else "trinary",
        "resolution": float(grid.resolution),
        "origin": [float(v) for v in grid.origin],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    atomic_write_text(yp, yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))
    return yp


def map_info(yaml_path: str | Path) -> dict[str, Any]:
    """Summary numbers of a map: size in cells and metres, resolution, origin, fractions."""
    grid = load_map(yaml_path)
    meta = read_map_yaml(yaml_path)
    w_m, h_m = grid.size_m
    return {
        "path": str(yaml_path),
        "image": str(meta["image"]),
        "mode": meta["mode"],
        "width_cells": grid.width,
        "height_cells": grid.height,
        "width_m": w_m,
        "height_m": h_m,
        "resolution": grid.resolution,
        "origin": list(grid.origin),
        **{f"{k}_fraction": v for k, v in grid.fractions().items()},
    }
