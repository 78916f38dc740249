"""Compiled runtimes (ONNX Runtime, OpenVINO): same descriptors as torch eager, cached export."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from vprtool.errors import ModelError
from vprtool.models import RUNTIMES, Backbone, embed_images, load_backbone
from vprtool.models import runtime as rt


def _images(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        h, w = (480, 640) if i % 2 else (240, 320)
        small = rng.integers(0, 256, (h // 16, w // 16, 3), dtype=np.uint8)
        out.append(cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR))
    return out


def _cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("model-cache")


@pytest.fixture(scope="module")
def eff_torch() -> Backbone:
    return load_backbone("efficientnet-lite0", device="cpu")  # the packaged ImageNet weights


@pytest.fixture(scope="module")
def eff_onnx(cache: Path) -> Backbone:
    return load_backbone("efficientnet-lite0", device="cpu", runtime="onnx", cache=cache)


def test_onnx_descriptors_match_torch(eff_torch: Backbone, eff_onnx: Backbone) -> None:
    imgs = _images(5)
    a, b = eff_torch.embed(imgs), eff_onnx.embed(imgs)
    assert b.shape == (5, 1280) and b.dtype == np.float32
    assert _cosine(a, b).min() >= 0.9999
    np.testing.assert_allclose(b, a, rtol=0.0, atol=1e-3 * float(np.abs(a).max()))
    # The dynamic batch axis: one image at a time and in batches give the same vectors.
    np.testing.assert_allclose(embed_images(eff_onnx, iter(imgs), batch_size=1), b, rtol=1e-4, atol=1e-5)
    # Identity is the torch backbone's (a database built with one runtime is searched with another).
    da, db = eff_torch.describe(), eff_onnx.describe()
    assert (da["runtime"], db["runtime"]) == ("torch", "onnx")
    assert {k: v for k, v in da.items() if k != "runtime"} == {k: v for k, v in db.items() if k != "runtime"}
    assert eff_onnx.embed([]).shape == (0, 1280)
    # Colour order still matters (the graph does not swap channels).
    bgr = eff_onnx.embed([imgs[0][:, :, ::-1].copy()])
    assert _cosine(bgr, b[:1])[0] < 0.999


def test_export_is_cached_by_weights_and_input(eff_onnx: Backbone, cache: Path, monkeypatch) -> None:
    path = eff_onnx.model_path  # type: ignore[attr-defined]
    assert path.parent == cache / "onnx" and path.name.startswith("efficientnet-lite0-224x224-")
    mtime = path.stat().st_mtime_ns
    calls = []
    real_export = rt.torch.onnx.export
    monkeypatch.setattr(rt.torch.onnx, "export", lambda *a, **k: calls.append(1) or real_export(*a, **k))
    again = load_backbone("efficientnet-lite0", device="cpu", runtime="onnx", cache=cache)
    assert calls == [] and again.model_path == path and path.stat().st_mtime_ns == mtime  # type: ignore[attr-defined]
    # Other weights: another file (the key holds the weights hash).
    rnd = load_backbone("efficientnet-lite0", weights="random", device="cpu", runtime="onnx", cache=cache)
    assert calls == [1] and rnd.model_path != path  # type: ignore[attr-defined]
    assert sorted(p.name for p in (cache / "onnx").iterdir() if p.suffix == ".tmp") == []


def test_cache_location_from_environment(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv(rt.CACHE_ENV, str(tmp_path / "c"))
    assert rt.cache_dir() == tmp_path / "c"
    monkeypatch.delenv(rt.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert rt.cache_dir() == tmp_path / "xdg" / "vprtool"


def test_resnet50_onnx_matches_torch(cache: Path) -> None:
    imgs = _images(2, seed=3)
    a = load_backbone("resnet50", weights="random", device="cpu").embed(imgs)
    b = load_backbone("resnet50", weights="random", device="cpu", runtime="onnx", cache=cache).embed(imgs)
    assert b.shape == (2, 2048)
    assert _cosine(a, b).min() >= 0.9999


def test_openvino_matches_torch(eff_torch: Backbone, cache: Path) -> None:
    pytest.importorskip("openvino")
    ov = load_backbone("efficientnet-lite0", device="cpu", runtime="openvino", cache=cache)
    imgs = _images(3, seed=1)
    assert _cosine(eff_torch.embed(imgs), ov.embed(imgs)).min() >= 0.9999
    assert ov.describe()["runtime"] == "openvino"


def test_runtime_errors_say_what_to_do(tmp_path: Path) -> None:
    assert RUNTIMES == ("torch", "onnx", "openvino")
    with pytest.raises(ModelError, match="unknown model.runtime 'tensorrt'.*torch, onnx, openvino"):
        load_backbone("efficientnet-lite0", weights="random", device="cpu", runtime="tensorrt")
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(ModelError, match="model.runtime=torch"):
        load_backbone("efficientnet-lite0", weights="random", device="cpu", runtime="onnx", cache=blocker)
    torch_bb = load_backbone("efficientnet-lite0", weights="random", device="cpu", runtime="torch")
    assert torch_bb.describe()["runtime"] == "torch"


def test_threads_follow_torch(eff_onnx: Backbone) -> None:
    import torch

    assert eff_onnx.threads == torch.get_num_threads() == rt.runtime_threads()  # type: ignore[attr-defined]


def test_compiled_runtime_on_a_gpu_keeps_torch() -> None:
    # The CPU wheels of ONNX Runtime / OpenVINO cannot use a CUDA device: the torch backbone
    # stays (with a warning) instead of silently moving the work to the CPU.
    import torch

    class OnGpu:
        device = torch.device("cuda")

    bb = OnGpu()
    with pytest.warns(UserWarning, match="keeps the torch runtime"):
        assert rt.compile_backbone(bb, "onnx") is bb  # type: ignore[arg-type]
    assert rt.compile_backbone(bb, "torch") is bb  # type: ignore[arg-type]
