"""GeM pooling: p = 1 is average pooling, the module and its numpy twin agree, the backbones
pool their own feature maps with it, and the choice is recorded and checked."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vprtool.config import load_config
from vprtool.errors import ConfigError, ModelError
from vprtool.models import load_backbone
from vprtool.models.pooling import GlobalPool, parse_pooling, pool_numpy, pooling_description


def _fmap(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # post-ReLU-like maps: non-negative, a few strong positions
    return np.maximum(rng.normal(0.0, 1.0, (3, 8, 5, 6)), 0.0).astype(np.float32) + 0.01


def test_gem_with_p1_is_gap_and_p_moves_towards_max() -> None:
    x = torch.from_numpy(_fmap())
    gap = GlobalPool("gap")(x)
    np.testing.assert_allclose(GlobalPool("gem", 1.0)(x).numpy(), gap.numpy(), rtol=1e-6)
    np.testing.assert_allclose(gap.numpy(), x.numpy().mean(axis=(2, 3)), rtol=1e-6)
    g3 = GlobalPool("gem", 3.0)(x).numpy()
    g16 = GlobalPool("gem", 16.0)(x).numpy()
    mx = x.numpy().max(axis=(2, 3))
    # power-mean inequality: mean <= M3 <= M16 <= max, strictly for non-constant maps
    assert np.all(gap.numpy() < g3) and np.all(g3 < g16) and np.all(g16 <= mx + 1e-6)
    assert np.all(g16 > 0.8 * mx)
    # a constant map pools to that constant whatever p
    c = torch.full((1, 2, 3, 3), 0.7)
    np.testing.assert_allclose(GlobalPool("gem", 3.0)(c).numpy(), 0.7, rtol=1e-6)


def test_numpy_twin_matches_the_module() -> None:
    f = _fmap(1)
    for kind, p in (("gap", 3.0), ("gem", 1.0), ("gem", 3.0), ("gem", 6.5)):
        np.testing.assert_allclose(
            pool_numpy(f, kind, p), GlobalPool(kind, p)(torch.from_numpy(f)).numpy(), rtol=1e-5
        )


def test_backbone_pools_its_feature_map_and_records_it() -> None:
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 256, (60, 80, 3), dtype=np.uint8) for _ in range(2)]
    gap = load_backbone("efficientnet-lite0", weights="random", device="cpu")
    gem = load_backbone("efficientnet-lite0", weights="random", device="cpu", pooling="gem", gem_p=3.0)
    fm = gem.feature_maps(imgs)
    assert fm.shape == (2, 1280, 7, 7)
    np.testing.assert_allclose(gem.embed(imgs), pool_numpy(fm, "gem", 3.0), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(gap.embed(imgs), pool_numpy(fm, "gap"), rtol=1e-4, atol=1e-6)
    assert not np.allclose(gem.embed(imgs), gap.embed(imgs), rtol=1e-3)
    d = gem.describe()["preprocessing"]["pooling"]
    assert d == pooling_description("gem", 3.0) and parse_pooling(d) == ("gem", 3.0)
    assert parse_pooling(gap.describe()["preprocessing"]["pooling"])[0] == "gap"
    assert parse_pooling(None)[0] == "gap"  # databases from before GeM
    # the class attribute is untouched: other instances keep average pooling
    assert parse_pooling(type(gem).preprocessing.pooling)[0] == "gap"


def test_resnet_gem_replaces_the_average_pool() -> None:
    rng = np.random.default_rng(1)
    imgs = [rng.integers(0, 256, (40, 40, 3), dtype=np.uint8)]
    bb = load_backbone("resnet50", weights="random", device="cpu", pooling="gem", gem_p=2.0)
    fm = bb.feature_maps(imgs)
    assert fm.shape[1] == 2048
    np.testing.assert_allclose(bb.embed(imgs), pool_numpy(fm, "gem", 2.0), rtol=1e-4, atol=1e-6)


def test_bad_pooling_is_refused() -> None:
    with pytest.raises(ModelError, match="model.pooling 'max'"):
        GlobalPool("max")
    with pytest.raises(ModelError, match=r"model.gem_p = 0.5 is out of range"):
        GlobalPool("gem", 0.5)
    with pytest.raises(ConfigError, match="model.pooling must be one of gap, gem"):
        load_config(None, ["model.pooling=max"])
    with pytest.raises(ConfigError, match=r"model.gem_p = 20.0 is out of range: it must be in \[1, 16\]"):
        load_config(None, ["model.gem_p=20"])
    cfg = load_config("thesis")
    assert cfg.model.pooling == "gap" and not cfg.retrieval.whitening and cfg.retrieval.rerank == "none"
