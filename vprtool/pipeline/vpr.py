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
from vprtool.errors import ConfigError, RunError


@dataclass
class VprContext:
    """What is loaded once per call in vpr mode: the database, its index and backbone."""

    db: Any
    index: Index
    backbone: Any


@dataclass
class VprStage:
    """What the VPR stage found for one spin (map frame, metres, radians)."""

    clusters: list[dict[str, Any]]
    hypotheses: list[Hypothesis]
    query_t_ns: list[int]
    query_desc: NDArray[np.float32]  # (q, dim) descriptors of the query images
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
    backbone = load_backbone(
        meta["backbone"], cfg.model.weights or meta.get("weights_path"), cfg.model.device, cfg.model.runtime
    )
    want = meta.get("weights_sha256")
    if want and backbone.weights_sha256 != want:
        raise ConfigError(
            f"database {db_dir} was built with {meta['backbone']} weights {want[:12]}…, "
            f"but the loaded weights are {backbone.weights_sha256[:12]}…: pass the same --set model.weights=FILE "
            "or rebuild the database"
        )
    r = cfg.retrieval
    index = make_index(np.asarray(db.descriptors, dtype=np.float32), r.metric, r.backend, r.faiss_min_rows)
    return VprContext(db=db, index=index, backbone=backbone)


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
    retrieval_s, cluster_s). ``camera_yaw`` (rad): the query camera's heading relative to
    the base, for a database of camera headings (the hypotheses are base poses)."""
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
    desc = ctx.backbone.embed(q_imgs)
    lap("embed_s")
    matches = ctx.index.search(np.asarray(desc, dtype=np.float32), cfg.retrieval.top_n)
    lap("retrieval_s")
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
        query_desc=np.asarray(desc, dtype=np.float32),
        matches=matches,
        matched=matched,
        labels=np.asarray(result.labels, dtype=np.int64),
        min_samples_used=int(result.min_samples_used),
        timings=timings,
    )
