"""Read CARMEN laser logs (plain text, optionally gzip-compressed), streaming, one record at a time.

Supported lines (everything else is counted and skipped):

- ``FLASER n r1..rn x y theta odom_x odom_y odom_theta timestamp host logger_timestamp``
  (``RLASER`` the same for the rear laser). ``x y theta`` is the laser pose, ``odom_*`` the
  robot's odometry pose, metres/radians; in *corrected* logs (poses after SLAM) both are the
  same corrected pose. The line says nothing about the beam geometry: see
  :func:`flaser_geometry`.
- ``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r1..rn
  m rem1..remm laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv fsd ssd
  turn_axis timestamp host logger_timestamp`` (newer CARMEN, explicit geometry).
- ``ODOM x y theta tv rv accel timestamp host logger_timestamp``.
- ``TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta timestamp host logger_timestamp``.
- ``PARAM name value [timestamp host logger_timestamp]``.
- ``NEFF value``: GMapping's effective particle count after the preceding scan.
- ``# ...`` comments.

Ranges at or above the log's "no return" marker (SICK lasers write about 81.8 m; some logs use
50 m) are returned as ``inf``. Times are seconds as written in the log (the first, IPC,
timestamp of a line).
"""

from __future__ import annotations

import gzip
import io
import math
import os
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray

from vprtool.core.types import LaserScan
from vprtool.errors import BagError
from vprtool.io.files import require_regular

__all__ = [
    "DEFAULT_NO_RETURN_M",
    "MAX_COORD_M",
    "CarmenInfo",
    "CarmenLaser",
    "CarmenNeff",
    "CarmenOdom",
    "CarmenParam",
    "CarmenRecord",
    "CarmenTruePos",
    "carmen_info",
    "flaser_geometry",
    "iter_carmen",
    "laser_to_scan",
]

#: Ranges at or above this many metres mean "no return" unless the log or the caller says
#: otherwise. Real indoor SICK returns in the Radish logs stay below ~40 m; the markers are
#: 81.83/81.91 m (SICK LMS "cm mode" overflow) or 50 m.
DEFAULT_NO_RETURN_M = 50.0

_MAX_PARAMS = ("robot_front_laser_max", "robot_rear_laser_max")
_KNOWN = ("FLASER", "RLASER", "ROBOTLASER1", "ODOM", "TRUEPOS", "PARAM", "NEFF")


@dataclass
class CarmenLaser:
    """One laser scan line (FLASER, RLASER or ROBOTLASER1).

    ``ranges``: metres, float32, ``inf`` for "no return". ``pose``: laser pose (x, y, theta) in
    the log's world frame; ``odom_pose``: robot odometry pose. ``t_s``: the line's timestamp
    (seconds). ``start_angle``/``fov``/``angle_increment``/``max_range`` (radians, metres) are
    only known for ROBOTLASER1 lines (None for FLASER/RLASER).
    """

    kind: str
    ranges: NDArray[np.float32]
    pose: tuple[float, float, float]
    odom_pose: tuple[float, float, float]
    t_s: float
    host: str = ""
    logger_t_s: float | None = None
    line: int = 0
    start_angle: float | None = None
    fov: float | None = None
    angle_increment: float | None = None
    max_range: float | None = None


@dataclass
class CarmenOdom:
    """An ODOM line: odometry pose (m, rad), translational/rotational velocity (m/s, rad/s)."""

    x: float
    y: float
    theta: float
    tv: float
    rv: float
    accel: float
    t_s: float
    host: str = ""
    line: int = 0


@dataclass
class CarmenTruePos:
    """A TRUEPOS line (simulator logs): true and odometry pose."""

    pose: tuple[float, float, float]
    odom_pose: tuple[float, float, float]
    t_s: float
    line: int = 0


@dataclass
class CarmenParam:
    """A PARAM line: parameter name and its value as written (a string)."""

    name: str
    value: str
    line: int = 0

    def as_float(self) -> float | None:
        """The value as a number, or None when it is not one (``on``, ``off`` ...)."""
        try:
            return float(self.value)
        except ValueError:
            return None


