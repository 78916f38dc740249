"""What makes two image databases "the same" (their recipe: source bag, extraction settings,
model, dtype), whether ``build-db`` may replace an existing ``--out``, and reusing the
descriptors of a finished database for a rebuild.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from vprtool.config import Config
from vprtool.errors import DatabaseError
from vprtool.io.database import EmbeddingCache, load_database, read_meta

__all__ = ["IDENTITY_KEYS", "Recipe", "check_output", "recipe", "seed_cache_from"]


class Recipe(TypedDict):
    """meta.json's ``recipe``: the resolved source bag, the ``database``/``topics``/``frames``
    config sections and the model (backbone, resolved weights path, dtype, pooling)."""

    source_bag: str
    database: dict[str, Any]
    topics: dict[str, Any]
    frames: dict[str, Any]
    model: dict[str, str | None]


def recipe(bag_path: Path, cfg: Config) -> Recipe:
    """What makes two databases 'the same': source bag, extraction settings, model and dtype."""
    weights = cfg.model.weights
    return {
        "source_bag": str(Path(bag_path).resolve()),
        "database": dataclasses.asdict(cfg.database),
        "topics": dataclasses.asdict(cfg.topics),
        "frames": dataclasses.asdict(cfg.frames),
        "model": {
            "backbone": cfg.model.backbone,
            "weights": str(Path(weights).expanduser().resolve()) if weights else None,
            "dtype": cfg.model.dtype,
            # Only when not the default, so databases built before GeM keep their recipe.
            **({"pooling": f"gem p={cfg.model.gem_p:g}"} if cfg.model.pooling == "gem" else {}),
        },
    }


def check_output(out_dir: Path, recipe: Recipe, force: bool) -> bool:
    """Whether ``out_dir`` may be replaced; DatabaseError when it holds something else (no force)."""
    if not out_dir.exists() and not out_dir.is_symlink():
        return False
    if out_dir.is_dir() and not any(out_dir.iterdir()):
        return True
    if force:
        return True
    try:
        meta = read_meta(out_dir)
    except DatabaseError:
        raise DatabaseError(
            f"{out_dir} exists and is not a vprtool database; choose another --out or pass --force to replace it"
        ) from None
    if meta.get("recipe") != recipe:
        old = meta.get("recipe", {}) or {}
        what = [
            k for k in ("source_bag", "database", "topics", "frames", "model") if old.get(k) != recipe.get(k)
        ]
        raise DatabaseError(
            f"{out_dir} already holds a different database (differs in: {', '.join(what) or 'format'}); "
            "choose another --out or pass --force to replace it"
        )
    return True


IDENTITY_KEYS = ("backbone", "dim", "weights_sha256", "preprocessing")


def seed_cache_from(out_dir: Path, cache: EmbeddingCache) -> int:
    """Reuse the float32 descriptors of a complete database in ``out_dir`` made by the same
    backbone identity (entries are keyed by image content, so any such database is valid).
    Returns the number of rows seeded."""
    try:
        db = load_database(out_dir, mmap=True)
    except DatabaseError:
        return 0
    if (
        any(db.meta.get(k) != cache.identity.get(k) for k in IDENTITY_KEYS)
        or db.descriptors.dtype != np.float32
    ):
        return 0
    for i in range(db.n):
        cache.seed(cache.key(db.image_path(i).read_bytes()), np.asarray(db.descriptors[i], dtype=np.float32))
    return db.n
