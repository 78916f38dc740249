"""Image databases on disk: write atomically, load with checks, cache embeddings, info, sparsify.

A database is a folder::

    DB_DIR/
      images/          one file per frame, as it came from the bag (JPEG/PNG bytes of a
                       CompressedImage; raw Images PNG-encoded), named <id>.<jpg|png>
      poses.csv        id,t_ns,x,y,yaw,image   (pose of base_link in the map frame: metres,
                       radians, yaw in (-pi, pi]; t_ns = image stamp in ns; image = file name)
      descriptors.npy  (n, dim) float32 or float16, row i = poses.csv row i
      meta.json        backbone, weights SHA-256, preprocessing, dim, dtype, source bag,
                       thresholds, effective config, vprtool version, created (UTC)
      whitening.npz    optional: PCA-whitening fitted on the descriptors (mean, components,
                       eigenvalues; :mod:`vprtool.core.whitening`); absent in older databases

Folders are written with :func:`vprtool.io.files.staged_output`: everything goes into a hidden
sibling folder that is renamed into place only when complete, so an interrupted build never
leaves a folder that loads as a database.

**Embedding cache.** ``build-db`` keeps finished descriptors in ``.<DB_DIR name>.cache/`` next to
the output folder (see :func:`cache_dir_for`), one subfolder per backbone + weights SHA-256 +
preprocessing, entries keyed by the SHA-256 of the stored image bytes. A rerun after an
interruption reuses them; the cache is removed once the database is complete.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from vprtool import __version__
from vprtool.core.sparsify import sparsify_poses
from vprtool.errors import DatabaseError
from vprtool.io.files import atomic_write_bytes, atomic_write_json, require_regular, staged_output
from vprtool.io.quiet import captured_stderr

FORMAT = "vprtool-image-database"
FORMAT_VERSION = 1
POSES_HEADER = ["id", "t_ns", "x", "y", "yaw", "image"]
DTYPES = ("float32", "float16")
REQUIRED = ("meta.json", "poses.csv", "descriptors.npy", "images")
IMAGE_EXT = {"jpeg": "jpg", "jpg": "jpg", "png": "png"}
WHITENING_FILE = "whitening.npz"
WHITENING_KEYS = ("mean", "components", "eigenvalues")


@dataclass
class Database:
    """A loaded database. Row ``i`` of every array is the same frame.

    ``poses`` (n, 3) ``[x, y, yaw]`` of ``base_link`` in ``map`` (metres, radians);
    ``t_ns`` (n,) image stamps in nanoseconds; ``ids`` (n,) the ``id`` column;
    ``images`` (n,) file names inside ``path / "images"``; ``descriptors`` (n, dim).
    """

    path: Path
    ids: NDArray[np.int64]
    t_ns: NDArray[np.int64]
    poses: NDArray[np.float64]
    images: list[str]
    descriptors: NDArray[Any]
    meta: dict[str, Any] = field(default_factory=dict)
    whitening: dict[str, NDArray[np.float64]] | None = None  # arrays of whitening.npz, if any

    @property
    def n(self) -> int:
        return int(self.poses.shape[0])

    @property
    def dim(self) -> int:
        return int(self.descriptors.shape[1])

    @property
    def backbone(self) -> str:
        return str(self.meta.get("backbone", ""))

    def image_path(self, i: int) -> Path:
        return self.path / "images" / self.images[i]

    def read_rgb(self, i: int) -> NDArray[np.uint8]:
        """Pixels of frame ``i`` as RGB uint8 (H, W, 3)."""
        p = self.image_path(i)
        require_regular(p, "database image", DatabaseError)
        # libjpeg/libpng report damage on fd 2; the DatabaseError below is the one line.
        with captured_stderr():
            bgr = cv2.imdecode(np.fromfile(p, dtype=np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise DatabaseError(f"image {p} of database {self.path} cannot be decoded; rebuild the database")
        return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


# --------------------------------------------------------------------------- writing


def image_bytes_and_ext(fmt: str, encoded: bytes | None, rgb: NDArray[np.uint8] | None) -> tuple[bytes, str]:
    """The bytes to store for an image and their extension: JPEG/PNG as they came, else PNG.

    ``fmt``/``encoded``/``rgb`` as in :class:`vprtool.core.types.Image`.
    """
    ext = IMAGE_EXT.get(fmt.lower())
    if ext is not None and encoded is not None:
        return encoded, ext
    if rgb is None:
        raise DatabaseError("an image with neither compressed bytes nor pixels cannot be stored")
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.asarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise DatabaseError("OpenCV could not PNG-encode an image for the database")
    return buf.tobytes(), "png"


def _poses_csv(
    ids: Sequence[int], t_ns: Sequence[int], poses: NDArray[np.float64], names: Sequence[str]
) -> str:
    buf = io.StringIO()
    buf.write(",".join(POSES_HEADER) + "\n")
    for i, t, (x, y, yaw), name in zip(ids, t_ns, poses.tolist(), names, strict=True):
        # repr() round-trips floats exactly: a reload gives the same poses bit for bit.
        buf.write(f"{int(i)},{int(t)},{x!r},{y!r},{yaw!r},{name}\n")
    return buf.getvalue()


def _npy_bytes(a: NDArray[Any]) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


class DatabaseWriter:
    """Stream frames into a new database folder; it appears at ``target`` only on :meth:`finish`.

    Use as a context manager::

        with DatabaseWriter(out, overwrite=True) as w:
            for ...: w.add(t_ns, pose, image_bytes, "jpg")
            w.finish(descriptors, meta)

    Leaving the block without :meth:`finish` (or by an exception) discards everything.
    """

    def __init__(self, target: Path, overwrite: bool = False) -> None:
        self.target = Path(target)
        self.overwrite = overwrite
        self.ids: list[int] = []
        self.t_ns: list[int] = []
        self.poses: list[tuple[float, float, float]] = []
        self.names: list[str] = []
        self._ctx: Any = None
        self.tmp: Path | None = None
        self._finished = False

    def __enter__(self) -> DatabaseWriter:
        # The --out rule of every command: refused unless overwrite, one writer at a time,
        # temporaries of a killed build cleaned up, errors naming the folder, not the temp.
        self._ctx = staged_output(self.target, force=self.overwrite, what="database")
        self.tmp = self._ctx.__enter__()
        (self.tmp / "images").mkdir()
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        ctx, self._ctx = self._ctx, None
        if exc_type is None and not self._finished:
            err = DatabaseError("database writer closed without finish(); nothing was written")
            ctx.__exit__(DatabaseError, err, None)  # discards the temporary folder
            raise err
        ctx.__exit__(exc_type, exc, tb)

    def add(
        self, t_ns: int, pose: Sequence[float], data: bytes, ext: str, frame_id: int | None = None
    ) -> int:
        """Store one frame's image bytes now; returns its id. ``pose`` = (x, y, yaw) in map."""
        assert self.tmp is not None, "use DatabaseWriter as a context manager"
        fid = len(self.ids) if frame_id is None else int(frame_id)
        name = f"{fid:06d}.{ext}"
        (self.tmp / "images" / name).write_bytes(data)
        self.ids.append(fid)
        self.t_ns.append(int(t_ns))
        self.poses.append((float(pose[0]), float(pose[1]), float(pose[2])))
        self.names.append(name)
        return fid

    def add_file(self, t_ns: int, pose: Sequence[float], src: Path, frame_id: int, name: str) -> None:
        """Store an existing image file (hard link when possible) under ``name``."""
        assert self.tmp is not None, "use DatabaseWriter as a context manager"
        dst = self.tmp / "images" / name
        try:
            os.link(src, dst)
        except OSError:
            shutil.copyfile(src, dst)
        self.ids.append(int(frame_id))
        self.t_ns.append(int(t_ns))
        self.poses.append((float(pose[0]), float(pose[1]), float(pose[2])))
        self.names.append(name)

    def finish(
        self,
        descriptors: NDArray[Any],
        meta: dict[str, Any],
        dtype: str = "float32",
        whitening: dict[str, NDArray[np.float64]] | None = None,
    ) -> None:
        """Write poses.csv, descriptors.npy (cast to ``dtype``), meta.json and, when given, the
        whitening arrays (``whitening.npz``: mean, components, eigenvalues); commit on exit."""
        assert self.tmp is not None, "use DatabaseWriter as a context manager"
        if dtype not in DTYPES:
            raise DatabaseError(
                f"descriptor dtype '{dtype}' is not supported; use one of {', '.join(DTYPES)}"
            )
        d = np.asarray(descriptors)
        n = len(self.ids)
        if d.ndim != 2 or d.shape[0] != n:
            raise DatabaseError(f"{d.shape[0] if d.ndim else 0} descriptors for {n} frames; they must match")
        if len(set(self.ids)) != n:
            raise DatabaseError("duplicate frame ids in the database being written")
        d = d.astype(dtype, copy=False)
        poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, 3)
        (self.tmp / "poses.csv").write_text(_poses_csv(self.ids, self.t_ns, poses, self.names))
        (self.tmp / "descriptors.npy").write_bytes(_npy_bytes(d))
        if whitening is not None:
            buf = io.BytesIO()
            arrays = {k: np.asarray(whitening[k], dtype=np.float64) for k in WHITENING_KEYS}
            np.savez(buf, **arrays)  # type: ignore[arg-type]
            (self.tmp / WHITENING_FILE).write_bytes(buf.getvalue())
        full = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            **meta,
            "n": n,
            "dim": int(d.shape[1]),
            "dtype": dtype,
        }
        full.setdefault("vprtool_version", __version__)
        full.setdefault("created", datetime.now(timezone.utc).isoformat(timespec="seconds"))
        (self.tmp / "meta.json").write_text(json.dumps(full, indent=2) + "\n")
        self._finished = True


