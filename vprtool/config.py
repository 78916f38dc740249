"""Typed, layered configuration.

Defaults in code are the thesis parameters unless noted; ``configs/default.yaml`` holds the
best settings and ``configs/thesis.yaml`` the thesis' own. Layers: code defaults → YAML file
(``--config``; a bare name like ``thesis`` means ``configs/thesis.yaml``) → ``--set
section.key=value`` overrides. Unknown sections or keys are errors. Every run writes its
effective config (``config.yaml``) into its output folder.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from vprtool.errors import ConfigError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


@dataclass
class DatabaseConfig:
    """build-db: extraction and sparsification."""

    image_topic: str | None = None  # auto-detected by type when None
    pose_source: str = "tf"  # "tf" or a pose topic (PoseStamped, PoseWithCovarianceStamped, Odometry)
    map_frame: str = "map"
    base_frame: str = "base_link"
    rate_hz: float = 5.0  # at most this many images per second are considered
    pose_tolerance_s: float = 0.2  # an image without a pose within this time is skipped
    min_dist: float = 0.15  # metres (thesis)
    min_yaw_deg: float = 10.0  # degrees (thesis)


@dataclass
class ModelConfig:
    """Descriptor backbone."""

    backbone: str = (
        "resnet50"  # thesis; needs ImageNet weights (see README); default.yaml: efficientnet-lite0
    )
    weights: str | None = None  # a weights file; None = the backbone's own offline/cached source
    device: str = "auto"  # auto | cpu | cuda
    batch_size: int = 16
    dtype: str = "float32"  # descriptor storage: float32 | float16


@dataclass
class QueryConfig:
    """relocalize: choice of query images during the in-place spin."""

    image_topic: str | None = None
    rate_hz: float = 2.5  # thesis: 18 images per 2*pi turn at 1 rad/s
    spin_min_rate: float = 0.3  # rad/s: odometry yaw rate that counts as spinning
    spin_max_speed: float = 0.1  # m/s: odometry translation allowed while spinning (drift, wheel slip)
    start_s: float | None = None
    end_s: float | None = None


@dataclass
class RetrievalConfig:
    metric: str = "euclidean"  # euclidean (thesis) | cosine
    top_n: int = 5


@dataclass
class ClusterConfig:
    eps: float = 0.9  # metres (thesis code)
    min_samples: int = 15
    lower_min_samples: bool = True  # thesis fallback: lower min_samples until a cluster exists
    mode: str = "thesis"  # thesis | default (votes, yaw from rotation, top-K hypotheses, scan check)
    top_k: int = 1  # clusters used to seed the filter
    scan_check: bool = False  # default mode: search each cluster's area with the scan, then refine
    scan_margin: float = 1.0  # m around a cluster's matched positions searched by the scan check
    scan_keep: float = 0.8  # hypotheses scoring under this share of the best seed no particles
    scan_accept: float = 0.9  # best cluster scores less: also search around every match (fallback)
    scan_fallback: bool = False


@dataclass
class FilterConfig:
    """AMCL-like particle filter (Nav2 defaults unless noted)."""

    particles: int = 1000  # thesis: min_particles = 1000
    kld: bool = False
    min_particles: int = 500
    max_particles: int = 2000
    pf_err: float = 0.05
    pf_z: float = 0.99
    alphas: list[float] = field(default_factory=lambda: [0.2, 0.2, 0.2, 0.2])
    z_hit: float = 0.5
    z_rand: float = 0.5
    sigma_hit: float = 0.2
    laser_max_range: float = 12.0
    likelihood_max_dist: float = 2.0
    beams: int = 60
    deskew: bool = False  # undo the scan's rotation during its 0.18 s sweep with odometry
    likelihood_scale: float = 1.0  # exponent on the scan likelihood; < 1 tempers correlated beams
    update_min_d: float = 0.05  # thesis: 0.05 m
    update_min_a: float = 0.05  # thesis: 0.05 rad
    resample_ess: float = 0.5  # resample when ESS < this fraction of N
    init_sigma_xy: float = 0.5  # m, Gaussian around each VPR hypothesis
    init_sigma_yaw: float = math.pi  # rad; the thesis could not estimate yaw
    converge_score: float = 0.85  # thesis threshold on the convergence score
    score_model: str = "field"  # field | occlusion (beams stopped short by people are excused)
    score_max_occluded: float = 0.35  # occlusion: at most this share of the beams is excused
    score_short_margin: float = 0.3  # occlusion: m a beam must end short of the map to be excused
    beam_skip: bool = False  # Nav2 AMCL do_beamskip: beams most particles cannot explain are skipped
    beam_skip_distance: float = 0.5  # m
    beam_skip_threshold: float = 0.3
    beam_skip_error_threshold: float = 0.9
    beam_skip_max_spread: float = 1.0  # m: skip only while the cloud is one hypothesis (0: always)
    score_trim: float = 0.0  # share of worst-fitting beams left out of the score (people, moved furniture)
    converge_updates: int = 1  # consecutive updates the rule must hold (thesis: the first one)
    init_uniform_fraction: float = 0.0  # share of particles spread uniformly beside the VPR seeds
    recovery_after_s: float = 0.0  # not converged this long after (re)seeding: respread a share (0 = off)
    recovery_fraction: float = 0.5  # share of the lightest particles respread uniformly on recovery
    converge_spread: float = 0.3  # m, particle spread (std of positions) bound
    time_limit_s: float = 30.0  # give up after this much bag time


@dataclass
class EvalConfig:
    success_dist: float = 0.5  # m
    success_yaw_deg: float = 15.0  # deg
    gt_tolerance_s: float = 0.05  # refuse to extrapolate ground truth beyond this


@dataclass
class DetectConfig:
    detector: str = "max-weight"  # max-weight (thesis) | scan-fit | entropy | wfast-wslow
    threshold: float | None = None  # None = the detector's own default
    min_duration_s: float = 0.5
    init_sigma_xy: float = 0.1  # m, tracking filter seeded around the known initial pose
    init_sigma_yaw: float = 0.1  # rad
    alpha_fast: float = 0.1
    alpha_slow: float = 0.001


@dataclass
class ScanMatchConfig:
    """``--mode scan``: lidar-only global relocalization by matching a window's submap against
    the whole map (branch and bound, :mod:`vprtool.core.globalmatch`)."""

    window_s: float = 10.0  # s of scans from --start when there is neither a spin nor --end
    max_travel_m: float = 5.0  # drift cap: odometry path (m) from the reference scan fused
    max_rotation_deg: float = 720.0  # drift cap: odometry rotation (deg) from the reference scan
    max_range: float = 12.0  # m: longer beams are left out of the submap
    voxel: float = 0.1  # m: submap downsampling cell
    max_points: int = 200  # submap points matched at most (evenly spread by bearing)
    resolution: float = 0.1  # m: search lattice (a whole multiple of the map's cell)
    yaw_step_deg: float = 1.0  # deg between searched yaws
    depth: int = 6  # pyramid levels: top blocks of 2^depth lattice cells
    keep: int = 5  # distinct candidates kept (K)
    window: float = 0.1  # every lattice pose within this score of the best is considered
    min_fit: float = 0.45  # best fit below this: failed (sim spins: right answers fit >= 0.516)
    margin: float = 0.03  # a rival within this fit of the best: ambiguous (sim: wrong bests led by <= 0.011)
    min_separation_m: float = 1.0  # candidates closer (and within min_separation_deg) are one place
    min_separation_deg: float = 30.0
    track_max_scans: int = 40  # window scans after the submap that re-score the candidates (0: off)
    track_min_step_m: float = 0.2  # m of odometry between two tracked scans


@dataclass
class SimConfig:
    world: str = "lab"
    trials: int = 10
    env: str = "both"  # static | dynamic | both
    format: str = "mcap"  # mcap | sqlite3 | ros1
    image_width: int = 160
    image_height: int = 120
    camera_rate_hz: float = 2.5  # trial camera rate (mapping runs use 5 Hz)
    gt_format: str = "timestamped"  # timestamped | vicon-tracker
    odom_alphas: list[float] = field(default_factory=lambda: [0.02, 0.02, 0.02, 0.02])
    raw_images: bool = False  # also write raw sensor_msgs/Image next to the JPEGs
    mapping_spacing: float | None = None  # m between mapping-tour waypoints (None: the world's own)
    mapping_spin_every: int | None = None  # a 360-degree turn at every k-th waypoint (0: never)


@dataclass
class Config:
    database: DatabaseConfig = field(default_factory=DatabaseConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    query: QueryConfig = field(default_factory=QueryConfig)
    retrieval: RetrievalConfig = field(default_factory=RetrievalConfig)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)
    scanmatch: ScanMatchConfig = field(default_factory=ScanMatchConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check/convert ``value`` to the annotated type ``tp``; raise ConfigError otherwise."""
    origin = typing.get_origin(tp)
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
    path: str | Path | None = None, overrides: list[str] | None = None, base: Config | None = None
) -> Config:
    """Build the effective config: defaults → YAML file → ``--set`` overrides."""
    cfg = base if base is not None else Config()
    if path is not None:
        p = resolve_config_path(path)
        try:
            data = yaml.safe_load(p.read_text()) or {}
        except yaml.YAMLError as e:
            raise ConfigError(f"config file {p} is not valid YAML: {str(e).splitlines()[0]}") from None
        except OSError as e:
            raise ConfigError(f"cannot read config file {p}: {e.strerror}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"config file {p} must hold a mapping of sections")
        _apply(cfg, data, "")
    for item in overrides or []:
        keys, value = parse_override(item)
        nested: Any = value
        for k in reversed(keys):
            nested = {k: nested}
        _apply(cfg, nested, "")
    check_choices(cfg)
    return cfg


# Keys whose value is one of a few names; checked once the config is complete, so a typo is
# an error up front rather than a fallback or a failure half-way through a run. (The
# backbone and the simulated world are checked where they are looked up: their lists grow.)
CHOICES: dict[tuple[str, str], tuple[str, ...]] = {
    ("model", "dtype"): ("float32", "float16"),
    ("retrieval", "metric"): ("euclidean", "cosine"),
    ("cluster", "mode"): ("thesis", "default"),
    ("filter", "score_model"): ("field", "occlusion"),
    ("detect", "detector"): ("max-weight", "scan-fit", "entropy", "wfast-wslow"),
    ("sim", "env"): ("static", "dynamic", "both"),
    ("sim", "format"): ("mcap", "sqlite3", "ros1"),
    ("sim", "gt_format"): ("timestamped", "vicon-tracker"),
}


def check_choices(cfg: Config) -> None:
    """Raise ConfigError when a named-choice key holds something else (see ``CHOICES``)."""
    for (section, key), allowed in CHOICES.items():
        value = getattr(getattr(cfg, section), key)
        if value not in allowed:
            raise ConfigError(f"{section}.{key} must be one of {', '.join(allowed)}, not {value!r}")


def config_to_yaml(cfg: Config) -> str:
    return yaml.safe_dump(cfg.to_dict(), sort_keys=False)


def write_effective_config(cfg: Config, out_dir: Path) -> Path:
    """Write ``config.yaml`` (the effective config) atomically into ``out_dir``."""
    from vprtool.io.files import atomic_write_text

    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / "config.yaml"
    atomic_write_text(target, config_to_yaml(cfg))
    return target
