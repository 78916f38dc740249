"""Conversion between rosbags message objects and the :mod:`vprtool.core.types` dataclasses.

Reading works on any rosbags message object with the ROS field names (ROS 1 and ROS 2
deserialise to the same field layout apart from ``Header.seq``). Writing builds messages from a
rosbags ``Typestore`` (ROS 2 Humble for MCAP/sqlite3, ROS 1 Noetic for ``.bag``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator
from typing import Any, TypedDict

import cv2
import numpy as np

from vprtool.core.geometry import quaternion_from_yaw, yaw_from_quaternion
from vprtool.core.types import Image, LaserScan, Odometry, PoseStamped, Transform
from vprtool.errors import BagError
from vprtool.io.quiet import NoiseCounter

#: Codec messages (libjpeg "Corrupt JPEG data ...") caught while decoding, process-wide.
DECODER_NOISE = NoiseCounter()

# Message type names, always in the ROS 2 form; ROS 1 names are normalised to these.
SCAN = "sensor_msgs/msg/LaserScan"
ODOM = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
TF_LEGACY = "tf/msg/tfMessage"  # ROS 1 ``tf`` package, same layout as TFMessage
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
POSE = "geometry_msgs/msg/PoseStamped"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"

SCAN_TYPES: tuple[str, ...] = (SCAN,)
ODOM_TYPES: tuple[str, ...] = (ODOM,)
TF_TYPES: tuple[str, ...] = (TF, TF_LEGACY)
IMAGE_TYPES: tuple[str, ...] = (IMAGE, COMPRESSED_IMAGE)
POSE_TYPES: tuple[str, ...] = (POSE, POSE_COV)
SUPPORTED_TYPES: tuple[str, ...] = SCAN_TYPES + ODOM_TYPES + TF_TYPES + IMAGE_TYPES + POSE_TYPES

RAW_ENCODINGS: tuple[str, ...] = (
    "rgb8",
    "bgr8",
    "rgba8",
    "bgra8",
    "mono8",
    "mono16",
    "bayer_rggb8",
    "bayer_bggr8",
    "bayer_gbrg8",
    "bayer_grbg8",
    "yuv422",
    "uyvy",
    "yuyv",
    "yuv422_yuy2",
)
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
# Two bytes per pixel: 16-bit grey, and packed 4:2:2 YUV (ROS "yuv422" is UYVY order).
_YUV_CODES = {
    "yuv422": cv2.COLOR_YUV2RGB_UYVY,
    "uyvy": cv2.COLOR_YUV2RGB_UYVY,
    "yuyv": cv2.COLOR_YUV2RGB_YUYV,
    "yuv422_yuy2": cv2.COLOR_YUV2RGB_YUYV,
}
# OpenCV names a Bayer pattern after the second row's first two pixels, ROS after the first
# row's: ROS bayer_rggb8 is OpenCV's BayerBG.
_BAYER_CODES = {
    "bayer_rggb8": cv2.COLOR_BayerBG2RGB,
    "bayer_bggr8": cv2.COLOR_BayerRG2RGB,
    "bayer_gbrg8": cv2.COLOR_BayerGR2RGB,
    "bayer_grbg8": cv2.COLOR_BayerGB2RGB,
}
_BYTES_PER_PIXEL = {
    **{k: v for k, v in _CHANNELS.items()},
    "mono16": 2,
    **{k: 2 for k in _YUV_CODES},
    **{k: 1 for k in _BAYER_CODES},
}

#: ``Image.format`` of a compressed image whose bytes could not be decoded. The stream goes on;
#: callers count these (see ``BagReader.corrupt_images``).
CORRUPT = "corrupt"


def normalize_msgtype(name: str) -> str:
    """ROS 1 style ``pkg/Type`` → ROS 2 style ``pkg/msg/Type``; ROS 2 names pass unchanged."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


# --------------------------------------------------------------------------- reading


