"""Wall panels: every kind draws inside its canvas, whatever the generator draws."""

from __future__ import annotations

import numpy as np
import pytest

from vprtool.sim import textures


@pytest.mark.parametrize("seed", [139, 193])
def test_a_tall_poster_hung_high_is_cut_at_the_top_of_the_wall(seed: int) -> None:
    # these seeds draw a first poster whose top lies above the 2.5 m wall (the willow world
    # of seed 911 crashed on one: the negative row sliced an empty band from the bottom)
    img = textures.wall_texture(np.random.default_rng(seed), "poster")
    assert img.shape == (textures.TEX_H, textures.TEX_W, 3)
    assert np.isfinite(img).all() and 0.0 <= float(img.min()) and float(img.max()) <= 1.0 + 1e-6


def test_every_kind_draws_a_full_panel() -> None:
    for kind in ("plain", "poster", "door", "pinboard", "whiteboard", "shelf", "colour", "stripes", "window"):
        for seed in range(40):
            img = textures.wall_texture(np.random.default_rng(seed), kind)
            assert img.shape == (textures.TEX_H, textures.TEX_W, 3), (kind, seed)
