"""What every plot module shares: the PNG writer and the colours (matplotlib's object API with
the Agg canvas only: no pyplot, no global state, no display)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Literal

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vprtool.io.files import atomic_write_bytes

DPI = 130
LineStyle = Literal["-", "--", ":"]
MODE_LINESTYLES: dict[str, LineStyle] = {"vpr": "-", "global": "--"}
MODE_COLORS: dict[str, str] = {"vpr": "#1f77b4", "global": "#d62728"}
CLUSTER_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]


def save_png(fig: Figure, out_png: Path | str) -> Path:
    """Render ``fig`` (Agg) and write it to ``out_png`` atomically; returns the path."""
    path = Path(out_png)
    atomic_write_bytes(path, render_png(fig))
    return path


def render_png(fig: Figure) -> bytes:
    """PNG bytes of a figure (Agg)."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()
