"""Likelihood-field sensor model (Thrun et al., table 6.3; Nav2 AMCL ``likelihood_field``).

Per beam endpoint at distance ``d`` from the nearest occupied cell (capped at
``max_dist``)::

    p(z | x) = z_hit * exp(-d² / (2 sigma_hit²)) + z_rand / max_range

and a particle's log-weight is the sum over the selected beams of ``log p`` (a product of
independent beam likelihoods; AMCL's ``1 + sum p³`` heuristic is not used: the log-sum is
the model itself and cannot underflow). Endpoints off the map count as ``d = max_dist``.

Beams: those with a finite range in ``[range_min, max_range)`` are valid (a beam at or
beyond ``max_range`` is "no return" and is skipped, like AMCL); ``beams`` of them are taken
evenly spread over the valid ones.

Speed: the per-cell ``log p`` is precomputed once as a float32 table, padded by
``max_range`` all round so every endpoint of an on-map particle lands inside it; per beam
the work is one float32 affine map, two truncations to int32, one index and one gather,
done in chunks of particles that stay in cache.

Convergence score (:meth:`LikelihoodField.score`): the mean over the selected beams of
``exp(-d² / (2 sigma_hit²))`` at a pose — the fraction of the scan that lands on the map,
softly. It lies in [0, 1] whatever the number of particles or beams: ≈ 1 when every
endpoint lies on an obstacle (localised), ≈ 0 when the endpoints fall in free space
(lost/kidnapped).

Occlusion-aware score (:meth:`LikelihoodField.score_occluded`, ``filter.score_model:
occlusion``): people and moved furniture stand in mapped free space, so the beams they stop
come back *short* of where the map says the beam should end. Such a beam says nothing
against the pose and is left out; a beam that ends *beyond* the map's obstacle (through a
wall) still counts against it: a beam is short when the map has no occupied cell on its ray
up to ``margin`` beyond its endpoint (the ray-cast range exceeds the reading by more than
the margin). Score = sum of
``exp(-d² / (2 sigma_hit²))`` over the beams not left out, divided by
``max(kept, (1 - max_occluded) * beams)``: at most ``max_occluded`` of the scan may be
excused, so a pose cannot score high by excusing most of its scan. Still in [0, 1] and
independent of the number of beams; equal to :meth:`score` when nothing is short.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core import _accel
from vprtool.core.geometry import transform_points
from vprtool.core.grid import OccupancyGrid

_CHUNK_ELEMS = 1 << 15  # particles x beams per chunk: stays in L2, and the small product stays below
# OpenBLAS's threading threshold (threads stall badly on a busy 2-core machine)


@dataclass
class Beams:
    """Selected beam endpoints in ``base_link`` (metres), ready for the sensor model."""

    points: NDArray[np.float64]  # (b, 2)
    index: NDArray[np.int64]  # (b,) indices into the scan's ranges

    def __len__(self) -> int:
        return int(self.points.shape[0])


class LikelihoodField:
    """Likelihood-field model of a 2-D laser on an :class:`OccupancyGrid`.

    Args:
        grid: the map (``map`` frame).
        z_hit, z_rand: mixture weights (Nav2 defaults 0.5, 0.5).
        sigma_hit: metres (0.2).
        max_range: metres; beams at or beyond are skipped (``laser_max_range``).
        max_dist: metres; distances are capped here (``laser_likelihood_max_dist``, 2.0).
        beams: number of beams used per scan (``max_beams``, 60).
        laser_pose: (x, y, yaw) of the laser in ``base_link``.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        z_hit: float = 0.5,
        z_rand: float = 0.5,
        sigma_hit: float = 0.2,
        max_range: float = 12.0,
        max_dist: float = 2.0,
        beams: int = 60,
        laser_pose: ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        if sigma_hit <= 0 or max_range <= 0 or max_dist <= 0:
            raise ValueError("sigma_hit, max_range and max_dist must be positive")
        if beams < 1:
            raise ValueError("beams must be >= 1")
        self.grid = grid
        self.z_hit = float(z_hit)
        self.z_rand = float(z_rand)
        self.sigma_hit = float(sigma_hit)
        self.max_range = float(max_range)
        self.max_dist = float(max_dist)
        self.n_beams = int(beams)
        self.laser_pose = np.asarray(laser_pose, dtype=np.float64).reshape(3)
        res = float(grid.resolution)
        self._res = res
        reach = self.max_range + float(np.hypot(self.laser_pose[0], self.laser_pose[1]))
        self._pad = int(math.ceil(reach / res)) + 2
        self._stride = grid.width + 2 * self._pad
        # The padded tables depend only on the map and these numbers: built once per map
        # (each bag of a batch, and each stage of one bag, makes its own sensor model).
        key = (
            "likelihood",
            self._pad,
            self.max_dist,
            self.sigma_hit,
            self.z_hit,
            self.z_rand,
            self.max_range,
        )
        self._logp, self._hit = grid.memo(key, self._tables)
        self._occupied = grid.occupied_mask()
        ox, oy, oyaw = (float(v) for v in grid.origin)
        self._origin = (ox, oy, oyaw)
        self._picks: dict[tuple[int, int], NDArray[np.int64]] = {}
        self.p_max = self.z_hit + self.z_rand / self.max_range
        self.p_min = self.z_hit * math.exp(-(self.max_dist**2) / (2.0 * self.sigma_hit**2)) + (
            self.z_rand / self.max_range
        )

    def _tables(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """The log-likelihood and hit-probability tables over the map padded by ``_pad``
        cells (off the map: ``max_dist`` from any obstacle), flattened row by row."""
        grid = self.grid
        dist = grid.distance_field(self.max_dist).astype(np.float64)
        padded = np.full(
            (grid.height + 2 * self._pad, grid.width + 2 * self._pad), self.max_dist, dtype=np.float64
        )
        padded[self._pad : self._pad + grid.height, self._pad : self._pad + grid.width] = dist
        hit = np.exp(-(padded**2) / (2.0 * self.sigma_hit**2))
        logp = np.log(self.z_hit * hit + self.z_rand / self.max_range).astype(np.float32).ravel()
        return logp, hit.astype(np.float32).ravel()

    # --- beams --------------------------------------------------------------------------
    def select_beams(
        self,
        ranges: ArrayLike,
        angles: ArrayLike,
        range_min: float = 0.0,
        range_max: float | None = None,
        count: int | None = None,
    ) -> Beams:
        """Pick up to ``count`` (default: the model's ``beams``) valid beams, evenly spread,
        as ``base_link`` endpoints.

        ``ranges`` metres, ``angles`` radians in the laser frame; a beam is valid when
        finite and in ``[range_min, min(range_max, max_range))``.
        """
        r = np.asarray(ranges, dtype=np.float64).ravel()
        a = np.asarray(angles, dtype=np.float64).ravel()
        if r.shape != a.shape:
            raise ValueError("ranges and angles must have the same length")
        top = self.max_range if range_max is None else min(self.max_range, float(range_max))
        # Comparisons with NaN are False (and silent): NaN beams drop out here too.
        ok = (r >= range_min) & (r < top)
        valid = np.nonzero(ok)[0]
        want = self.n_beams if count is None else max(1, int(count))
        if valid.size > want:
            key = (int(valid.size), want)
            pick = self._picks.get(key)
            if pick is None:
                # Spacing > 1, so the rounded picks are distinct.
                pick = np.round(np.linspace(0, valid.size - 1, want)).astype(np.int64)
                self._picks[key] = pick
            valid = valid[pick]
        lx, ly, lyaw = self.laser_pose
        th = a[valid] + lyaw
        pts = np.stack([lx + r[valid] * np.cos(th), ly + r[valid] * np.sin(th)], axis=-1)
        return Beams(points=pts.reshape(-1, 2), index=valid.astype(np.int64))

    # --- evaluation ---------------------------------------------------------------------
    def _lookup(
        self,
        table: NDArray[np.float32],
        poses: NDArray[np.float64],
        beams: Beams | NDArray[np.float64],
        per_beam: bool = False,
    ) -> NDArray[Any]:
        """Sum over beams of ``table`` at each pose's endpoints, (n,) float64; with
        ``per_beam`` the values themselves, (n, b) float32.

        Poses off the grid get ``table[0]`` at every endpoint (every endpoint a miss).
        """
        pts = beams.points if isinstance(beams, Beams) else np.asarray(beams, dtype=np.float64)
        n, b = poses.shape[0], pts.shape[0]
        if per_beam:
            vals = np.empty((n, b), dtype=np.float32)
        if b == 0 or n == 0:
            return vals if per_beam else np.zeros(n, dtype=np.float64)
        if _accel.ENABLED and not per_beam:
            return self._lookup_numba(table, poses, pts)
        if n <= 4 and not per_beam:
            return self._lookup_few(table, poses, pts)
        ox, oy, oyaw = self._origin
        inv = 1.0 / self._res
        if oyaw == 0.0:
            gx = (poses[:, 0] - ox) * inv
            gy = (poses[:, 1] - oy) * inv
            th = poses[:, 2]
        else:
            co, so = math.cos(oyaw), math.sin(oyaw)
            dx, dy = poses[:, 0] - ox, poses[:, 1] - oy
            gx = (co * dx + so * dy) * inv
            gy = (-so * dx + co * dy) * inv
            th = poses[:, 2] - oyaw
        h, w = self.grid.height, self.grid.width
        off = (gx < 0) | (gx >= w) | (gy < 0) | (gy >= h)
        pad = float(self._pad)
        # Rows of the affine maps u = gx + c*bx - s*by, v = gy + s*bx + c*by (cells), u rows
        # first, v rows second, so one product gives both.
        c = np.cos(th)
        s = np.sin(th)
        a = np.empty((2, n, 3), dtype=np.float32)
        a[0, :, 0] = np.clip(gx, 0, w) + pad
        a[0, :, 1] = c
        a[0, :, 2] = -s
        a[1, :, 0] = np.clip(gy, 0, h) + pad
        a[1, :, 1] = s
        a[1, :, 2] = c
        bm = np.empty((3, b), dtype=np.float32)
        bm[0] = 1.0
        bm[1] = pts[:, 0] * inv
        bm[2] = pts[:, 1] * inv
        stride = np.int32(self._stride)
        # Endpoints farther than the padding (hand-made beams) need clamping to stay inside.
        clamp = float(np.max(np.abs(bm[1:]))) >= self._pad - 1
        hi_u, hi_v = np.float32(w + 2 * pad - 1), np.float32(h + 2 * pad - 1)
        ones = np.ones(b, dtype=np.float32)
        out = np.empty(n, dtype=np.float64)
        step = max(1, _CHUNK_ELEMS // b)
        for s0 in range(0, n, step):
            s1 = min(n, s0 + step)
            m = s1 - s0
            uv = a[:, s0:s1].reshape(2 * m, 3) @ bm
            if clamp:
                np.clip(uv[:m], 0, hi_u, out=uv[:m])
                np.clip(uv[m:], 0, hi_v, out=uv[m:])
            # Inside the padded table both are >= 0, so truncation is floor.
            iv = uv.astype(np.int32)
            flat = iv[m:]
            flat *= stride
            flat += iv[:m]
            if per_beam:
                table.take(flat, out=vals[s0:s1])
            else:
                # A product with ones sums the rows several times faster than .sum(axis=1).
                out[s0:s1] = table.take(flat) @ ones
        if per_beam:
            if np.any(off):
                vals[off] = table[0]
            return vals
        if np.any(off):
            out[off] = b * float(table[0])
        return out

    def _lookup_numba(
        self, table: NDArray[np.float32], poses: NDArray[np.float64], pts: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """:meth:`_lookup` by the compiled loop of :mod:`vprtool.core._accel` (same cells)."""
        ox, oy, oyaw = self._origin
        inv = 1.0 / self._res
        h, w = self.grid.height, self.grid.width
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        out = np.empty(poses.shape[0], dtype=np.float64)
        bx = np.ascontiguousarray(pts[:, 0] * inv)
        by = np.ascontiguousarray(pts[:, 1] * inv)
        hi_u, hi_v = float(w + 2 * self._pad - 1), float(h + 2 * self._pad - 1)
        co, so = math.cos(oyaw), math.sin(oyaw)

        def run(a: int, b: int) -> None:
            _accel.lookup_sum(
                poses[a:b], bx, by, table, self._stride, float(self._pad), ox, oy, co, so, oyaw, inv,
                w, h, hi_u, hi_v, out[a:b],
            )  # fmt: skip

        _accel.in_parts(run, poses.shape[0])
        return out

    def _lookup_few(
        self, table: NDArray[np.float32], poses: NDArray[np.float64], pts: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """:meth:`_lookup` for a handful of poses, in float64 without the batch set-up."""
        ox, oy, oyaw = self._origin
        co, so = math.cos(oyaw), math.sin(oyaw)
        h, w = self.grid.height, self.grid.width
        hi_u, hi_v = w + 2 * self._pad - 1, h + 2 * self._pad - 1
        out = np.empty(poses.shape[0], dtype=np.float64)
        for i, (px, py, pyaw) in enumerate(poses.tolist()):
            c, s = math.cos(pyaw), math.sin(pyaw)
            ex = px + c * pts[:, 0] - s * pts[:, 1] - ox
            ey = py + s * pts[:, 0] + c * pts[:, 1] - oy
            gx, gy = (
                (co * (px - ox) + so * (py - oy)) / self._res,
                (-so * (px - ox) + co * (py - oy)) / self._res,
            )
            if not (0 <= gx < w and 0 <= gy < h):
                out[i] = pts.shape[0] * float(table[0])
                continue
            u = np.clip(np.floor((co * ex + so * ey) / self._res) + self._pad, 0, hi_u).astype(np.int64)
            v = np.clip(np.floor((-so * ex + co * ey) / self._res) + self._pad, 0, hi_v).astype(np.int64)
            out[i] = float(table[v * self._stride + u].sum(dtype=np.float64))
        return out

    def log_likelihood(self, poses: ArrayLike, beams: Beams | ArrayLike) -> NDArray[np.float64]:
        """Log-likelihood (natural log, sum over beams) of the scan at each pose (n, 3).

        ``poses`` are ``base_link`` poses in ``map``; ``beams`` from :meth:`select_beams`
        or (b, 2) ``base_link`` endpoints. Poses off the grid score as if every endpoint
        were ``max_dist`` from any obstacle.
        """
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        bb = beams if isinstance(beams, Beams) else np.asarray(beams, dtype=np.float64).reshape(-1, 2)
        return self._lookup(self._logp, p, bb)

    def log_likelihood_beamskip(
        self,
        poses: ArrayLike,
        beams: Beams | ArrayLike,
        skip_distance: float = 0.5,
        skip_threshold: float = 0.3,
        error_threshold: float = 0.9,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """:meth:`log_likelihood` with Nav2 AMCL's beam skipping (``do_beamskip``).

        A beam whose endpoint lies within ``skip_distance`` m of an obstacle for fewer than
        ``skip_threshold`` of the particles is one the cloud as a whole cannot explain — a
        person or a moved chair in front of a localised robot — and is left out for every
        particle (so it moves no weight between them). When more than ``error_threshold`` of
        the beams would be skipped (a lost cloud agrees on nothing), none is. Returns the
        log-likelihoods (n,) and the skipped-beam mask (b,).
        """
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        bb = beams if isinstance(beams, Beams) else np.asarray(beams, dtype=np.float64).reshape(-1, 2)
        vals = self._lookup(self._logp, p, bb, per_beam=True)
        nb = vals.shape[1]
        if nb == 0 or p.shape[0] == 0:
            return np.zeros(p.shape[0], dtype=np.float64), np.zeros(nb, dtype=bool)
        near = np.float32(
            math.log(
                self.z_hit * math.exp(-(skip_distance**2) / (2.0 * self.sigma_hit**2))
                + self.z_rand / self.max_range
            )
        )
        frac = np.count_nonzero(vals >= near, axis=0) / p.shape[0]
        skip = frac < skip_threshold
        if skip.mean() > error_threshold:
            skip[:] = False
        keep = (~skip).astype(np.float32)
        return np.asarray(vals @ keep, dtype=np.float64), skip

    def score(self, poses: ArrayLike, beams: Beams | ArrayLike, trim: float = 0.0) -> NDArray[np.float64]:
        """Convergence score in [0, 1] at each pose (n, 3): mean over beams of
        ``exp(-d² / (2 sigma_hit²))`` (see the module docstring). 0 with no beam.

        ``trim`` in [0, 1): average only the best ``1 - trim`` of the beams, so people and
        moved furniture (beams the map cannot explain) do not hold a localised robot below the
        threshold; a lost robot still scores low because most of its beams miss.
        """
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        bb = beams if isinstance(beams, Beams) else np.asarray(beams, dtype=np.float64).reshape(-1, 2)
        nb = len(bb) if isinstance(bb, Beams) else int(bb.shape[0])
        if nb == 0:
            return np.zeros(p.shape[0], dtype=np.float64)
        if trim <= 0.0:
            return np.asarray(self._lookup(self._hit, p, bb) / nb, dtype=np.float64)
        pts = bb.points if isinstance(bb, Beams) else bb
        keep = max(1, int(math.ceil((1.0 - min(trim, 0.99)) * nb)))
        out = np.empty(p.shape[0], dtype=np.float64)
        for s in range(0, p.shape[0], 512):
            _, hit = self._endpoint_hits(p[s : s + 512], pts)
            top = -np.partition(-hit, keep - 1, axis=1)[:, :keep]
            out[s : s + 512] = top.mean(axis=1)
        return out

    def score_occluded(
        self,
        pose: ArrayLike,
        beams: Beams | ArrayLike,
        max_occluded: float = 0.35,
        margin: float | None = None,
    ) -> float:
        """Occlusion-aware convergence score in [0, 1] at one pose (see the module docstring).

        A beam is *short* (excused) when its measured range is more than ``margin`` m
        (default ``1.5 * sigma_hit``) below the range ray-cast on the map along the same
        direction from the laser; at most ``max_occluded`` of the beams are excused.
        """
        pts = beams.points if isinstance(beams, Beams) else np.asarray(beams, dtype=np.float64).reshape(-1, 2)
        nb = int(pts.shape[0])
        if nb == 0:
            return 0.0
        q = np.asarray(pose, dtype=np.float64).reshape(3)
        hit = np.exp(-(self.endpoint_distance(q, pts) ** 2) / (2.0 * self.sigma_hit**2))
        m = 1.5 * self.sigma_hit if margin is None else float(margin)
        short = self._free_beyond(q, pts, m)
        floor = (1.0 - min(max(max_occluded, 0.0), 1.0)) * nb
        kept = float(nb - int(short.sum()))
        return float(hit[~short].sum() / max(kept, floor, 1e-12))

    def _free_beyond(
        self, pose: NDArray[np.float64], pts: NDArray[np.float64], margin: float
    ) -> NDArray[np.bool_]:
        """Per beam: True when the map has no occupied cell on the ray from the laser to
        ``margin`` m beyond the endpoint — the beam stopped short of anything mapped.

        Equivalent to "measured < ray-cast range - margin", without casting to the wall:
        the ray is sampled every half cell up to its own end + margin (cells off the map are
        free, like a ray that leaves the map).
        """
        lx, ly, _ = (float(v) for v in self.laser_pose)
        o = transform_points(pose, np.array([lx, ly]))  # the laser, in map
        end = transform_points(pose, pts)
        d = end - o
        r = np.hypot(d[:, 0], d[:, 1])
        unit = d / np.maximum(r, 1e-12)[:, None]
        reach = np.minimum(r + margin, self.max_range)
        step = 0.5 * self._res
        t = np.arange(int(math.ceil(float(reach.max(initial=0.0)) / step)) + 1) * step
        along = t[None, :] <= reach[:, None]
        xy = o[None, None, :] + t[None, :, None] * unit[:, None, :]
        cr = self.grid.world_to_cell(xy)
        inside = (
            (cr[..., 0] >= 0)
            & (cr[..., 0] < self.grid.width)
            & (cr[..., 1] >= 0)
            & (cr[..., 1] < self.grid.height)
        )
        occ = np.zeros(inside.shape, dtype=bool)
        occ[inside] = self._occupied[cr[..., 1][inside], cr[..., 0][inside]]
        return np.asarray(~np.any(occ & along, axis=1))

    def score_mapped(self, poses: ArrayLike, beams: Beams | ArrayLike) -> NDArray[np.float64]:
        """:meth:`score` over only the endpoints that fall on mapped cells (free or occupied,
        inside the grid) at each pose (n, 3); NaN where none does. An endpoint in a cell the
        map never observed says nothing against the pose: the wall it hit may be one the
        mapping run did not see."""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        pts = beams.points if isinstance(beams, Beams) else np.asarray(beams, dtype=np.float64).reshape(-1, 2)
        out = np.full(p.shape[0], np.nan)
        if pts.shape[0] == 0:
            return out
        xy, hit = self._endpoint_hits(p, pts)
        mapped = self.grid.value_at(xy) >= 0
        n = mapped.sum(axis=1)
        ok = n > 0
        out[ok] = np.where(mapped, hit, 0.0)[ok].sum(axis=1) / n[ok]
        return out

    def _endpoint_hits(
        self, poses: NDArray[np.float64], pts: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The map-frame end points (n, b, 2) of ``base_link`` points ``pts`` (b, 2) at each
        pose (n, 3), and each one's ``exp(-d² / (2 sigma_hit²))`` (n, b), float64."""
        c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
        xy = np.stack(
            [
                poses[:, 0:1] + c * pts[None, :, 0] - s * pts[None, :, 1],
                poses[:, 1:2] + s * pts[None, :, 0] + c * pts[None, :, 1],
            ],
            axis=-1,
        )
        d = self.grid.distance_at(xy, self.max_dist).astype(np.float64)
        return xy, np.exp(-(d**2) / (2.0 * self.sigma_hit**2))

    def endpoint_distance(self, pose: ArrayLike, beams: Beams | ArrayLike) -> NDArray[np.float64]:
        """Distance (m, capped at ``max_dist``) from each endpoint at one pose to the map."""
        pts = beams.points if isinstance(beams, Beams) else np.asarray(beams, dtype=np.float64).reshape(-1, 2)
        xy = transform_points(pose, pts)
        return np.asarray(self.grid.distance_at(xy, self.max_dist), dtype=np.float64)
