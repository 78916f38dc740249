"""The config's named choices (core/choices) are exactly what the implementing modules offer,
and loading a config stays light (no particle filter, numba or scipy.ndimage)."""

from __future__ import annotations

import subprocess
import sys
from typing import get_args

from vprtool.core import choices
from vprtool.core.detectors import SPECS
from vprtool.core.particle_filter import SCORE_MODELS
from vprtool.core.retrieval import METRICS


def test_each_choice_is_what_its_module_implements() -> None:
    assert set(get_args(choices.DetectorName)) == set(SPECS)
    assert SCORE_MODELS == get_args(choices.ScoreModel)
    assert METRICS == get_args(choices.Metric)
    assert set(get_args(choices.ClusterMode)) == {"thesis", "default"}


def test_config_and_the_cli_load_without_the_heavy_modules() -> None:
    code = (
        "import sys, vprtool.cli, vprtool.config as c; c.load_config('default', []); "
        "print(sorted(m for m in ('numba', 'scipy.ndimage', 'torch', 'vprtool.core.particle_filter') if m in sys.modules))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]", p.stdout