def stamp_ns(header: Any) -> int:
    """Nanoseconds of a ``std_msgs/Header`` stamp."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _yaw(q: Any) -> float:
    return float(yaw_from_quaternion(q.x, q.y, q.z, q.w))


class _Planar(TypedDict):
    x: float
    y: float
    yaw: float


def _planar(position: Any, orientation: Any) -> _Planar:
    """A ROS position (m) and orientation quaternion as the planar ``x``, ``y`` (m) and ``yaw``
    (rad) of the message types."""
    return {"x": float(position.x), "y": float(position.y), "yaw": _yaw(orientation)}


def _flipped(q: Any) -> bool:
    """Whether the rotation turns the z axis downwards (R[2, 2] < 0): roll or pitch near pi."""
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    n = x * x + y * y + z * z + w * w
    return bool(n > 0 and 1.0 - 2.0 * (x * x + y * y) / n < 0.0)


def scan_from_ros(msg: Any) -> LaserScan:
    """``sensor_msgs/LaserScan`` → LaserScan (ranges copied to float32, NaN/inf kept)."""
    return LaserScan(
        t_ns=stamp_ns(msg.header),
        frame_id=str(msg.header.frame_id),
        angle_min=float(msg.angle_min),
        angle_increment=float(msg.angle_increment),
        range_min=float(msg.range_min),
        range_max=float(msg.range_max),
        ranges=np.array(msg.ranges, dtype=np.float32),
        angle_max=float(msg.angle_max),
        scan_time=float(msg.scan_time),
        time_increment=float(msg.time_increment),
    )


def odometry_from_ros(msg: Any) -> Odometry:
    """``nav_msgs/Odometry`` → Odometry (planar pose, body-frame twist)."""
    p = msg.pose.pose
    tw = msg.twist.twist
    return Odometry(
        t_ns=stamp_ns(msg.header),
        frame_id=str(msg.header.frame_id),
        child_frame_id=str(msg.child_frame_id),
        **_planar(p.position, p.orientation),
        vx=float(tw.linear.x),
        vy=float(tw.linear.y),
        wz=float(tw.angular.z),
    )


def transforms_from_ros(msg: Any) -> list[Transform]:
    """``tf2_msgs/TFMessage`` → list of Transform, each with its own header stamp."""
    out = []
    for ts in msg.transforms:
        tr = ts.transform
        out.append(
            Transform(
                t_ns=stamp_ns(ts.header),
                parent=str(ts.header.frame_id),
                child=str(ts.child_frame_id),
                **_planar(tr.translation, tr.rotation),
                z=float(tr.translation.z),
                flipped=_flipped(tr.rotation),
            )
        )
    return out


def pose_from_ros(msg: Any, msgtype: str) -> PoseStamped:
    """``PoseStamped`` / ``PoseWithCovarianceStamped`` → PoseStamped (covariance 6x6 kept)."""
    cov = None
    if msgtype == POSE_COV:
        pose = msg.pose.pose
        cov = np.array(msg.pose.covariance, dtype=np.float64).reshape(6, 6)
    else:
        pose = msg.pose
    return PoseStamped(
        t_ns=stamp_ns(msg.header),
        frame_id=str(msg.header.frame_id),
        **_planar(pose.position, pose.orientation),
        covariance=cov,
    )


def _sniff_format(data: bytes) -> str | None:
    if data[:3] == b"\xff\xd8\xff":
        return "jpeg"
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "png"
    return None


def decode_compressed(data: bytes, t_ns: int, frame_id: str, fmt_hint: str = "") -> Image:
    """Decode JPEG/PNG bytes to RGB uint8 with OpenCV.

    Undecodable bytes give ``Image(rgb=None, format="corrupt")`` rather than an exception, so
    one broken frame does not end a long stream.
    """
    fmt = _sniff_format(data) or (fmt_hint.split(";")[0].strip().lower() or "jpeg")
    buf = np.frombuffer(data, dtype=np.uint8)
    bgr = None
    # libjpeg/libpng complain on fd 2 about damaged data (once per image); that text is
    # counted in DECODER_NOISE, never printed, and the image is judged by the result alone.
    with DECODER_NOISE.quiet():
        try:
            bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
        except cv2.error:
            bgr = None
    if bgr is None:
        return Image(t_ns=t_ns, frame_id=frame_id, rgb=None, format=CORRUPT, encoded=data)
    rgb = np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
    return Image(t_ns=t_ns, frame_id=frame_id, rgb=rgb, format=fmt, encoded=data)


def decode_image(img: Image) -> Image:
    """Decode an image read with ``decode_images=False`` (a no-op when ``rgb`` is set)."""
    if img.rgb is not None or img.encoded is None or img.format == CORRUPT:
        return img
    return decode_compressed(img.encoded, img.t_ns, img.frame_id, img.format)


def compressed_from_ros(msg: Any, topic: str, decode: bool = True) -> Image:
    """``sensor_msgs/CompressedImage`` → Image (``encoded`` keeps the original bytes)."""
    t_ns = stamp_ns(msg.header)
    frame_id = str(msg.header.frame_id)
    hint = str(msg.format)
    if "compresseddepth" in hint.lower().replace(" ", ""):
        raise BagError(
            f"topic {topic}: CompressedImage format {hint!r} is a depth image, not a colour image; "
            "choose a colour image topic with --image-topic"
        )
    data = bytes(msg.data)
    if not decode:
        fmt = _sniff_format(data) or (hint.split(";")[0].strip().lower() or "jpeg")
        return Image(t_ns=t_ns, frame_id=frame_id, rgb=None, format=fmt, encoded=data)
    return decode_compressed(data, t_ns, frame_id, hint)


def raw_from_ros(msg: Any, topic: str) -> Image:
    """``sensor_msgs/Image`` → Image with RGB uint8 pixels.

    Encodings: rgb8, bgr8, rgba8, bgra8, mono8, mono16 (scaled to 8 bits by its top byte),
    bayer_rggb8/bggr8/gbrg8/grbg8 (OpenCV demosaicing), yuv422 (= uyvy), uyvy, yuyv
    (= yuv422_yuy2). Raises BagError for any other encoding. A buffer too short for
    ``height * step`` gives a ``format="corrupt"`` image (as a broken compressed frame does).
    """
    t_ns = stamp_ns(msg.header)
    frame_id = str(msg.header.frame_id)
    enc = str(msg.encoding)
    key = enc.lower()
    bpp = _BYTES_PER_PIXEL.get(key)
    if bpp is None:
        raise BagError(
            f"topic {topic}: raw image encoding {enc!r} is not supported (supported: "
            f"{', '.join(RAW_ENCODINGS)}, or a CompressedImage in jpeg/png); convert the images, "
            "e.g. republish them as rgb8 or compressed"
        )
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if step < w * bpp or data.size < h * step or h == 0 or w == 0:
        return Image(t_ns=t_ns, frame_id=frame_id, rgb=None, format=CORRUPT, encoded=None)
    rows = data[: h * step].reshape(h, step)[:, : w * bpp]
    if key in _CHANNELS:
        ch = _CHANNELS[key]
        px = rows.reshape(h, w, ch)
        if key == "rgb8":
            rgb = px.copy()
        elif key == "bgr8":
            rgb = np.ascontiguousarray(px[:, :, ::-1])
        elif key == "rgba8":
            rgb = np.ascontiguousarray(px[:, :, :3])
        elif key == "bgra8":
            rgb = np.ascontiguousarray(px[:, :, 2::-1])
        else:  # mono8
            rgb = np.ascontiguousarray(np.repeat(px, 3, axis=2))
    elif key == "mono16":
        order = ">u2" if int(getattr(msg, "is_bigendian", 0)) else "<u2"
        grey = np.ascontiguousarray(rows).view(order).reshape(h, w)
        g8 = (grey >> 8).astype(np.uint8)
        rgb = np.ascontiguousarray(np.repeat(g8[:, :, None], 3, axis=2))
    elif key in _BAYER_CODES:
        rgb = np.ascontiguousarray(cv2.cvtColor(np.ascontiguousarray(rows), _BAYER_CODES[key]))
    else:  # packed YUV 4:2:2
        if w % 2:
            return Image(t_ns=t_ns, frame_id=frame_id, rgb=None, format=CORRUPT, encoded=None)
        packed = np.ascontiguousarray(rows).reshape(h, w, 2)
        rgb = np.ascontiguousarray(cv2.cvtColor(packed, _YUV_CODES[key]))
    return Image(t_ns=t_ns, frame_id=frame_id, rgb=rgb.astype(np.uint8, copy=False), format=key, encoded=None)


# --------------------------------------------------------------------------- laser scans


def scan_ranges(scan: LaserScan) -> np.ndarray:
    """Ranges (metres, float64) with every "no return" as NaN, whatever the driver wrote.

    Drivers mark a missing echo with NaN, +inf, -inf or 0, and some write values outside their
    own ``[range_min, range_max]``; all of these become NaN. When ``range_max`` is 0 or not
    finite (a driver that leaves it unset) only the upper clip is skipped.
    """
    r = np.asarray(scan.ranges, dtype=np.float64).copy()
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(r) | (r <= 0.0)
        lo = float(scan.range_min)
        if math.isfinite(lo) and lo > 0:
            bad |= r < lo
        hi = float(scan.range_max)
        if math.isfinite(hi) and hi > 0:
            bad |= r > hi
    r[bad] = np.nan
    return r


def scan_angles(scan: LaserScan) -> np.ndarray:
    """Beam angles (radians, laser frame): ``angle_min + i * angle_increment``.

    Works for asymmetric fields of view and a negative increment (a counter-rotating head);
    ``angle_max`` is not trusted (drivers disagree by one beam about it).
    """
    return float(scan.angle_min) + float(scan.angle_increment) * np.arange(
        np.asarray(scan.ranges).size, dtype=np.float64
    )


def scan_period_s(scan: LaserScan, stamp_period_s: float | None) -> tuple[float, float]:
    """``(scan_time, time_increment)`` in seconds, filled in when the driver left them 0.

    ``stamp_period_s``: the time between this scan's stamp and its neighbour's (the rotation
    period of a spinning lidar). Missing ``time_increment`` is the time the head takes to
    turn by one ``angle_increment`` at that period. Both 0 when nothing is known.
    """
    st = float(scan.scan_time) if math.isfinite(scan.scan_time) and scan.scan_time > 0 else 0.0
    ti = float(scan.time_increment)
    ti = abs(ti) if math.isfinite(ti) and ti != 0 else 0.0
    if st <= 0 and ti > 0:
        st = ti * np.asarray(scan.ranges).size
    if st <= 0 and stamp_period_s is not None and stamp_period_s > 0:
        st = float(stamp_period_s)
    if ti <= 0 and st > 0:
        ti = abs(float(scan.angle_increment)) / (2.0 * math.pi) * st
    return st, ti


def fill_scan_timing(scans: Iterable[tuple[int, LaserScan]]) -> Iterator[tuple[int, LaserScan]]:
    """Stream ``(t_ns, scan)`` with ``scan_time``/``time_increment`` filled from the stamps.

    A scan without them gets the period to the next scan's stamp (the last one: to the previous
    scan's), so deskewing works on drivers that do not publish the timing. One scan is held
    back to look ahead. Scans that have their timing pass unchanged.
    """
    held: tuple[int, LaserScan] | None = None
    last_period: float | None = None
    for item in scans:
        if held is not None:
            period = (item[1].t_ns - held[1].t_ns) * 1e-9
            if period > 0:
                last_period = period
            yield held[0], _with_timing(held[1], last_period)
        held = item
    if held is not None:
        yield held[0], _with_timing(held[1], last_period)


def _with_timing(scan: LaserScan, period_s: float | None) -> LaserScan:
    st, ti = scan_period_s(scan, period_s)
    if st == scan.scan_time and ti == scan.time_increment:
        return scan
    return dataclasses.replace(scan, scan_time=st, time_increment=ti)


# --------------------------------------------------------------------------- writing


class RosBuilder:
    """Builds rosbags message objects of one typestore from vprtool dataclasses."""

    def __init__(self, typestore: Any, ros1: bool) -> None:
        self.ts = typestore
        self.ros1 = ros1
        self._seq: dict[str, int] = {}
        T = typestore.types
        self._Header = T["std_msgs/msg/Header"]
        self._Time = T["builtin_interfaces/msg/Time"]
        self._Point = T["geometry_msgs/msg/Point"]
        self._Vector3 = T["geometry_msgs/msg/Vector3"]
        self._Quat = T["geometry_msgs/msg/Quaternion"]
        self._Pose = T["geometry_msgs/msg/Pose"]

    def header(self, t_ns: int, frame_id: str, topic: str) -> Any:
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        stamp = self._Time(sec=sec, nanosec=nsec)
        if self.ros1:
            # ROS 1 headers carry a per-publisher sequence number.
            seq = self._seq.get(topic, 0)
            self._seq[topic] = seq + 1
            return self._Header(seq=seq, stamp=stamp, frame_id=frame_id)
        return self._Header(stamp=stamp, frame_id=frame_id)

    def quat(self, yaw: float) -> Any:
        x, y, z, w = quaternion_from_yaw(float(yaw))
        return self._Quat(x=x, y=y, z=z, w=w)

    def pose(self, x: float, y: float, yaw: float, z: float = 0.0) -> Any:
        return self._Pose(
            position=self._Point(x=float(x), y=float(y), z=float(z)), orientation=self.quat(yaw)
        )

    def scan(self, topic: str, s: LaserScan) -> Any:
        n = int(s.ranges.size)
        angle_max = (
            float(s.angle_max)
            if s.angle_max is not None
            else float(s.angle_min + s.angle_increment * max(n - 1, 0))
        )
        return self.ts.types[SCAN](
            header=self.header(s.t_ns, s.frame_id, topic),
            angle_min=float(s.angle_min),
            angle_max=angle_max,
            angle_increment=float(s.angle_increment),
            time_increment=float(s.time_increment),
            scan_time=float(s.scan_time),
            range_min=float(s.range_min),
            range_max=float(s.range_max),
            ranges=np.ascontiguousarray(s.ranges, dtype=np.float32).reshape(-1),
            intensities=np.zeros(0, dtype=np.float32),
        )

    def odometry(self, topic: str, o: Odometry) -> Any:
        T = self.ts.types
        twist = T["geometry_msgs/msg/Twist"](
            linear=self._Vector3(x=float(o.vx), y=float(o.vy), z=0.0),
            angular=self._Vector3(x=0.0, y=0.0, z=float(o.wz)),
        )
        zeros = np.zeros(36, dtype=np.float64)
        return T[ODOM](
            header=self.header(o.t_ns, o.frame_id, topic),
            child_frame_id=o.child_frame_id,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(o.x, o.y, o.yaw), covariance=zeros),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=zeros.copy()),
        )

    def tf_message(self, topic: str, tfs: list[Transform]) -> Any:
        T = self.ts.types
        stamped = []
        for tf in tfs:
            x, y, z, w = quaternion_from_yaw(float(tf.yaw))
            if tf.flipped:
                # yaw then roll pi: q_yaw * (1, 0, 0, 0) = (cos(yaw/2), sin(yaw/2), 0, 0)
                x, y, z, w = w, z, 0.0, 0.0
            stamped.append(
                T["geometry_msgs/msg/TransformStamped"](
                    header=self.header(tf.t_ns, tf.parent, topic),
                    child_frame_id=tf.child,
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=self._Vector3(x=float(tf.x), y=float(tf.y), z=float(tf.z)),
                        rotation=self._Quat(x=x, y=y, z=z, w=w),
                    ),
                )
            )
        return T[TF](transforms=stamped)

    def raw_image(self, topic: str, img: Image, rgb: np.ndarray) -> Any:
        h, w = int(rgb.shape[0]), int(rgb.shape[1])
        data = np.ascontiguousarray(rgb, dtype=np.uint8).reshape(-1)
        return self.raw_image_bytes(topic, img.t_ns, img.frame_id, data, h, w, "rgb8", w * 3)

    def raw_image_bytes(
        self,
        topic: str,
        t_ns: int,
        frame_id: str,
        data: np.ndarray,
        height: int,
        width: int,
        encoding: str,
        step: int,
    ) -> Any:
        """A ``sensor_msgs/Image`` with any encoding and row stride (bytes), as given."""
        return self.ts.types[IMAGE](
            header=self.header(t_ns, frame_id, topic),
            height=int(height),
            width=int(width),
            encoding=encoding,
            is_bigendian=0,
            step=int(step),
            data=np.ascontiguousarray(data, dtype=np.uint8).reshape(-1),
        )

    def compressed_image(self, topic: str, img: Image, data: bytes, fmt: str) -> Any:
        return self.ts.types[COMPRESSED_IMAGE](
            header=self.header(img.t_ns, img.frame_id, topic),
            format=fmt,
            data=np.frombuffer(data, dtype=np.uint8),
        )

    def pose_stamped(self, topic: str, p: PoseStamped, with_covariance: bool) -> Any:
        T = self.ts.types
        header = self.header(p.t_ns, p.frame_id, topic)
        pose = self.pose(p.x, p.y, p.yaw)
        if not with_covariance:
            return T[POSE](header=header, pose=pose)
        cov = (
            np.zeros(36, dtype=np.float64)
            if p.covariance is None
            else np.asarray(p.covariance, dtype=np.float64).reshape(-1)
        )
        if cov.size != 36:
            raise BagError(f"topic {topic}: pose covariance must have 36 values (6x6), got {cov.size}")
        return T[POSE_COV](
            header=header,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
        )
