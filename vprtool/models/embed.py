"""Batched embedding pipeline shared by the torch backbones.

Images come in as RGB ``uint8`` arrays ``(H, W, 3)`` of any size. Preprocessing is:

1. resize each image to the backbone's input size with ``cv2.resize(..., INTER_AREA)``
   (aspect ratio not kept, no crop: the whole field of view is described);
2. stack the batch into one ``uint8`` array ``(B, H, W, 3)`` and move it to the device as
   ``uint8`` (4x less to copy than float32);
3. on the torch side, view it as ``(B, 3, H, W)`` (that view *is* channels-last memory, which
   the CPU convolution kernels prefer), convert to float32 and normalise with the ImageNet
   mean/std in one fused multiply-add.

The network then runs in ``torch.inference_mode()`` and its last feature map is pooled into
one descriptor per image: global average (``gap``, the thesis) or GeM (``model.pooling``,
:mod:`vprtool.models.pooling`).

For inference the backbones fold every BatchNorm into the convolution before it (exact up to
float rounding) and run channels-last; together about 1.8x faster on CPU than the plain
module (see ``benchmarks/bench_embed.py``). ``optimize=False`` keeps the plain module.
"""

from __future__ import annotations

import hashlib
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

import cv2
import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from vprtool.errors import ModelError
from vprtool.models.pooling import DEFAULT_GEM_P, check_pooling, pooling_description

IMAGENET_MEAN_RGB = (0.485 * 255.0, 0.456 * 255.0, 0.406 * 255.0)
IMAGENET_STD_RGB = (0.229 * 255.0, 0.224 * 255.0, 0.225 * 255.0)

# Sentinel for ``load_backbone(..., weights=RANDOM_WEIGHTS)``: a seeded random initialisation,
# for benchmarks and for the pretrained-vs-random test.
RANDOM_WEIGHTS = "random"
RANDOM_SEED = 0


@dataclass(frozen=True)
class Preprocessing:
    """How a backbone wants its input. ``mean``/``std`` are per RGB channel on the 0..255 scale."""

    input_size: tuple[int, int]  # (height, width) in pixels
    mean: tuple[float, float, float] = IMAGENET_MEAN_RGB
    std: tuple[float, float, float] = IMAGENET_STD_RGB
    color: str = "RGB"
    resize: str = "cv2.resize INTER_AREA to input_size (aspect ratio not kept, no crop)"
    pooling: str = "global average pool of the last feature map"

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["input_size"] = list(self.input_size)
        d["mean"] = list(self.mean)
        d["std"] = list(self.std)
        return d


_Net = TypeVar("_Net", bound=nn.Module)


