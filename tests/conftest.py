"""Shared fixtures: paths to the real data sets beside the repository."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared"
DATASETS = SHARED / "datasets"


@pytest.fixture(scope="session")
def datasets() -> Path:
    if not DATASETS.exists():
        pytest.skip(f"real data sets not found at {DATASETS} (CI copies shared/ beside the repo)")
    return DATASETS


@pytest.fixture(scope="session")
def willow_yaml(datasets: Path) -> Path:
    return datasets / "willow" / "willow-full-0.05.yaml"
