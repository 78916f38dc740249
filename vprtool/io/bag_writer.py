"""Write robot bags: ROS 2 folders (MCAP or sqlite3, Humble types) and ROS 1 ``.bag`` files
(Noetic types) from the :mod:`vprtool.core.types` dataclasses, on top of ``rosbags``.

Writing is atomic: the bag is built in a hidden sibling folder and renamed into place on a
clean close, so an interrupted write never leaves anything at ``path``. For the same calls,
the bytes written are identical run to run (no wall-clock time is stored). Times in ns.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import cv2
import numpy as np

from vprtool.core.types import Image, LaserScan, Odometry, PoseStamped, Transform
from vprtool.errors import BagError
from vprtool.io import bag_types as bt
from vprtool.io.bag_types import (
    COMPRESSED_IMAGE,
    IMAGE,
    ODOM,
    POSE,
    POSE_COV,
    SCAN,
    TF,
    TF_TYPES,
    decode_image,
    normalize_msgtype,
)
from vprtool.io.files import temp_name

__all__ = ["FORMATS", "BagFormat", "BagWriter", "describe_error", "writer_typestore"]

BagFormat = Literal["mcap", "sqlite3", "ros1"]
FORMATS: tuple[str, ...] = ("mcap", "sqlite3", "ros1")


def describe_error(err: BaseException) -> str:
    """A rosbags error as one readable phrase (its sentence, or its type and text)."""
    text = " ".join(str(a) for a in err.args).strip().rstrip(".") if err.args else ""
    name = type(err).__name__
    # rosbags' own errors carry a readable sentence; other exceptions need their type.
    if text and (name.endswith("ReaderError") or name.endswith("WriterError")):
        return text
    return f"{name}: {text}" if text else name


_TYPESTORES: dict[bool, Any] = {}


def writer_typestore(ros1: bool) -> Any:
    """Shared per process: a typestore caches its generated (de)serialisers, which are slow to build."""
    ts = _TYPESTORES.get(ros1)
    if ts is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        if ros1:
            ts = get_typestore(Stores.ROS1_NOETIC)
            # Noetic's store lacks tf2_msgs; this definition has the real ROS 1 md5sum.
            ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF))
        else:
            ts = get_typestore(Stores.ROS2_HUMBLE)
        _TYPESTORES[ros1] = ts
    return ts


def _tf_static_qos() -> list[Any]:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    # rosbag2 stores "infinite" durations as the largest representable rclcpp Duration.
    inf = QosTime(9223372036, 854775807)
    return [
        Qos(
            QosHistory.KEEP_LAST,
            1,
            QosReliability.RELIABLE,
            QosDurability.TRANSIENT_LOCAL,
            inf,
            inf,
            QosLiveliness.AUTOMATIC,
            inf,
            False,
        )
    ]


class BagWriter:
    """Write vprtool messages into a new bag, atomically.

    ``fmt``: ``"mcap"`` or ``"sqlite3"`` (ROS 2, CDR, Humble types; ``path`` is the bag folder)
    or ``"ros1"`` (``path`` is the ``.bag`` file, Noetic types). ``path`` must not exist unless
    ``overwrite``. Every message's header stamp and record time are the message's ``t_ns``
    (nanoseconds, >= 0). Use as a context manager; on an exception nothing is left at ``path``.
    """

    def __init__(self, path: str | os.PathLike[str], fmt: str = "mcap", *, overwrite: bool = False) -> None:
        if fmt not in FORMATS:
            raise BagError(f"unknown bag format {fmt!r}; choose one of {', '.join(FORMATS)}")
        self.path = Path(path)
        self.fmt = fmt
        self.overwrite = overwrite
        if os.path.lexists(self.path) and not overwrite:
            raise BagError(f"{self.path} already exists; remove it or choose another output path")
        ts = writer_typestore(fmt == "ros1")
        self.typestore = ts
        #: Low-level builder of rosbags messages for :meth:`write_message`.
        self.ros = bt.RosBuilder(ts, ros1=fmt == "ros1")
        self._conns: dict[tuple[str, str], Any] = {}
        self._writer: Any = None
        self._tmp: Path | None = None
        self.count = 0

    # ---------------------------------------------------------------- lifecycle

    def open(self) -> BagWriter:
        """Start writing into a hidden temporary sibling of ``path``."""
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        if self._writer is not None:
            return self
        parent = self.path.parent
        parent.mkdir(parents=True, exist_ok=True)
        # Named before it is made, so that a Ctrl-C right after the mkdir still finds it.
        self._tmp = temp_name(parent, f".{self.path.name}.", ".partial")
        # Inside the temporary folder the bag has its final name: ROS 2 names the storage file
        # after the bag folder and records that name in metadata.yaml.
        inner = self._tmp / self.path.name
        try:
            os.mkdir(self._tmp)
            if self.fmt == "ros1":
                self._writer = Writer1(inner)
            else:
                plugin = StoragePlugin.MCAP if self.fmt == "mcap" else StoragePlugin.SQLITE3
                self._writer = Writer2(inner, version=8, storage_plugin=plugin)
            self._writer.open()
        except BaseException as err:
            self._writer = None
            self._discard()
            if not isinstance(err, Exception):
                raise
            raise BagError(f"cannot create bag {self.path}: {describe_error(err)}") from err
        return self

    def close(self) -> None:
        """Finish the bag and move it to ``path``."""
        if self._writer is None or self._tmp is None:
            return
        writer, self._writer = self._writer, None
        try:
            try:
                writer.close()
            except Exception as err:
                raise BagError(f"cannot finish bag {self.path}: {describe_error(err)}") from err
            inner = self._tmp / self.path.name
            if os.path.lexists(self.path):
                if not self.overwrite:
                    raise BagError(f"{self.path} appeared while writing; not overwriting it")
                # Move the old bag into the temporary folder: it goes when that folder goes.
                os.replace(self.path, self._tmp / ".old")
            os.replace(inner, self.path)
        finally:
            self._discard()

    def abort(self) -> None:
        """Drop everything written so far; nothing appears at ``path``."""
        writer, self._writer = self._writer, None
        if writer is not None:
            # Best effort: the temporary folder is removed below whatever the writer says.
            with contextlib.suppress(Exception):
                writer.abort()
        self._discard()

    def _discard(self) -> None:
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # ------------------------------------------------------------------ writing

    def _connection(self, topic: str, msgtype: str, static_tf: bool = False) -> Any:
        key = (topic, msgtype)
        conn = self._conns.get(key)
        if conn is None:
            if self._writer is None:
                self.open()
            if self.fmt == "ros1":
                conn = self._writer.add_connection(
                    topic, msgtype, typestore=self.typestore, latching=1 if static_tf else None
                )
            else:
                qos = _tf_static_qos() if static_tf else ()
                conn = self._writer.add_connection(
                    topic, msgtype, typestore=self.typestore, offered_qos_profiles=qos
                )
            self._conns[key] = conn
        return conn

    def write_message(self, topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
        """Low level: write a rosbags message object built from ``self.typestore``.

        ``msgtype`` in the ROS 2 form; ``t_ns`` is the record time (ns, >= 0).
        """
        if int(t_ns) < 0:
            raise BagError(f"topic {topic}: negative time {t_ns} ns; bag times start at the epoch")
        msgtype = normalize_msgtype(msgtype)
        conn = self._connection(topic, msgtype, static_tf=msgtype in TF_TYPES and topic.endswith("tf_static"))
        try:
            if self.fmt == "ros1":
                data = self.typestore.serialize_ros1(msg, msgtype)
            else:
                data = self.typestore.serialize_cdr(msg, msgtype)
        except Exception as err:
            raise BagError(f"topic {topic}: cannot serialise a {msgtype}: {describe_error(err)}") from err
        self._writer.write(conn, int(t_ns), data)
        self.count += 1

    def write_scan(self, topic: str, scan: LaserScan) -> None:
        """Write a ``sensor_msgs/msg/LaserScan`` at ``scan.t_ns``."""
        self.write_message(topic, SCAN, scan.t_ns, self.ros.scan(topic, scan))

    def write_odometry(self, topic: str, odom: Odometry) -> None:
        """Write a ``nav_msgs/msg/Odometry`` (pose of child in frame, body twist) at ``odom.t_ns``."""
        self.write_message(topic, ODOM, odom.t_ns, self.ros.odometry(topic, odom))

    def write_tf(
        self,
        transforms: list[Transform],
        static: bool = False,
        *,
        topic: str | None = None,
        t_ns: int | None = None,
    ) -> None:
        """Write one ``tf2_msgs/msg/TFMessage`` on ``/tf`` (or ``/tf_static`` when ``static``).

        Each transform keeps its own stamp; the record time is ``t_ns`` or the latest stamp.
        ROS 2 ``/tf_static`` is offered with transient-local QoS, ROS 1 as latched.
        """
        if not transforms:
            raise BagError("write_tf needs at least one transform")
        name = topic or ("/tf_static" if static else "/tf")
        rec = max(tf.t_ns for tf in transforms) if t_ns is None else t_ns
        self.write_message(name, TF, rec, self.ros.tf_message(name, list(transforms)))

    def write_image(self, topic: str, img: Image, compressed: bool = True, jpeg_quality: int = 90) -> None:
        """Write an image at ``img.t_ns``.

        ``compressed``: ``sensor_msgs/msg/CompressedImage``; ``img.encoded`` is written as it is
        when ``img.format`` is jpeg or png, else ``img.rgb`` is JPEG-encoded at ``jpeg_quality``.
        Otherwise a raw ``sensor_msgs/msg/Image`` in rgb8 from ``img.rgb``.
        """
        if compressed and img.encoded is not None and img.format in ("jpeg", "png"):
            msg = self.ros.compressed_image(topic, img, img.encoded, img.format)
            self.write_message(topic, COMPRESSED_IMAGE, img.t_ns, msg)
            return
        rgb = img.rgb
        if rgb is None:
            rgb = decode_image(img).rgb
        if rgb is None:
            raise BagError(f"topic {topic}: image at t={img.t_ns} ns has no pixels to write")
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise BagError(f"topic {topic}: image must be RGB uint8 (H, W, 3), got {rgb.dtype} {rgb.shape}")
        if compressed:
            ok, buf = cv2.imencode(
                ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
            )
            if not ok:
                raise BagError(f"topic {topic}: OpenCV could not JPEG-encode the image")
            msg = self.ros.compressed_image(topic, img, buf.tobytes(), "jpeg")
            self.write_message(topic, COMPRESSED_IMAGE, img.t_ns, msg)
        else:
            self.write_message(topic, IMAGE, img.t_ns, self.ros.raw_image(topic, img, rgb))

    def write_pose(self, topic: str, pose: PoseStamped, with_covariance: bool = False) -> None:
        """Write a ``PoseStamped`` or (``with_covariance``) ``PoseWithCovarianceStamped``."""
        msgtype = POSE_COV if with_covariance else POSE
        self.write_message(topic, msgtype, pose.t_ns, self.ros.pose_stamped(topic, pose, with_covariance))
