"""GeM pooling: p = 1 is average pooling, the module and its numpy twin agree, the backbones
pool their own feature maps with it, and the choice is recorded and checked."""

from __future__ import annotations

from pathlib import Path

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
    gem = load_backbone("efficientnet-lite0", weights="random", device="cpu", pooling="gem", gem_p=3.0)
    fm = gem.feature_maps(imgs)
    assert fm.shape == (2, 1280, 7, 7)
    e_gem = gem.embed(imgs)
    np.testing.assert_allclose(e_gem, pool_numpy(fm, "gem", 3.0), rtol=1e-4, atol=1e-6)
    d = gem.describe()["preprocessing"]["pooling"]
    assert d == pooling_description("gem", 3.0) and parse_pooling(d) == ("gem", 3.0)
    # the class attribute is untouched: other instances keep average pooling
    assert parse_pooling(type(gem).preprocessing.pooling)[0] == "gap"
    assert parse_pooling(None)[0] == "gap"  # databases from before GeM
    gem.net.pool = GlobalPool("gap")  # the same network with the thesis pooling
    e_gap = gem.embed(imgs)
    np.testing.assert_allclose(e_gap, pool_numpy(fm, "gap"), rtol=1e-4, atol=1e-6)
    assert np.all(e_gem >= e_gap - 1e-6) and not np.allclose(e_gem, e_gap, rtol=1e-3)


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


def test_gem_survives_the_onnx_export(tmp_path: Path) -> None:
    pytest.importorskip("onnxruntime")
    from dataclasses import replace

    from vprtool.models.runtime import export_key

    rng = np.random.default_rng(2)
    imgs = [rng.integers(0, 256, (60, 80, 3), dtype=np.uint8) for _ in range(2)]
    eager = load_backbone("efficientnet-lite0", weights="random", device="cpu", pooling="gem", gem_p=3.0)
    onnx = load_backbone("efficientnet-lite0", "random", "cpu", "onnx", tmp_path, pooling="gem", gem_p=3.0)
    np.testing.assert_allclose(onnx.embed(imgs), eager.embed(imgs), rtol=1e-3, atol=1e-5)
    assert onnx.describe()["preprocessing"]["pooling"] == pooling_description("gem", 3.0)
    # the export cache tells the pools apart: a GAP graph is never reused for GeM
    key = export_key(eager)
    eager.preprocessing = replace(eager.preprocessing, pooling=pooling_description("gap"))
    assert export_key(eager) != key
