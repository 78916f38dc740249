"""One small simulated lab, mapped and embedded once per test session (shared by the
relocalize and demo tests)."""

from __future__ import annotations

from pathlib import Path

import pytest

from vprtool.config import Config, load_config


def small_cfg(**sets: object) -> Config:
    overrides = [
        "database.min_dist=0.35",
        "database.min_yaw_deg=25",
        "sim.trials=2",
        "sim.env=both",
        "filter.time_limit_s=12",
    ]
    overrides += [f"{k}={v}" for k, v in sets.items()]
    return load_config("default", overrides)


def other_building_map(folder: Path) -> Path:
    """A walled 3 m square 100 m away from every simulated world: a map no database of ours
    belongs to (``folder``/other.yaml)."""
    import numpy as np

    from vprtool.core.grid import OccupancyGrid
    from vprtool.io.maps import save_map

    d = np.zeros((60, 60), dtype=np.int16)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    return save_map(OccupancyGrid(d, 0.05, (100.0, 100.0, 0.0)), folder / "other.yaml")


@pytest.fixture(scope="session")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated lab: map, mapping bag, 2 positions x static/dynamic, ground truth."""
    from vprtool.pipeline.sim import simulate
    from vprtool.sim.world import RouteParams

    out = tmp_path_factory.mktemp("lab") / "sim"
    cfg = small_cfg()
    simulate(out, cfg.sim, seed=11, route=RouteParams(spacing=2.5, spin_every=1))
    return out


@pytest.fixture(scope="session")
def lab_db(lab: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from vprtool.pipeline.build_db import build_db

    db = tmp_path_factory.mktemp("labdb") / "db"
    build_db(lab / "bags" / "mapping", db, small_cfg())
    return db
