"""Plots on the map: the image database (thesis Figs 3.2, 3.3), retrieved matches and DBSCAN
clusters (Figs 3.6, 3.8), particle clouds with the scan (Figs 3.9-3.11) and a run's figures.

Frames: everything is drawn in the ``map`` frame, metres and radians.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.transforms import Affine2D
from numpy.typing import ArrayLike, NDArray

from vprtool.core.coverage import Coverage
from vprtool.core.grid import OccupancyGrid
from vprtool.core.metrics import mode_label
from vprtool.report.plot_common import CLUSTER_COLORS
from vprtool.report.plot_common import save_png as _save


def _map_rgb(grid: OccupancyGrid) -> NDArray[np.uint8]:
    """map_server look: free white, occupied black, unknown grey, partial in between; as
    8-bit RGBA (the levels matplotlib's ``gray`` colormap gives the same values; colours, not
    values, so that drawing it maps nothing through a colormap), made
    once per map: a run writes four figures of the same map, and each bag of a batch again."""

    def make() -> NDArray[np.uint8]:
        d = grid.data.astype(np.float64)
        v = np.where(d < 0, 0.80, 1.0 - np.clip(d, 0, 100) / 100.0)
        grey = np.minimum(v * 256.0, 255.0).astype(np.uint8)
        return np.dstack([grey, grey, grey, np.full_like(grey, 255)])

    return grid.memo(("plot-grey",), make)


def _points(a: ArrayLike) -> NDArray[np.float64]:
    """Any point/pose array as 2-D ``(N, k)`` (a single pose becomes one row)."""
    arr = np.asarray(a, dtype=np.float64)
    return arr.reshape(1, -1) if arr.ndim == 1 else arr.reshape(-1, arr.shape[-1])


def _known_bounds(grid: OccupancyGrid) -> tuple[float, float, float, float]:
    """The ``map``-frame box (x0, x1, y0, y1) around the known cells (all cells when none
    is known), once per map like :func:`_map_rgb`."""

    def make() -> tuple[float, float, float, float]:
        known = ~grid.unknown_mask()
        rows = np.flatnonzero(known.any(axis=1))
        cols = np.flatnonzero(known.any(axis=0))
        if rows.size == 0:
            rows, cols = np.array([0, grid.height - 1]), np.array([0, grid.width - 1])
        r0, r1, c0, c1 = rows[0], rows[-1], cols[0], cols[-1]
        corners = grid.cell_to_world(np.array([[c0, r0], [c1, r1], [c0, r1], [c1, r0]]))
        return (
            float(corners[:, 0].min()),
            float(corners[:, 0].max()),
            float(corners[:, 1].min()),
            float(corners[:, 1].max()),
        )

    return grid.memo(("plot-known-bounds",), make)


def _map_axes(
    grid: OccupancyGrid, extra_xy: Sequence[ArrayLike] = (), title: str = ""
) -> tuple[Figure, Axes]:
    """A figure sized to the shown area (known cells plus ``extra_xy``), the map drawn in it."""
    x0, x1, y0, y1 = _known_bounds(grid)
    for a in extra_xy:
        p = _points(a)
        if p.size and p.shape[1] >= 2:
            ok = np.isfinite(p[:, :2]).all(axis=1)
            if ok.any():
                x0, x1 = min(x0, float(p[ok, 0].min())), max(x1, float(p[ok, 0].max()))
                y0, y1 = min(y0, float(p[ok, 1].min())), max(y1, float(p[ok, 1].max()))
    m = 0.5 + 0.03 * max(x1 - x0, y1 - y0)
    x0, x1, y0, y1 = x0 - m, x1 + m, y0 - m, y1 + m
    aspect = (y1 - y0) / max(x1 - x0, 1e-6)
    # Size the figure to the data's aspect so the equal-aspect axes fill it (no dead bands).
    fw = 8.0
    fh = float(np.clip(fw * aspect * 0.92 + 1.0, 3.0, 11.0))
    fig = Figure(figsize=(fw, fh), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    _draw_map(ax, grid, (x0, x1, y0, y1))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        fig.suptitle(title, fontweight="bold")
    return fig, ax


def _draw_map(ax: Axes, grid: OccupancyGrid, window: tuple[float, float, float, float]) -> None:
    """The occupancy grid as an image under everything else, placed by its origin (x, y, yaw).

    Only the cells under ``window`` (x0, x1, y0, y1 in ``map``, the axes' limits) are handed to
    matplotlib, a cell beyond each side included: it resamples the whole image it is given on
    every draw, and a zoom inset shows a few dozen of a large map's million cells."""
    ox, oy, oyaw = grid.origin
    x0, x1, y0, y1 = window
    cells = grid.world_to_cell_float([[x0, y0], [x0, y1], [x1, y0], [x1, y1]])
    c0 = max(0, math.floor(float(cells[:, 0].min())) - 1)
    c1 = min(grid.width, math.ceil(float(cells[:, 0].max())) + 1)
    r0 = max(0, math.floor(float(cells[:, 1].min())) - 1)
    r1 = min(grid.height, math.ceil(float(cells[:, 1].max())) + 1)
    res = grid.resolution
    if c0 >= c1 or r0 >= r1:
        return  # the window shows none of the map
    tr = Affine2D().rotate(oyaw).translate(ox, oy) + ax.transData
    ax.imshow(
        _map_rgb(grid)[r0:r1, c0:c1],
        origin="lower",
        extent=(c0 * res, c1 * res, r0 * res, r1 * res),
        interpolation="nearest",
        transform=tr,
        zorder=0,
    )


def _legend(ax: Axes) -> None:
    """The legend under the map, outside it: inside, it hides part of the map (often the
    part that matters) and collides with a zoom inset."""
    handles, labels = ax.get_legend_handles_labels()
    if handles and ax.figure is not None:
        ax.figure.legend(
            handles, labels, loc="outside lower center", ncols=min(3, len(handles)), fontsize=8, frameon=False
        )


def _arrows(
    ax: Axes,
    poses: NDArray[np.float64],
    length: float,
    color: str,
    label: str | None,
    zorder: int = 3,
    width: float = 0.004,
    alpha: float = 1.0,
) -> None:
    ax.quiver(
        poses[:, 0],
        poses[:, 1],
        np.cos(poses[:, 2]),
        np.sin(poses[:, 2]),
        color=color,
        angles="xy",
        scale_units="xy",
        scale=1.0 / length,
        width=width,
        headwidth=4,
        headlength=5,
        headaxislength=4.5,
        alpha=alpha,
        label=label,
        zorder=zorder,
    )


#: How each kind of pose is marked, the same in every figure: colour, marker and whether it
#: is a hollow ring drawn above the rest (the truth, so that a seed or estimate centimetres
#: from it stays visible inside it).
_POSE_STYLES: dict[str, tuple[str, str, bool]] = {
    "centre": ("#ffd700", "*", False),  # a DBSCAN cluster's centre
    "seed": ("#ff7f0e", "D", False),  # the pose the filter was seeded at
    "estimate": ("#9467bd", "o", False),  # the filter's estimate
    "truth": ("#2ca02c", "o", True),  # the true pose
    "candidate": ("#e377c2", "s", True),  # a place an unsure run could not rule out
}
_PARTICLE_COLOR = "#1f5fbf"


def _pose_marker(ax: Axes, pose: ArrayLike, kind: str, label: str, length: float) -> None:
    """A pose of ``kind`` (a key of :data:`_POSE_STYLES`) as a marker with a heading arrow."""
    color, marker, hollow = _POSE_STYLES[kind]
    p = np.asarray(pose, dtype=np.float64).reshape(-1)
    if hollow:
        ax.plot(
            [p[0]], [p[1]], marker, markerfacecolor="none", markeredgecolor=color, markeredgewidth=2.2,
            markersize=15, label=label, zorder=7,
        )  # fmt: skip
    else:
        ax.plot(
            [p[0]], [p[1]], marker, color=color, markersize=9, markeredgecolor="black", label=label, zorder=6
        )
    if p.size >= 3 and math.isfinite(p[2]):
        ax.annotate(
            "",
            xy=(p[0] + length * math.cos(p[2]), p[1] + length * math.sin(p[2])),
            xytext=(p[0], p[1]),
            arrowprops={"arrowstyle": "-|>", "color": color, "lw": 2.0, "alpha": 0.8 if hollow else 1.0},
            zorder=7 if hollow else 6,
        )


def _particle_cloud(
    ax: Axes, p: NDArray[np.float64], length: float, label: str | None, width: float, alpha: float
) -> None:
    """Particles ``(N, 3)`` as arrows of ``length``, ``width`` and ``alpha``, or as dots when
    none has a heading (yaw NaN)."""
    if np.isfinite(p[:, 2]).any():
        _arrows(ax, p, length, _PARTICLE_COLOR, label, width=width, alpha=alpha)
    else:
        ax.plot(p[:, 0], p[:, 1], ".", color=_PARTICLE_COLOR, markersize=2, label=label, zorder=3)


def _arrow_len(grid: OccupancyGrid) -> float:
    x0, x1, y0, y1 = _known_bounds(grid)
    return float(np.clip(0.035 * max(x1 - x0, y1 - y0), 0.1, 1.0))


def plot_database(
    grid: OccupancyGrid,
    poses: ArrayLike,
    out_png: Path | str,
    sparse_poses: ArrayLike | None = None,
    title: str | None = None,
) -> Path:
    """The image database on the map: the dense path of all poses ``(N, 3)`` in red (thesis
    Fig. 3.2) and the sparse poses kept after sparsification as blue arrows (Fig. 3.3).
    Without ``sparse_poses`` the given poses themselves are drawn as arrows too."""
    dense = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    sparse = dense if sparse_poses is None else np.asarray(sparse_poses, dtype=np.float64).reshape(-1, 3)
    fig, ax = _map_axes(
        grid,
        [dense, sparse],
        title or f"Image database on the map: {len(sparse)} of {len(dense)} images kept",
    )
    if sparse.shape[0]:
        # Light and thin, under the path: where the database images lie and which way they
        # look, without hiding the route (the arrows pile up at every 360-degree turn).
        _arrows(
            ax, sparse, 0.6 * _arrow_len(grid), "#1f5fbf", f"database images ({len(sparse)})",
            zorder=3, width=0.0025, alpha=0.45,
        )  # fmt: skip
    if dense.shape[0]:
        ax.plot(
            dense[:, 0],
            dense[:, 1],
            "-",
            color="#d62728",
            linewidth=1.1,
            label=f"dense path ({len(dense)} images)",
            zorder=4,
        )
    _legend(ax)
    return _save(fig, out_png)


def plot_coverage(
    grid: OccupancyGrid,
    cov: Coverage,
    out_png: Path | str,
    db_poses: ArrayLike | None = None,
    path: ArrayLike | None = None,
) -> Path:
    """Where a spin finds database views (:class:`vprtool.core.coverage.Coverage`): each lattice
    square of the free space coloured by the share of a turn with views, from red (none)
    through yellow to green (all); squares below ``cov.need`` are hatched, for there
    look-alike places end ambiguous. ``db_poses``: the database's image positions, as dots;
    ``path``: the mapping run's dense path (N, ≥2), as a line."""
    db = None if db_poses is None else np.asarray(db_poses, dtype=np.float64).reshape(-1, 3)
    route = None if path is None else _points(path)
    fig, ax = _map_axes(
        grid,
        [a for a in (cov.points, db, route) if a is not None],
        f"Spin coverage {100 * cov.ready:.0f} %: free space with views for ≥ {100 * cov.need:.0f} % of a turn",
    )
    if cov.points.shape[0]:
        ij = np.floor(cov.points / cov.step).astype(np.int64)
        lo = ij.min(axis=0)
        img = np.full(tuple((ij.max(axis=0) - lo + 1)[::-1]), np.nan)
        img[ij[:, 1] - lo[1], ij[:, 0] - lo[0]] = cov.share
        x0, y0 = lo * cov.step
        x1, y1 = (ij.max(axis=0) + 1) * cov.step
        shown = ax.imshow(
            img, origin="lower", extent=(x0, x1, y0, y1), cmap="RdYlGn", vmin=0.0, vmax=1.0,
            alpha=0.75, interpolation="nearest", zorder=2,
        )  # fmt: skip
        thin = np.where(np.isfinite(img) & (img < cov.need), 1.0, np.nan)
        if np.isfinite(thin).any():
            ax.contourf(
                np.linspace(x0 + cov.step / 2, x1 - cov.step / 2, img.shape[1]),
                np.linspace(y0 + cov.step / 2, y1 - cov.step / 2, img.shape[0]),
                thin, levels=[0.5, 1.5], colors="none", hatches=["////"], zorder=2.5,
            )  # fmt: skip
        bar = fig.colorbar(shown, ax=ax, shrink=0.8, pad=0.01)
        bar.set_label("share of a turn with database views")
        bar.ax.axhline(cov.need, color="black", linewidth=1.2)
    if db is not None and db.shape[0]:
        ax.plot(db[:, 0], db[:, 1], ".", color="#1f3f8f", markersize=1.5, label=f"database images ({len(db)})", zorder=3)  # fmt: skip
    if route is not None and route.shape[0]:
        ax.plot(route[:, 0], route[:, 1], "-", color="#d62728", linewidth=0.8, label="mapping run", zorder=4)
    ax.plot(
        [],
        [],
        " ",
        label=f"hatched: below {100 * cov.need:.0f} % of a turn (look-alikes end ambiguous there)",
    )
    _legend(ax)
    return _save(fig, out_png)


def plot_matches_on_map(
    grid: OccupancyGrid,
    matched_xy: ArrayLike,
    labels: ArrayLike | None,
    out_png: Path | str,
    **options: Any,
) -> Path:
    """Write :func:`matches_figure` to ``out_png``; ``options``: its optional arguments (``db_xy``,
    ``centroids``, ``true_pose``, ``title``, ``seed``, ``seed_label``), by name."""
    return _save(matches_figure(grid, matched_xy, labels, **options), out_png)


def matches_figure(
    grid: OccupancyGrid,
    matched_xy: ArrayLike,
    labels: ArrayLike | None,
    db_xy: ArrayLike | None = None,
    centroids: ArrayLike | None = None,
    true_pose: ArrayLike | None = None,
    title: str | None = None,
    seed: ArrayLike | None = None,
    seed_label: str = "chosen seed",
) -> Figure:
    """Retrieved database poses on the map coloured by DBSCAN cluster (thesis Figs 3.6, 3.8).

    ``matched_xy`` ``(N, 2+)``: positions of the top-N matches (m, ``map``); ``labels`` (N,):
    DBSCAN labels, -1 = noise (grey crosses); ``labels=None``: all matches in one colour,
    before clustering. Optional: all database positions ``db_xy`` as small dots, cluster
    ``centroids`` ``(K, 2|3)`` as stars (with heading if given; by default each cluster's mean
    position), the chosen ``seed`` (x, y, yaw: the pose the filter was seeded at, labelled
    ``seed_label``) and the ``true_pose`` ``(x, y, yaw)``, a ring drawn above the rest."""
    m = _points(matched_xy)
    if labels is None:
        lab = np.full(m.shape[0], -2, dtype=np.int64)
    else:
        lab = np.asarray(labels).reshape(-1)
    if lab.size != m.shape[0]:
        raise ValueError(f"labels has {lab.size} entries for {m.shape[0]} matches")
    extra: list[ArrayLike] = [m]
    if db_xy is not None:
        extra.append(np.asarray(db_xy, dtype=np.float64))
    fig, ax = _map_axes(grid, extra, title or "Retrieved matches and DBSCAN clusters")
    if db_xy is not None:
        d = _points(db_xy)
        ax.plot(d[:, 0], d[:, 1], ".", color="0.55", markersize=3, label="database poses", zorder=1)
    if labels is None and m.shape[0]:
        ax.plot(
            m[:, 0], m[:, 1], "o", color="#1f77b4", markersize=5, alpha=0.7, markeredgecolor="black",
            markeredgewidth=0.4, label=f"retrieved matches: {m.shape[0]} database images (before DBSCAN)", zorder=4,
        )  # fmt: skip
    noise = lab == -1
    if noise.any():
        ax.plot(
            m[noise, 0],
            m[noise, 1],
            "x",
            color="0.35",
            markersize=5,
            label=f"noise: {int(noise.sum())} matches in no cluster",
            zorder=3,
        )
    sizes = {int(k): int((lab == k).sum()) for k in np.unique(lab[lab >= 0])}
    for i, k in enumerate(sorted(sizes, key=lambda k: -sizes[k])):
        sel = lab == k
        color = CLUSTER_COLORS[i % len(CLUSTER_COLORS)]
        ax.plot(
            m[sel, 0],
            m[sel, 1],
            "o",
            color=color,
            markersize=5,
            alpha=0.8,
            markeredgecolor="black",
            markeredgewidth=0.4,
            label=f"cluster {k}: {sizes[k]} matches",
            zorder=4,
        )
    L = _arrow_len(grid)
    if centroids is None and sizes:
        # Each cluster's centre: the place retrieval + DBSCAN alone would seed at.
        centroids = np.array([m[lab == k, :2].mean(axis=0) for k in sorted(sizes, key=lambda k: -sizes[k])])
    if centroids is not None:
        for j, row in enumerate(_points(centroids)):
            _pose_marker(ax, row, "centre", "cluster centre" if j == 0 else "_", L * 1.5)
    if seed is not None:
        _pose_marker(ax, seed, "seed", seed_label, L * 1.5)
    if true_pose is not None:
        _pose_marker(ax, true_pose, "truth", "true pose", L * 1.5)
    _legend(ax)
    return fig


def plot_particles(
    grid: OccupancyGrid,
    particles: ArrayLike,
    scan_xy: ArrayLike | None = None,
    true_pose: ArrayLike | None = None,
    out_png: Path | str | None = None,
    **options: Any,
) -> Path:
    """Write :func:`particles_figure` to ``out_png``: the particle cloud on the map (thesis Figs
    3.9–3.11); ``options``: its other optional arguments (``weights``, ``estimate``, ``title``,
    ``seed``, ``estimate_label``), by name. ``out_png`` is required (it has a default only so
    the signature can keep this argument order)."""
    if out_png is None:
        raise ValueError("plot_particles needs out_png")
    return _save(particles_figure(grid, particles, scan_xy, true_pose, **options), out_png)


def particles_figure(
    grid: OccupancyGrid,
    particles: ArrayLike,
    scan_xy: ArrayLike | None = None,
    true_pose: ArrayLike | None = None,
    weights: ArrayLike | None = None,
    estimate: ArrayLike | None = None,
    title: str | None = None,
    seed: ArrayLike | None = None,
    estimate_label: str = "estimate",
    candidates: ArrayLike | None = None,
) -> Figure:
    """Particle cloud on the map (thesis Figs 3.9–3.11): particles ``(N, 3)`` as short arrows
    (coloured by ``weights`` if given), the laser scan ``scan_xy`` ``(M, 2)`` already in the
    ``map`` frame as red dots, the filter ``estimate`` (labelled ``estimate_label``), the VPR
    ``seed`` and the ``true_pose``; a converged cloud (90 % of the particles within
    :data:`ZOOM_HALF_M` of the ``estimate``) gets a zoom inset around the estimate.
    ``candidates`` ``(k, 3)``: the places an ``ambiguous``/``failed`` run weighed, numbered
    best first, so the figure shows why it names no pose. ``particles`` may be empty (a run
    without a filter: its candidates and answer only)."""
    p = _points(particles)
    if p.shape[1] == 2:
        p = np.column_stack([p, np.full(p.shape[0], np.nan)])
    extra: list[ArrayLike] = [p]
    if true_pose is not None:
        extra.append(_points(true_pose))
    fig, ax = _map_axes(grid, extra, title or "Particle filter")
    L = _arrow_len(grid) * 0.6
    has_weights = weights is not None
    if not len(p):
        pass  # no cloud (``--mode scan``: only its candidates)
    elif weights is not None:
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        order = np.argsort(w)
        sc = ax.scatter(
            p[order, 0], p[order, 1], c=w[order], s=6, cmap="viridis", zorder=3, label=f"particles ({len(p)})"
        )
        fig.colorbar(sc, ax=ax, shrink=0.7, label="weight")
    else:
        _particle_cloud(ax, p, L, f"particles ({len(p)})", width=0.0022, alpha=0.6)
    if scan_xy is not None:
        s = np.asarray(scan_xy, dtype=np.float64).reshape(-1, 2)
        ax.plot(s[:, 0], s[:, 1], ".", color="#d62728", markersize=3, label="laser scan", zorder=4)
    if seed is not None:
        _pose_marker(ax, seed, "seed", "VPR seed", L * 2.5)
    if estimate is not None:
        _pose_marker(ax, estimate, "estimate", estimate_label, L * 2.5)
    if candidates is not None:
        cs = _points(candidates)
        for i, c in enumerate(cs):
            _pose_marker(
                ax, c, "candidate", f"candidates ({len(cs)}, no answer)" if i == 0 else "_nolegend_", L * 2.5
            )
            ax.annotate(str(i + 1), (c[0], c[1]), xytext=(7, 7), textcoords="offset points", fontsize=9,
                        color="#8c1d6b", weight="bold", zorder=8,
                        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85})  # fmt: skip
    if true_pose is not None:
        _pose_marker(ax, true_pose, "truth", "true pose", L * 2.5)
    _legend(ax)
    if estimate is not None and not has_weights and candidates is None and len(p):
        _zoom_inset(ax, grid, p, estimate, true_pose)
    return fig