def seeded_random_net(build: Callable[[], _Net]) -> _Net:
    """``build()`` under a fixed torch seed (``weights="random"``), leaving the global RNG alone."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(RANDOM_SEED)
        return build()


def resolve_device(device: str) -> torch.device:
    """``auto`` → ``cuda`` when available else ``cpu``; ``cuda`` without a GPU is a ModelError."""
    d = (device or "auto").lower()
    if d == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if d == "cpu":
        return torch.device("cpu")
    if d.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ModelError(
                f"device '{device}' asked for, but this torch build sees no CUDA GPU; "
                "use --device cpu (or auto)"
            )
        return torch.device(d)
    raise ModelError(f"unknown device '{device}': use auto, cpu or cuda")


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


def resize_batch(images: Sequence[NDArray[np.uint8]], size: tuple[int, int]) -> NDArray[np.uint8]:
    """Resize RGB uint8 images to ``size`` = (height, width) and stack to ``(B, H, W, 3)`` uint8."""
    h, w = size
    out = np.empty((len(images), h, w, 3), dtype=np.uint8)
    for i, im in enumerate(images):
        a = np.asarray(im)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise ModelError(
                f"image {i} of the batch has shape {a.shape} and dtype {a.dtype}; backbones take "
                "RGB uint8 arrays of shape (H, W, 3)"
            )
        if a.shape[0] == h and a.shape[1] == w:
            out[i] = a
        else:
            # cv2 writes into the preallocated slot: no per-image temporary batch copy.
            cv2.resize(a, (w, h), dst=out[i], interpolation=cv2.INTER_AREA)
    return out


def fold_conv_bn(owner: nn.Module, conv: str, bn: str) -> None:
    """Fold ``owner.<bn>`` (eval-mode BatchNorm2d) into ``owner.<conv>``; the BN becomes Identity."""
    c, b = getattr(owner, conv), getattr(owner, bn)
    if isinstance(b, nn.BatchNorm2d):
        setattr(owner, conv, fuse_conv_bn_eval(c.eval(), b.eval()))
        setattr(owner, bn, nn.Identity())


@contextmanager
def _deterministic(device: torch.device) -> Iterator[None]:
    """Ask torch for deterministic kernels on CPU for the duration of a forward pass.

    CPU inference kernels are deterministic already, so this costs nothing there; the flag is
    restored afterwards because it is process-wide.
    """
    if device.type != "cpu":
        yield
        return
    prev = torch.are_deterministic_algorithms_enabled()
    prev_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(prev, warn_only=prev_warn)


class BackboneIdentity:
    """What names a backbone's descriptors, whatever runtime computes them: name, dim,
    preprocessing and weights hash/source (a database built with one runtime is searched with
    another), and the ``runtime`` that runs it."""

    name: str = ""
    dim: int = 0
    preprocessing: Preprocessing
    weights_sha256: str = ""
    weights_source: str = ""
    runtime: str = ""

    @property
    def input_size(self) -> tuple[int, int]:
        """(height, width) in pixels the network sees."""
        return self.preprocessing.input_size

    def describe(self) -> dict[str, Any]:
        """What goes into a database's ``meta.json`` about this backbone (and its runtime)."""
        return {
            "backbone": self.name,
            "dim": self.dim,
            "weights_sha256": self.weights_sha256,
            "weights_source": self.weights_source,
            "preprocessing": self.preprocessing.to_dict(),
            "runtime": self.runtime,
        }


class TorchBackbone(BackboneIdentity):
    """Shared implementation of the :class:`vprtool.models.base.Backbone` protocol.

    Subclasses set ``name``, ``dim``, ``preprocessing`` and build ``self.net``, a module mapping a
    normalised float batch ``(B, 3, H, W)`` to pooled descriptors ``(B, dim)``.
    """

    runtime = "torch"

    def __init__(self, net: torch.nn.Module, device: torch.device, channels_last: bool = True) -> None:
        self.device = device
        self.net = net.eval().to(device)
        if channels_last:
            # Channels-last is what the CPU convolution kernels are fastest with (~1.4x here).
            self.net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        mean = torch.tensor(self.preprocessing.mean, dtype=torch.float32, device=device)
        std = torch.tensor(self.preprocessing.std, dtype=torch.float32, device=device)
        # (x - mean) / std as one multiply-add: x * scale + shift.
        self._scale = (1.0 / std).view(1, 3, 1, 1)
        self._shift = (-mean / std).view(1, 3, 1, 1)

    def to_tensor(self, batch_uint8: NDArray[np.uint8]) -> torch.Tensor:
        """``(B, H, W, 3)`` uint8 at input size → normalised float32 ``(B, 3, H, W)`` on the device."""
        t = torch.from_numpy(np.ascontiguousarray(batch_uint8))
        if self.device.type == "cuda":
            t = t.pin_memory().to(self.device, non_blocking=True)
        # permute of NHWC memory is an NCHW tensor in channels_last layout: no copy.
        x = t.permute(0, 3, 1, 2).to(torch.float32)
        # One fused pass, in place on the fresh float copy (keeps the channels-last layout).
        return torch.addcmul(self._shift, x, self._scale, out=x)

    def forward_tensor(self, x: torch.Tensor) -> torch.Tensor:
        """Raw forward of a ready, normalised batch ``(B, 3, H, W)`` → ``(B, dim)`` (no grad)."""
        with torch.inference_mode(), _deterministic(self.device):
            out: torch.Tensor = self.net(x)
        return out

    def embed(self, images: Sequence[NDArray[np.uint8]]) -> NDArray[np.float32]:
        """Descriptors ``(B, dim)`` float32 of RGB uint8 images ``(H, W, 3)`` (any size)."""
        if len(images) == 0:
            return np.zeros((0, self.dim), dtype=np.float32)
        batch = resize_batch(images, self.input_size)
        with torch.inference_mode(), _deterministic(self.device):
            feats = self.net(self.to_tensor(batch))
        return np.ascontiguousarray(feats.float().cpu().numpy(), dtype=np.float32)

    def feature_maps(self, images: Sequence[NDArray[np.uint8]]) -> NDArray[np.float32]:
        """The last feature maps ``(B, dim, h, w)`` before pooling (``self.net.features``).

        ``embed`` is the pooling of these (:mod:`vprtool.models.pooling`); a benchmark can pool
        one stored map several ways.
        """
        batch = resize_batch(images, self.input_size)
        with torch.inference_mode(), _deterministic(self.device):
            fm = self.net.features(self.to_tensor(batch))  # type: ignore[operator]
        return np.ascontiguousarray(fm.float().cpu().numpy(), dtype=np.float32)