def save_database(
    out_dir: Path,
    poses: NDArray[np.float64],
    t_ns: Sequence[int],
    images: Sequence[tuple[bytes, str]],
    descriptors: NDArray[Any],
    meta: dict[str, Any],
    dtype: str = "float32",
    overwrite: bool = False,
) -> Path:
    """Write a whole database folder atomically.

    ``poses`` (n, 3) in map (m, rad); ``t_ns`` (n,) ns; ``images`` n pairs (bytes, "jpg"|"png");
    ``descriptors`` (n, dim); ``meta`` extra keys for meta.json (backbone, weights_sha256, ...).
    ``overwrite`` replaces an existing folder. Returns ``out_dir``.
    """
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if not (p.shape[0] == len(t_ns) == len(images)):
        raise DatabaseError(
            f"{p.shape[0]} poses, {len(t_ns)} stamps and {len(images)} images; they must match"
        )
    with DatabaseWriter(Path(out_dir), overwrite=overwrite) as w:
        for pose, t, (data, ext) in zip(p.tolist(), t_ns, images, strict=True):
            w.add(int(t), pose, data, ext)
        w.finish(descriptors, meta, dtype)
    return Path(out_dir)


# --------------------------------------------------------------------------- reading


def read_meta(path: Path) -> dict[str, Any]:
    """``meta.json`` of a database folder (DatabaseError when missing or not a database)."""
    path = Path(path)
    mp = path / "meta.json"
    require_regular(mp, "database file", DatabaseError)
    try:
        meta = json.loads(mp.read_text())
    except FileNotFoundError:
        raise DatabaseError(
            f"{path} is not an image database (no meta.json); build one with vprtool build-db"
        ) from None
    except (OSError, ValueError) as e:
        raise DatabaseError(
            f"{mp} is unreadable or not JSON ({e}); rebuild the database with vprtool build-db"
        ) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DatabaseError(
            f"{mp} is not a vprtool image database's meta.json; rebuild with vprtool build-db"
        )
    if int(meta.get("format_version", 0)) > FORMAT_VERSION:
        raise DatabaseError(
            f"database {path} has format version {meta.get('format_version')}, newer than this vprtool "
            f"({FORMAT_VERSION}); upgrade vprtool"
        )
    return meta


