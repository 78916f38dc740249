"""The plot functions write real PNGs of a sensible size (their look was checked by eye)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vprtool.core.grid import OccupancyGrid
from vprtool.core.metrics import RunMetrics, comparison_table
from vprtool.report import plots

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@pytest.fixture(scope="module")
def grid() -> OccupancyGrid:
    d = np.full((80, 120), -1, np.int16)
    d[10:70, 10:110] = 0
    d[10:12, 10:110] = d[68:70, 10:110] = 100
    d[10:70, 10:12] = d[10:70, 108:110] = 100
    d[10:50, 60:61] = 100
    return OccupancyGrid(d, 0.05, (-0.5, -0.5, 0.0))


def test_position_errors_figure(tmp_path: Path) -> None:
    t = np.linspace(0, 10, 21)
    series = [
        plots.ErrorSeries("p1_static", "vpr", "static", t, np.linspace(1.5, 0.2, 21), 6.0, True),
        plots.ErrorSeries("p1_static", "global", "static", t, np.linspace(3.0, 1.0, 21), None, False),
        plots.ErrorSeries("p1_dynamic", "vpr", "dynamic", t, np.linspace(1.0, 0.3, 21), 99.0, True),
    ]
    out = plots.plot_position_errors("1", series, tmp_path / "e.png", success_dist=0.5)
    w, h = _png_size(out)
    assert w > 1.8 * h  # two panels side by side
    assert not list(tmp_path.glob(".*tmp"))


def test_comparison_chart(tmp_path: Path) -> None:
    runs = [
        RunMetrics("a", "vpr", "static", "1", 0.5, None, 0.1, 1.0, True, 4.0, True),
        RunMetrics("a", "global", "static", "1", None, None, 2.0, 9.0, False, None, False),
    ]
    out = plots.plot_comparison(comparison_table(runs, ["vpr", "global"]), tmp_path / "c.png")
    w, h = _png_size(out)
    assert w > 2.5 * h  # three panels in a row


def test_map_plots(tmp_path: Path, grid: OccupancyGrid) -> None:
    t = np.linspace(0, 2 * np.pi, 80)
    poses = np.column_stack([2.5 + 1.5 * np.cos(t), 1.5 + 0.8 * np.sin(t), t + np.pi / 2])
    p1 = plots.plot_database(grid, poses, tmp_path / "db.png", sparse_poses=poses[::8])
    rng = np.random.default_rng(0)
    m = rng.normal([1.5, 1.5], 0.2, (30, 2))
    labels = np.r_[np.zeros(20, int), -np.ones(10, int)]
    p2 = plots.plot_matches_on_map(
        grid,
        m,
        labels,
        tmp_path / "m.png",
        db_xy=poses[:, :2],
        centroids=[[1.5, 1.5, 0.2]],
        true_pose=[1.6, 1.4, 0.3],
    )
    parts = np.column_stack([rng.normal(1.5, 0.3, (200, 2)), rng.uniform(-3, 3, 200)])
    p3 = plots.plot_particles(grid, parts, rng.normal(1.5, 1.0, (50, 2)), [1.6, 1.4, 0.3], tmp_path / "p.png")
    p4 = plots.plot_particles(grid, parts[:, :2], out_png=tmp_path / "p2.png", weights=rng.random(200))
    for p in (p1, p2, p3, p4):
        w, h = _png_size(p)
        assert 600 < w < 1400 and 300 < h < 1500
    with pytest.raises(ValueError, match="labels"):
        plots.plot_matches_on_map(grid, m, labels[:5], tmp_path / "bad.png")
    with pytest.raises(ValueError, match="out_png"):
        plots.plot_particles(grid, parts)


def test_position_errors_show_every_run_and_go_log_when_errors_span_decades() -> None:
    t_static = np.linspace(0, 7, 15)
    t_dyn = np.linspace(0, 11, 23)
    series = [
        plots.ErrorSeries("p2_static", "global", "static", t_static, np.linspace(6.0, 0.2, 15), 7.0, True),
        plots.ErrorSeries("p2_static", "vpr", "static", t_static[10:], np.full(5, 0.01), 7.0, True),
        # converged (wrongly) at 11.2 s, later than anything in the static panel
        plots.ErrorSeries("p2_dynamic", "global", "dynamic", t_dyn, np.full(23, 3.0), 11.2, False),
    ]
    fig = plots.position_errors_figure("2", series, success_dist=0.5)
    axes = fig.get_axes()
    assert len(axes) == 2
    for ax in axes:
        assert ax.get_xlim()[1] >= 11.2  # the dynamic run and its marker are on the plot
        assert ax.get_yscale() == "log"  # 1 cm next to 6 m
        assert ax.get_ylim()[0] < 0.01 < 6.0 < ax.get_ylim()[1]
    title = fig.texts[0].get_text()
    assert "p2_dynamic" in title and "p2_static" in title and "VPR" in title
    # small spans keep the linear scale
    lin = plots.position_errors_figure("1", [series[0]], success_dist=0.5)
    assert lin.get_axes()[0].get_yscale() == "linear"


def test_comparison_splits_time_into_spin_and_filter() -> None:
    runs = [
        RunMetrics("a", "vpr", "static", "1", 0.5, None, 0.1, 1.0, True, 6.9, True, 6.4, 0.5),
        RunMetrics("a", "global", "static", "1", None, None, 0.2, 2.0, True, 2.2, True, 0.0, 2.2),
    ]
    table = comparison_table(runs, ["vpr", "global"])
    assert table.get("spin_mean_s", "vpr_static") == pytest.approx(6.4)
    assert table.get("filter_mean_s", "vpr_static") == pytest.approx(0.5)
    fig = plots.comparison_figure(table)
    time_ax = fig.get_axes()[1]
    # the VPR bar is two stacked patches: 6.4 s hatched spin, then 0.5 s of filter on top
    heights = sorted(round(p.get_height(), 3) for p in time_ax.patches if p.get_height() > 0)
    assert heights == [0.5, 2.2, 6.4]
    spin_bar = [p for p in time_ax.patches if round(p.get_height(), 3) == 6.4][0]
    assert spin_bar.get_hatch() == "//"
    filt = [p for p in time_ax.patches if round(p.get_height(), 3) == 0.5][0]
    assert filt.get_y() == pytest.approx(6.4)


def test_relocalization_figures_take_titles_seed_and_estimate(tmp_path: Path, grid: OccupancyGrid) -> None:
    rng = np.random.default_rng(1)
    xy = rng.normal([1.5, 1.5], 0.3, (40, 2))
    labels = np.r_[np.zeros(25, int), np.ones(10, int), -np.ones(5, int)]
    parts = np.column_stack([rng.normal(1.5, 0.3, (300, 2)), rng.uniform(-3, 3, 300)])
    plots.plot_relocalization(tmp_path, grid, xy, labels, parts, parts[:50], rng.normal(1.5, 1.0, (60, 2)))
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == ["clusters.png", "matches.png", "particles_final.png", "particles_init.png"]
    out = tmp_path / "titled"
    out.mkdir()
    plots.plot_relocalization(
        out, grid, xy, labels, parts, parts[:50], None, name="trial_01_static", mode="vpr",
        init_t_s=7.6, final_t_s=8.1, seed=[1.5, 1.5, 0.2], estimate=[1.52, 1.49, 0.21], status="converged",
    )  # fmt: skip
    for n in names:
        w, h = _png_size(out / n)
        assert 600 < w < 1400 and 300 < h < 1500
    with pytest.raises(ValueError, match="labels"):
        plots.plot_matches_on_map(grid, xy, labels[:3], tmp_path / "bad.png")
