"""JSON helpers shared by the readers and writers of :mod:`vprtool.io.runs`."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vprtool.errors import RunError, VprError
from vprtool.io.files import require_regular

JsonObject = dict[str, Any]
RERUN = "re-run vprtool relocalize"


def is_num(v: Any) -> bool:
    """Whether ``v`` is a JSON number (bool is not)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def num(v: Any, where: str, fix: str = RERUN, error: type[VprError] = RunError) -> float:
    """``v`` as a float; ``error`` naming ``where`` and ``fix`` when it is not a number."""
    if not is_num(v):
        raise error(f"{where} must be a number, got {v!r}; {fix}")
    return float(v)


def opt_num(v: Any, where: str, fix: str = RERUN, error: type[VprError] = RunError) -> float | None:
    """:func:`num`, with None for null / absent."""
    return None if v is None else num(v, where, fix, error)


def opt_str(v: Any) -> str | None:
    """``v`` as a string, None for null / absent."""
    return None if v is None else str(v)


def pose_json(p: Sequence[float] | None) -> JsonObject | None:
    """A pose (x, y, yaw) as the ``{x, y, yaw}`` object the run files hold (None stays null)."""
    return None if p is None else {"x": p[0], "y": p[1], "yaw": p[2]}


def read_pose(
    o: Mapping[str, Any], where: str, fix: str = RERUN, error: type[VprError] = RunError
) -> tuple[float, float, float]:
    """The pose (x, y, yaw) of a ``{x, y, yaw}`` object; ``error`` (see :func:`num`) for a
    missing or non-number part, named ``where.x`` etc."""
    x, y, yaw = (num(o.get(k), f"{where}.{k}", fix, error) for k in ("x", "y", "yaw"))
    return x, y, yaw


def finite_or_none(v: Any) -> float | None:
    """``v`` as a finite float, None for anything else (hints that may be absent or junk)."""
    return float(v) if is_num(v) and math.isfinite(v) else None


def opt_int(v: Any, where: str, fix: str = RERUN, error: type[VprError] = RunError) -> int | None:
    """``v`` as an int, None for null / absent; ``error`` for anything else."""
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int):
        raise error(f"{where} must be an integer, got {v!r}; {fix}")
    return v


def jsonable(o: Any) -> Any:
    """``o`` with non-finite floats as null and numpy scalars as Python numbers (strict JSON)."""
    if isinstance(o, Mapping):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.generic):
        return jsonable(o.item())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def load_json(path: Path, what: str, fix: str, error: type[VprError] = RunError) -> JsonObject:
    """The JSON object in ``path`` (``what`` it should hold); one-line ``error`` when the file is
    missing, unreadable, not JSON or not an object, ending with ``fix``."""
    require_regular(path, "file", error)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path} does not exist; {fix}") from None
    except OSError as e:
        raise error(f"cannot read {path}: {e.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        msg = f"{e.msg} at line {e.lineno}" if isinstance(e, json.JSONDecodeError) else "not text"
        raise error(f"{path} is not valid JSON ({msg}); {fix}") from None
    if not isinstance(data, dict):
        raise error(f"{path} must hold a JSON object ({what}); {fix}")
    return data


def extra_keys(d: Mapping[str, Any], known: Sequence[str]) -> JsonObject:
    """The entries of ``d`` whose keys are not ``known`` (kept so that a rewrite loses nothing)."""
    return {k: v for k, v in d.items() if k not in known}
