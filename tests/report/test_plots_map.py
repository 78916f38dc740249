"""What the map figures show: meaningful legends, the truth as a ring above the seed or estimate,
cluster centres, and a zoom inset on a converged cloud only."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.lines import Line2D

from vprtool.core.grid import OccupancyGrid
from vprtool.report import plots_map


@pytest.fixture(scope="module")
def grid() -> OccupancyGrid:
    # 6 m x 4 m room (0.05 m cells), walls around, known everywhere inside
    d = np.full((80, 120), -1, np.int16)
    d[0:80, 0:120] = 0
    d[0:2, :] = d[78:80, :] = 100
    d[:, 0:2] = d[:, 118:120] = 100
    return OccupancyGrid(d, 0.05, (0.0, 0.0, 0.0))


def _legend_texts(fig) -> list[str]:  # type: ignore[no-untyped-def]
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


def _line(fig, label: str) -> Line2D:  # type: ignore[no-untyped-def]
    for ln in fig.axes[0].get_lines():
        if ln.get_label() == label:
            return ln
    raise AssertionError(f"no line labelled {label!r}")


def test_matches_legend_counts_and_centres(grid: OccupancyGrid) -> None:
    xy = np.r_[np.full((5, 2), [1.0, 1.0]), np.full((3, 2), [4.0, 3.0]), [[2.0, 3.0], [5.0, 1.0]]]
    labels = np.r_[np.zeros(5, int), np.ones(3, int), [-1, -1]]
    fig = plots_map.matches_figure(
        grid, xy, labels, true_pose=[1.1, 1.0, 0.0], seed=[1.05, 1.0, 0.0], seed_label="chosen seed (scan)"
    )
    texts = _legend_texts(fig)
    assert "cluster 0: 5 matches" in texts and "cluster 1: 3 matches" in texts
    assert "noise: 2 matches in no cluster" in texts
    assert "chosen seed (scan)" in texts and "true pose" in texts and "cluster centre" in texts
    # centres: the clusters' mean positions, largest cluster first
    centre = _line(fig, "cluster centre")
    assert centre.get_xdata()[0] == pytest.approx(1.0) and centre.get_ydata()[0] == pytest.approx(1.0)
    # the truth is a ring above the seed, so the seed 5 cm away stays visible
    truth = _line(fig, "true pose")
    assert truth.get_markerfacecolor() == "none"
    assert truth.get_zorder() > _line(fig, "chosen seed (scan)").get_zorder()


def test_converged_cloud_gets_a_zoom_inset(grid: OccupancyGrid) -> None:
    rng = np.random.default_rng(0)
    tight = np.column_stack([rng.normal([3.0, 2.0], 0.05, (200, 2)), rng.normal(0.5, 0.05, 200)])
    fig = plots_map.particles_figure(
        grid,
        tight,
        estimate=[3.0, 2.0, 0.5],
        true_pose=[3.02, 2.0, 0.5],
        estimate_label="final estimate (converged)",
    )
    ax = fig.axes[0]
    assert len(ax.child_axes) == 1
    ins = ax.child_axes[0]
    assert ins.get_xlim() == pytest.approx((3.0 - plots_map.ZOOM_HALF_M, 3.0 + plots_map.ZOOM_HALF_M))
    texts = _legend_texts(fig)
    assert "final estimate (converged)" in texts and "true pose" in texts and "particles (200)" in texts


def test_inset_goes_to_the_corner_away_from_the_estimate(grid: OccupancyGrid) -> None:
    rng = np.random.default_rng(2)
    for est, right, top in (([1.0, 0.8], True, True), ([5.0, 3.2], False, False)):
        cloud = np.column_stack([rng.normal(est, 0.05, (100, 2)), np.zeros(100)])
        fig = plots_map.particles_figure(grid, cloud, estimate=[*est, 0.0])
        FigureCanvasAgg(fig)
        fig.draw_without_rendering()  # the inset's place is fixed at draw time
        ax, ins = fig.axes[0], fig.axes[0].child_axes[0]
        a, b = ax.get_position(), ins.get_position()
        assert (b.x0 > a.x0 + a.width / 2) == right and (b.y0 > a.y0 + a.height / 2) == top


def test_spread_cloud_has_no_inset(grid: OccupancyGrid) -> None:
    rng = np.random.default_rng(1)
    spread = np.column_stack([rng.uniform(0.2, 5.8, (300, 2)) * [1, 0.66], rng.uniform(-3, 3, 300)])
    fig = plots_map.particles_figure(grid, spread, estimate=[3.0, 2.0, 0.0])
    assert fig.axes[0].child_axes == []
    # no estimate: nothing to zoom on either
    tight = np.column_stack([rng.normal([3.0, 2.0], 0.05, (50, 2)), np.zeros(50)])
    assert plots_map.particles_figure(grid, tight).axes[0].child_axes == []


def test_an_unsure_run_shows_every_candidate_numbered_and_no_zoom(grid: OccupancyGrid) -> None:
    """An ambiguous run names no pose: its figure shows the places it could not tell apart,
    numbered best first, instead of zooming on one of them."""
    rng = np.random.default_rng(3)
    tight = np.column_stack([rng.normal([1.0, 1.0], 0.05, (200, 2)), np.zeros(200)])
    cands = [[1.0, 1.0, 0.0], [5.0, 3.0, np.pi], [3.0, 1.0, 1.0]]
    fig = plots_map.particles_figure(
        grid, tight, estimate=[1.0, 1.0, 0.0], estimate_label="final estimate (ambiguous)", candidates=cands
    )
    ax = fig.axes[0]
    assert ax.child_axes == []  # no zoom on a place that is not the answer
    assert "candidates (3, no answer)" in _legend_texts(fig)
    marks = [ln for ln in ax.get_lines() if ln.get_marker() == "s"]
    assert [(ln.get_xdata()[0], ln.get_ydata()[0]) for ln in marks] == [(1.0, 1.0), (5.0, 3.0), (3.0, 1.0)]
    assert [t.get_text() for t in ax.texts if t.get_text().isdigit()] == ["1", "2", "3"]


def test_a_run_without_a_filter_shows_its_candidates_and_no_cloud(grid: OccupancyGrid) -> None:
    """``--mode scan`` has no particles: its figure shows the candidates (or the answer) only,
    without a 'particles (0)' legend entry or a zoom on nothing."""
    none = np.zeros((0, 3))
    unsure = plots_map.particles_figure(
        grid, none, candidates=[[1.0, 1.0, 0.0], [5.0, 3.0, 1.0]], title="Scan match"
    )
    texts = _legend_texts(unsure)
    assert "candidates (2, no answer)" in texts and not any(t.startswith("particles") for t in texts)
    answer = plots_map.particles_figure(grid, none, estimate=[1.0, 1.0, 0.0], estimate_label="answer")
    assert _legend_texts(answer) == ["answer"] and answer.axes[0].child_axes == []


def _render(
    grid: OccupancyGrid, window: tuple[float, float, float, float], shown: tuple[float, ...]
) -> np.ndarray:
    """The map drawn with the cells of ``window`` handed over, seen through axes limited to ``shown``."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 3))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    plots_map._draw_map(ax, grid, window)
    ax.set_xlim(shown[0], shown[1])
    ax.set_ylim(shown[2], shown[3])
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba()).copy()


