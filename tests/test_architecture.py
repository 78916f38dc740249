"""House rule 1: vprtool/core is pure — it imports nothing from io, cli, report, sim, pipeline."""

from __future__ import annotations

import ast
from pathlib import Path

CORE = Path(__file__).resolve().parent.parent / "vprtool" / "core"
FORBIDDEN = (
    "vprtool.io",
    "vprtool.cli",
    "vprtool.report",
    "vprtool.sim",
    "vprtool.pipeline",
    "vprtool.models",
)
FORBIDDEN_CALLS = {"print", "open", "input", "exit"}


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
    return names


def test_core_imports_nothing_outside_core() -> None:
    files = sorted(CORE.glob("*.py"))
    assert len(files) >= 4
    bad = [(f.name, m) for f in files for m in _imports(f) if m.startswith(FORBIDDEN)]
    assert bad == []


def test_core_does_no_io_or_printing() -> None:
    bad = []
    for f in sorted(CORE.glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id in FORBIDDEN_CALLS
            ):
                bad.append((f.name, node.func.id, node.lineno))
    assert bad == []


def test_detector_catches_a_violation(tmp_path: Path) -> None:
    f = tmp_path / "x.py"
    f.write_text("from vprtool.io.maps import load_map\nimport vprtool.cli\n")
    assert [m for m in _imports(f) if m.startswith(FORBIDDEN)] == ["vprtool.io.maps", "vprtool.cli"]
