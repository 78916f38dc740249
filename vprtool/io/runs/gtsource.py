"""What ``vprtool evaluate --gt`` points at: one ground-truth file, a folder of them, or a
simulator manifest — resolved to a ground-truth file per run name."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from vprtool.errors import GroundTruthError
from vprtool.io.files import require_regular
from vprtool.io.runs.manifest import MANIFEST_FILE, read_manifest

if TYPE_CHECKING:
    from vprtool.core.trajectory import Trajectory

GT_SUFFIXES = (".csv", ".txt", ".tum")


@dataclass(frozen=True)
class GtEntry:
    """Ground truth for one run name (``env``/``position``/``bag`` from the manifest when known)."""

    name: str
    path: Path
    env: str | None = None
    position: str | None = None
    bag: Path | None = None


@dataclass(frozen=True)
class GtSource:
    """Resolved ``--gt``: ``kind`` ``file`` (``single`` for every run) | ``folder`` |
    ``manifest`` (with the mapping run's bag and ground truth, for calibration)."""

    kind: str
    path: Path
    entries: dict[str, GtEntry]
    single: Path | None = None
    mapping_bag: Path | None = None
    mapping_gt: Path | None = None


def _manifest_path(gt: Path) -> Path | None:
    if gt.is_dir() and (gt / MANIFEST_FILE).is_file():
        return gt / MANIFEST_FILE
    if gt.is_file() and gt.suffix.lower() == ".json":
        return gt
    return None


def _from_manifest(path: Path) -> GtSource:
    man = read_manifest(path, require=("gt",), error=GroundTruthError)
    entries: dict[str, GtEntry] = {}
    for t in man.trials:
        assert t.gt is not None  # required above
        entries[t.name] = GtEntry(
            name=t.name,
            path=man.resolve(t.gt),
            env=t.env,
            position=None if t.position is None else str(t.position),
            bag=man.resolve(t.bag) if t.bag else None,
        )
    m = man.mapping
    if m is not None and m.bag and m.gt:
        return GtSource(
            "manifest", path, entries, mapping_bag=man.resolve(m.bag), mapping_gt=man.resolve(m.gt)
        )
    return GtSource("manifest", path, entries)


def resolve_gt(gt: Path) -> GtSource:
    """Classify ``--gt``: a manifest (file, or folder holding ``manifest.json``), a folder of
    ground-truth files (``.csv``/``.txt``/``.tum``, paired by stem), or one file."""
    gt = Path(gt)
    if not gt.exists():
        raise GroundTruthError(f"ground truth {gt} does not exist")
    man = _manifest_path(gt)
    if man is not None:
        return _from_manifest(man)
    if not gt.is_dir():
        return GtSource(kind="file", path=gt, entries={}, single=gt)
    entries: dict[str, GtEntry] = {}
    for p in sorted(gt.iterdir()):
        if not p.is_file() or p.name.startswith(".") or p.suffix.lower() not in GT_SUFFIXES:
            continue
        if p.stem in entries:
            raise GroundTruthError(
                f"two ground-truth files for run '{p.stem}' in {gt}: {entries[p.stem].path.name} and "
                f"{p.name}; keep one"
            )
        entries[p.stem] = GtEntry(name=p.stem, path=p)
    if not entries:
        raise GroundTruthError(
            f"no ground-truth files ({', '.join(GT_SUFFIXES)}) in {gt}; name them <run name>.csv"
        )
    return GtSource(kind="folder", path=gt, entries=entries)


def read_gt(path: Path, rotation: str, gt_start_ns: int | None) -> Trajectory:
    """A ground-truth file (any format :func:`vprtool.io.groundtruth.read_trajectory` knows);
    GroundTruthError when it is missing or holds no pose."""
    from vprtool.io.groundtruth import read_trajectory

    if not os.path.lexists(path):
        raise GroundTruthError(f"ground-truth file {path} does not exist")
    require_regular(path, "ground-truth file", GroundTruthError)
    traj = read_trajectory(path, fmt="auto", rotation=rotation, gt_start_ns=gt_start_ns)
    if len(traj) == 0:
        raise GroundTruthError(f"ground truth {path} holds no poses")
    return traj


_ENV_TOKEN = re.compile(r"(?i)(^|[_\-. ])(static|dynamic)(?=$|[_\-. ])")


def run_labels(name: str, entry: GtEntry | None, env: str | None, position: str | None) -> tuple[str, str]:
    """``(env, position)`` of run ``name``: from its manifest ``entry``, else the result's own
    ``env`` / ``position``, else its name (a ``static`` / ``dynamic`` token is the env, the
    rest the position, so ``p1_static`` is at ``p1``)."""
    e = (entry.env if entry is not None else None) or env
    if not e:
        m = _ENV_TOKEN.search(name)
        e = m.group(2).lower() if m else "unknown"
    pos = (entry.position if entry is not None else None) or position
    if not pos:
        stripped = _ENV_TOKEN.sub(r"\1", name).strip("_-. ")
        pos = re.sub(r"[_\-. ]{2,}", "_", stripped) or name
    return e, pos