@dataclass
class CarmenNeff:
    """A NEFF line: effective particle count of the SLAM filter after the preceding scan."""

    value: float
    after_t_s: float | None = None
    line: int = 0


CarmenRecord = CarmenLaser | CarmenOdom | CarmenTruePos | CarmenParam | CarmenNeff


def _open_text(path: Path) -> IO[str]:
    """Open a plain or gzip-compressed log as text; the compression is sniffed, not guessed."""
    if not os.path.lexists(path):
        raise BagError(f"CARMEN log not found: {path}; give the path of a .log or .log.gz file")
    if path.is_dir():
        raise BagError(f"{path} is a folder; give the path of a CARMEN .log or .log.gz file")
    require_regular(path, "CARMEN log", BagError)
    try:
        with path.open("rb") as f:
            head = f.read(2)
    except OSError as err:
        raise BagError(f"cannot read CARMEN log {path}: {err.strerror or err}") from err
    if head == b"\x1f\x8b":
        return io.TextIOWrapper(gzip.open(path, "rb"), encoding="ascii", errors="replace")
    return path.open("r", encoding="ascii", errors="replace")


#: Largest plausible |x|, |y| of a pose (m): real logs span metres to kilometres. A corrupt
#: number (x = 1e7) must be an error here, not a loop of a billion odometry sub-steps later.
MAX_COORD_M = 1.0e5
#: Largest plausible |theta| (rad); some loggers do not wrap it, none turn a thousand times.
MAX_THETA_RAD = 1.0e3
#: Largest plausible |timestamp| (s): about 3000 years of Unix time.
MAX_STAMP_S = 1.0e11
#: Most beams one scan line may claim.
MAX_BEAMS = 100_000


def _bad(path: Path, lineno: int, what: str) -> BagError:
    return BagError(
        f"CARMEN log {path} line {lineno}: {what}; fix or delete the line, or skip malformed lines "
        "(`vprtool import carmen --skip-malformed`; strict=False in iter_carmen)"
    )


