"""Typed, layered configuration.

Defaults in code are the thesis parameters unless noted; ``configs/default.yaml`` holds the
best settings and ``configs/thesis.yaml`` the thesis' own. Layers: code defaults → YAML file
(``--config``; a bare name like ``thesis`` means ``configs/thesis.yaml``) → ``--set
section.key=value`` overrides. Unknown sections or keys are errors. Every run writes its
effective config (``config.yaml``) into its output folder.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from vprtool.core.choices import ClusterMode, DetectorName, Metric, ScoreModel
from vprtool.errors import ConfigError

DescriptorDtype = Literal["float32", "float16"]
Runtime = Literal["torch", "onnx", "openvino"]
RetrievalBackend = Literal["auto", "numpy", "faiss"]
SimEnv = Literal["static", "dynamic", "both"]
BagFormat = Literal["mcap", "sqlite3", "ros1"]
GtFormat = Literal["timestamped", "vicon-tracker"]
Pooling = Literal["gap", "gem"]
Rerank = Literal["none", "orb", "sift"]
RerankGeometry = Literal["homography", "fundamental"]


def num(default: Any, lo: float | None = None, hi: float | None = None, *, open_lo: bool = False) -> Any:
    """A numeric config field with its allowed range ``[lo, hi]`` (``(lo, hi]`` with
    ``open_lo``), checked at load (:func:`check_ranges`)."""
    return field(default=default, metadata={"range": (lo, hi, open_lo)})


CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


@dataclass
class DatabaseConfig:
    """build-db: extraction and sparsification."""

    image_topic: str | None = None  # auto-detected by type when None
    pose_source: str = "tf"  # "tf" or a pose topic (PoseStamped, PoseWithCovarianceStamped, Odometry)
    map_frame: str = "map"
    base_frame: str = "base_link"
    rate_hz: float = num(5.0, 0.0, open_lo=True)  # at most this many images per second are considered
    pose_tolerance_s: float = num(0.2, 0.0)  # an image without a pose within this time is skipped
    min_dist: float = num(0.15, 0.0)  # metres (thesis)
    min_yaw_deg: float = num(10.0, 0.0, 360.0)  # degrees (thesis)


@dataclass
class ModelConfig:
    """Descriptor backbone."""

    backbone: str = (
        "resnet50"  # thesis; needs ImageNet weights (see README); default.yaml: efficientnet-lite0
    )
    weights: str | None = None  # a weights file; None = the backbone's own offline/cached source
    device: str = "auto"  # auto | cpu | cuda
    batch_size: int = num(16, 1)
    dtype: DescriptorDtype = "float32"  # descriptor storage: float32 | float16
    pooling: Pooling = "gap"  # last feature map → descriptor: gap (thesis) | gem (generalised mean)
    gem_p: float = num(3.0, 1.0, 16.0)  # GeM exponent (1 = average, large = max), fixed, not learned
    runtime: Runtime = "onnx"  # torch (eager) | onnx (ONNX Runtime, measured fastest) | openvino


@dataclass
class QueryConfig:
    """relocalize: choice of query images during the in-place spin."""

    image_topic: str | None = None
    rate_hz: float = num(2.5, 0.0, open_lo=True)  # thesis: 18 images per 2*pi turn at 1 rad/s
    spin_min_rate: float = num(0.3, 0.0, open_lo=True)  # rad/s: odometry yaw rate that counts as spinning
    # m/s: odometry translation allowed while spinning (drift, wheel slip)
    spin_max_speed: float = num(0.1, 0.0)
    start_s: float | None = None
    end_s: float | None = None


@dataclass
class RetrievalConfig:
    metric: Metric = "euclidean"  # euclidean (thesis) | cosine
    top_n: int = num(5, 1)
    whitening: bool = False  # PCA-whiten DB + query descriptors (fitted on the DB at build-db)
    whiten_dim: int | None = None  # keep this many leading axes (None: all, at most DB size - 1)
    whiten_power: float = num(0.5, 0.0, 1.0)  # axes divided by eigenvalue**power (0.5: full whitening)
    rerank: Rerank = "none"  # none | orb | sift: local-feature re-rank of the top candidates
    rerank_top: int = num(10, 1)  # global candidates per query that the re-rank checks
    rerank_geometry: RerankGeometry = "homography"  # RANSAC model: homography | fundamental
    rerank_min_inliers: int = num(12, 0)  # fewer RANSAC inliers is no geometric evidence
    rerank_ratio: float = num(0.8, 0.0, 1.0, open_lo=True)  # Lowe ratio test on local matches
    rerank_threshold_px: float = num(4.0, 0.0, open_lo=True)  # RANSAC reprojection threshold, px
    rerank_weight: float = num(0.0, 0.0)  # > 0: rank by cosine + weight * inliers (0: verified first)
    backend: RetrievalBackend = "auto"  # auto (by database size) | numpy | faiss (pip extra faiss)
    faiss_min_rows: int = num(2_000_000, 1)  # auto: faiss (when installed) from this many database rows


@dataclass
class ClusterConfig:
    eps: float = num(0.9, 0.0, open_lo=True)  # metres (thesis code)
    min_samples: int = num(15, 1)
    lower_min_samples: bool = True  # thesis fallback: lower min_samples until a cluster exists
    mode: ClusterMode = "thesis"  # thesis | default (votes, yaw from rotation, top-K hypotheses, scan check)
    top_k: int = num(1, 1)  # clusters used to seed the filter
    scan_check: bool = False  # default mode: search each cluster's area with the scan, then refine
    scan_margin: float = num(1.0, 0.0)  # m around a cluster's matched positions searched by the scan check
    scan_keep: float = num(0.8, 0.0, 1.0)  # hypotheses scoring under this share of the best seed no particles
    # best cluster scores less: also search around every match (fallback)
    scan_accept: float = num(0.9, 0.0, 1.0)
    scan_fallback: bool = False
    scan_step: float = num(0.1, 0.0, open_lo=True)  # m, the scan check's coarse position grid
    scan_yaw_step_deg: float = num(4.0, 0.1, 90.0)  # deg, its coarse yaw steps
    scan_beams: int = num(30, 1)  # beams scored on the coarse grid
    scan_candidates: int = num(5, 1)  # best coarse poses refined per searched region
    scan_separation: float = num(0.3, 0.0)  # m between those candidates
    scan_refine_step: float = num(0.05, 0.0, open_lo=True)  # m, finest pattern-search step (all beams)
    scan_refine_yaw_deg: float = num(2.0, 0.01, 45.0)  # deg, its finest yaw step


@dataclass
class FilterConfig:
    """AMCL-like particle filter (Nav2 defaults unless noted)."""

    particles: int = num(1000, 1)  # thesis: min_particles = 1000
    kld: bool = False
    min_particles: int = num(500, 1)
    max_particles: int = num(2000, 1)
    pf_err: float = num(0.05, 0.0, open_lo=True)
    pf_z: float = num(0.99, 0.0, 1.0, open_lo=True)
    alphas: list[float] = field(default_factory=lambda: [0.2, 0.2, 0.2, 0.2])
    z_hit: float = num(0.5, 0.0, 1.0)
    z_rand: float = num(0.5, 0.0, 1.0)
    sigma_hit: float = num(0.2, 0.0, open_lo=True)
    laser_max_range: float = num(12.0, 0.0, open_lo=True)
    likelihood_max_dist: float = num(2.0, 0.0, open_lo=True)
    beams: int = num(60, 1)
    deskew: bool = False  # undo the scan's rotation during its 0.18 s sweep with odometry
    # exponent on the scan likelihood; < 1 tempers correlated beams
    likelihood_scale: float = num(1.0, 0.0, open_lo=True)
    update_min_d: float = num(0.05, 0.0)  # thesis: 0.05 m
    update_min_a: float = num(0.05, 0.0)  # thesis: 0.05 rad
    resample_ess: float = num(0.5, 0.0, 1.0)  # resample when ESS < this fraction of N
    init_sigma_xy: float = num(0.5, 0.0)  # m, Gaussian around each VPR hypothesis
    init_sigma_yaw: float = num(math.pi, 0.0)  # rad; the thesis could not estimate yaw
    converge_score: float = num(0.85, 0.0, 1.0)  # thesis threshold on the convergence score
    score_model: ScoreModel = "field"  # field | occlusion (beams stopped short by people are excused)
    score_max_occluded: float = num(0.35, 0.0, 1.0)  # occlusion: at most this share of the beams is excused
    score_short_margin: float = num(0.3, 0.0)  # occlusion: m a beam must end short of the map to be excused
    beam_skip: bool = False  # Nav2 AMCL do_beamskip: beams most particles cannot explain are skipped
    beam_skip_distance: float = num(0.5, 0.0, open_lo=True)  # m
    beam_skip_threshold: float = num(0.3, 0.0, 1.0)
    beam_skip_error_threshold: float = num(0.9, 0.0, 1.0)
    beam_skip_max_spread: float = num(1.0, 0.0)  # m: skip only while the cloud is one hypothesis (0: always)
    # share of worst-fitting beams left out of the score (people, moved furniture)
    score_trim: float = num(0.0, 0.0, 0.9)
    converge_updates: int = num(1, 1)  # consecutive updates the rule must hold (thesis: the first one)
    # share of particles spread uniformly beside the VPR seeds
    init_uniform_fraction: float = num(0.0, 0.0, 0.9)
    # not converged this long after (re)seeding: respread a share (0 = off)
    recovery_after_s: float = num(0.0, 0.0)
    # share of the lightest particles respread uniformly on recovery
    recovery_fraction: float = num(0.5, 0.0, 1.0)
    converge_spread: float = num(0.3, 0.0, open_lo=True)  # m, particle spread (std of positions) bound
    mode_quota: float = num(0.0, 0.0, 0.5)  # share of particles each heavy mode keeps at resampling (0: AMCL)
    mode_max: int = num(8, 1)  # modes that get the quota (the heaviest)
    mode_min_mass: float = num(1e-3, 0.0, 0.5)  # a mode lighter than this share of the weight gets none
    # > 0: converged needs the heaviest mode to hold this share, and bounds its own spread
    converge_dominance: float = num(0.0, 0.0, 1.0)
    time_limit_s: float = num(30.0, 0.0, open_lo=True)  # give up after this much bag time


@dataclass
class OutcomeConfig:
    """How a relocalization is judged (:func:`vprtool.core.outcome.decide`): converged,
    ambiguous between look-alike places, or failed. Calibrated on the simulator (README)."""

    enabled: bool = False  # thesis: the filter's rule alone; default.yaml: on
    min_fit: float = num(0.85, 0.0, 1.0)  # best candidate's scan fit below this: failed
    margin: float = num(0.04, 0.0, 1.0)  # places whose scan fit is within this of the best are tied
    appearance_min: float = num(0.65, 0.0, 1.0)  # the images break a tie only for a place scoring this ...
    appearance_lead: float = num(0.15, 0.0, 1.0)  # ... and leading every tied rival by this
    # ... and only when the database saw every tied place (each pair of them) from this share of the spin's views
    coverage_min: float = num(0.0, 0.0, 1.0)
    # ... plus this times the scan fit by which a rival fits better: fit and looks weighed together
    fit_trade: float = num(0.0, 0.0)
    # a place where more of the scan's beams pass through the map's walls cannot be the answer
    max_see_through: float = num(1.0, 0.0, 1.0)
    see_through_tol: float = num(0.3, 0.0)  # m (+5 % of the range) a beam may end beyond the map's wall
    # a tied place whose scan log-likelihood per beam (ray-cast beam model) trails the best by more than this is ruled out (0: off)
    scan_lead: float = num(0.0, 0.0)
    # ... and only when the best tied place's log-likelihood per beam is at least this (explains its beams well)
    beam_min: float = num(0.5)
    # a beam ruling stands only if no place it ruled out leads on appearance by this much (0: off)
    beam_contradict: float = num(0.0, 0.0, 1.0)
    # the images overrule a tied place the beams prefer only by this times its better log-likelihood per beam more
    beam_trade: float = num(0.0, 0.0)
    # the best place's log-likelihood per beam below this: the scan holds much the map lacks ...
    weak_beams: float = num(-0.2)
    # ... and places within this fit of it are tied (0: never wider than margin)
    weak_margin: float = num(0.0, 0.0, 1.0)
    beam_sigma: float = num(0.08, 0.0, open_lo=True)  # m: range noise of that beam model
    # ... and there the images pay this (not beam_trade) for a rival's better beams (None: beam_trade)
    weak_beam_trade: float | None = None
    # the filter did not converge: a clear candidate still answers when it fits this well
    unconverged_min_fit: float = num(0.93, 0.0, 1.0)
    settled_answers: bool = True  # ... or when the filter settled on it (one tight mode), its score low
    # no images (--mode global): an answer fitting under this (0: off) ...
    lidar_min_fit: float = num(0.0, 0.0, 1.0)
    # ... with more than this share of its beams through the map's walls fails: a bag on another building's map
    lidar_see_through: float = num(0.15, 0.0, 1.0)
    lookalikes: int = num(5, 1, 50)  # look-alike places the global scan matcher hands the outcome
    fit_scans: int = num(5, 1, 50)  # scan fit = mean over the filter's last this many weighed scans
    # candidates closer than this (and the yaw) are one mode
    separation_m: float = num(1.0, 0.0, open_lo=True)
    separation_deg: float = num(30.0, 0.0, 180.0, open_lo=True)
    view_radius: float = num(1.5, 0.0, open_lo=True)  # m: database images a predicted view may come from
    view_yaw_deg: float = num(30.0, 0.0, 180.0, open_lo=True)  # and how far their heading may differ
    view_sight: bool = True  # ... and only images in sight of the place on the map (not behind a wall)
    view_match: bool = True  # tied places also compared on views taken at like distances ...
    # m: ... at least the farther one's nearest view distance minus this; the images must agree on both
    view_match_slack: float = num(0.2, 0.0)
    global_candidates: bool = True  # also weigh the global scan matcher's look-alikes (section scanmatch)
    map_twins: bool = True  # and the places where the map looks like it does at the best-fitting one:
    # the map's own view from there fits them this close (0.2 also finds rooms of one shape furnished otherwise, and costs right answers)
    twin_window: float = num(0.1, 0.0, 1.0)
    verify: Rerank = "none"  # none | orb | sift: tied places' predicted views checked with local features
    verify_queries: int = num(8, 1)  # spin images checked per tied place (evenly spaced over the turn)
    verify_views: int = num(2, 1)  # predicted database views checked per spin image (most alike first)
    verify_inliers: int = num(30, 1)  # RANSAC inliers that count as a full match of one image
    verify_weight: float = num(0.5, 0.0, 1.0)  # share of the verified score in a tied place's appearance


@dataclass
class EvalConfig:
    success_dist: float = num(0.5, 0.0, open_lo=True)  # m
    success_yaw_deg: float = num(15.0, 0.0, 180.0, open_lo=True)  # deg
    gt_tolerance_s: float = num(0.05, 0.0)  # refuse to extrapolate ground truth beyond this


@dataclass
class DetectConfig:
    detector: DetectorName = "max-weight"  # max-weight (thesis) | scan-fit | entropy | wfast-wslow
    threshold: float | None = None  # None = the detector's own default
    min_duration_s: float = num(0.5, 0.0)
    init_sigma_xy: float = num(0.1, 0.0)  # m, tracking filter seeded around the known initial pose
    init_sigma_yaw: float = num(0.1, 0.0)  # rad
    alpha_fast: float = num(0.1, 0.0, 1.0)
    alpha_slow: float = num(0.001, 0.0, 1.0)


@dataclass
class ScanMatchConfig:
    """``--mode scan``: lidar-only global relocalization by matching a window's submap against
    the whole map (branch and bound, :mod:`vprtool.core.globalmatch`)."""

    # s of scans from --start when there is neither a spin nor --end
    window_s: float = num(10.0, 0.0, open_lo=True)
    max_travel_m: float = num(5.0, 0.0)  # drift cap: odometry path (m) from the reference scan fused
    max_rotation_deg: float = num(720.0, 0.0)  # drift cap: odometry rotation (deg) from the reference scan
    max_range: float = num(12.0, 0.0, open_lo=True)  # m: longer beams are left out of the submap
    voxel: float = num(0.1, 0.0, open_lo=True)  # m: submap downsampling cell
    max_points: int = num(200, 1)  # submap points matched at most (evenly spread by bearing)
    resolution: float = num(0.1, 0.0, open_lo=True)  # m: search lattice (a whole multiple of the map's cell)
    yaw_step_deg: float = num(1.0, 0.0, open_lo=True)  # deg between searched yaws
    depth: int = num(6, 0, 12)  # pyramid levels: top blocks of 2^depth lattice cells
    keep: int = num(5, 1)  # distinct candidates kept (K)
    window: float = num(0.1, 0.0)  # every lattice pose within this score of the best is considered
    # best fit below this: failed (sim spins: right answers fit >= 0.516)
    min_fit: float = num(0.45, 0.0, 1.0)
    # a rival within this fit of the best: ambiguous (sim: wrong bests led by <= 0.011)
    margin: float = num(0.03, 0.0)
    # candidates closer (and within min_separation_deg) are one place
    min_separation_m: float = num(1.0, 0.0, open_lo=True)
    min_separation_deg: float = num(30.0, 0.0, 180.0)
    track_max_scans: int = num(40, 0)  # window scans after the submap that re-score the candidates (0: off)
    track_min_step_m: float = num(0.2, 0.0)  # m of odometry between two tracked scans
    # an answer whose beams a rival explains better (outcome.scan_lead, fit_trade): ambiguous
    beam_veto: bool = True
    # an answer a rival fits within scanmatch.margin over the scan points on mapped cells: ambiguous
    mapped_veto: bool = True


@dataclass
class SimConfig:
    world: str = "lab"
    trials: int = num(10, 1)
    env: SimEnv = "both"  # static | dynamic | both
    format: BagFormat = "mcap"  # mcap | sqlite3 | ros1
    image_width: int = num(160, 8, 4096)
    image_height: int = num(120, 8, 4096)
    camera_rate_hz: float = num(2.5, 0.0, open_lo=True)  # trial camera rate (mapping runs use 5 Hz)
    gt_format: GtFormat = "timestamped"  # timestamped | vicon-tracker
    odom_alphas: list[float] = field(default_factory=lambda: [0.02, 0.02, 0.02, 0.02])
    raw_images: bool = False  # also write raw sensor_msgs/Image next to the JPEGs
    mapping_spacing: float | None = None  # m between mapping-tour waypoints (None: the world's own)
    mapping_spin_every: int | None = None  # a 360-degree turn at every k-th waypoint (0: never)
    profile: str = "default"  # default | nav2 (TurtleBot/Nav2 frames, topics, mounts) | nav2-flipped


@dataclass
class TopicsConfig:
    """Topic of each sensor role, for every command that reads a bag; None = auto-detect by type.

    CLI: ``--scan-topic``, ``--odom-topic`` (a topic, or ``tf`` for TF odom→base), ``--image-topic``.
    """

    scan: str | None = None  # sensor_msgs/LaserScan
    odom: str | None = None  # nav_msgs/Odometry, or "tf": TF odom→base (auto when the bag has none)
    image: str | None = None  # sensor_msgs/Image or CompressedImage


@dataclass
class FramesConfig:
    """Frame names (None = from the message headers / TF tree) and hand-given sensor mounts.

    ``laser_pose`` / ``camera_pose``: ``"x,y,yaw"`` (m, m, rad) of the sensor in the base frame,
    used instead of TF (for bags without the mount in ``/tf_static``). ``time_source``:
    ``header`` (message header stamps count) or ``receive`` (the bag's record times).
    CLI: ``--base-frame``; the rest with ``--set frames.KEY=VALUE``.
    """

    map: str | None = None  # None: "map"
    odom: str | None = None  # None: the odometry's header frame, else "odom"
    base: str | None = None  # None: the odometry's child frame, else the TF root below odom
    laser: str | None = None  # None: the scans' header frame
    camera: str | None = None  # None: the images' header frame
    laser_pose: str | None = None
    camera_pose: str | None = None
    time_source: str = "header"  # header | receive


@dataclass
class Config:
    database: DatabaseConfig = field(default_factory=DatabaseConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    query: QueryConfig = field(default_factory=QueryConfig)
    retrieval: RetrievalConfig = field(default_factory=RetrievalConfig)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    outcome: OutcomeConfig = field(default_factory=OutcomeConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)
    scanmatch: ScanMatchConfig = field(default_factory=ScanMatchConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    topics: TopicsConfig = field(default_factory=TopicsConfig)
    frames: FramesConfig = field(default_factory=FramesConfig)
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check/convert ``value`` to the annotated type ``tp``; raise ConfigError otherwise."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value in allowed:
            return value
        raise ConfigError(f"{where} must be one of {', '.join(map(str, allowed))}, not {value!r}")
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{where}: invalid value {value!r}")
    if origin is list:
        (inner,) = typing.get_args(tp) or (Any,)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        return [_coerce(v, inner, f"{where}[{i}]") for i, v in enumerate(value)]
    if tp is Any:
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected an integer, got {value!r}")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            # YAML 1.1 reads 1e-6 (no dot) as a string; it is plainly a number.
            try:
                return float(value)
            except ValueError:
                pass
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{where}: expected a string, got {value!r}")
    raise ConfigError(f"{where}: unsupported type {tp}")


def _apply(obj: Any, data: dict[str, Any], where: str) -> None:
    hints = typing.get_type_hints(type(obj))
    names = {f.name for f in dataclasses.fields(obj)}
    for key, value in data.items():
        if key not in names:
            known = ", ".join(sorted(names))
            raise ConfigError(f"unknown config key '{where}{key}' (known keys: {known})")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"config section '{where}{key}' must be a mapping, got {value!r}")
            _apply(current, value, f"{where}{key}.")
        else:
            setattr(obj, key, _coerce(value, hints[key], f"{where}{key}"))


def resolve_config_path(name_or_path: str | Path) -> Path:
    """A path, or a bare name of a file in ``configs/`` (``thesis`` → ``configs/thesis.yaml``)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    cand = CONFIG_DIR / f"{name_or_path}.yaml"
    if cand.exists():
        return cand
    names = sorted(q.stem for q in CONFIG_DIR.glob("*.yaml")) if CONFIG_DIR.exists() else []
    raise ConfigError(f"config '{name_or_path}' not found: give a YAML path or one of {names}")


def parse_override(item: str) -> tuple[list[str], Any]:
    """Parse ``section.key=value`` (value is YAML: numbers, true/false, lists, null)."""
    if "=" not in item:
        raise ConfigError(f"--set '{item}' must look like section.key=value, e.g. filter.particles=2000")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set '{item}' has an empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() != "" else ""
    except yaml.YAMLError:
        value = raw
    return key.split("."), value


def load_config(
    path: str | Path | None = None,
    overrides: list[str] | None = None,
    base: Config | None = None,
    values: dict[str, Any] | None = None,
) -> Config:
    """Build the effective config: defaults → YAML file → ``--set`` overrides → ``values``
    (typed ``{"section.key": value}``, e.g. from CLI flags; None values are skipped), then
    check every range. Every layer goes through the same typed, checked assignment."""
    cfg = base if base is not None else Config()
    if path is not None:
        p = resolve_config_path(path)
        from vprtool.io.files import require_regular

        require_regular(p, "config file", ConfigError)
        try:
            data = yaml.safe_load(p.read_text()) or {}
        except UnicodeDecodeError:
            raise ConfigError(f"config file {p} is not UTF-8 text; give a YAML config file") from None
        except yaml.YAMLError as e:
            raise ConfigError(f"config file {p} is not valid YAML: {str(e).splitlines()[0]}") from None
        except OSError as e:
            raise ConfigError(f"cannot read config file {p}: {e.strerror}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"config file {p} must hold a mapping of sections")
        _apply(cfg, data, "")
    items = [parse_override(item) for item in overrides or []]
    items += [(k.split("."), v) for k, v in (values or {}).items() if v is not None]
    for keys, value in items:
        nested: Any = value
        for k in reversed(keys):
            nested = {k: nested}
        _apply(cfg, nested, "")
    check_ranges(cfg)
    return cfg


def _range_text(lo: float | None, hi: float | None, open_lo: bool) -> str:
    if hi is None:
        return f"{'>' if open_lo else '>='} {lo:g}"
    if lo is None:
        return f"<= {hi:g}"
    return f"in {'(' if open_lo else '['}{lo:g}, {hi:g}]"


def check_ranges(cfg: Config) -> None:
    """Raise ConfigError (naming the key, the value and the allowed range) when a numeric
    key lies outside the range its field declares (:func:`num`), or a pair of keys
    contradicts itself. Named choices are checked as they are assigned (``Literal`` types)."""
    for sec in dataclasses.fields(cfg):
        section = getattr(cfg, sec.name)
        if not dataclasses.is_dataclass(section):
            continue
        for f in dataclasses.fields(section):
            spec = f.metadata.get("range")
            value = getattr(section, f.name)
            if spec is None or value is None:
                continue
            lo, hi, open_lo = spec
            bad = (lo is not None and (value <= lo if open_lo else value < lo)) or (
                hi is not None and value > hi
            )
            if bad or (isinstance(value, float) and not math.isfinite(value)):
                raise ConfigError(
                    f"{sec.name}.{f.name} = {value!r} is out of range: it must be {_range_text(lo, hi, open_lo)}"
                )
    for key, alphas in (("filter.alphas", cfg.filter.alphas), ("sim.odom_alphas", cfg.sim.odom_alphas)):
        if len(alphas) != 4 or any(not math.isfinite(a) or a < 0 for a in alphas):
            raise ConfigError(f"{key} = {alphas!r}: it must be four numbers >= 0 (alpha1..alpha4)")
    fc = cfg.filter
    if fc.kld and fc.min_particles > fc.max_particles:
        raise ConfigError(
            f"filter.min_particles ({fc.min_particles}) is above filter.max_particles ({fc.max_particles})"
        )
    if cfg.sim.mapping_spacing is not None and cfg.sim.mapping_spacing <= 0:
        raise ConfigError(
            f"sim.mapping_spacing = {cfg.sim.mapping_spacing!r} is out of range: it must be > 0"
        )
    if cfg.sim.mapping_spin_every is not None and cfg.sim.mapping_spin_every < 0:
        raise ConfigError(
            f"sim.mapping_spin_every = {cfg.sim.mapping_spin_every!r} is out of range: it must be >= 0"
        )
    if cfg.retrieval.whiten_dim is not None and cfg.retrieval.whiten_dim < 1:
        raise ConfigError(
            f"retrieval.whiten_dim = {cfg.retrieval.whiten_dim!r} is out of range: it must be >= 1 (or null: all)"
        )
    sm = cfg.scanmatch
    if sm.window < sm.margin:
        raise ConfigError(
            f"scanmatch.window ({sm.window}) must be >= scanmatch.margin ({sm.margin}): "
            "the search must see every rival the decision could count"
        )
    if cfg.detect.threshold is not None and not math.isfinite(cfg.detect.threshold):
        raise ConfigError(f"detect.threshold = {cfg.detect.threshold!r} must be a finite number")


def section_kwargs(
    func: typing.Callable[..., Any], section: Any, renames: dict[str, str] | None = None
) -> dict[str, Any]:
    """The keyword arguments of ``func`` that a config section holds, by name (``renames``:
    section key -> argument name where they differ); lists become tuples. Sections map onto
    the constructors and functions they configure this way, so a key added to both reaches
    the code without a hand-written copy that could forget it."""
    params = inspect.signature(func).parameters
    out: dict[str, Any] = {}
    for f in dataclasses.fields(section):
        name = (renames or {}).get(f.name, f.name)
        if name in params:
            value = getattr(section, f.name)
            out[name] = tuple(value) if isinstance(value, list) else value
    return out


def config_to_yaml(cfg: Config) -> str:
    return yaml.safe_dump(cfg.to_dict(), sort_keys=False)


def write_effective_config(cfg: Config, out_dir: Path) -> Path:
    """Write ``config.yaml`` (the effective config) atomically into ``out_dir``."""
    from vprtool.io.files import atomic_write_text

    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / "config.yaml"
    atomic_write_text(target, config_to_yaml(cfg))
    return target
