"""Global pooling of a backbone's last feature map into one descriptor.

``gap``: global average pooling, the thesis' descriptor (mean over the ``h x w`` positions).

``gem``: generalised-mean pooling (Radenović et al., "Fine-tuning CNN image retrieval with no
human annotation", TPAMI 2018): ``(mean(max(x, eps) ** p)) ** (1 / p)`` per channel. ``p = 1``
is average pooling, ``p → ∞`` max pooling; ``p = 3`` (the paper's value, here fixed, not
learned) weights the few strongly activated positions (distinctive objects) more than a
plain average does, which is what helps retrieval with an ImageNet backbone. Feature maps of
the backbones here are post-ReLU (>= 0), so the clamp only guards ``0 ** (1/p)`` gradients
and tiny negative rounding.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from vprtool.errors import ModelError

PoolingName = Literal["gap", "gem"]
POOLINGS: tuple[str, ...] = ("gap", "gem")
GEM_EPS = 1e-6
DEFAULT_GEM_P = 3.0


def check_pooling(kind: str, p: float) -> None:
    """Raise ModelError for an unknown pooling or a GeM exponent outside ``[1, 16]``."""
    if kind not in POOLINGS:
        raise ModelError(f"unknown model.pooling '{kind}': use one of {', '.join(POOLINGS)}")
    if kind == "gem" and not (1.0 <= float(p) <= 16.0):
        raise ModelError(f"model.gem_p = {p!r} is out of range: it must be in [1, 16]")


def pooling_description(kind: str, p: float = DEFAULT_GEM_P) -> str:
    """The text stored in ``meta.json`` (``preprocessing.pooling``) for this pooling."""
    if kind == "gem":
        return f"GeM pool (p={float(p):g}) of the last feature map"
    return "global average pool of the last feature map"


def parse_pooling(text: str | None) -> tuple[str, float]:
    """(kind, p) back from :func:`pooling_description` text (databases before GeM: ``gap``)."""
    if text and text.startswith("GeM pool (p="):
        return "gem", float(text[len("GeM pool (p=") :].split(")", 1)[0])
    return "gap", DEFAULT_GEM_P


class GlobalPool(nn.Module):
    """``(B, C, H, W)`` feature map → ``(B, C)`` descriptor by ``gap`` or ``gem`` (fixed ``p``)."""

    def __init__(self, kind: str = "gap", p: float = DEFAULT_GEM_P) -> None:
        super().__init__()
        check_pooling(kind, p)
        self.kind = kind
        self.p = float(p)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.kind == "gap":
            return x.mean(dim=(2, 3))
        if self.p == 1.0:
            return x.clamp(min=GEM_EPS).mean(dim=(2, 3))
        return x.clamp(min=GEM_EPS).pow(self.p).mean(dim=(2, 3)).pow(1.0 / self.p)

    def extra_repr(self) -> str:
        return f"kind={self.kind}, p={self.p:g}"


def pool_numpy(
    fmap: NDArray[np.floating], kind: str = "gap", p: float = DEFAULT_GEM_P
) -> NDArray[np.float32]:
    """Numpy twin of :class:`GlobalPool`: ``(B, C, H, W)`` → ``(B, C)`` float32.

    Lets a benchmark pool one stored feature map several ways without re-running the network.
    """
    check_pooling(kind, p)
    x = np.asarray(fmap, dtype=np.float64)
    if x.ndim != 4:
        raise ModelError(f"a feature map must be (B, C, H, W), got shape {x.shape}")
    if kind == "gap":
        out: NDArray[np.float32] = x.mean(axis=(2, 3)).astype(np.float32)
        return out
    x = np.maximum(x, GEM_EPS)
    out = (np.power(x, p).mean(axis=(2, 3)) ** (1.0 / p)).astype(np.float32)
    return out
