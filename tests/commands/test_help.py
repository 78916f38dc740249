"""Readable --help (vprtool.commands.help): metavars and the config's defaults on every command."""

from __future__ import annotations

import typing

from typer.models import ParameterInfo

from vprtool.cli import app
from vprtool.config import load_config


def _infos(cb: typing.Callable[..., object]) -> dict[str, ParameterInfo]:
    hints = typing.get_type_hints(cb, include_extras=True)
    out = {}
    for name, hint in hints.items():
        infos = [a for a in typing.get_args(hint)[1:] if isinstance(a, ParameterInfo)]
        if infos:
            out[name] = infos[0]
    return out


def test_every_parameter_has_a_readable_metavar_and_config_defaults_show() -> None:
    cmds = {c.name: c.callback for c in app.registered_commands}
    for name, cb in cmds.items():
        assert cb is not None
        for pname, info in _infos(cb).items():
            assert info.metavar and "[" not in info.metavar and "<" not in info.metavar, (name, pname)
    reloc = _infos(cmds["relocalize"])
    assert reloc["bags"].metavar == "BAG" and reloc["odom_topic"].metavar == "TOPIC|tf"
    seed = load_config("default").seed
    assert reloc["seed"].help is not None and f"[default: {seed}, config seed]" in reloc["seed"].help
    backbone = _infos(cmds["build-db"])["backbone"].help
    assert backbone is not None and "config model.backbone]" in backbone
