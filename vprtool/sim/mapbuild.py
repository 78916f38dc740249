"""Occupancy map from scans, the way a SLAM system (SLAM Toolbox / Karto) would save it.

Each keyframe scan is placed at its SLAM pose (truth plus a small, smooth error), free space
is ray-traced along each beam, the end cell counts a hit. A cell is occupied when it was hit
in a large enough share of the rays that reached it, free when rays only passed through it,
unknown when no ray reached it. Range noise and pose error give walls of realistic thickness.
The grid is axis-aligned in ``map`` with a margin around everything seen.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from vprtool.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

F64 = NDArray[np.float64]


class OccupancyMapper:
    """Accumulates hit/pass counts of beams; ``to_grid()`` makes the map."""

    def __init__(self, resolution: float = 0.05, occupied_ratio: float = 0.1) -> None:
        self.resolution = float(resolution)
        self.occupied_ratio = float(occupied_ratio)
        self._origins: list[F64] = []
        self._ends: list[F64] = []

    def add_scan(self, beam_poses: F64, angles: F64, ranges: NDArray[np.floating], max_range: float) -> None:
        """One scan: per-beam laser poses (beams, 3) in ``map``, beam angles, ranges (m)."""
        r = np.asarray(ranges, dtype=np.float64)
        ok = np.isfinite(r) & (r <= max_range)
        p = np.asarray(beam_poses, dtype=np.float64).reshape(-1, 3)[ok]
        a = p[:, 2] + np.asarray(angles, dtype=np.float64)[ok]
        o = p[:, :2]
        e = o + r[ok, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
        self._origins.append(o)
        self._ends.append(e)

    def to_grid(self, margin: float = 1.0) -> OccupancyGrid:
        res = self.resolution
        if not self._ends:
            raise ValueError("no scans were added")
        o = np.concatenate(self._origins)
        e = np.concatenate(self._ends)
        lo = np.minimum(o.min(axis=0), e.min(axis=0)) - margin
        hi = np.maximum(o.max(axis=0), e.max(axis=0)) + margin
        ox, oy = np.floor(lo / res) * res
        w = int(np.ceil((hi[0] - ox) / res))
        h = int(np.ceil((hi[1] - oy) / res))
        hits = np.zeros(h * w, dtype=np.int64)
        passes = np.zeros(h * w, dtype=np.int64)
        ec = np.floor((e[:, 0] - ox) / res).astype(np.int64)
        er = np.floor((e[:, 1] - oy) / res).astype(np.int64)
        np.add.at(hits, er * w + ec, 1)
        # Free space: sample each beam every half cell up to one cell short of its end;
        # consecutive repeats of a cell along one beam count once.
        chunk = 2000
        step = res * 0.5
        for s in range(0, o.shape[0], chunk):
            oo, ee = o[s : s + chunk], e[s : s + chunk]
            d = np.hypot(*(ee - oo).T)
            n = np.maximum(np.floor((d - res) / step).astype(np.int64), 0)
            tot = int(n.sum())
            if tot == 0:
                continue
            beam = np.repeat(np.arange(oo.shape[0]), n)
            first = np.cumsum(n) - n
            k = np.arange(tot) - np.repeat(first, n)
            f = (k * step) / np.maximum(d[beam], 1e-9)
            px = oo[beam, 0] + f * (ee[beam, 0] - oo[beam, 0])
            py = oo[beam, 1] + f * (ee[beam, 1] - oo[beam, 1])
            lin = np.floor((py - oy) / res).astype(np.int64) * w + np.floor((px - ox) / res).astype(np.int64)
            new = np.ones(tot, dtype=bool)
            new[1:] = (lin[1:] != lin[:-1]) | (beam[1:] != beam[:-1])
            passes += np.bincount(lin[new], minlength=h * w)
        total = hits + passes
        data = np.full(h * w, UNKNOWN, dtype=np.int16)
        # Occupied: hit in a large enough share of the rays that reached it (Karto/SLAM
        # Toolbox style), and either hit twice or next to such a cell. A lone stray hit
        # (range noise far behind a wall) is not a wall: it stays free or unknown.
        ratio_ok = hits >= self.occupied_ratio * total
        strong = ((hits >= 2) & ratio_ok).reshape(h, w)
        support = ndimage.binary_dilation(strong, structure=np.ones((3, 3), dtype=bool)).ravel()
        occ = strong.ravel() | ((hits == 1) & ratio_ok & support)
        data[passes > 0] = FREE
        data[occ] = OCCUPIED
        return OccupancyGrid(data.reshape(h, w), res, (float(ox), float(oy), 0.0))