def _floats(tokens: list[str], path: Path, lineno: int) -> list[float]:
    try:
        vals = [float(t) for t in tokens]
    except ValueError:
        raise _bad(path, lineno, f"expected numbers, got {' '.join(tokens[:6])!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise _bad(path, lineno, "non-finite number")
    return vals


def _check_pose(v: list[float], what: str, path: Path, lineno: int) -> None:
    """Range-check (x, y, theta): a corrupt number is an error naming the line."""
    for name, val, lim in (
        ("x", v[0], MAX_COORD_M),
        ("y", v[1], MAX_COORD_M),
        ("theta", v[2], MAX_THETA_RAD),
    ):
        if abs(val) > lim:
            unit = "rad" if name == "theta" else "m"
            raise _bad(path, lineno, f"{what} {name} = {val:g} {unit} is out of range (|{name}| <= {lim:g})")


def _check_stamp(t: float, path: Path, lineno: int) -> None:
    if abs(t) > MAX_STAMP_S:
        raise _bad(path, lineno, f"timestamp {t:g} s is out of range (|t| <= {MAX_STAMP_S:g})")


def _ranges(tokens: list[str], no_return: float, path: Path, lineno: int) -> NDArray[np.float32]:
    try:
        r = np.array(tokens, dtype=np.float64)
    except ValueError:
        raise _bad(path, lineno, "a range reading is not a number") from None
    r[~np.isfinite(r) | (r >= no_return)] = np.inf
    return r.astype(np.float32)


def _pose(v: list[float]) -> tuple[float, float, float]:
    return (v[0], v[1], v[2])


def _parse_flaser(kind: str, tok: list[str], no_return: float, path: Path, lineno: int) -> CarmenLaser:
    if len(tok) < 2:
        raise _bad(path, lineno, f"{kind} without a beam count")
    try:
        n = int(tok[1])
    except ValueError:
        raise _bad(path, lineno, f"{kind} beam count {tok[1]!r} is not an integer") from None
    # n ranges, 6 pose values and at least the timestamp.
    if n < 1 or n > MAX_BEAMS or len(tok) < 2 + n + 7:
        raise _bad(path, lineno, f"{kind} says {n} beams but has {len(tok)} fields (need {n + 9}+)")
    ranges = _ranges(tok[2 : 2 + n], no_return, path, lineno)
    v = _floats(tok[2 + n : 2 + n + 7], path, lineno)
    _check_pose(v[0:3], f"{kind} laser pose", path, lineno)
    _check_pose(v[3:6], f"{kind} odometry pose", path, lineno)
    _check_stamp(v[6], path, lineno)
    host = tok[2 + n + 7] if len(tok) > 2 + n + 7 else ""
    logger = _opt_float(tok, 2 + n + 8)
    return CarmenLaser(kind, ranges, _pose(v[0:3]), _pose(v[3:6]), v[6], host, logger, lineno)


def _parse_robotlaser(tok: list[str], no_return: float, path: Path, lineno: int) -> CarmenLaser:
    # ROBOTLASER1 type start fov res maxrange accuracy remission_mode n r.. m rem.. 6 poses
    # tv rv fsd ssd turn_axis timestamp host logger
    if len(tok) < 9:
        raise _bad(path, lineno, "ROBOTLASER1 line too short")
    head = _floats(tok[2:7], path, lineno)
    try:
        n = int(tok[8])
        m = int(tok[9 + n])
    except (ValueError, IndexError):
        raise _bad(path, lineno, "ROBOTLASER1 reading counts are not integers") from None
    base = 10 + n + m
    if n < 1 or n > MAX_BEAMS or m < 0 or len(tok) < base + 12:
        raise _bad(path, lineno, f"ROBOTLASER1 says {n} beams, {m} remissions but has {len(tok)} fields")
    start, fov, res, max_range, _acc = head
    if abs(start) > 2 * math.pi or not 0 < fov <= 2 * math.pi + 1e-6 or not 0 < res <= 2 * math.pi:
        raise _bad(
            path,
            lineno,
            f"ROBOTLASER1 beam geometry start {start:g}, fov {fov:g}, step {res:g} rad is invalid",
        )
    marker = min(no_return, max_range) if max_range > 0 else no_return
    ranges = _ranges(tok[9 : 9 + n], marker, path, lineno)
    v = _floats(tok[base : base + 12], path, lineno)
    _check_pose(v[0:3], "ROBOTLASER1 laser pose", path, lineno)
    _check_pose(v[3:6], "ROBOTLASER1 robot pose", path, lineno)
    _check_stamp(v[11], path, lineno)
    host = tok[base + 12] if len(tok) > base + 12 else ""
    logger = _opt_float(tok, base + 13)
    return CarmenLaser(
        "ROBOTLASER1",
        ranges,
        _pose(v[0:3]),
        _pose(v[3:6]),
        v[11],
        host,
        logger,
        lineno,
        start_angle=start,
        fov=fov,
        angle_increment=res,
        max_range=max_range,
    )


def _opt_float(tok: list[str], i: int) -> float | None:
    if i >= len(tok):
        return None
    try:
        return float(tok[i])
    except ValueError:
        return None


def iter_carmen(
    path: str | os.PathLike[str],
    *,
    no_return_m: float | None = None,
    strict: bool = True,
    kinds: tuple[str, ...] | None = None,
    stats: dict[str, int] | None = None,
) -> Iterator[CarmenRecord]:
    """Stream the records of a CARMEN log in file order.

    ``no_return_m``: ranges at or above this (metres) become ``inf``. None: the log's
    ``robot_front_laser_max``/``robot_rear_laser_max`` PARAM when one came before the scan,
    capped at :data:`DEFAULT_NO_RETURN_M`. ``strict``: raise BagError on a malformed line (with
    its number); otherwise skip it and count it under ``stats["malformed"]``. ``kinds``: only
    yield these line types (e.g. ``("FLASER",)``); other lines are counted, not parsed
    (PARAMs always are: they can set the no-return threshold).
    ``stats``: a dict filled with the count of every line type seen (``"unknown"`` for types
    this reader does not know, ``"comment"``, ``"malformed"``).
    """
    p = Path(path)
    counts = stats if stats is not None else {}
    explicit = no_return_m is not None
    no_return = float(no_return_m) if no_return_m is not None else DEFAULT_NO_RETURN_M
    last_t: float | None = None
    want = None if kinds is None else set(kinds)
    f = _open_text(p)
    try:
        lineno = 0
        while True:
            try:
                line = f.readline()
            except (EOFError, OSError, zlib.error) as err:
                raise BagError(
                    f"CARMEN log {p} is truncated or corrupt after line {lineno} ({err}); "
                    "copy it again or decompress what is left with `zcat`"
                ) from err
            if not line:
                break
            lineno += 1
            s = line.strip()
            if not s:
                continue
            if s.startswith("#"):
                counts["comment"] = counts.get("comment", 0) + 1
                continue
            kind = s.split(None, 1)[0]
            if want is not None and kind not in want and kind != "PARAM":
                # Not asked for: count it without parsing it (PARAMs are always read, they
                # can change the no-return threshold).
                key = kind if kind in _KNOWN else "unknown"
                counts[key] = counts.get(key, 0) + 1
                continue
            tok = s.split()
            try:
                rec = _parse(kind, tok, no_return, last_t, p, lineno)
            except BagError:
                if strict:
                    raise
                counts["malformed"] = counts.get("malformed", 0) + 1
                continue
            if rec is None:
                counts["unknown"] = counts.get("unknown", 0) + 1
                continue
            counts[kind] = counts.get(kind, 0) + 1
            if isinstance(rec, CarmenParam) and not explicit and rec.name in _MAX_PARAMS:
                v = rec.as_float()
                if v is not None and v > 0:
                    no_return = min(DEFAULT_NO_RETURN_M, v)
            if isinstance(rec, (CarmenLaser, CarmenOdom, CarmenTruePos)):
                last_t = rec.t_s
            if want is None or kind in want:
                yield rec
    finally:
        f.close()


def _parse(
    kind: str, tok: list[str], no_return: float, last_t: float | None, path: Path, lineno: int
) -> CarmenRecord | None:
    if kind in ("FLASER", "RLASER"):
        return _parse_flaser(kind, tok, no_return, path, lineno)
    if kind == "ROBOTLASER1":
        return _parse_robotlaser(tok, no_return, path, lineno)
    if kind == "ODOM":
        if len(tok) < 8:
            raise _bad(path, lineno, f"ODOM needs 7 numbers, has {len(tok) - 1} fields")
        v = _floats(tok[1:8], path, lineno)
        _check_pose(v[0:3], "ODOM pose", path, lineno)
        _check_stamp(v[6], path, lineno)
        host = tok[8] if len(tok) > 8 else ""
        return CarmenOdom(v[0], v[1], v[2], v[3], v[4], v[5], v[6], host=host, line=lineno)
    if kind == "TRUEPOS":
        if len(tok) < 8:
            raise _bad(path, lineno, f"TRUEPOS needs 7 numbers, has {len(tok) - 1} fields")
        v = _floats(tok[1:8], path, lineno)
        _check_pose(v[0:3], "TRUEPOS true pose", path, lineno)
        _check_pose(v[3:6], "TRUEPOS odometry pose", path, lineno)
        _check_stamp(v[6], path, lineno)
        return CarmenTruePos(_pose(v[0:3]), _pose(v[3:6]), v[6], lineno)
    if kind == "PARAM":
        if len(tok) < 3:
            raise _bad(path, lineno, "PARAM needs a name and a value")
        return CarmenParam(tok[1], tok[2], lineno)
    if kind == "NEFF":
        if len(tok) < 2:
            raise _bad(path, lineno, "NEFF without a value")
        return CarmenNeff(_floats(tok[1:2], path, lineno)[0], last_t, lineno)
    return None


def flaser_geometry(
    n_beams: int, fov_deg: float = 180.0, first_deg: float | None = None
) -> tuple[float, float]:
    """``(angle_min, angle_increment)`` in radians for an ``n_beams`` FLASER scan.

    The beams span ``fov_deg`` starting at ``first_deg`` (default ``-fov_deg/2``: centred on the
    heading, counter-clockwise). An even count (180, 360) steps by ``fov/n`` (the last beam is
    one step short of ``+fov/2``); an odd count (181, 361) by ``fov/(n-1)`` and reaches
    ``+fov/2`` — so 180 and 181 beams over 180° are both 1° steps.
    """
    if n_beams < 1:
        raise ValueError("a scan needs at least one beam")
    fov = math.radians(fov_deg)
    steps = n_beams - 1 if n_beams % 2 == 1 and n_beams > 1 else n_beams
    inc = fov / steps
    start = -fov / 2.0 if first_deg is None else math.radians(first_deg)
    return start, inc


def laser_to_scan(
    rec: CarmenLaser,
    t_ns: int | None = None,
    frame_id: str = "laser",
    fov_deg: float = 180.0,
    first_deg: float | None = None,
    range_min: float = 0.01,
    range_max: float | None = None,
) -> LaserScan:
    """Convert a laser record to a :class:`LaserScan` (laser frame, metres, radians).

    FLASER/RLASER geometry comes from ``fov_deg``/``first_deg`` (see :func:`flaser_geometry`);
    ROBOTLASER1 lines carry their own. ``t_ns`` defaults to the line's timestamp.
    ``range_min``: readings below it (CARMEN writes 0 for a failed reading) are invalid.
    ``range_max``: the largest valid range; default the largest finite reading allowed by the
    no-return marker (values at the marker are already ``inf``).
    """
    n = int(rec.ranges.size)
    if rec.start_angle is not None and rec.angle_increment is not None:
        start, inc = rec.start_angle, rec.angle_increment
    else:
        start, inc = flaser_geometry(n, fov_deg, first_deg)
    if range_max is None:
        finite = rec.ranges[np.isfinite(rec.ranges)]
        rmax = rec.max_range if rec.max_range else DEFAULT_NO_RETURN_M
        range_max = float(max(rmax, float(finite.max()) if finite.size else 0.0))
    t = int(round(rec.t_s * 1e9)) if t_ns is None else int(t_ns)
    return LaserScan(
        t_ns=t,
        frame_id=frame_id,
        angle_min=float(start),
        angle_increment=float(inc),
        range_min=float(range_min),
        range_max=float(range_max),
        ranges=np.asarray(rec.ranges, dtype=np.float32),
        angle_max=float(start + inc * (n - 1)),
    )


@dataclass
class CarmenInfo:
    """Summary of a CARMEN log (one streaming pass)."""

    path: str
    counts: dict[str, int]
    laser_kind: str | None
    beams: list[int]
    scans: int
    t_start_s: float | None
    t_end_s: float | None
    non_monotonic: int
    max_finite_range: float
    no_return_beams: int
    params: dict[str, str] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        if self.t_start_s is None or self.t_end_s is None:
            return 0.0
        return self.t_end_s - self.t_start_s


def carmen_info(
    path: str | os.PathLike[str], laser: str = "FLASER", no_return_m: float | None = None
) -> CarmenInfo:
    """Count lines, beams, time span and no-return readings of ``laser`` scans in one pass."""
    counts: dict[str, int] = {}
    params: dict[str, str] = {}
    beams: set[int] = set()
    n = 0
    t0: float | None = None
    t1: float | None = None
    back = 0
    rmax = 0.0
    nret = 0
    for rec in iter_carmen(path, no_return_m=no_return_m, stats=counts):
        if isinstance(rec, CarmenParam):
            params[rec.name] = rec.value
        elif isinstance(rec, CarmenLaser) and rec.kind == laser:
            n += 1
            beams.add(int(rec.ranges.size))
            if t0 is None:
                t0 = rec.t_s
            if t1 is not None and rec.t_s <= t1:
                back += 1
            t1 = rec.t_s if t1 is None else max(t1, rec.t_s)
            fin = np.isfinite(rec.ranges)
            nret += int((~fin).sum())
            if fin.any():
                rmax = max(rmax, float(rec.ranges[fin].max()))
    return CarmenInfo(
        path=str(path),
        counts=counts,
        laser_kind=laser if n else None,
        beams=sorted(beams),
        scans=n,
        t_start_s=t0,
        t_end_s=t1,
        non_monotonic=back,
        max_finite_range=rmax,
        no_return_beams=nret,
        params=params,
    )
