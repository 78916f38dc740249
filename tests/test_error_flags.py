"""Every ``--flag`` that vprtool's messages and hints name exists in the CLI."""

from __future__ import annotations

import ast
import re
from pathlib import Path
from typing import Any

import pytest
import typer

from vprtool.cli import app

SRC = Path(__file__).resolve().parent.parent / "vprtool"
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9]*(?:-[a-z0-9]+)*")


def _cli_flags() -> set[str]:
    flags: set[str] = set()

    def walk(cmd: Any) -> None:
        for p in cmd.params:
            flags.update(o for o in (*p.opts, *p.secondary_opts) if o.startswith("--"))
        for sub in getattr(cmd, "commands", {}).values():
            walk(sub)

    walk(typer.main.get_command(app))
    return flags | {"--help"}  # click adds -h/--help itself


def _message_flags() -> dict[str, list[str]]:
    """flag → where it is named, from every string literal except docstrings."""
    found: dict[str, list[str]] = {}
    for path in sorted(SRC.rglob("*.py")):
        tree = ast.parse(path.read_text())
        docs = set()
        for node in ast.walk(tree):
            body = getattr(node, "body", None)
            if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
                if isinstance(body[0].value, ast.Constant):
                    docs.add(id(body[0].value))
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
                for flag in FLAG.findall(node.value):
                    found.setdefault(flag, []).append(f"{path.relative_to(SRC.parent)}:{node.lineno}")
    return found


def test_every_flag_in_a_message_exists() -> None:
    cli = _cli_flags()
    named = _message_flags()
    assert {"--scan-topic", "--odom-topic", "--image-topic", "--base-frame", "--set"} <= cli
    assert len(named) > 20  # the scan finds the hints at all
    missing = {f: w for f, w in named.items() if f not in cli}
    assert not missing, missing


@pytest.mark.parametrize(
    ("what", "flag"),
    [("laser scan", "--scan-topic"), ("odometry", "--odom-topic"), ("image", "--image-topic")],
)
def test_resolve_topic_names_real_flags(tmp_path: Path, what: str, flag: str) -> None:
    # BagReader.resolve_topic builds its flag from ``what``: the name must be a real flag.
    import numpy as np

    from vprtool.core.types import Image, LaserScan, Odometry
    from vprtool.errors import BagError
    from vprtool.io.bags import IMAGE_TYPES, ODOM_TYPES, SCAN_TYPES, BagWriter, open_bag

    with BagWriter(tmp_path / "b", "mcap") as w:
        for topic in ("/a", "/b"):
            w.write_scan(f"{topic}/scan", LaserScan(1, "l", 0, 0.1, 0, 5, np.ones(3, np.float32)))
            w.write_odometry(f"{topic}/odom", Odometry(1, "odom", "base", 0, 0, 0))
            w.write_image(f"{topic}/img", Image(1, "c", np.zeros((4, 4, 3), np.uint8)))
    types = {"laser scan": SCAN_TYPES, "odometry": ODOM_TYPES, "image": IMAGE_TYPES}[what]
    with open_bag(tmp_path / "b") as bag, pytest.raises(BagError) as e:
        bag.resolve_topic(None, types, what)
    assert flag in str(e.value) and flag in _cli_flags()
