"""Read robot bags: ROS 1 ``.bag``, ROS 2 folders (sqlite3 ``.db3`` or MCAP) and
single ``.mcap`` / ``.db3`` files, on top of ``rosbags``.

Reading streams ``(topic, t_ns, message)`` lazily with the :mod:`vprtool.core.types`
dataclasses; nothing is loaded whole. ``t_ns`` is the bag's record (log) time in nanoseconds;
each dataclass's own ``t_ns`` is its header stamp (for the bags we write the two are equal).

Message type names are always given in the ROS 2 form (``sensor_msgs/msg/LaserScan``), for
ROS 1 bags too.

Writing is :mod:`vprtool.io.bag_writer` (``BagWriter`` is importable from here too).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from vprtool.core.tf import TfBuffer
from vprtool.core.types import Transform
from vprtool.errors import BagError, TfError
from vprtool.io import bag_types as bt
from vprtool.io.bag_types import (
    COMPRESSED_IMAGE,
    CORRUPT,
    IMAGE,
    IMAGE_TYPES,
    ODOM,
    ODOM_TYPES,
    POSE,
    POSE_COV,
    POSE_TYPES,
    RAW_ENCODINGS,
    SCAN,
    SCAN_TYPES,
    SUPPORTED_TYPES,
    TF,
    TF_TYPES,
    decode_image,
    normalize_msgtype,
)
from vprtool.io.bag_writer import FORMATS, BagFormat, BagWriter, describe_error, writer_typestore
from vprtool.io.files import require_regular
from vprtool.io.roles import TopicWording, choose_topic

__all__ = [
    "BagFormat",
    "BagInfo",
    "BagReader",
    "BagWriter",
    "FORMATS",
    "TopicInfo",
    "open_bag",
    "decode_image",
    "CORRUPT",
    "RAW_ENCODINGS",
    "SCAN",
    "ODOM",
    "TF",
    "IMAGE",
    "COMPRESSED_IMAGE",
    "POSE",
    "POSE_COV",
    "SCAN_TYPES",
    "ODOM_TYPES",
    "TF_TYPES",
    "IMAGE_TYPES",
    "POSE_TYPES",
    "SUPPORTED_TYPES",
]

Storage = Literal["rosbag1", "sqlite3", "mcap"]

_MAGIC_ROS1 = b"#ROSBAG V2.0"
_MAGIC_MCAP = b"\x89MCAP0\r\n"
_MAGIC_SQLITE = b"SQLite format 3\x00"
_SUFFIX = {"rosbag1": ".bag", "mcap": ".mcap", "sqlite3": ".db3"}
_REPAIR = {
    "rosbag1": "or repair it with `rosbag reindex`",
    "mcap": "or repair it with `mcap recover`",
    "sqlite3": "or salvage it with `sqlite3 FILE .recover`",
}


def _hint(kind: str | None) -> str:
    how = _REPAIR.get(kind or "", "")
    return (
        "the file may be truncated (interrupted recording or incomplete copy) or corrupt; "
        f"copy it again{', ' + how if how else ''}"
    )


def _check_sqlite(path: Path) -> None:
    """Catch a truncated sqlite3 file early; SQLite itself only notices on a late page read."""
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(100)
    except OSError as err:
        raise BagError(f"cannot read bag {path}: {err.strerror or err}") from err
    if len(head) < 100:
        raise BagError(f"cannot open bag {path}: the sqlite3 header is incomplete; {_hint('sqlite3')}")
    page = int.from_bytes(head[16:18], "big")
    page = 65536 if page == 1 else page
    pages = int.from_bytes(head[28:32], "big")
    # The in-header page count is only trustworthy when "version-valid-for" matches the
    # change counter (SQLite file format, section 1.3.7).
    if head[92:96] == head[24:28] and pages and size < page * pages:
        raise BagError(
            f"cannot open bag {path}: the file has {size} bytes but its header promises "
            f"{page * pages}; {_hint('sqlite3')}"
        )


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: name, ROS 2 style message type, message count, mean rate (Hz).

    ``rate_hz`` is ``(count - 1) / bag duration``: exact for a regular topic that spans the bag.
    """

    name: str
    msgtype: str
    count: int
    rate_hz: float = 0.0


