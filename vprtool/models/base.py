"""The descriptor-backbone protocol and the explicit name → class registry.

A backbone turns RGB ``uint8`` images ``(H, W, 3)`` into one float32 descriptor each. Add a new
one by writing a class that satisfies :class:`Backbone` (usually a
:class:`vprtool.models.embed.TorchBackbone` subclass) and listing it in :data:`BACKBONES`.
Optional heavy dependencies are imported inside the class, with a :class:`ModelError` hint
when missing.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from vprtool.errors import ModelError
from vprtool.models.efficientnet import EfficientNetLite0
from vprtool.models.embed import RANDOM_WEIGHTS, Preprocessing
from vprtool.models.pooling import DEFAULT_GEM_P
from vprtool.models.resnet import ResNet50
from vprtool.models.runtime import RUNTIMES, compile_backbone

__all__ = ["BACKBONES", "RANDOM_WEIGHTS", "RUNTIMES", "Backbone", "Preprocessing", "load_backbone"]


@runtime_checkable
class Backbone(Protocol):
    """What every descriptor backend offers."""

    name: str  # registry name, e.g. "resnet50"
    dim: int  # descriptor length
    preprocessing: Preprocessing  # input size (h, w), mean/std (0..255 scale, RGB), resize policy
    weights_sha256: str  # SHA-256 of the weights file ("random-seed0" for random weights)
    weights_source: str  # where the weights came from (file / hub-cache / package / random)

    @property
    def input_size(self) -> tuple[int, int]:
        """(height, width) in pixels fed to the network."""
        ...

    def describe(self) -> dict[str, Any]:
        """Backbone name, dim, weights SHA-256/source and preprocessing, for ``meta.json``."""
        ...

    def embed(self, images: Sequence[NDArray[np.uint8]]) -> NDArray[np.float32]:
        """Descriptors ``(B, dim)`` float32 of a batch of RGB uint8 images ``(H, W, 3)``."""
        ...


BACKBONES: dict[str, type] = {
    "resnet50": ResNet50,
    "efficientnet-lite0": EfficientNetLite0,
}


def load_backbone(
    name: str,
    weights: str | os.PathLike[str] | None = None,
    device: str = "auto",
    runtime: str = "torch",
    cache: str | os.PathLike[str] | None = None,
    *,
    pooling: str = "gap",
    gem_p: float = DEFAULT_GEM_P,
) -> Backbone:
    """Instantiate backbone ``name`` with its weights on ``device`` (``auto`` | ``cpu`` | ``cuda``).

    ``runtime``: ``torch`` (eager), ``onnx`` (ONNX Runtime) or ``openvino``: see
    :mod:`vprtool.models.runtime`; the compiled ones export the checked torch module once and
    cache the file under ``cache`` (default :func:`vprtool.models.runtime.cache_dir`).

    ``pooling``: ``gap`` (global average, the thesis) or ``gem`` (generalised mean with
    exponent ``gem_p``) of the last feature map; see :mod:`vprtool.models.pooling`. It is part
    of the exported graph, so every runtime pools the same way.

    ``weights``: a weights file; None = the backbone's default source (resnet50: torch hub cache,
    then the torchvision URL; efficientnet-lite0: the packaged offline weights);
    ``"random"`` = a seeded random initialisation (benchmarks and tests).
    Raises ModelError for an unknown name, missing/wrong weights or an unavailable device.
    """
    cls = BACKBONES.get(name)
    if cls is None:
        raise ModelError(f"unknown backbone '{name}'; choose one of: {', '.join(BACKBONES)}")
    if (runtime or "torch").lower() not in RUNTIMES:
        raise ModelError(f"unknown model.runtime '{runtime}': use one of {', '.join(RUNTIMES)}")
    if pooling == "gap":
        # Plug-in backbones need not know about pooling: the default passes nothing.
        torch_bb = cls(weights=weights, device=device)
    elif "pooling" not in inspect.signature(cls).parameters:
        raise ModelError(f"backbone '{name}' offers no model.pooling={pooling}; use --set model.pooling=gap")
    else:
        torch_bb = cls(weights=weights, device=device, pooling=pooling, gem_p=gem_p)
    bb: Backbone = compile_backbone(torch_bb, runtime, Path(cache) if cache is not None else None)
    return bb
