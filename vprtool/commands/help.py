"""Readable ``--help``: every parameter gets a metavar (``BAG``, ``DIR``, ``TOPIC|tf`` ... rather than
typer's ``<list[Path]>``), and the options that take their default from the config show the
effective one (from ``configs/default.yaml``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import typer
from typer.core import TyperArgument, TyperCommand

# Metavars by parameter name (typer's own read like code: <list[Path]>); the rest by type.
_METAVARS: dict[str, str] = {
    "bags": "BAG", "bag": "BAG", "out_dir": "DIR", "map_yaml": "MAP", "db": "DB", "config": "FILE|NAME",
    "sets": "KEY=VALUE", "seed": "N", "world": "NAME|MAP", "trials": "N", "env": "ENV", "fmt": "FORMAT",
    "image_size": "WxH", "camera_rate": "HZ", "gt_format": "FORMAT", "profile": "NAME", "scenario": "NAME",
    "scan_topic": "TOPIC", "odom_topic": "TOPIC|tf", "image_topic": "TOPIC", "base_frame": "FRAME",
    "map_frame": "FRAME", "pose_source": "tf|TOPIC", "rate": "HZ", "min_dist": "M", "min_yaw_deg": "DEG",
    "backbone": "NAME", "weights": "FILE", "device": "DEVICE", "batch_size": "N", "mode": "MODE",
    "start": "S", "end": "S", "after_event": "EVENTS", "run_dirs": "RUN", "gt": "GT",
    "calibration": "FILE", "calibrate": "GT", "calibrate_bag": "BAG", "success_dist": "M",
    "success_yaw_deg": "DEG", "gt_start": "S", "rotation": "NAME", "samples": "DIR", "simulate": "N",
    "initial_pose": "X,Y,YAW", "detector": "NAME", "threshold": "X", "truth": "T1,T2,...", "log": "LOG",
    "fov_deg": "DEG", "odom_noise": "A1,A2,A3,A4", "resolution": "M", "scan_rate": "HZ", "out_png": "PNG",
}  # fmt: skip
_BY_TYPE: dict[Any, str] = {Path: "PATH", int: "N", float: "X", str: "TEXT"}
# Options whose default comes from the config: (command, parameter) -> config key.
_CONFIG_DEFAULTS: dict[tuple[str, str], str] = {
    ("sim", "world"): "sim.world", ("sim", "trials"): "sim.trials", ("sim", "env"): "sim.env",
    ("sim", "fmt"): "sim.format", ("sim", "camera_rate"): "sim.camera_rate_hz",
    ("sim", "gt_format"): "sim.gt_format", ("sim", "profile"): "sim.profile",
    ("build-db", "pose_source"): "database.pose_source", ("build-db", "rate"): "database.rate_hz",
    ("build-db", "min_dist"): "database.min_dist", ("build-db", "min_yaw_deg"): "database.min_yaw_deg",
    ("build-db", "backbone"): "model.backbone", ("build-db", "device"): "model.device",
    ("build-db", "batch_size"): "model.batch_size", ("evaluate", "success_dist"): "eval.success_dist",
    ("evaluate", "success_yaw_deg"): "eval.success_yaw_deg", ("detect", "detector"): "detect.detector",
}  # fmt: skip


def _config_value(cfg: Any, key: str) -> Any:
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


class _ReadableCommand(TyperCommand):
    """A command whose arguments show their metavar only (typer adds ``<list[Path]>``)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        for p in self.params:
            if isinstance(p, TyperArgument) and p.metavar:
                p.display_type_rich = lambda ctx: None  # type: ignore[method-assign]


def polish_help(apps: Sequence[typer.Typer]) -> None:
    """Give every parameter a readable metavar and show the effective default (from
    configs/default.yaml) of the options that take theirs from the config."""
    import typing

    from typer.models import ParameterInfo

    try:
        from vprtool.config import load_config

        defaults: Any = load_config("default")
    except Exception:  # a broken default.yaml must not break --help; its error shows on use
        defaults = None
    for typer_app in apps:
        for cmd in typer_app.registered_commands:
            cb = cmd.callback
            if cb is None:
                continue
            name = cmd.name or cb.__name__
            if cmd.cls in (None, TyperCommand):
                cmd.cls = _ReadableCommand
            # Evaluated once and stored back: the string annotations (``from __future__ import
            # annotations``) would otherwise give typer fresh, unpolished parameter infos.
            hints = typing.get_type_hints(cb, include_extras=True)
            cb.__annotations__ = hints
            for pname, hint in hints.items():
                args = typing.get_args(hint)
                infos = [a for a in args[1:] if isinstance(a, ParameterInfo)]
                if not infos:
                    continue
                info = infos[0]
                if info.metavar is None:
                    base = [t for t in typing.get_args(args[0]) if t is not type(None)] or [args[0]]
                    inner = typing.get_args(base[0]) or base
                    info.metavar = _METAVARS.get(pname, _BY_TYPE.get(inner[0], "VALUE"))
                if pname == "seed" and defaults is not None and info.help and "[default" not in info.help:
                    info.help += f"  [default: {defaults.seed}, config seed]"
                key = _CONFIG_DEFAULTS.get((name, pname))
                if key and defaults is not None and info.help and "[default" not in info.help:
                    info.help += f"  [default: {_config_value(defaults, key)}, config {key}]"
                if (name, pname) == ("sim", "image_size") and defaults is not None and info.help:
                    sc = defaults.sim
                    info.help += f"  [default: {sc.image_width}x{sc.image_height}, config sim.image_*]"
