"""The simulator's ``manifest.json``: the data set ``vprtool sim`` wrote, paths relative to it.

Keys (design.md): ``world``, ``seed``, ``map`` (path of map.yaml), ``mapping`` (``{name, bag,
gt}``), ``trials`` (``{name, env, bag, gt, kidnap_pose: {x, y, yaw}, kidnap_time_s}`` and
more). Poses in ``map``, metres/radians; times in seconds from the run's bag start. Optional
keys that are None are not written, so a hand-made minimal manifest reads and writes back
unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vprtool.errors import RunError, VprError
from vprtool.io.files import atomic_write_json
from vprtool.io.runs._json import (
    JsonObject,
    extra_keys,
    jsonable,
    load_json,
    opt_int,
    opt_num,
    opt_str,
    pose_json,
    read_pose,
)

MANIFEST_FILE = "manifest.json"
_FIX = "pass the manifest.json written by vprtool sim"


@dataclass(frozen=True)
class ManifestRun:
    """A recorded run of the data set (the mapping run, or a trial): its bag and ground truth
    (paths relative to the manifest), duration (s) and camera rate (Hz)."""

    name: str
    bag: str | None = None
    gt: str | None = None
    duration_s: float | None = None
    camera_rate_hz: float | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ManifestTrial(ManifestRun):
    """A kidnap trial: ``env`` static | dynamic, ``kidnap_pose`` (x, y, yaw) in ``map`` at
    ``kidnap_time_s``, ``position`` the kidnap position it shares with its other-env twin,
    the spin window (s), and the dynamic world's ``people`` and ``light_gain``."""

    env: str | None = None
    kidnap_pose: tuple[float, float, float] | None = None
    kidnap_time_s: float | None = None
    position: int | str | None = None
    spin_start_s: float | None = None
    spin_end_s: float | None = None
    people: int | None = None
    light_gain: float | None = None


@dataclass(frozen=True)
class Manifest:
    """A simulator ``manifest.json``; ``path`` is where it was read from (not written).

    ``topics``, ``frames`` and ``sim`` (the effective simulator config) are JSON objects.
    """

    trials: Sequence[ManifestTrial]
    world: str | None = None
    seed: int | None = None
    map: str | None = None
    mapping: ManifestRun | None = None
    format_version: int | None = None
    bag_format: str | None = None
    gt_format: str | None = None
    gt_frame: str | None = None
    start_time_ns: int | None = None
    topics: JsonObject | None = None
    frames: JsonObject | None = None
    sim: JsonObject | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)
    path: Path | None = field(default=None, compare=False)

    def resolve(self, rel: str) -> Path:
        """A path of the manifest (relative to its folder) as a path to open."""
        return (self.path.parent if self.path is not None else Path(".")) / rel


_RUN_KEYS = ("name", "bag", "gt", "duration_s", "camera_rate_hz")
_TRIAL_KEYS = (
    "name", "env", "bag", "gt", "kidnap_pose", "kidnap_time_s", "position", "spin_start_s",
    "spin_end_s", "duration_s", "camera_rate_hz", "people", "light_gain",
)  # fmt: skip
_TOP_KEYS = (
    "format_version", "world", "seed", "map", "mapping", "trials", "bag_format", "gt_format",
    "gt_frame", "start_time_ns", "topics", "frames", "sim",
)  # fmt: skip


def _compact(d: Mapping[str, Any], extra: Mapping[str, Any]) -> JsonObject:
    out = {k: v for k, v in d.items() if v is not None}
    out.update({k: v for k, v in extra.items() if k not in out})
    return out


def manifest_to_json(m: Manifest) -> JsonObject:
    """The JSON object :func:`write_manifest` writes (None fields left out)."""

    def run(r: ManifestRun) -> JsonObject:
        return _compact({k: getattr(r, k) for k in _RUN_KEYS}, r.extra)

    def trial(t: ManifestTrial) -> JsonObject:
        d = {k: getattr(t, k) for k in _TRIAL_KEYS}
        d["kidnap_pose"] = pose_json(t.kidnap_pose)
        return _compact(d, t.extra)

    d = {k: getattr(m, k) for k in _TOP_KEYS}
    d["mapping"] = None if m.mapping is None else run(m.mapping)
    d["trials"] = [trial(t) for t in m.trials]
    return jsonable(_compact(d, m.extra))  # type: ignore[no-any-return]


