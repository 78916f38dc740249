"""Shared fixtures: paths to the real data sets beside the repository."""

from __future__ import annotations

import os
from collections.abc import Iterator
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


@pytest.fixture(scope="session", autouse=True)
def _model_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Exports of the compiled runtimes (model.runtime=onnx, the default) go to one folder per
    test session, never the user's cache; subprocesses (benchmark smoke runs) inherit it."""
    old = os.environ.get("VPRTOOL_CACHE_DIR")
    os.environ["VPRTOOL_CACHE_DIR"] = str(tmp_path_factory.mktemp("vprtool-cache"))
    yield
    if old is None:
        os.environ.pop("VPRTOOL_CACHE_DIR", None)
    else:
        os.environ["VPRTOOL_CACHE_DIR"] = old
