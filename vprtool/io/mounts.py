"""Sensor mounts from TF: the laser's and the camera's pose in the robot's base frame.

A mount is planar ``(x, y, yaw)`` (metres, radians, in the base frame) plus ``flipped``: the
sensor is upside down (roll pi), which mirrors its beam angles, so a beam at angle ``a`` in the
laser frame points at ``yaw - a`` in the base frame instead of ``yaw + a``.

The mount comes from ``/tf_static`` or ``/tf`` at the scan's (image's) stamp, chained through
any intermediate frames (``base_footprint→base_link→laser``); ``frames.laser_pose`` /
``frames.camera_pose`` (``"x,y,yaw"``) replace TF for bags that lack it. A transform that is
not in the bag is an error naming both frames and the override, never a silent zero.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vprtool.core.tf import TfBuffer
from vprtool.core.types import LaserScan, Transform
from vprtool.errors import ConfigError, TfError


def _wrap(a: float) -> float:
    r = math.remainder(a, 2.0 * math.pi)
    return math.pi if r <= -math.pi else r


@dataclass(frozen=True)
class Mount:
    """Pose of a sensor frame in the base frame: metres, radians; ``flipped`` = upside down.

    ``source``: ``"tf_static"``, ``"tf"``, ``"config"`` (``frames.*_pose``) or ``"same frame"``.
    """

    x: float
    y: float
    yaw: float
    flipped: bool = False
    source: str = "tf_static"

    @property
    def pose(self) -> NDArray[np.float64]:
        """``[x, y, yaw]`` (the flip is not in it; see :func:`apply_laser_mount`)."""
        return np.array([self.x, self.y, self.yaw], dtype=np.float64)

    def compose(self, other: Mount) -> Mount:
        """``self ∘ other``: ``other`` is given in ``self``'s frame. Reflections compose too."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        ox, oy = other.x, (-other.y if self.flipped else other.y)
        yaw = self.yaw + (-other.yaw if self.flipped else other.yaw)
        return Mount(
            self.x + c * ox - s * oy,
            self.y + s * ox + c * oy,
            _wrap(yaw),
            self.flipped != other.flipped,
            other.source if other.source == "tf" else self.source,
        )

    def inverse(self) -> Mount:
        """The parent's pose in the sensor frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        ix, iy = -(c * self.x + s * self.y), s * self.x - c * self.y
        if self.flipped:
            # (R F)^-1 = F R^-1 = R F: same yaw, mirrored translation.
            return Mount(ix, -iy, self.yaw, True, self.source)
        return Mount(ix, iy, _wrap(-self.yaw), False, self.source)

    def describe(self) -> str:
        flip = ", upside down" if self.flipped else ""
        return (
            f"x {self.x:+.3f} m, y {self.y:+.3f} m, yaw {math.degrees(self.yaw):+.1f}°{flip} ({self.source})"
        )


def parse_pose(text: str, key: str) -> Mount:
    """``"x,y,yaw"`` (m, m, rad; optional 4th value ``flipped``/``1``) → Mount from the config."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        if len(parts) not in (3, 4):
            raise ValueError
        x, y, yaw = (float(p) for p in parts[:3])
        flipped = len(parts) == 4 and parts[3].lower() in ("1", "true", "flipped", "upside-down")
        if len(parts) == 4 and not flipped and parts[3].lower() not in ("0", "false", "upright"):
            raise ValueError
    except ValueError:
        raise ConfigError(
            f"frames.{key} {text!r} must be x,y,yaw (metres, metres, radians), optionally followed by "
            f",flipped for an upside-down sensor; e.g. --set frames.{key}=0.1,0,3.1416"
        ) from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ConfigError(f"frames.{key} {text!r} must be finite numbers")
    return Mount(x, y, _wrap(yaw), flipped, "config")


class MountTf:
    """A TF buffer plus each edge's flip flag (which the planar buffer drops).

    Build it with :func:`mount_tf_from_bag` (or fill ``buf``/``flips`` yourself in tests).
    """

    def __init__(self, buf: TfBuffer, flips: dict[tuple[str, str], bool]) -> None:
        self.buf = buf
        self.flips = flips

    def _path(self, a: str, b: str) -> list[str] | None:
        adj: dict[str, set[str]] = {}
        for p, c, _, _ in self.buf.edges():
            adj.setdefault(p, set()).add(c)
            adj.setdefault(c, set()).add(p)
        if a not in adj or b not in adj:
            return None
        prev = {a: a}
        q = deque([a])
        while q:
            cur = q.popleft()
            for nxt in sorted(adj[cur]):
                if nxt not in prev:
                    prev[nxt] = cur
                    q.append(nxt)
        if b not in prev:
            return None
        path = [b]
        while path[-1] != a:
            path.append(prev[path[-1]])
        return path[::-1]

    def mount(self, base: str, sensor: str, t_ns: int) -> Mount | None:
        """Pose of ``sensor`` in ``base`` at ``t_ns`` (ns), or None when TF has no path."""
        base, sensor = base.lstrip("/"), sensor.lstrip("/")
        path = self._path(base, sensor)
        if path is None:
            return None
        statics = {(p, c): st for p, c, st, _ in self.buf.edges()}
        out = Mount(0.0, 0.0, 0.0, False, "tf_static")
        for a, b in zip(path[:-1], path[1:], strict=True):
            fwd = (a, b) in statics
            parent, child = (a, b) if fwd else (b, a)
            try:
                x, y, yaw = (float(v) for v in self.buf.lookup(parent, child, int(t_ns)))
            except TfError:
                return None
            step = Mount(
                x,
                y,
                yaw,
                self.flips.get((parent, child), False),
                "tf_static" if statics[(parent, child)] else "tf",
            )
            out = out.compose(step if fwd else step.inverse())
        return out