ZOOM_HALF_M = 0.75  # half-width of the zoom inset around a converged estimate


def _zoom_inset(
    ax: Axes,
    grid: OccupancyGrid,
    p: NDArray[np.float64],
    estimate: ArrayLike,
    true_pose: ArrayLike | None,
) -> None:
    """A close-up of a converged cloud (most particles within :data:`ZOOM_HALF_M` of the
    estimate): at map scale it is a blot that hides whether estimate and truth agree. Placed
    in the corner of the axes farthest from the estimate."""
    e = np.asarray(estimate, dtype=np.float64).reshape(-1)
    near = np.max(np.abs(p[:, :2] - e[:2]), axis=1) <= ZOOM_HALF_M
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    if near.mean() < 0.9 or (x1 - x0) < 6 * ZOOM_HALF_M:
        return
    fx, fy = (e[0] - x0) / (x1 - x0), (e[1] - y0) / (y1 - y0)
    size = 0.34
    bx = 0.01 if fx > 0.5 else 0.99 - size
    by = 0.01 if fy > 0.5 else 0.99 - size
    ins = ax.inset_axes((bx, by, size, size))
    _draw_map(ins, grid, (e[0] - ZOOM_HALF_M, e[0] + ZOOM_HALF_M, e[1] - ZOOM_HALF_M, e[1] + ZOOM_HALF_M))
    _particle_cloud(ins, p, 0.25 * ZOOM_HALF_M, None, width=0.006, alpha=0.5)
    if true_pose is not None:
        _pose_marker(ins, true_pose, "truth", "_", 0.6 * ZOOM_HALF_M)
    _pose_marker(ins, e, "estimate", "_", 0.6 * ZOOM_HALF_M)
    ins.set_xlim(e[0] - ZOOM_HALF_M, e[0] + ZOOM_HALF_M)
    ins.set_ylim(e[1] - ZOOM_HALF_M, e[1] + ZOOM_HALF_M)
    ins.set_aspect("equal")
    ins.set_xticks([])
    ins.set_yticks([])
    ins.set_title(f"zoom: {2 * ZOOM_HALF_M:g} m", fontsize=7)
    ax.indicate_inset_zoom(ins, edgecolor="0.3")


