"""Robot motion: a Kobuki-like differential drive following planned routes, and in-place spins.

Motion is a sequence of primitives (wait, turn in place, drive straight, spin) with trapezoidal
velocity profiles, evaluated in closed form at any time, so every sensor samples the exact
true pose. Limits: Kobuki ≤ 0.65 m/s and ≤ 180°/s.

Route planning for the mapping run: waypoints on a lattice over the free space (with
clearance), ordered by a greedy nearest-neighbour tour over geodesic (Dijkstra) distances on a
coarse clearance grid, joined by shortest paths that keep away from walls, then shortened by
line-of-sight checks.

Frames: poses are ``base_link`` in ``map`` (x, y, yaw), metres and radians; time in ns.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from vprtool.core.geometry import wrap_angle
from vprtool.core.grid import OccupancyGrid
from vprtool.errors import SimError

F64 = NDArray[np.float64]

MAX_V = 0.65  # m/s (Kobuki)
MAX_W = np.pi  # rad/s (180°/s)

WAIT, TURN, DRIVE = 0, 1, 2


@dataclass
class MotionLimits:
    """Velocity (m/s, rad/s) and acceleration (m/s², rad/s²) limits of one kind of motion."""

    v: float = 0.5  # m/s, driving
    a: float = 0.5  # m/s², driving
    w: float = 1.5  # rad/s, turning on the way
    aw: float = 2.0  # rad/s², turning on the way
    spin_w: float = 1.0  # rad/s, spinning in place
    spin_aw: float = 2.0  # rad/s², spinning in place

    def __post_init__(self) -> None:
        if not (0 < self.v <= MAX_V and 0 < self.w <= MAX_W and 0 < self.spin_w <= MAX_W):
            raise SimError(f"motion limits exceed the Kobuki's (≤ {MAX_V} m/s, ≤ 180°/s)")


def _profile(dist: float, vmax: float, acc: float) -> tuple[float, float, float]:
    """Trapezoid for |dist|: (duration, peak speed, acceleration time)."""
    d = abs(dist)
    if d <= 0:
        return 0.0, 0.0, 0.0
    if d < vmax * vmax / acc:
        ta = float(np.sqrt(d / acc))
        return 2.0 * ta, acc * ta, ta
    ta = vmax / acc
    return ta * 2.0 + (d - vmax * ta) / vmax, vmax, ta


def _progress(t: F64, dur: F64, peak: F64, ta: F64, acc: F64) -> tuple[F64, F64]:
    """Distance covered and speed at local times ``t`` of trapezoid profiles (vectorised)."""
    t = np.clip(t, 0.0, dur)
    tc = dur - 2.0 * ta  # cruise time
    s1 = 0.5 * acc * np.minimum(t, ta) ** 2
    s2 = peak * np.clip(t - ta, 0.0, np.maximum(tc, 0.0))
    td = np.clip(t - ta - np.maximum(tc, 0.0), 0.0, ta)
    s3 = peak * td - 0.5 * acc * td * td
    v = np.where(t < ta, acc * t, np.where(t < ta + tc, peak, np.maximum(peak - acc * td, 0.0)))
    return s1 + s2 + s3, v


@dataclass
class Motion:
    """A piecewise trajectory of primitives from ``t0_ns``; evaluate with :meth:`poses`."""

    t0_ns: int
    start: tuple[float, float, float]
    kinds: list[int] = field(default_factory=list)
    starts_s: list[float] = field(default_factory=list)
    durations: list[float] = field(default_factory=list)
    amounts: list[float] = field(default_factory=list)  # metres (drive) or signed radians (turn)
    peaks: list[float] = field(default_factory=list)
    taccs: list[float] = field(default_factory=list)
    accs: list[float] = field(default_factory=list)
    p0: list[tuple[float, float, float]] = field(default_factory=list)
    spins: list[tuple[float, float]] = field(default_factory=list)  # (start s, end s) of full spins

    @property
    def end_pose(self) -> tuple[float, float, float]:
        if not self.kinds:
            return self.start
        x, y, th = self.p0[-1]
        k, a = self.kinds[-1], self.amounts[-1]
        if k == DRIVE:
            return (x + a * np.cos(th), y + a * np.sin(th), th)
        if k == TURN:
            return (x, y, float(wrap_angle(th + a)))
        return (x, y, th)

    @property
    def duration_s(self) -> float:
        return (self.starts_s[-1] + self.durations[-1]) if self.kinds else 0.0

    @property
    def end_ns(self) -> int:
        return self.t0_ns + int(round(self.duration_s * 1e9))

    def _add(self, kind: int, amount: float, vmax: float, acc: float, duration: float | None = None) -> None:
        p = self.end_pose
        t = self.duration_s
        if kind == WAIT:
            dur, peak, ta = float(duration or 0.0), 0.0, 0.0
        else:
            dur, peak, ta = _profile(amount, vmax, acc)
        if dur <= 0:
            return
        self.kinds.append(kind)
        self.starts_s.append(t)
        self.durations.append(dur)
        self.amounts.append(float(amount))
        self.peaks.append(peak)
        self.taccs.append(ta)
        self.accs.append(acc)
        self.p0.append(p)

    def wait(self, seconds: float) -> None:
        self._add(WAIT, 0.0, 0.0, 0.0, seconds)

    def turn(self, angle: float, lim: MotionLimits) -> None:
        """Turn in place by ``angle`` rad (signed, any size)."""
        self._add(TURN, angle, lim.w, lim.aw)

    def turn_to(self, heading: float, lim: MotionLimits) -> None:
        d = float(wrap_angle(heading - self.end_pose[2]))
        if abs(d) > 1e-4:
            self.turn(d, lim)

    def drive(self, dist: float, lim: MotionLimits) -> None:
        self._add(DRIVE, dist, lim.v, lim.a)

    def spin(self, angle: float, w: float, aw: float) -> None:
        """A full in-place spin (recorded in ``spins``) by ``angle`` rad at ``w`` rad/s."""
        t = self.duration_s
        self._add(TURN, angle, w, aw)
        self.spins.append((t, self.duration_s))

    def go_to(self, x: float, y: float, lim: MotionLimits) -> None:
        px, py, _ = self.end_pose
        d = float(np.hypot(x - px, y - py))
        if d < 1e-3:
            return
        self.turn_to(float(np.arctan2(y - py, x - px)), lim)
        self.drive(d, lim)

    # ------------------------------------------------------------------ evaluation

    def _arrays(self) -> tuple[F64, ...]:
        return tuple(
            np.asarray(v, dtype=np.float64)
            for v in (
                self.kinds,
                self.starts_s,
                self.durations,
                self.amounts,
                self.peaks,
                self.taccs,
                self.accs,
            )
        )

    def poses(self, t_ns: NDArray[np.int64] | list[int] | int) -> F64:
        """True poses (n, 3) at times ``t_ns``; before the start / after the end it stands still."""
        return self.state(t_ns)[0]

    def state(self, t_ns: NDArray[np.int64] | list[int] | int) -> tuple[F64, F64, F64]:
        """(poses (n, 3), forward speed v (n,) m/s, yaw rate w (n,) rad/s) at ``t_ns``."""
        t = (np.atleast_1d(np.asarray(t_ns, dtype=np.int64)) - self.t0_ns).astype(np.float64) * 1e-9
        n = t.size
        if not self.kinds:
            p = np.tile(np.asarray(self.start, dtype=np.float64), (n, 1))
            return p, np.zeros(n), np.zeros(n)
        kinds, starts, durs, amounts, peaks, tas, accs = self._arrays()
        i = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(kinds) - 1)
        local = t - starts[i]
        s, v = _progress(local, durs[i], peaks[i], tas[i], accs[i])
        sign = np.sign(amounts[i])
        p0 = np.asarray(self.p0, dtype=np.float64)[i]
        k = kinds[i]
        before = t < 0
        drive = (k == DRIVE) & ~before
        turn = (k == TURN) & ~before
        x = p0[:, 0] + np.where(drive, s * sign * np.cos(p0[:, 2]), 0.0)
        y = p0[:, 1] + np.where(drive, s * sign * np.sin(p0[:, 2]), 0.0)
        th = p0[:, 2] + np.where(turn, s * sign, 0.0)
        vv = np.where(drive, v * sign, 0.0)
        ww = np.where(turn, v * sign, 0.0)
        return np.stack([x, y, wrap_angle(th)], axis=1), vv, ww


# ============================================================================ planning


@dataclass
class PlanningGrid:
    """Clearance (m) to the nearest obstacle on a coarse grid over the free space."""

    clearance: F64  # [row, col], row 0 at the bottom; 0 outside free space
    resolution: float
    origin: tuple[float, float]

    @staticmethod
    def from_grid(grid: OccupancyGrid, resolution: float = 0.1) -> PlanningGrid:
        if abs(grid.origin[2]) > 1e-9:
            raise SimError("route planning needs a map with origin yaw 0")
        free = grid.free_mask()
        occ = ~free  # unknown counts as an obstacle for the robot
        clr = np.asarray(ndimage.distance_transform_edt(~occ), dtype=np.float64) * grid.resolution
        f = max(1, int(round(resolution / grid.resolution)))
        h, w = clr.shape[0] // f, clr.shape[1] // f
        coarse = clr[: h * f, : w * f].reshape(h, f, w, f).min(axis=(1, 3))
        return PlanningGrid(coarse, grid.resolution * f, (grid.origin[0], grid.origin[1]))

    def cell(self, xy: F64) -> tuple[int, int]:
        c = int(np.floor((xy[0] - self.origin[0]) / self.resolution))
        r = int(np.floor((xy[1] - self.origin[1]) / self.resolution))
        return r, c

    def center(self, r: NDArray[np.int64] | int, c: NDArray[np.int64] | int) -> F64:
        return np.stack(
            [
                self.origin[0] + (np.asarray(c) + 0.5) * self.resolution,
                self.origin[1] + (np.asarray(r) + 0.5) * self.resolution,
            ],
            axis=-1,
        )

    def clearance_at(self, xy: F64) -> F64:
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        c = np.floor((p[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        r = np.floor((p[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        h, w = self.clearance.shape
        ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        out = np.zeros(p.shape[0])
        out[ok] = self.clearance[r[ok], c[ok]]
        return out

    def line_clear(self, a: F64, b: F64, min_clear: float) -> bool:
        d = float(np.hypot(*(b - a)))
        n = max(2, int(np.ceil(d / (self.resolution * 0.5))) + 1)
        pts = a[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None, :]
        return bool(np.all(self.clearance_at(pts) >= min_clear))

    def graph(self, min_clear: float) -> tuple[sparse.csr_matrix, NDArray[np.int64]]:
        """8-connected graph over cells with clearance ≥ ``min_clear``; edges cost more near walls."""
        h, w = self.clearance.shape
        ok = self.clearance >= min_clear
        ids = -np.ones((h, w), dtype=np.int64)
        ids[ok] = np.arange(int(ok.sum()))
        cost = 1.0 + 3.0 * np.exp(-(self.clearance - min_clear) / 0.25)
        rows, cols, vals = [], [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            a = ids[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)]
            b = ids[max(0, dr) : h - max(0, -dr), max(0, dc) : w - max(0, -dc)]
            ca = cost[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)]
            cb = cost[max(0, dr) : h - max(0, -dr), max(0, dc) : w - max(0, -dc)]
            m = (a >= 0) & (b >= 0)
            length = self.resolution * (np.sqrt(2.0) if dr and dc else 1.0)
            rows.append(a[m])
            cols.append(b[m])
            vals.append(length * 0.5 * (ca[m] + cb[m]))
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        v = np.concatenate(vals)
        n = int(ok.sum())
        g = sparse.coo_matrix(
            (np.concatenate([v, v]), (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(n, n)
        ).tocsr()
        return g, ids


def lattice_waypoints(pg: PlanningGrid, spacing: float, clearance: float, rng: np.random.Generator) -> F64:
    """Waypoints about ``spacing`` m apart over the free space, each with ≥ ``clearance`` m."""
    h, w = pg.clearance.shape
    ox, oy = pg.origin
    off = rng.uniform(0.0, spacing, size=2)
    xs = np.arange(ox + off[0], ox + w * pg.resolution, spacing)
    ys = np.arange(oy + off[1], oy + h * pg.resolution, spacing)
    good = pg.clearance >= clearance
    rr, cc = np.nonzero(good)
    if rr.size == 0:
        raise SimError(
            f"no free space with {clearance} m clearance for the robot; is the map closed and large enough?"
        )
    centers = pg.center(rr, cc)
    out = []
    from scipy.spatial import cKDTree

    tree = cKDTree(centers)
    for y in ys:
        for x in xs:
            d, j = tree.query([x, y])
            if d <= spacing * 0.45:
                out.append(centers[j])
    pts = np.array(out) if out else centers[:1]
    # Remove near-duplicates produced by snapping.
    keep: list[int] = []
    for i, p in enumerate(pts):
        if all(np.hypot(*(p - pts[k])) > spacing * 0.5 for k in keep):
            keep.append(i)
    return np.asarray(pts[keep], dtype=np.float64)


def plan_tour(pg: PlanningGrid, start: F64, waypoints: F64, path_clear: float) -> list[F64]:
    """Greedy nearest-neighbour tour from ``start`` over ``waypoints`` (geodesic distances).

    Returns the path (polyline, (k, 2) metres) to each visited waypoint in order; waypoints
    that cannot be reached are skipped.
    """
    g, ids = pg.graph(path_clear)
    h, w = ids.shape

    def node(p: F64) -> int:
        r, c = pg.cell(p)
        if 0 <= r < h and 0 <= c < w and ids[r, c] >= 0:
            return int(ids[r, c])
        # Snap to the nearest graph node.
        rr, cc = np.nonzero(ids >= 0)
        j = int(np.argmin((rr - r) ** 2 + (cc - c) ** 2))
        return int(ids[rr[j], cc[j]])

    nodes = np.array([node(p) for p in waypoints], dtype=np.int64)
    cur = node(start)
    node_rc = np.argwhere(ids >= 0)  # row-major order == id order
    remaining = list(range(len(waypoints)))
    paths: list[F64] = []
    cur_xy = np.asarray(start, dtype=np.float64)
    while remaining:
        dist, pred = csgraph.dijkstra(g, indices=cur, return_predecessors=True)
        cand = [(float(dist[nodes[i]]), i) for i in remaining]
        cand = [c for c in cand if np.isfinite(c[0])]
        if not cand:
            break
        _, best = min(cand)
        remaining.remove(best)
        target = nodes[best]
        chain = [target]
        while chain[-1] != cur and pred[chain[-1]] >= 0:
            chain.append(int(pred[chain[-1]]))
        chain.reverse()
        rc = node_rc[np.asarray(chain)]
        pts = pg.center(rc[:, 0], rc[:, 1])
        pts = (
            np.vstack([cur_xy[None, :], pts[1:-1], waypoints[best][None, :]])
            if len(pts) > 1
            else np.vstack([cur_xy, waypoints[best]])
        )
        paths.append(shortcut(pg, pts, path_clear))
        cur, cur_xy = int(target), waypoints[best]
        # Drop waypoints already passed close by (they add nothing to coverage).
        remaining = [i for i in remaining if _polyline_distance(paths[-1], waypoints[i]) > 0.25]
    return paths


def _polyline_distance(poly: F64, p: F64) -> float:
    a, b = poly[:-1], poly[1:]
    e = b - a
    ll = np.maximum(np.einsum("ij,ij->i", e, e), 1e-18)
    s = np.clip(np.einsum("ij,ij->i", p[None, :] - a, e) / ll, 0.0, 1.0)
    q = a + s[:, None] * e
    return float(np.min(np.hypot(q[:, 0] - p[0], q[:, 1] - p[1])))


def shortcut(pg: PlanningGrid, pts: F64, min_clear: float) -> F64:
    """Greedy line-of-sight simplification of a polyline."""
    if len(pts) <= 2:
        return pts
    out = [pts[0]]
    i = 0
    n = len(pts)
    while i < n - 1:
        j = n - 1
        while j > i + 1 and not pg.line_clear(pts[i], pts[j], min_clear):
            j = max(i + 1, i + (j - i) // 2) if j - i > 8 else j - 1
        out.append(pts[j])
        i = j
    return np.asarray(out)


def mapping_motion(
    t0_ns: int,
    start: tuple[float, float, float],
    paths: list[F64],
    lim: MotionLimits,
    spin_every: int = 1,
    settle_s: float = 2.0,
) -> Motion:
    """Drive the paths in order, spinning 360° at every ``spin_every``-th waypoint."""
    m = Motion(t0_ns, start)
    m.wait(settle_s)
    for k, path in enumerate(paths):
        for p in path[1:]:
            m.go_to(float(p[0]), float(p[1]), lim)
        if spin_every > 0 and k % spin_every == 0:
            m.spin(2.0 * np.pi, lim.spin_w, lim.spin_aw)
    m.wait(settle_s)
    return m


@dataclass(frozen=True)
class TrialSpin:
    """The spin of a kidnap trial (a plain trial and a kidnap run alike): 360° at ``w`` rad/s
    (angular acceleration ``aw`` rad/s²), then ``extra_s`` s more at that rate."""

    extra_s: float = 10.0
    w: float = 1.0
    aw: float = 2.0

    def add_to(self, m: Motion) -> None:
        """Append the spin to ``m``."""
        m.spin(2.0 * np.pi + self.w * self.extra_s, self.w, self.aw)


def trial_motion(
    t0_ns: int,
    pose: tuple[float, float, float],
    still_s: float = 1.0,
    spin: TrialSpin = TrialSpin(),
    end_s: float = 1.0,
) -> Motion:
    """Kidnap trial: stand ``still_s``, then the trial ``spin``, then stand ``end_s``."""
    m = Motion(t0_ns, pose)
    m.wait(still_s)
    spin.add_to(m)
    m.wait(end_s)
    return m
