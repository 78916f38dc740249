"""One odometry reader and one alignment rule for every command.

Odometry is the pose of the base frame in the odom frame (metres, radians), from a
``nav_msgs/msg/Odometry`` topic or, when the bag has none, from TF ``odom→base``. It is read
whole (odometry is small: 50 Hz for an hour is 180 000 poses) into an :class:`OdomTrack`, which
answers "where was the base at time t" by interpolation.

**The alignment rule** (the same for relocalize, detect, build-db and check): a time is
covered when the nearest odometry sample is at most :data:`ODOM_TOLERANCE_NS` (0.2 s) away;
between samples the pose is interpolated (linear in x, y, shortest arc in yaw), within the
tolerance outside the first/last sample the end pose is held. Anything else has no pose: odometry
is never extrapolated or interpolated across a dropout longer than twice the tolerance.

**Clocks.** ``time_source="header"`` uses the message header stamps (what the sensor driver
says), ``"receive"`` the bag's record times (what the recorder saw; use it when a driver's clock
jumps). Stamps that go backwards are counted (``out_of_order``), reported, and the samples are
sorted by their stamp; never silently relabelled.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.tf import TfBuffer
from vprtool.core.trajectory import StampedPoses
from vprtool.core.types import LaserScan
from vprtool.errors import BagError, ConfigError, TfError
from vprtool.io.bag_types import TF_TYPES, fill_scan_timing

#: The one tolerance (ns) between a time and its nearest odometry sample.
ODOM_TOLERANCE_NS = 200_000_000


class OdometryGapError(BagError, ValueError):
    """A time without odometry within the tolerance. A ValueError too, so code written for
    :meth:`vprtool.core.trajectory.Trajectory.interpolate` (deskew) catches it unchanged."""


def message_time(t_rec: int, msg: Any, time_source: str) -> int:
    """The time (ns) a message counts at: its header stamp, or the record time ``t_rec``.

    A header stamp of 0 (a driver that does not stamp) falls back to the record time.
    """
    if time_source == "receive":
        return int(t_rec)
    if time_source != "header":
        raise ConfigError(f"frames.time_source must be header or receive, not {time_source!r}")
    t = int(getattr(msg, "t_ns", 0) or 0)
    return t if t > 0 else int(t_rec)


@dataclass
class OdomTrack(StampedPoses):
    """Base poses ``(n, 3)`` in the odom frame at strictly increasing ``t_ns`` (int64 ns).

    ``source``: e.g. ``"topic /odom"`` or ``"TF odom→base_footprint"``. ``out_of_order``:
    samples whose stamp is earlier than one before them in the bag (:func:`behind_count`);
    ``duplicates``: samples with the stamp of an earlier one (the last of them is kept).
    """

    t_ns: NDArray[np.int64]
    poses: NDArray[np.float64]
    source: str
    odom_frame: str
    base_frame: str
    out_of_order: int = 0
    duplicates: int = 0
    tolerance_ns: int = ODOM_TOLERANCE_NS

    def covered(self, t_ns: ArrayLike) -> NDArray[np.bool_]:
        """Mask: which times have a sample within the tolerance (see the module docstring)."""
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        i = np.searchsorted(self.t_ns, t)
        right = np.where(
            i < self.t_ns.size, self.t_ns[np.minimum(i, self.t_ns.size - 1)] - t, np.iinfo(np.int64).max
        )
        left = np.where(i > 0, t - self.t_ns[np.maximum(i - 1, 0)], np.iinfo(np.int64).max)
        return np.asarray(np.minimum(left, right) <= self.tolerance_ns)

    def at(self, t_ns: ArrayLike) -> NDArray[np.float64]:
        """Poses ``(m, 3)`` at the times ``t_ns`` (ns). Raises OdometryGapError (a BagError and a
        ValueError) for an uncovered time."""
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        ok = self.covered(t)
        if not np.all(ok):
            bad = int(t[np.argmin(ok)])
            raise OdometryGapError(
                f"no odometry ({self.source}) within {self.tolerance_ns * 1e-9:g} s of "
                f"t={bad * 1e-9:.3f} s ({int(np.count_nonzero(~ok))} of {t.size} times; odometry covers "
                f"{self.start_ns * 1e-9:.3f}…{self.end_ns * 1e-9:.3f} s)"
            )
        return self._interp(t)

    def at_or_none(self, t_ns: int) -> NDArray[np.float64] | None:
        """The pose at one time, or None when the time is not covered."""
        if not bool(self.covered(int(t_ns))[0]):
            return None
        out: NDArray[np.float64] = self._interp(np.array([int(t_ns)], dtype=np.int64))[0]
        return out

    def report(self) -> str:
        """One line about clock problems, ``""`` when there were none."""
        if not self.out_of_order and not self.duplicates:
            return ""
        return (
            f"odometry ({self.source}): {self.out_of_order} stamps went backwards, {self.duplicates} repeated; "
            "samples sorted by stamp (if the clock jumped, use --set frames.time_source=receive)"
        )


def behind_count(t_ns: NDArray[np.int64]) -> int:
    """How many stamps are earlier than some stamp before them in the stream (a clock that
    jumped back 1 s at 10 Hz puts the next 10 samples behind)."""
    if t_ns.size < 2:
        return 0
    latest = np.maximum.accumulate(t_ns)
    return int(np.count_nonzero(t_ns[1:] < latest[:-1]))


def _track(t: list[int], p: list[tuple[float, float, float]], source: str, odom: str, base: str) -> OdomTrack:
    ta = np.asarray(t, dtype=np.int64)
    pa = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    back = behind_count(ta)
    order = np.argsort(ta, kind="stable")
    ta, pa = ta[order], pa[order]
    keep = np.ones(ta.size, dtype=bool)
    keep[:-1] = ta[1:] != ta[:-1]  # last write wins on equal stamps
    dup = int(ta.size - np.count_nonzero(keep))
    return OdomTrack(ta[keep], pa[keep], source, odom, base, back, dup)


def read_odometry(
    bag: Any,
    topic: str | None,
    odom_frame: str,
    base_frame: str,
    time_source: str = "header",
    tf: TfBuffer | None = None,
) -> OdomTrack:
    """Read the odometry of ``bag`` into an :class:`OdomTrack`.

    ``topic``: a ``nav_msgs/msg/Odometry`` topic, or None for TF ``odom_frame→base_frame``
    (from ``/tf``; ``tf`` may pass an already-filled buffer). Frames are names without ``/``.
    Raises BagError when there are fewer than 2 samples (the filter and the spin finder need
    motion) or TF has no such transform.
    """
    t: list[int] = []
    p: list[tuple[float, float, float]] = []
    odom_frame, base_frame = odom_frame.lstrip("/"), base_frame.lstrip("/")
    if topic is not None:
        for _, t_rec, msg in bag.messages([topic]):
            t.append(message_time(t_rec, msg, time_source))
            p.append((float(msg.x), float(msg.y), float(msg.yaw)))
        source = f"topic {topic}"
    else:
        source = f"TF {odom_frame}→{base_frame}"
        stamps: list[int] = []
        buf = tf if tf is not None else TfBuffer()
        fill = tf is None
        names = bag.topics_of_type(*TF_TYPES)
        for top, t_rec, tfs in bag.messages(names):
            static = top.rstrip("/").endswith("tf_static")
            for x in tfs:
                if fill:
                    try:
                        buf.add(x, static=static)
                    except TfError:
                        continue
                if not static and {x.parent.lstrip("/"), x.child.lstrip("/")} & {odom_frame, base_frame}:
                    stamps.append(int(t_rec) if time_source == "receive" else int(x.t_ns))
        if not stamps:
            raise BagError(
                f"{bag.path}: no odometry: no nav_msgs/msg/Odometry topic and no TF {odom_frame}→{base_frame} on "
                "/tf; give an odometry topic with --odom-topic TOPIC, or the base frame with --base-frame NAME"
            )
        uniq = np.unique(np.asarray(stamps, dtype=np.int64))
        try:
            poses = buf.lookup_many(odom_frame, base_frame, uniq)
        except TfError as err:
            raise BagError(
                f"{bag.path}: cannot read odometry from TF {odom_frame}→{base_frame}: {err}; give an "
                "odometry topic with --odom-topic TOPIC, or the frames with --base-frame NAME and "
                "--set frames.odom=NAME"
            ) from None
        back = behind_count(np.asarray(stamps, dtype=np.int64))
        track = OdomTrack(uniq, poses, source, odom_frame, base_frame, back, 0)
        if len(track) < 2:
            raise BagError(
                f"{bag.path}: odometry ({source}) has fewer than 2 samples; the filter needs odometry"
            )
        return track
    track = _track(t, p, source, odom_frame, base_frame)
    if len(track) < 2:
        raise BagError(
            f"{bag.path}: odometry ({source}) has fewer than 2 messages; the filter needs odometry"
        )
    return track


def scans(
    bag: Any,
    topic: str,
    time_source: str = "header",
    start_ns: int | None = None,
    end_ns: int | None = None,
) -> Iterator[tuple[int, LaserScan]]:
    """Stream ``(t_ns, scan)`` of a LaserScan topic with the time that counts (``time_source``)
    as both ``t_ns`` and ``scan.t_ns``, and the sweep timing filled in from the stamps when the
    driver left ``scan_time``/``time_increment`` at 0 (see :func:`fill_scan_timing`).
    ``start_ns``/``end_ns``: record-time window (ns, inclusive)."""

    def raw() -> Iterator[tuple[int, LaserScan]]:
        for _, t_rec, s in bag.messages([topic], start_ns=start_ns, end_ns=end_ns):
            t = message_time(t_rec, s, time_source)
            if t != s.t_ns:
                s.t_ns = t
            yield t, s

    # A window whose scans hold no usable beam (all NaN/inf or outside [range_min, range_max])
    # would otherwise run a filter on nothing and end as "no convergence" or "no kidnap".
    seen, usable, first, last = 0, False, 0, 0
    for t, s in fill_scan_timing(raw()):
        seen += 1
        first, last = (t if seen == 1 else first), t
        usable = usable or bool(np.any(s.valid()))
        yield t, s
    if seen and not usable:
        t0 = int(getattr(bag, "start_ns", 0) or 0)
        raise BagError(
            f"scan topic {topic} has no valid ranges in {(first - t0) * 1e-9:.2f}…{(last - t0) * 1e-9:.2f} s "
            f"({seen} scans, every beam NaN/inf or outside range_min…range_max); check the recording "
            "or choose another --scan-topic"
        )


def scans_with_odometry(
    bag: Any,
    topic: str,
    track: OdomTrack,
    time_source: str = "header",
    start_ns: int | None = None,
    end_ns: int | None = None,
) -> Iterator[tuple[int, NDArray[np.float64] | None, LaserScan]]:
    """``(t_ns, odom_pose | None, scan)`` per scan: the base pose in odom at the scan's time
    under the one alignment rule (None when not covered)."""
    for t, s in scans(bag, topic, time_source, start_ns, end_ns):
        yield t, track.at_or_none(t), s