def mount_tf_from_bag(bag: object, tolerance_ns: int = 500_000_000) -> MountTf:
    """Read every TF topic of a bag (``/tf_static`` static) into a :class:`MountTf`.

    ``tolerance_ns``: how far a scan stamp may lie outside a dynamic mount's TF coverage.
    """
    flips: dict[tuple[str, str], bool] = {}

    def flip(tf: Transform) -> None:
        flips.setdefault((tf.parent.lstrip("/"), tf.child.lstrip("/")), bool(tf.flipped))

    buf = bag.read_tf(tolerance_ns, on_add=flip)  # type: ignore[attr-defined]
    return MountTf(buf, flips)


def _missing(kind: str, key: str, base: str, sensor: str, t_ns: int, tf: MountTf | None) -> TfError:
    known = ", ".join(tf.buf.frames) if tf is not None and tf.buf.frames else "none"
    return TfError(
        f"no transform {base}→{sensor} (the {kind} mount) in the bag's /tf_static or /tf at "
        f"t={t_ns * 1e-9:.3f} s (TF frames: {known}); record it, or give the mount by hand with "
        f"--set frames.{key}=x,y,yaw (metres, metres, radians in {base})"
    )


def sensor_mount(
    tf: MountTf | None,
    base: str,
    sensor: str | None,
    t_ns: int,
    override: str | None,
    kind: str = "laser",
) -> Mount:
    """The mount of a ``kind`` ("laser" or "camera") sensor frame in ``base`` at ``t_ns``.

    ``override`` (``frames.laser_pose``/``frames.camera_pose``) wins over TF. A sensor whose
    frame is the base frame (or has no frame id) sits at the origin. Raises TfError naming both
    frames and ``--set frames.<kind>_pose=x,y,yaw`` when TF has no transform between them.
    """
    key = f"{kind}_pose"
    if override:
        return parse_pose(override, key)
    if not sensor or sensor.lstrip("/") == base.lstrip("/"):
        return Mount(0.0, 0.0, 0.0, False, "same frame")
    m = tf.mount(base, sensor, t_ns) if tf is not None else None
    if m is None:
        raise _missing(kind, key, base.lstrip("/"), sensor.lstrip("/"), t_ns, tf)
    return m


def laser_mount(tf: MountTf | None, base: str, laser: str | None, t_ns: int, override: str | None) -> Mount:
    """The laser's mount in ``base`` at the scan stamp ``t_ns`` (see :func:`sensor_mount`)."""
    return sensor_mount(tf, base, laser, t_ns, override, "laser")


def camera_yaw(tf: MountTf | None, base: str, camera: str | None, t_ns: int, override: str | None) -> float:
    """Heading (radians) of the camera's optical axis relative to the base's x axis.

    Camera frames come in two conventions: a body-style frame (x forward) and the ROS optical
    frame (z forward, x right: a ``*_optical_frame`` child). For an optical frame the optical
    axis is the frame's z axis, whose planar heading is the parent's yaw chain plus the optical
    rotation; we take the heading of the last non-optical frame on the chain, which is where
    drivers put the camera's body. Raises TfError like :func:`sensor_mount`.
    """
    name = (camera or "").lstrip("/")
    if name.endswith("optical_frame") and tf is not None and not override:
        path = tf._path(base.lstrip("/"), name)
        if path is not None and len(path) >= 2:
            body = path[-2]
            return sensor_mount(tf, base, body, t_ns, None, "camera").yaw
    return sensor_mount(tf, base, camera, t_ns, override, "camera").yaw


def apply_laser_mount(scan: LaserScan, mount: Mount) -> LaserScan:
    """The scan with its beam angles turned into the base frame's orientation.

    Beam ``i`` of the result points at ``mount.yaw ± (angle_min + i * angle_increment)`` (minus
    when the laser is upside down), so the rest of the code sees a forward-facing, upright laser
    at ``(mount.x, mount.y, 0)``; use that as the filter's laser pose. Beam order, ranges and
    timing are unchanged (deskew still walks the beams in the order they were taken).
    """
    sign = -1.0 if mount.flipped else 1.0
    amin = mount.yaw + sign * float(scan.angle_min)
    inc = sign * float(scan.angle_increment)
    amax = None if scan.angle_max is None else mount.yaw + sign * float(scan.angle_max)
    return dataclasses.replace(scan, angle_min=amin, angle_increment=inc, angle_max=amax)


def filter_laser_pose(mount: Mount) -> NDArray[np.float64]:
    """Laser pose ``[x, y, 0]`` to pair with a scan passed through :func:`apply_laser_mount`."""
    return np.array([mount.x, mount.y, 0.0], dtype=np.float64)


def prepare_scan(scan: LaserScan, mount: Mount) -> LaserScan:
    """What the filter should see of a driver's scan: every "no return" (NaN, inf, 0, outside
    ``[range_min, range_max]``) as NaN, and the beam angles in the base frame's orientation
    (:func:`apply_laser_mount`). Pair it with :func:`filter_laser_pose` ``(mount)``."""
    from vprtool.io.bag_types import scan_ranges

    clean = dataclasses.replace(scan, ranges=scan_ranges(scan).astype(np.float32))
    return apply_laser_mount(clean, mount)
