"""The dynamic environment: moved furniture, people walking, and where trials happen.

As in the thesis' dynamic tests, one rearrangement of the furniture is drawn per world and
seed and used by every dynamic trial; people (vertical cylinders seen by lidar and camera)
walk straight legs between random free points near the robot, never through walls or
furniture and never closer than ``robot_gap`` to the robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from vprtool.core.grid import OccupancyGrid
from vprtool.sim.robot import PlanningGrid
from vprtool.sim.world import Person, Prism, World

F64 = NDArray[np.float64]


def trial_positions(pg: PlanningGrid, n: int, rng: np.random.Generator, clearance: float = 0.5) -> F64:
    """``n`` positions (x, y) spread over the free space (farthest-point sampling), each at
    least ``clearance`` m from any obstacle."""
    rr, cc = np.nonzero(pg.clearance >= clearance)
    if rr.size == 0:
        raise ValueError("no free space far enough from obstacles")
    pts = pg.center(rr, cc)
    chosen = [int(rng.integers(pts.shape[0]))]
    d = np.hypot(*(pts - pts[chosen[0]]).T)
    for _ in range(1, n):
        # Farthest point, with a little randomness among the farthest few percent.
        top = np.nonzero(d >= np.quantile(d, 0.97))[0]
        j = int(top[int(rng.integers(top.size))])
        chosen.append(j)
        d = np.minimum(d, np.hypot(*(pts - pts[j]).T))
    return np.asarray(pts[chosen], dtype=np.float64)


def _clearance_grid(world: World, furniture: list[Prism]) -> tuple[OccupancyGrid, F64]:
    g = world.truth_grid(furniture=furniture)
    clr = np.asarray(ndimage.distance_transform_edt(g.free_mask()), dtype=np.float64) * g.resolution
    return g, clr


def _footprint_ok(p: Prism, g: OccupancyGrid, clr: F64, min_clear: float) -> bool:
    lo = p.polygon.min(axis=0)
    hi = p.polygon.max(axis=0)
    step = g.resolution
    xs = np.arange(lo[0], hi[0] + step, step)
    ys = np.arange(lo[1], hi[1] + step, step)
    pts = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    pts = np.concatenate([pts[p.contains(pts)], p.polygon])
    cr = g.world_to_cell(pts)
    if not np.all(g.in_bounds(cr)):
        return False
    return bool(np.all(clr[cr[:, 1], cr[:, 0]] >= min_clear))


@dataclass
class Rearrangement:
    """The dynamic env's furniture and what changed: ``moved`` names → (dx, dy, dyaw), ``added`` names."""

    furniture: list[Prism]
    moved: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    added: list[str] = field(default_factory=list)


def rearrange_furniture(
    world: World,
    keep_clear: F64,
    rng: np.random.Generator,
    keep_gap: float = 0.8,
    n_added: int = 1,
    max_moved: int = 12,
) -> Rearrangement:
    """Move most movable furniture (at most ``max_moved`` pieces, those nearest the points
    ``keep_clear`` first) by 0.5–1.5 m and up to ±35°, and add ``n_added`` boxes.

    Nothing ends up within ``keep_gap`` m of the points ``keep_clear`` (the trial positions)
    or overlaps walls or other furniture.
    """
    furn = list(world.furniture)
    out = Rearrangement(furn)
    keep = np.asarray(keep_clear, dtype=np.float64).reshape(-1, 2)

    def far_from_keep(p: Prism) -> bool:
        if keep.size == 0:
            return True
        pts = np.concatenate([p.polygon, p.centroid[None, :]])
        d = np.min(np.hypot(pts[:, None, 0] - keep[None, :, 0], pts[:, None, 1] - keep[None, :, 1]))
        return bool(d >= keep_gap and not np.any(p.contains(keep)))

    movable = [i for i, p in enumerate(furn) if p.movable]
    order = rng.permutation(len(movable)) if movable else np.zeros(0, dtype=np.int64)
    n_move = min(max_moved, max(min(2, len(movable)), int(round(0.75 * len(movable)))))
    if keep.size and len(movable) > max_moved:
        # In a big building, move what a kidnapped robot would see: pieces near trial spots.
        cen = np.array([furn[movable[int(k)]].centroid for k in order])
        near = np.min(
            np.hypot(cen[:, None, 0] - keep[None, :, 0], cen[:, None, 1] - keep[None, :, 1]), axis=1
        )
        order = order[np.argsort(near, kind="stable")]
    for k in order[:n_move]:
        i = movable[int(k)]
        others = furn[:i] + furn[i + 1 :]
        g, clr = _clearance_grid(world, others)
        for _ in range(40):
            dist = rng.uniform(0.5, 1.5)
            ang = rng.uniform(-np.pi, np.pi)
            dyaw = rng.uniform(-0.6, 0.6)
            cand = furn[i].moved(dist * np.cos(ang), dist * np.sin(ang), dyaw)
            if far_from_keep(cand) and _footprint_ok(cand, g, clr, 0.08):
                furn[i] = cand
                out.moved[cand.name] = (float(dist * np.cos(ang)), float(dist * np.sin(ang)), float(dyaw))
                break
    box_tex = world.furniture_tex.get("box", [0])
    for a in range(n_added):
        g, clr = _clearance_grid(world, furn)
        free = np.argwhere(clr >= 0.5)
        for _ in range(60):
            r, c = free[int(rng.integers(free.shape[0]))]
            x, y = g.cell_to_world(np.array([c, r]))
            cand = Prism.box(
                f"new-box-{a + 1}",
                float(x),
                float(y),
                rng.uniform(0.4, 0.7),
                rng.uniform(0.35, 0.6),
                rng.uniform(-np.pi, np.pi),
                rng.uniform(0.5, 0.9),
                int(box_tex[int(rng.integers(len(box_tex)))]),
                True,
            )
            if far_from_keep(cand) and _footprint_ok(cand, g, clr, 0.1):
                furn.append(cand)
                out.added.append(cand.name)
                break
    return out