def _read_poses(path: Path) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], list[str]]:
    ids: list[int] = []
    ts: list[int] = []
    xyz: list[tuple[float, float, float]] = []
    names: list[str] = []
    require_regular(path, "database file", DatabaseError)
    with open(path, newline="") as f:
        rows = csv.reader(f)
        header = next(rows, None)
        if header is None or [h.strip() for h in header] != POSES_HEADER:
            raise DatabaseError(
                f"{path}: header must be {','.join(POSES_HEADER)}, got {header}; rebuild the database"
            )
        for lineno, row in enumerate(rows, start=2):
            if not row:
                continue
            try:
                i, t, x, y, yaw, name = row
                ids.append(int(i))
                ts.append(int(t))
                xyz.append((float(x), float(y), float(yaw)))
            except ValueError:
                raise DatabaseError(
                    f"{path} line {lineno}: expected id,t_ns,x,y,yaw,image, got {row}"
                ) from None
            names.append(name)
    return (
        np.asarray(ids, dtype=np.int64),
        np.asarray(ts, dtype=np.int64),
        np.asarray(xyz, dtype=np.float64).reshape(-1, 3),
        names,
    )


def load_database(path: Path | str, mmap: bool = False, check_images: bool = True) -> Database:
    """Load and check a database folder.

    Raises DatabaseError when the folder is missing, incomplete (a file missing), or
    inconsistent (poses rows ≠ descriptor rows, dim ≠ meta, missing image files, ...).
    ``mmap`` memory-maps the descriptors instead of reading them.
    """
    path = Path(path)
    if not path.is_dir():
        raise DatabaseError(
            f"database folder {path} does not exist; build one with vprtool build-db BAG --out {path}"
        )
    missing = [name for name in REQUIRED if not (path / name).exists()]
    if missing:
        raise DatabaseError(
            f"database {path} is incomplete (missing {', '.join(missing)}); rebuild it with vprtool build-db"
        )
    meta = read_meta(path)
    ids, t_ns, poses, names = _read_poses(path / "poses.csv")
    require_regular(path / "descriptors.npy", "database file", DatabaseError)
    try:
        desc = np.load(path / "descriptors.npy", mmap_mode="r" if mmap else None, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise DatabaseError(f"{path / 'descriptors.npy'} is unreadable ({e}); rebuild the database") from None
    if desc.ndim != 2:
        raise DatabaseError(
            f"{path / 'descriptors.npy'} must be 2-D (n, dim), got shape {desc.shape}; rebuild"
        )
    if desc.shape[0] != poses.shape[0]:
        raise DatabaseError(
            f"database {path} is inconsistent: {poses.shape[0]} rows in poses.csv but {desc.shape[0]} "
            "descriptors; rebuild it with vprtool build-db"
        )
    if "dim" in meta and int(meta["dim"]) != desc.shape[1]:
        raise DatabaseError(
            f"database {path} is inconsistent: meta.json says dim {meta['dim']}, descriptors have {desc.shape[1]}"
        )
    if "n" in meta and int(meta["n"]) != desc.shape[0]:
        raise DatabaseError(
            f"database {path} is inconsistent: meta.json says {meta['n']} frames, poses.csv has {poses.shape[0]}"
        )
    if len(set(ids.tolist())) != ids.size:
        raise DatabaseError(f"database {path} has duplicate ids in poses.csv; rebuild it")
    if check_images:
        img_dir = path / "images"
        absent = [n for n in names if not (img_dir / n).is_file()]
        if absent:
            raise DatabaseError(
                f"database {path} lacks {len(absent)} image files (e.g. images/{absent[0]}); rebuild it"
            )
    whitening = None
    if (path / WHITENING_FILE).is_file():
        try:
            with np.load(path / WHITENING_FILE, allow_pickle=False) as z:
                whitening = {k: np.asarray(z[k], dtype=np.float64) for k in WHITENING_KEYS}
        except (OSError, ValueError, KeyError) as e:
            raise DatabaseError(
                f"{path / WHITENING_FILE} is unreadable ({e}); delete it (it is refitted) or rebuild the database"
            ) from None
    return Database(
        path=path,
        ids=ids,
        t_ns=t_ns,
        poses=poses,
        images=names,
        descriptors=desc,
        meta=meta,
        whitening=whitening,
    )


# --------------------------------------------------------------------------- info / sparsify


@dataclass
class DatabaseInfo:
    """What ``vprtool db info`` shows. Extent in map metres; times in ns."""

    path: str
    n: int
    dim: int
    dtype: str
    backbone: str
    weights_sha256: str
    extent_x: tuple[float, float]
    extent_y: tuple[float, float]
    path_length_m: float
    t_start_ns: int
    t_end_ns: int
    source_bag: str
    min_dist: float | None
    min_yaw_deg: float | None
    size_bytes: int
    created: str
    vprtool_version: str

    def summary_rows(self) -> list[tuple[str, str]]:
        """(label, value) rows for a table."""
        return [
            ("frames", str(self.n)),
            ("backbone", f"{self.backbone} ({self.dim}-D {self.dtype})"),
            ("weights sha256", self.weights_sha256[:16] + ("…" if len(self.weights_sha256) > 16 else "")),
            ("extent x (m)", f"{self.extent_x[0]:.2f} … {self.extent_x[1]:.2f}"),
            ("extent y (m)", f"{self.extent_y[0]:.2f} … {self.extent_y[1]:.2f}"),
            ("path length (m)", f"{self.path_length_m:.2f}"),
            ("duration (s)", f"{(self.t_end_ns - self.t_start_ns) * 1e-9:.2f}"),
            ("sparsify", f"{self.min_dist} m / {self.min_yaw_deg} deg"),
            ("source bag", self.source_bag),
            ("size (MB)", f"{self.size_bytes / 1e6:.2f}"),
            ("created", self.created),
        ]


def database_info(path: Path | str) -> DatabaseInfo:
    """Counts, extent and backbone of a database (``vprtool db info``)."""
    db = load_database(path, mmap=True)
    m = db.meta
    p = db.poses
    if db.n:
        ext_x = (float(p[:, 0].min()), float(p[:, 0].max()))
        ext_y = (float(p[:, 1].min()), float(p[:, 1].max()))
        length = float(np.sum(np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))))
        t0, t1 = int(db.t_ns.min()), int(db.t_ns.max())
    else:
        ext_x = ext_y = (math.nan, math.nan)
        length, t0, t1 = 0.0, 0, 0
    thr = m.get("thresholds", {}) or {}
    src = m.get("source_bag", {}) or {}
    size = sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())
    return DatabaseInfo(
        path=str(path),
        n=db.n,
        dim=db.dim,
        dtype=str(db.descriptors.dtype),
        backbone=db.backbone,
        weights_sha256=str(m.get("weights_sha256", "")),
        extent_x=ext_x,
        extent_y=ext_y,
        path_length_m=length,
        t_start_ns=t0,
        t_end_ns=t1,
        source_bag=str(src.get("path", "")) if isinstance(src, dict) else str(src),
        min_dist=thr.get("min_dist"),
        min_yaw_deg=thr.get("min_yaw_deg"),
        size_bytes=size,
        created=str(m.get("created", "")),
        vprtool_version=str(m.get("vprtool_version", "")),
    )