@dataclass(frozen=True)
class BagInfo:
    """Summary of a bag (what ``vprtool bag info`` prints). Times in ns since the epoch."""

    path: str
    storage: str
    start_ns: int
    end_ns: int
    duration_s: float
    message_count: int
    topics: list[TopicInfo] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict."""
        return asdict(self)


# =========================================================================== reading


def _sniff(path: Path) -> Storage:
    """Storage kind of a single file from its magic bytes; BagError when it is none of them."""
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except PermissionError as err:
        raise BagError(f"cannot read bag {path}: permission denied; check the file's permissions") from err
    except OSError as err:
        raise BagError(f"cannot read bag {path}: {err.strerror or err}") from err
    if not head:
        raise BagError(f"bag {path} is empty (0 bytes); the recording or copy failed, record it again")
    if head.startswith(_MAGIC_ROS1):
        return "rosbag1"
    if head.startswith(_MAGIC_MCAP):
        return "mcap"
    if head.startswith(_MAGIC_SQLITE):
        return "sqlite3"
    raise BagError(
        f"{path} is not a bag: it is neither a ROS 1 bag, an MCAP file nor a ROS 2 sqlite3 "
        f"database (it starts with {head[:12]!r}); point at a .bag file, a ROS 2 bag folder "
        "or a .mcap/.db3 file"
    )


def _check_metadata(meta: Path) -> None:
    """A ROS 2 bag's metadata.yaml must be YAML text describing a bag; say so in a short line
    rather than let the YAML parser quote a garbage file's bytes."""
    require_regular(meta, "bag metadata", BagError)
    import yaml

    fix = "copy the bag folder again, or delete metadata.yaml and point at the .mcap/.db3 file inside"
    try:
        raw = meta.read_bytes()
    except OSError as err:
        raise BagError(f"cannot read {meta}: {err.strerror or err}") from err
    try:
        text = raw.decode("utf-8")
        data = yaml.safe_load(text) if "\x00" not in text else None
    except (UnicodeDecodeError, yaml.YAMLError) as err:
        where = ""
        mark = getattr(err, "problem_mark", None)
        if mark is not None:
            where = f" (line {mark.line + 1})"
        kind = "not UTF-8 text" if isinstance(err, UnicodeDecodeError) else f"not valid YAML{where}"
        raise BagError(f"bag metadata {meta} is {kind}; {fix}") from None
    if not isinstance(data, dict) or not isinstance(data.get("rosbag2_bagfile_information"), dict):
        raise BagError(f"bag metadata {meta} has no rosbag2_bagfile_information section; {fix}")


def _find_bag(path: Path) -> tuple[Path, Storage | None]:
    """Resolve what rosbags should open: a ROS 2 folder (storage None) or a single file."""
    if not os.path.lexists(path):
        raise BagError(
            f"bag not found: {path}; check the path (ROS 1: a .bag file; ROS 2: the bag folder "
            "with metadata.yaml, or a single .mcap/.db3 file)"
        )
    if path.name == "metadata.yaml" and path.is_file():
        path = path.parent  # the user pointed inside the bag folder
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            _check_metadata(path / "metadata.yaml")
            return path, None
        # A folder holding one bag file but no metadata.yaml (e.g. copied without it).
        files = sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3", ".bag") and p.is_file())
        if len(files) == 1:
            return files[0], _sniff(files[0])
        what = f"{len(files)} .bag/.mcap/.db3 files" if files else "no .bag/.mcap/.db3 file"
        raise BagError(
            f"{path} is a folder but not a ROS 2 bag: it has no metadata.yaml and {what}; "
            "point at the bag folder itself, or at a .bag/.mcap/.db3 file"
        )
    if not path.is_file():
        raise BagError(f"{path} is not a regular file or folder; point at a bag file or folder")
    return path, _sniff(path)


#: the words of :meth:`BagReader.resolve_topic`'s errors (see :class:`~vprtool.io.roles.TopicWording`)
_BAG_WORDING = TopicWording(
    wrong_type="topic {topic} in {path} has type {type}, not a {what} type ({types}); {what} topics in "
    "this bag: {listing}",
    not_in_bag="topic {topic} is not in {path}; {what} topics ({types}) in this bag: {listing}; choose one "
    "with {flag}",
    no_topic="no {what} topic ({types}) in {path}; topics in this bag: {others}",
    several="several {what} topics: {cands}; choose one with {flag}",
)
_ROLE_FLAGS = {
    "laser scan": "--scan-topic",
    "scan": "--scan-topic",
    "odometry": "--odom-topic",
    "odom": "--odom-topic",
    "image": "--image-topic",
}


def _rate(count: int, duration_ns: int) -> float:
    if count < 2 or duration_ns <= 0:
        return 0.0
    return (count - 1) / (duration_ns * 1e-9)


