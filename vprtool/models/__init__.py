"""Descriptor backbones behind one small protocol (``resnet50``, ``efficientnet-lite0``).

``load_backbone(name, weights=None, device="auto", runtime="torch")`` returns a :class:`Backbone`;
``BACKBONES`` is the explicit name → class registry.
"""

from vprtool.models.base import BACKBONES, RANDOM_WEIGHTS, RUNTIMES, Backbone, Preprocessing, load_backbone
from vprtool.models.embed import embed_images

__all__ = [
    "BACKBONES",
    "RANDOM_WEIGHTS",
    "RUNTIMES",
    "Backbone",
    "Preprocessing",
    "embed_images",
    "load_backbone",
]