@dataclass
class Walker:
    """A person walking: positions at knot times ``t_s`` (seconds from the run start)."""

    t_s: F64
    xy: F64
    radius: float
    height: float
    tex: int

    def at(self, t_s: float) -> Person:
        x = float(np.interp(t_s, self.t_s, self.xy[:, 0]))
        y = float(np.interp(t_s, self.t_s, self.xy[:, 1]))
        return Person(x, y, self.radius, self.height, self.tex)


def _seg_point_dist(a: F64, b: F64, p: F64) -> float:
    e = b - a
    ll = float(e @ e)
    s = 0.0 if ll < 1e-12 else float(np.clip((p - a) @ e / ll, 0.0, 1.0))
    q = a + s * e
    return float(np.hypot(*(q - p)))


def make_walkers(
    pg: PlanningGrid,
    robot_xy: F64,
    duration_s: float,
    rng: np.random.Generator,
    textures: list[int],
    n: int,
    robot_gap: float = 0.7,
    near: tuple[float, float] = (1.0, 4.5),
) -> list[Walker]:
    """``n`` people walking near ``robot_xy`` for ``duration_s`` seconds."""
    rr, cc = np.nonzero(pg.clearance >= 0.35)
    pts = pg.center(rr, cc)
    d = np.hypot(*(pts - robot_xy).T)
    start_ok = pts[(d >= near[0]) & (d <= near[1])]
    if start_ok.shape[0] == 0:
        start_ok = pts[d >= robot_gap + 0.3]
    walkers: list[Walker] = []
    for k in range(n):
        if start_ok.shape[0] == 0:
            break
        cur = start_ok[int(rng.integers(start_ok.shape[0]))]
        t = 0.0
        ts, xs = [0.0], [cur.copy()]
        speed = rng.uniform(0.4, 1.1)
        while t < duration_s + 1.0:
            goal = None
            for _ in range(30):
                cand = pts[int(rng.integers(pts.shape[0]))]
                dist = float(np.hypot(*(cand - cur)))
                if not 0.8 <= dist <= 5.0:
                    continue
                if float(np.hypot(*(cand - robot_xy))) > near[1] + 1.5:
                    continue
                if _seg_point_dist(cur, cand, robot_xy) < robot_gap:
                    continue
                if not pg.line_clear(cur, cand, 0.3):
                    continue
                goal = cand
                break
            if goal is None:
                t += 2.0
                ts.append(t)
                xs.append(cur.copy())
                continue
            t += float(np.hypot(*(goal - cur))) / speed
            ts.append(t)
            xs.append(goal.copy())
            cur = goal
            if rng.random() < 0.3:
                t += rng.uniform(0.5, 2.0)
                ts.append(t)
                xs.append(cur.copy())
        walkers.append(
            Walker(
                np.asarray(ts),
                np.asarray(xs),
                float(rng.uniform(0.18, 0.25)),
                float(rng.uniform(1.55, 1.9)),
                int(textures[k % len(textures)]),
            )
        )
    return walkers