@pytest.mark.parametrize("yaw", [0.0, 0.4, -2.0])
def test_map_cropped_to_the_window_draws_the_same_pixels(yaw: float) -> None:
    # a map with structure everywhere (so a misplaced crop shows), origin rotated or not
    rng = np.random.default_rng(3)
    d = np.where(rng.random((90, 130)) < 0.3, 100, 0).astype(np.int16)
    d[rng.random(d.shape) < 0.1] = -1
    g = OccupancyGrid(d, 0.05, (1.0, -2.0, yaw))
    x0, x1, y0, y1 = plots_map._known_bounds(g)
    everything = (x0 - 1, x1 + 1, y0 - 1, y1 + 1)
    for shown in [(x0 + 0.9, x0 + 2.4, y0 + 1.1, y0 + 2.6), (x0 - 0.5, x1 - 1.0, y0 + 0.3, y1)]:
        full = _render(g, everything, shown)
        cropped = _render(g, shown, shown)
        assert np.array_equal(full, cropped)
        assert len(np.unique(cropped.reshape(-1, 4), axis=0)) >= 3  # free, occupied, unknown all shown
    # a window beside the map draws nothing, and says nothing
    blank = _render(g, (x1 + 5, x1 + 6, y1 + 5, y1 + 6), (x1 + 5, x1 + 6, y1 + 5, y1 + 6))
    assert len(np.unique(blank.reshape(-1, 4), axis=0)) == 1
