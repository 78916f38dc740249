"""The batched embedding pipeline and the backbone registry."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from vprtool.errors import ModelError
from vprtool.models import BACKBONES, Backbone, embed_images, load_backbone
from vprtool.models.embed import (
    IMAGENET_MEAN_RGB,
    IMAGENET_STD_RGB,
    iter_batches,
    resize_batch,
    resolve_device,
)


@pytest.fixture(scope="module")
def eff() -> Backbone:
    return load_backbone("efficientnet-lite0", weights="random", device="cpu")


def _images(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    # Mixed sizes, as images from different bags would be; smooth so that resizing matters.
    out = []
    for i in range(n):
        h, w = (120, 160) if i % 2 else (240, 320)
        small = rng.integers(0, 256, (h // 8, w // 8, 3), dtype=np.uint8)
        out.append(cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR))
    return out


def test_registry_is_explicit_and_protocol_holds(eff: Backbone) -> None:
    assert set(BACKBONES) == {"resnet50", "efficientnet-lite0"}
    assert isinstance(eff, Backbone)
    assert eff.name == "efficientnet-lite0" and eff.dim == 1280 and eff.input_size == (224, 224)
    assert eff.preprocessing.color == "RGB" and "INTER_AREA" in eff.preprocessing.resize
    with pytest.raises(ModelError, match="unknown backbone 'vgg16'.*resnet50, efficientnet-lite0"):
        load_backbone("vgg16")


def test_vectorised_preprocessing_equals_per_image_reference(eff: Backbone) -> None:
    imgs = _images(5)
    got = eff.to_tensor(resize_batch(imgs, (224, 224))).numpy()
    mean = np.array(IMAGENET_MEAN_RGB, np.float32)
    std = np.array(IMAGENET_STD_RGB, np.float32)
    for i, im in enumerate(imgs):
        r = cv2.resize(im, (224, 224), interpolation=cv2.INTER_AREA).astype(np.float32)
        ref = ((r - mean) / std).transpose(2, 0, 1)
        np.testing.assert_allclose(got[i], ref, rtol=1e-5, atol=1e-5)
    # Channel 0 is red: a pure red image normalises with the red mean/std (no BGR swap).
    red = np.zeros((224, 224, 3), np.uint8)
    red[..., 0] = 255
    t = eff.to_tensor(red[None])[0, :, 0, 0].numpy()
    np.testing.assert_allclose(t, (np.array([255, 0, 0]) - mean) / std, rtol=1e-6)


def test_embed_is_deterministic_batched_and_colour_aware(eff: Backbone) -> None:
    imgs = _images(6)
    a = eff.embed(imgs)
    b = eff.embed(imgs)
    assert a.shape == (6, 1280) and a.dtype == np.float32
    assert np.array_equal(a, b)  # bit-identical on CPU
    # Streaming in batches gives the same vectors as one big batch (up to float rounding).
    s = embed_images(eff, iter(imgs), batch_size=4)
    np.testing.assert_allclose(s, a, rtol=1e-4, atol=0.0)
    # RGB vs BGR input changes the descriptor: order matters, the pipeline does not swap.
    bgr = eff.embed([im[:, :, ::-1].copy() for im in imgs[:2]])
    assert not np.allclose(bgr, a[:2], rtol=1e-2, atol=0.0)  # relative: random-net outputs are tiny
    assert eff.embed([]).shape == (0, 1280)


def test_pipeline_equals_raw_forward(eff: Backbone) -> None:
    imgs = _images(3)
    x = eff.to_tensor(resize_batch(imgs, eff.input_size))
    np.testing.assert_array_equal(eff.forward_tensor(x).numpy(), eff.embed(imgs))


def test_bad_inputs(eff: Backbone) -> None:
    with pytest.raises(ModelError, match=r"RGB uint8 arrays of shape \(H, W, 3\)"):
        eff.embed([np.zeros((10, 10), np.uint8)])
    with pytest.raises(ModelError, match="RGB uint8"):
        eff.embed([np.zeros((10, 10, 3), np.float32)])
    with pytest.raises(ModelError, match="batch size"):
        list(iter_batches([1, 2], 0))
    with pytest.raises(ModelError, match="unknown device"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ModelError, match="--device cpu"):
            resolve_device("cuda")
        assert resolve_device("auto").type == "cpu"
    assert [len(b) for b in iter_batches(range(10), 4)] == [4, 4, 2]


def test_deterministic_flag_is_restored(eff: Backbone) -> None:
    before = torch.are_deterministic_algorithms_enabled()
    eff.embed(_images(1))
    assert torch.are_deterministic_algorithms_enabled() == before
