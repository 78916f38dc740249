"""The VPR stage of ``relocalize``: query images of the spin → embeddings → top-N matches →
DBSCAN → initial-pose hypotheses (thesis sections 3.3–3.4).

Loads and reads; the algorithms live in :mod:`vprtool.core.retrieval` and
:mod:`vprtool.core.clustering`.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vprtool.config import Config
from vprtool.core.clustering import Hypothesis, cluster_matches, hypotheses_default, initial_pose_thesis
from vprtool.core.retrieval import Index, Matches, make_index
from vprtool.core.scan import OdomAt
from vprtool.core.whitening import PcaWhitening, fit_whitening
from vprtool.errors import ConfigError, RunError


@dataclass
class VprContext:
    """What is loaded once per call in vpr mode: the database, its index and backbone."""

    db: Any
    index: Index
    backbone: Any
    whitening: PcaWhitening | None = None  # applied to the queries when retrieval.whitening
    reranker: Any = None  # vprtool.models.rerank.Reranker when retrieval.rerank is orb | sift
    verifier: Any = None  # vprtool.models.rerank.Reranker when outcome.verify is orb | sift
    descriptors: NDArray[np.float32] | None = None  # the searched (whitened) database rows


@dataclass
class VprStage:
    """What the VPR stage found for one spin (map frame, metres, radians)."""

    clusters: list[dict[str, Any]]
    hypotheses: list[Hypothesis]
    query_t_ns: list[int]
    query_desc: NDArray[np.float32]  # (q, dim) descriptors of the query images
    query_images: list[NDArray[np.uint8]]  # the query images themselves (RGB), for the outcome
    matches: Matches
    matched: NDArray[np.float64]  # (m, 3) database pose of each match
    labels: NDArray[np.int64]  # DBSCAN label of each match (-1: noise)
    min_samples_used: int
    timings: dict[str, float] = field(default_factory=dict)


def _default_backbone() -> str:
    from vprtool.config import load_config

    return str(load_config("default").model.backbone)


def load_vpr(db_dir: Path, cfg: Config) -> VprContext:
    """The database at ``db_dir``, its search index and the backbone that built it."""
    from vprtool.io.database import load_database
    from vprtool.models import load_backbone
    from vprtool.models.pooling import parse_pooling

    db = load_database(db_dir)
    meta = db.meta
    asked = cfg.model.backbone
    if asked != meta["backbone"] and asked != _default_backbone():
        # The database decides the descriptor; a config asking for another one is a mistake
        # to report, not a request to ignore.
        raise ConfigError(
            f"the config asks for backbone {asked} but database {db_dir} was built with "
            f"{meta['backbone']}; pass --set model.backbone={meta['backbone']} or rebuild the database "
            f"with vprtool build-db --backbone {asked}"
        )
    # Queries are pooled the way the database was (meta.json), whatever model.pooling says now.
    pooling, gem_p = parse_pooling((meta.get("preprocessing") or {}).get("pooling"))
    backbone = load_backbone(
        meta["backbone"],
        weights=cfg.model.weights or meta.get("weights_path"),
        device=cfg.model.device,
        runtime=cfg.model.runtime,
        pooling=pooling,
        gem_p=gem_p,
    )
    want = meta.get("weights_sha256")
    if want and backbone.weights_sha256 != want:
        raise ConfigError(
            f"database {db_dir} was built with {meta['backbone']} weights {want[:12]}…, "
            f"but the loaded weights are {backbone.weights_sha256[:12]}…: pass the same --set model.weights=FILE "
            "or rebuild the database"
        )
    r = cfg.retrieval
    whitening = database_whitening(db) if r.whitening else None
    descriptors = np.asarray(db.descriptors, dtype=np.float32)
    if whitening is not None:
        descriptors = whitening.transform(descriptors, r.whiten_dim, r.whiten_power)
    index = make_index(descriptors, r.metric, r.backend, r.faiss_min_rows)
    reranker = None
    if r.rerank != "none":
        from vprtool.models.rerank import Reranker

        reranker = Reranker(
            db.read_rgb,
            r.rerank,
            r.rerank_geometry,
            r.rerank_min_inliers,
            r.rerank_ratio,
            r.rerank_threshold_px,
            weight=r.rerank_weight,
        )
    verifier = None
    if cfg.outcome.enabled and cfg.outcome.verify != "none":
        from vprtool.models.rerank import Reranker

        if reranker is not None and r.rerank == cfg.outcome.verify:
            verifier = reranker  # the same features: share the cache
        else:
            verifier = Reranker(
                db.read_rgb,
                cfg.outcome.verify,
                r.rerank_geometry,
                r.rerank_min_inliers,
                r.rerank_ratio,
                r.rerank_threshold_px,
            )
    return VprContext(
        db=db,
        index=index,
        backbone=backbone,
        whitening=whitening,
        reranker=reranker,
        verifier=verifier,
        descriptors=descriptors,
    )


def database_whitening(db: Any) -> PcaWhitening:
    """The database's PCA-whitening: its ``whitening.npz``, else fitted on its descriptors now
    (databases built before whitening, or sparsified ones). ConfigError when it cannot be."""
    try:
        if db.whitening is not None:
            w = PcaWhitening.from_arrays(**db.whitening)
            if w.in_dim == db.dim:
                return w
        return fit_whitening(np.asarray(db.descriptors, dtype=np.float64))
    except ValueError as e:
        raise ConfigError(
            f"database {db.path}: no whitening can be fitted ({e}); use --set retrieval.whitening=false"
        ) from None


def query_images(
    bag: Any, topic: str, start_ns: int, end_ns: int, rate_hz: float
) -> tuple[list[int], list[np.ndarray]]:
    """Images on a regular grid of ``rate_hz`` inside the window (camera stamps jitter, so each
    grid slot takes the first image within a quarter period before it or later)."""
    step = int(1e9 / rate_hz) if rate_hz > 0 else 0
    ts: list[int] = []
    imgs: list[np.ndarray] = []
    target = start_ns
    for _, t, img in bag.messages([topic], start_ns=start_ns, end_ns=end_ns):
        if img.rgb is None or t < target - step // 4:
            continue
        ts.append(t)
        imgs.append(img.rgb)
        while target - step // 4 <= t and step > 0:
            target += step
    return ts, imgs


def vpr_stage(
    ctx: VprContext,
    bag: Any,
    image_topic: str,
    spin_start: int,
    t_ref: int,
    odom_at: OdomAt,
    cfg: Config,
    camera_yaw: float = 0.0,
) -> VprStage:
    """Query images of the spin → embeddings → top-N matches → DBSCAN → hypotheses at
    ``t_ref``; the seconds of each stage in ``timings`` (query_images_s, embed_s,
    retrieval_s, rerank_s, cluster_s). ``camera_yaw`` (rad): the query camera's heading relative
    to the base, for a database of camera headings (the hypotheses are base poses)."""
    timings: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(key: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[key] = now - clock
        clock = now

    q_t, q_imgs = query_images(bag, image_topic, spin_start, t_ref, cfg.query.rate_hz)
    if not q_imgs:
        raise RunError(
            f"{bag.path}: no decodable image on {image_topic} during the spin; check --image-topic"
        )
    lap("query_images_s")
    desc = np.asarray(ctx.backbone.embed(q_imgs), dtype=np.float32)
    lap("embed_s")
    r = cfg.retrieval
    if ctx.whitening is not None:
        desc = ctx.whitening.transform(desc, r.whiten_dim, r.whiten_power)
    k = max(r.top_n, r.rerank_top) if ctx.reranker is not None else r.top_n
    matches = ctx.index.search(desc, k)
    lap("retrieval_s")
    if ctx.reranker is not None:
        from vprtool.models.rerank import rerank_matches

        matches, _ = rerank_matches(ctx.reranker, matches, q_imgs, r.top_n, desc, ctx.descriptors)
        lap("rerank_s")
    matched = np.asarray(ctx.db.poses, dtype=np.float64)[matches.db_idx]
    c = cfg.cluster
    result = cluster_matches(
        matched[:, :2], matches.query_idx, matches.distance, c.eps, c.min_samples, c.lower_min_samples
    )
    q_t_arr = np.asarray(q_t, dtype=np.int64)
    hyps: list[Hypothesis]
    if c.mode == "thesis":
        h = initial_pose_thesis(result, matched)
        hyps = [h] if h is not None else []
    else:
        odom_q = odom_at(q_t_arr[matches.query_idx])[:, 2]
        # yaw from the rotation gives the camera's heading at t_ref; the base is camera_yaw less
        odom_ref = float(odom_at(np.array([t_ref], dtype=np.int64))[0, 2]) - camera_yaw
        members = {cl.label: cl.members for cl in result}
        hyps = []
        for h in hypotheses_default(result, matched, odom_q, odom_ref, c.top_k):
            pts = matched[members[h.label], :2]
            # where the scan check looks: the box around the cluster's matched positions
            box = (*pts.min(axis=0), *pts.max(axis=0))
            hyps.append(dataclasses.replace(h, extent=tuple(float(v) for v in box)))  # type: ignore[arg-type]
    if not hyps:
        raise RunError(
            f"{bag.path}: DBSCAN found no cluster among {len(matches)} matches; check the database"
        )
    lap("cluster_s")
    return VprStage(
        clusters=[cl.to_dict() for cl in result],
        hypotheses=hyps,
        query_t_ns=q_t,
        query_images=q_imgs,
        query_desc=np.asarray(desc, dtype=np.float32),
        matches=matches,
        matched=matched,
        labels=np.asarray(result.labels, dtype=np.int64),
        min_samples_used=int(result.min_samples_used),
        timings=timings,
    )