def write_manifest(path: Path, m: Manifest) -> Path:
    """Write ``manifest.json`` atomically; ``path`` is the file or the data-set folder."""
    p = Path(path)
    p = p / MANIFEST_FILE if p.suffix != ".json" else p
    atomic_write_json(p, manifest_to_json(m))
    return p


def _trial(t: Any, i: int, path: Path, require: Sequence[str], error: type[VprError]) -> ManifestTrial:
    where = f"{path}: trials[{i}]"
    if not isinstance(t, dict) or "name" not in t or any(not t.get(k) for k in require):
        need = ", ".join(f"'{k}'" for k in ("name", *require))
        raise error(f"{where} needs {need}; {_FIX}")
    kp = t.get("kidnap_pose")
    pose = None
    if kp is not None:
        if not isinstance(kp, dict):
            raise error(f"{where}.kidnap_pose must be {{x, y, yaw}}; {_FIX}")
        pose = read_pose(kp, f"{where}.kidnap_pose", _FIX, error)
    pos = t.get("position")

    def opt(k: str) -> float | None:
        return opt_num(t.get(k), f"{where}.{k}", _FIX, error)

    return ManifestTrial(
        name=str(t["name"]),
        env=opt_str(t.get("env")),
        bag=opt_str(t.get("bag")),
        gt=opt_str(t.get("gt")),
        kidnap_pose=pose,
        kidnap_time_s=opt("kidnap_time_s"),
        position=pos if isinstance(pos, (int, str)) and not isinstance(pos, bool) else opt_str(pos),
        spin_start_s=opt("spin_start_s"),
        spin_end_s=opt("spin_end_s"),
        duration_s=opt("duration_s"),
        camera_rate_hz=opt("camera_rate_hz"),
        people=opt_int(t.get("people"), f"{where}.people", _FIX, error),
        light_gain=opt("light_gain"),
        extra=extra_keys(t, _TRIAL_KEYS),
    )


def _mapping(v: Any, path: Path, error: type[VprError]) -> ManifestRun | None:
    if not isinstance(v, dict):
        return None
    return ManifestRun(
        name=str(v.get("name") or "mapping"),
        bag=opt_str(v.get("bag")),
        gt=opt_str(v.get("gt")),
        duration_s=opt_num(v.get("duration_s"), f"{path}: mapping.duration_s", _FIX, error),
        camera_rate_hz=opt_num(v.get("camera_rate_hz"), f"{path}: mapping.camera_rate_hz", _FIX, error),
        extra=extra_keys(v, _RUN_KEYS),
    )


def _obj(v: Any) -> JsonObject | None:
    return v if isinstance(v, dict) else None


def read_manifest(path: Path, require: Sequence[str] = (), error: type[VprError] = RunError) -> Manifest:
    """Read a simulator ``manifest.json`` (the file, or a folder holding one).

    ``require``: trial keys the caller needs (``bag`` to relocalize, ``gt`` to evaluate);
    every trial must have a ``name``. Raises ``error`` (the caller's area: RunError for
    relocalize, GroundTruthError for evaluate) with one line naming the file and the key.
    """
    p = Path(path)
    p = p / MANIFEST_FILE if p.is_dir() else p
    d = load_json(p, "a simulator manifest", _FIX, error)
    trials = d.get("trials")
    if not isinstance(trials, list):
        raise error(f"{p} is not a simulator manifest (no 'trials' list); {_FIX}")
    return Manifest(
        trials=tuple(_trial(t, i, p, require, error) for i, t in enumerate(trials)),
        world=opt_str(d.get("world")),
        seed=opt_int(d.get("seed"), f"{p}: seed", _FIX, error),
        map=opt_str(d.get("map")),
        mapping=_mapping(d.get("mapping"), p, error),
        format_version=opt_int(d.get("format_version"), f"{p}: format_version", _FIX, error),
        bag_format=opt_str(d.get("bag_format")),
        gt_format=opt_str(d.get("gt_format")),
        gt_frame=opt_str(d.get("gt_frame")),
        start_time_ns=opt_int(d.get("start_time_ns"), f"{p}: start_time_ns", _FIX, error),
        topics=_obj(d.get("topics")),
        frames=_obj(d.get("frames")),
        sim=_obj(d.get("sim")),
        extra=extra_keys(d, _TOP_KEYS),
        path=p,
    )
