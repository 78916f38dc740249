"""Occupancy grid in the ROS ``nav_msgs/OccupancyGrid`` convention and its likelihood field.

``data[row, col]``: row 0 is the bottom row (cell (0, 0) is the lower-left corner, at the map
origin), values -1 unknown, 0 free, 100 occupied, 1..99 in between (map_server "scale"
mode). The origin ``(x, y, yaw)`` is the pose of cell (0, 0)'s lower-left corner in ``map``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

UNKNOWN = -1
FREE = 0
OCCUPIED = 100
T = TypeVar("T")


@dataclass
class OccupancyGrid:
    """A 2-D occupancy grid. Resolution in metres per cell; origin in the ``map`` frame."""

    data: NDArray[np.int16]
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self.data = np.asarray(self.data, dtype=np.int16)
        if self.data.ndim != 2:
            raise ValueError("occupancy data must be 2-D")
        if not self.resolution > 0:
            raise ValueError("resolution must be positive")
        self._memo: dict[tuple[object, ...], object] = {}

    # --- size ---------------------------------------------------------------------------
    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) in metres."""
        return (self.width * self.resolution, self.height * self.resolution)

    # --- masks --------------------------------------------------------------------------
    def occupied_mask(self) -> NDArray[np.bool_]:
        return np.asarray(self.data >= OCCUPIED)

    def free_mask(self) -> NDArray[np.bool_]:
        return np.asarray(self.data == FREE)

    def unknown_mask(self) -> NDArray[np.bool_]:
        return np.asarray(self.data < 0)

    def fractions(self) -> dict[str, float]:
        """Fractions of free, occupied and unknown cells (the rest are 'partial')."""
        n = float(self.data.size)
        return {
            "free": float(self.free_mask().sum()) / n,
            "occupied": float(self.occupied_mask().sum()) / n,
            "unknown": float(self.unknown_mask().sum()) / n,
        }

    # --- transforms ---------------------------------------------------------------------
    def world_to_cell_float(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Continuous cell coordinates (col, row) of map-frame points (…, 2)."""
        p = np.asarray(xy, dtype=np.float64)
        ox, oy, oyaw = self.origin
        dx = p[..., 0] - ox
        dy = p[..., 1] - oy
        c, s = np.cos(oyaw), np.sin(oyaw)
        u = (c * dx + s * dy) / self.resolution
        v = (-s * dx + c * dy) / self.resolution
        return np.stack([u, v], axis=-1)

    def world_to_cell(self, xy: ArrayLike) -> NDArray[np.int64]:
        """Integer cell indices (col, row) of map-frame points; may lie outside the grid."""
        return np.floor(self.world_to_cell_float(xy)).astype(np.int64)

    def cell_to_world(self, cr: ArrayLike) -> NDArray[np.float64]:
        """Map-frame centre of cells given as (col, row) (…, 2)."""
        q = np.asarray(cr, dtype=np.float64) + 0.5
        ox, oy, oyaw = self.origin
        u = q[..., 0] * self.resolution
        v = q[..., 1] * self.resolution
        c, s = np.cos(oyaw), np.sin(oyaw)
        return np.stack([ox + c * u - s * v, oy + s * u + c * v], axis=-1)

    def in_bounds(self, cr: ArrayLike) -> NDArray[np.bool_]:
        q = np.asarray(cr)
        return np.asarray(
            (q[..., 0] >= 0) & (q[..., 0] < self.width) & (q[..., 1] >= 0) & (q[..., 1] < self.height)
        )

    def value_at(self, xy: ArrayLike) -> NDArray[np.int16]:
        """Cell values at map-frame points; UNKNOWN outside the grid."""
        cr = self.world_to_cell(xy)
        ok = self.in_bounds(cr)
        out = np.full(cr.shape[:-1], UNKNOWN, dtype=np.int16)
        out[ok] = self.data[cr[..., 1][ok], cr[..., 0][ok]]
        return out

    def is_free(self, xy: ArrayLike) -> NDArray[np.bool_]:
        return np.asarray(self.value_at(xy) == FREE)

    def near_free(self, xy: ArrayLike, radius: float) -> NDArray[np.bool_]:
        """Whether each map-frame point lies within ``radius`` m of a free cell (False off the
        grid): a robot's recorded path lies there; another building's does not."""
        free = self.free_mask()
        cr = self.world_to_cell(xy)
        ok = self.in_bounds(cr)
        out = np.zeros(cr.shape[:-1], dtype=bool)
        if not free.any():
            return out
        d = ndimage.distance_transform_edt(~free, sampling=self.resolution)
        out[ok] = np.asarray(d)[cr[..., 1][ok], cr[..., 0][ok]] <= radius
        return out

    def free_cells_world(self) -> NDArray[np.float64]:
        """Map-frame centres of all free cells, shape (n, 2)."""
        rows, cols = np.nonzero(self.free_mask())
        return self.cell_to_world(np.stack([cols, rows], axis=-1))

    # --- likelihood field ---------------------------------------------------------------
    def memo(self, key: tuple[object, ...], make: Callable[[], T]) -> T:
        """``make()``, computed once per map and ``key`` and kept with the map: the tables
        derived from it (a sensor model's padded likelihood field) that every bag relocalized
        on the same map would otherwise build again. The map's cells must not change after."""
        hit = self._memo.get(key)
        if hit is None:
            hit = self._memo[key] = make()
        return hit  # type: ignore[return-value]

    def distance_field(self, max_dist: float) -> NDArray[np.float32]:
        """Metric distance (m) from each cell centre to the nearest occupied cell, capped at max_dist.

        Computed with scipy's exact Euclidean distance transform; cached per ``max_dist``
        (:meth:`memo`). A map with no occupied cell gives ``max_dist`` everywhere.
        """
        key = float(max_dist)

        def make() -> NDArray[np.float32]:
            occ = self.occupied_mask()
            if not occ.any():
                return np.full(self.data.shape, key, dtype=np.float32)
            d = ndimage.distance_transform_edt(~occ, sampling=self.resolution)
            return np.minimum(np.asarray(d, dtype=np.float32), np.float32(key))

        return self.memo(("distance", key), make)

    def distance_at(self, xy: ArrayLike, max_dist: float) -> NDArray[np.float32]:
        """Distance (m) to the nearest obstacle at map-frame points; ``max_dist`` off the grid."""
        field = self.distance_field(max_dist)
        cr = self.world_to_cell(xy)
        ok = self.in_bounds(cr)
        out = np.full(cr.shape[:-1], np.float32(max_dist), dtype=np.float32)
        out[ok] = field[cr[..., 1][ok], cr[..., 0][ok]]
        return out