def plot_relocalization(
    folder: Path,
    grid: OccupancyGrid,
    matched_xy: ArrayLike | None,
    labels: ArrayLike | None,
    init_particles: ArrayLike,
    particles: ArrayLike,
    scan_xy: ArrayLike | None,
    *,
    name: str | None = None,
    mode: str | None = None,
    init_t_s: float | None = None,
    final_t_s: float | None = None,
    seed: ArrayLike | None = None,
    estimate: ArrayLike | None = None,
    status: str | None = None,
    truth: ArrayLike | None = None,
    truth_init: ArrayLike | None = None,
    candidates: ArrayLike | None = None,
) -> None:
    """The per-run figures of ``relocalize`` in ``folder``: ``matches.png`` and
    ``clusters.png`` (vpr mode: retrieved database positions, all, then by DBSCAN label),
    ``particles_init.png`` and ``particles_final.png`` (with the deskewed scan at the
    final pose).

    Optional, for the titles and markers: the run's ``name`` and ``mode``; ``init_t_s`` /
    ``final_t_s``, bag times (s from the first message) of the two particle clouds; the
    chosen VPR ``seed`` and the filter's final ``estimate`` (x, y, yaw in ``map``); the run's
    ``status`` (converged | ambiguous | failed); ``truth`` (x, y, yaw), the true pose when known,
    at ``final_t_s``, and ``truth_init`` the same at ``init_t_s`` (default: ``truth``; a robot
    spinning in place keeps its position but not its heading); ``candidates`` (k, 3), the
    distinct places the outcome weighed, drawn on the final figure when the run is not
    ``converged``.
    """
    folder = Path(folder)
    truth_start = truth if truth_init is None else truth_init
    who = " ".join(p for p in (name, f"({mode_label(mode)})" if mode else None) if p) or "relocalization"

    def at(t: float | None) -> str:
        return f", t = {t:.1f} s" if t is not None else ""

    if matched_xy is not None and labels is not None:
        xy = np.asarray(matched_xy, dtype=np.float64).reshape(-1, 2)
        plot_matches_on_map(
            grid, xy, None, folder / "matches.png", true_pose=truth_start, seed=seed,
            title=f"{who}: {len(xy)} retrieved matches of the query spin{at(init_t_s)}",
        )  # fmt: skip
        plot_matches_on_map(
            grid, xy, labels, folder / "clusters.png", true_pose=truth_start, seed=seed,
            seed_label="chosen seed (best cluster after the scan check)",
            title=f"{who}: DBSCAN clusters of the matches{at(init_t_s)}",
        )  # fmt: skip
    plot_particles(
        grid, init_particles, out_png=folder / "particles_init.png", seed=seed, true_pose=truth_start,
        title=f"{who}: particles at the start of the filter{at(init_t_s)}",
    )  # fmt: skip
    word = f" ({status})" if status else ""
    plot_particles(
        grid, particles, scan_xy=scan_xy, out_png=folder / "particles_final.png", estimate=estimate,
        true_pose=truth, estimate_label=f"final estimate{word}",
        title=f"{who}: final particles and scan{at(final_t_s)}{word}",
        candidates=candidates if status in ("ambiguous", "failed") and candidates is not None
        and len(np.atleast_1d(candidates)) else None,
    )  # fmt: skip