class PretrainedBackbone(TorchBackbone, ABC):
    """A :class:`TorchBackbone` built from checked ImageNet weights, or a seeded random net.

    ``weights``: None (the subclass's default source), a weights file, or
    :data:`RANDOM_WEIGHTS` (a seeded random net: a baseline for what training adds).
    ``device``: auto | cpu | cuda. ``optimize`` (default) lets the subclass fold/rewrite the
    module for inference and run channels-last. ``pooling``: ``gap`` | ``gem`` (exponent
    ``gem_p``). Subclasses give :meth:`build` (a fresh network), :meth:`load` (the checked
    weights: network, file, source, SHA-256) and :meth:`head` (network → pooled descriptors).
    """

    def __init__(
        self,
        weights: str | os.PathLike[str] | None = None,
        device: str = "auto",
        optimize: bool = True,
        pooling: str = "gap",
        gem_p: float = DEFAULT_GEM_P,
    ) -> None:
        dev = resolve_device(device)
        check_pooling(pooling, gem_p)
        self.preprocessing = replace(self.preprocessing, pooling=pooling_description(pooling, gem_p))
        if weights is not None and str(weights) == RANDOM_WEIGHTS:
            net = seeded_random_net(self.build)
            self.weights_sha256 = f"random-seed{RANDOM_SEED}"
            self.weights_source = RANDOM_WEIGHTS
        else:
            net, path, source, sha = self.load(weights)
            self.weights_sha256 = sha
            self.weights_source = f"{source}:{path}"
        super().__init__(self.head(net, pooling, gem_p, optimize), dev, channels_last=optimize)

    @staticmethod
    @abstractmethod
    def build() -> torch.nn.Module:
        """A fresh network with random weights (the architecture)."""

    @abstractmethod
    def load(self, weights: str | os.PathLike[str] | None) -> tuple[torch.nn.Module, Path, str, str]:
        """The network with the checked weights ``weights`` (None: the default source), the
        weights file, where it came from and its SHA-256; ModelError when they do not fit."""

    @abstractmethod
    def head(self, net: torch.nn.Module, pooling: str, gem_p: float, optimize: bool) -> torch.nn.Module:
        """``net`` as a module from a normalised batch to pooled descriptors ``(B, dim)``."""


def iter_batches(items: Iterable[Any], batch_size: int) -> Iterator[list[Any]]:
    """Chunks of ``batch_size`` consecutive items (the last may be shorter)."""
    if batch_size < 1:
        raise ModelError(f"batch size must be >= 1, got {batch_size}")
    buf: list[Any] = []
    for it in items:
        buf.append(it)
        if len(buf) == batch_size:
            yield buf
            buf = []
    if buf:
        yield buf


def embed_images(
    backbone: Any, images: Iterable[NDArray[np.uint8]], batch_size: int = 16
) -> NDArray[np.float32]:
    """Embed a stream of RGB uint8 images in batches; returns ``(n, dim)`` float32.

    Only ``batch_size`` decoded images are held at a time (plus the descriptors).
    """
    out = [backbone.embed(b) for b in iter_batches(images, batch_size)]
    if not out:
        return np.zeros((0, int(backbone.dim)), dtype=np.float32)
    return np.concatenate(out, axis=0)
