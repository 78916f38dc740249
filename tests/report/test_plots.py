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