@dataclass
class SparsifyResult:
    """Outcome of :func:`sparsify_database`."""

    src: str
    dst: str
    n_in: int
    n_out: int
    min_dist: float
    min_yaw_deg: float


def sparsify_database(
    src: Path | str, dst: Path | str, min_dist: float, min_yaw_deg: float, force: bool = False
) -> SparsifyResult:
    """Write a sparser copy of a database (``vprtool db sparsify``); no re-embedding.

    Keeps frame ``i`` when it is at least ``min_dist`` metres or ``min_yaw_deg`` degrees from
    the last kept frame (in row order). Ids, image names and descriptors of kept frames are
    copied unchanged. ``dst`` must differ from ``src``; an existing ``dst`` needs ``force``.
    """
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise DatabaseError(f"sparsify writes a new database: give an --out other than {src}")
    if not (math.isfinite(min_dist) and min_dist >= 0 and math.isfinite(min_yaw_deg) and min_yaw_deg >= 0):
        raise DatabaseError(
            f"--min-dist and --min-yaw-deg must be finite and >= 0, got {min_dist} m and {min_yaw_deg} deg"
        )
    if dst.exists() and not force:
        raise DatabaseError(f"--out {dst} already exists; choose another --out or pass --force to replace it")
    db = load_database(src)
    keep = sparsify_poses(db.poses, min_dist, math.radians(min_yaw_deg))
    meta = {
        k: v
        for k, v in db.meta.items()
        if k not in ("n", "dim", "dtype", "format", "format_version", "created")
    }
    meta["thresholds"] = {"min_dist": float(min_dist), "min_yaw_deg": float(min_yaw_deg)}
    meta["sparsified_from"] = {"path": str(src.resolve()), "n": db.n, "thresholds": db.meta.get("thresholds")}
    with DatabaseWriter(dst, overwrite=force) as w:
        for i in keep.tolist():
            w.add_file(int(db.t_ns[i]), db.poses[i].tolist(), db.image_path(i), int(db.ids[i]), db.images[i])
        w.finish(np.asarray(db.descriptors[keep]), meta, str(db.descriptors.dtype))
    return SparsifyResult(str(src), str(dst), db.n, int(keep.size), float(min_dist), float(min_yaw_deg))