class BagReader:
    """An open bag. Use :func:`open_bag`; close it (or use ``with``) when done.

    Attributes: ``path``; ``storage`` ("rosbag1" | "sqlite3" | "mcap"); ``start_ns`` and
    ``end_ns`` (record times of the first and last message, ns since the epoch; 0 for an
    empty bag); ``message_count``; ``topics`` ({name: TopicInfo}, sorted by name);
    ``corrupt_images`` (images yielded with ``format="corrupt"`` so far).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.rosbag2 import Reader as Reader2

        self.path = Path(path)
        self.corrupt_images = 0
        self._tmpdir: str | None = None
        target, kind = _find_bag(self.path)
        hint_kind: str | None = kind
        if kind == "sqlite3":
            _check_sqlite(target)
        elif kind is None:
            for db in sorted(target.glob("*.db3")):
                _check_sqlite(db)
            hint_kind = "mcap" if any(target.glob("*.mcap")) else "sqlite3"
        if kind is not None and target.suffix != _SUFFIX[kind]:
            # rosbags picks the reader from the suffix; show it the file under the right one.
            self._tmpdir = tempfile.mkdtemp(prefix="vprtool-bag-")
            link = Path(self._tmpdir) / f"bag{_SUFFIX[kind]}"
            os.symlink(target.resolve(), link)
            target = link
        try:
            self._reader = AnyReader([target], default_typestore=writer_typestore(False))
            self._reader.open()
        except BaseException as err:
            self._cleanup()
            if isinstance(err, (KeyboardInterrupt, SystemExit)):
                raise
            raise BagError(f"cannot open bag {self.path}: {describe_error(err)}; {_hint(hint_kind)}") from err

        if kind is None:
            storage = self._reader.readers[0]
            assert isinstance(storage, Reader2)
            ident = type(storage.storage).__name__
            sub = getattr(storage.storage, "storages", [])
            ident = type(sub[0]).__name__ if sub else ident
            kind = "mcap" if "Mcap" in ident else "sqlite3"
        self.storage: Storage = kind

        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        self._conns: dict[str, list[Any]] = {}
        for conn in self._reader.connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + max(int(conn.msgcount), 0)
            types.setdefault(conn.topic, normalize_msgtype(conn.msgtype))
            self._conns.setdefault(conn.topic, []).append(conn)
        self.message_count = int(sum(counts.values()))
        if self.message_count:
            self.start_ns = int(self._reader.start_time)
            # rosbags reports the end as one past the last message.
            self.end_ns = max(int(self._reader.end_time) - 1, self.start_ns)
        else:
            self.start_ns = self.end_ns = 0
        dur = self.end_ns - self.start_ns
        self.topics: dict[str, TopicInfo] = {
            name: TopicInfo(name, types[name], counts[name], _rate(counts[name], dur))
            for name in sorted(counts)
        }

    # ---------------------------------------------------------------- lifecycle

    def _cleanup(self) -> None:
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = None

    def close(self) -> None:
        """Close the bag (idempotent)."""
        reader = getattr(self, "_reader", None)
        if reader is not None and reader.stack is not None:
            reader.close()
        self._cleanup()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()  # with or without an exception: a reader has nothing to undo

    # ------------------------------------------------------------------- summary

    @property
    def duration_s(self) -> float:
        """Seconds from the first to the last message."""
        return (self.end_ns - self.start_ns) * 1e-9

    def info(self) -> BagInfo:
        """Storage, time span and per-topic type/count/rate."""
        return BagInfo(
            path=str(self.path),
            storage=self.storage,
            start_ns=self.start_ns,
            end_ns=self.end_ns,
            duration_s=self.duration_s,
            message_count=self.message_count,
            topics=list(self.topics.values()),
        )

    def topics_of_type(self, *msgtypes: str) -> list[str]:
        """Sorted names of the topics whose type is one of ``msgtypes`` (ROS 1 or 2 spelling)."""
        want = {normalize_msgtype(m) for m in msgtypes}
        return [t.name for t in self.topics.values() if t.msgtype in want]

    def resolve_topic(self, topic: str | None, msgtypes: tuple[str, ...], what: str) -> str:
        """The topic to read for ``what`` ("laser scan", "odometry", "image": in messages, and picks the flag).

        Given ``topic``: it must exist with one of ``msgtypes``. None: the single topic of those
        types. Otherwise BagError listing the candidates.
        """
        # the flags every bag-reading command has (vprtool.io.roles); never a made-up one
        flag = _ROLE_FLAGS.get(what, "--set topics.ROLE=TOPIC")
        table = {name: t.msgtype for name, t in self.topics.items()}
        return choose_topic(
            str(self.path), table, msgtypes, topic, what=what, role=what, flag=flag, types=", ".join(msgtypes),
            wording=_BAG_WORDING,
        )  # fmt: skip

    # ------------------------------------------------------------------ messages

    def _connections(self, topics: Iterable[str]) -> list[Any]:
        conns: list[Any] = []
        for name in topics:
            info = self.topics.get(name)
            if info is None:
                avail = ", ".join(self.topics) or "none"
                raise BagError(f"topic {name} is not in {self.path}; topics in this bag: {avail}")
            if info.msgtype not in SUPPORTED_TYPES:
                raise BagError(
                    f"topic {name} has type {info.msgtype}, which vprtool cannot decode "
                    f"(supported: {', '.join(SUPPORTED_TYPES)})"
                )
            conns.extend(self._conns[name])
        return conns

    def messages(
        self,
        topics: str | Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
        decode_images: bool = True,
    ) -> Iterator[tuple[str, int, Any]]:
        """Stream ``(topic, t_ns, msg)`` in record-time order, lazily.

        ``topics``: one name, several, or None for every topic of a supported type.
        ``start_ns``/``end_ns``: record-time window in ns, both inclusive.
        ``msg`` is LaserScan, Odometry, list[Transform] (TFMessage), Image or PoseStamped.
        Images: ``rgb`` is RGB uint8 (H, W, 3). With ``decode_images=False`` compressed images
        keep only ``encoded`` (decode later with :func:`decode_image`); raw ones are cheap and
        are always converted. A compressed image that cannot be decoded (or a raw one whose
        buffer is too short) is yielded with ``rgb=None, format="corrupt"`` and counted in
        ``corrupt_images``; an unsupported raw encoding raises BagError.
        Unknown or undecodable topics raise BagError at the call, before any message.
        """
        if topics is None:
            names = [t.name for t in self.topics.values() if t.msgtype in SUPPORTED_TYPES]
        elif isinstance(topics, str):
            names = [topics]
        else:
            names = list(topics)
        # Validated here, not in the generator, so a wrong topic fails at the call.
        conns = self._connections(names)
        if not conns:
            return iter(())
        return self._stream(conns, start_ns, end_ns, decode_images)

    def _stream(
        self, conns: list[Any], start_ns: int | None, end_ns: int | None, decode_images: bool
    ) -> Iterator[tuple[str, int, Any]]:
        reader = self._reader
        stop = None if end_ns is None else int(end_ns) + 1
        it = reader.messages(connections=conns, start=start_ns, stop=stop)
        while True:
            try:
                conn, t_ns, raw = next(it)
            except StopIteration:
                return
            except Exception as err:
                raise BagError(
                    f"error reading bag {self.path}: {describe_error(err)}; {_hint(self.storage)}"
                ) from err
            msgtype = normalize_msgtype(conn.msgtype)
            try:
                ros = reader.deserialize(raw, conn.msgtype)
            except Exception as err:
                raise BagError(
                    f"cannot decode a {msgtype} message on {conn.topic} at t={t_ns} ns in "
                    f"{self.path}: {describe_error(err)}; {_hint(self.storage)}"
                ) from err
            yield conn.topic, int(t_ns), self._convert(ros, msgtype, conn.topic, decode_images)

    def _convert(self, ros: Any, msgtype: str, topic: str, decode_images: bool) -> Any:
        if msgtype == SCAN:
            return bt.scan_from_ros(ros)
        if msgtype == ODOM:
            return bt.odometry_from_ros(ros)
        if msgtype in TF_TYPES:
            return bt.transforms_from_ros(ros)
        if msgtype == COMPRESSED_IMAGE:
            img = bt.compressed_from_ros(ros, topic, decode=decode_images)
        elif msgtype == IMAGE:
            img = bt.raw_from_ros(ros, topic)
        else:
            return bt.pose_from_ros(ros, msgtype)
        if img.format == CORRUPT:
            self.corrupt_images += 1
        return img

    def read_tf(
        self,
        tolerance_ns: int = 0,
        topics: Iterable[str] | None = None,
        on_add: Callable[[Transform], None] | None = None,
    ) -> TfBuffer:
        """Fill a :class:`TfBuffer` from the bag's TF topics (streamed).

        Default topics: every TFMessage topic; those named ``.../tf_static`` are static.
        Transforms from a frame to itself or with an empty frame name are skipped, as tf2
        rejects them. ``on_add`` sees every transform the buffer took (its stamps, its flip).
        """
        names = self.topics_of_type(*TF_TYPES) if topics is None else list(topics)
        buf = TfBuffer(tolerance_ns=tolerance_ns)
        for topic, _, tfs in self.messages(names):
            static = topic.rstrip("/").endswith("tf_static")
            for tf in tfs:
                try:
                    buf.add(tf, static=static)
                except TfError:
                    continue
                if on_add is not None:
                    on_add(tf)
        return buf


def open_bag(path: str | os.PathLike[str]) -> BagReader:
    """Open a ROS 1 ``.bag``, a ROS 2 bag folder (sqlite3 or MCAP) or a single ``.mcap``/``.db3``.

    Raises BagError (missing path, folder that is not a bag, truncated/corrupt or non-bag file,
    unreadable file) with a message saying what to do.
    """
    return BagReader(path)