# --------------------------------------------------------------------------- embedding cache


def cache_dir_for(out_dir: Path) -> Path:
    """Where ``build-db`` caches embeddings for ``out_dir``: ``.<name>.cache`` beside it."""
    out_dir = Path(out_dir)
    return out_dir.parent / f".{out_dir.name}.cache"


class EmbeddingCache:
    """Descriptors of already-embedded images, keyed by SHA-256 of the image bytes.

    One subfolder per backbone identity (name, weights SHA-256, preprocessing), so changing any
    of these never reuses stale vectors. Entries are written in atomic batch files
    (``part-NNNNNN.npz``): an interruption loses at most the batch in flight.
    """

    def __init__(self, root: Path, identity: dict[str, Any]) -> None:
        self.root = Path(root)
        blob = json.dumps(identity, sort_keys=True).encode()
        self.dir = self.root / hashlib.sha256(blob).hexdigest()[:20]
        self._mem: dict[str, NDArray[np.float32]] = {}
        self._parts = 0
        if self.dir.is_dir():
            for part in sorted(self.dir.glob("part-*.npz")):
                self._parts += 1
                try:
                    with np.load(part, allow_pickle=False) as z:
                        keys, vecs = z["keys"], z["desc"]
                except (OSError, ValueError, KeyError):
                    continue  # unreadable part: those images are simply embedded again
                for k, v in zip(keys.tolist(), vecs, strict=True):
                    self._mem[str(k)] = v
        self.identity = identity

    @staticmethod
    def key(data: bytes) -> str:
        """Cache key of an image: hex SHA-256 of its stored bytes."""
        return hashlib.sha256(data).hexdigest()

    def __len__(self) -> int:
        return len(self._mem)

    def get(self, key: str) -> NDArray[np.float32] | None:
        return self._mem.get(key)

    def seed(self, key: str, desc: NDArray[np.float32]) -> None:
        """Add one known descriptor in memory only (e.g. from a previous complete database)."""
        self._mem.setdefault(key, np.asarray(desc, dtype=np.float32))

    def put(self, keys: Sequence[str], desc: NDArray[np.float32]) -> None:
        """Record a finished batch (in memory and as one atomic file)."""
        d = np.asarray(desc, dtype=np.float32)
        if len(keys) != d.shape[0]:
            raise DatabaseError(f"{len(keys)} keys for {d.shape[0]} descriptors in the embedding cache")
        if not self.dir.is_dir():
            self.dir.mkdir(parents=True, exist_ok=True)
            atomic_write_json(self.dir / "identity.json", self.identity)
        buf = io.BytesIO()
        np.savez(buf, keys=np.asarray(list(keys), dtype="U64"), desc=d)
        atomic_write_bytes(self.dir / f"part-{self._parts:06d}.npz", buf.getvalue())
        self._parts += 1
        for k, v in zip(keys, d, strict=True):
            self._mem[k] = v

    def clear(self) -> None:
        """Remove the whole cache folder (all identities)."""
        shutil.rmtree(self.root, ignore_errors=True)
