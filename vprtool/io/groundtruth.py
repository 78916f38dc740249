"""Ground-truth trajectory files: Vicon Tracker/Nexus CSV exports, timestamped CSV, TUM.

Readers return :class:`vprtool.core.trajectory.Trajectory` (planar ``x, y, yaw`` in metres and
radians, ``t_ns`` integer nanoseconds) in the file's own frame (for Vicon: the Vicon world
frame, which is *not* ``map``; evaluation calibrates between the two).

Formats
-------
``vicon-tracker``
    The Vicon Tracker "Export CSV" layout::

        Objects
        100
        ,,Global Angle robot:robot,,,Global Translation robot:robot,,
        Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ
        ,,deg,deg,deg,mm,mm,mm
        1,0,0.01,-0.02,45.0,1234.5,-678.9,420.1

    Line 2 is the frame rate (Hz); angles in degrees (Euler XYZ by default, or helical =
    rotation vector), translations in millimetres. Rows with empty cells (object not tracked
    in that frame) are skipped. The file holds no absolute time: the time of its first frame
    comes from a sidecar ``<file>.start.json`` (``{"start_time_ns": ...}``) or from the
    caller (``gt_start_ns``); frame ``f`` is at ``start + (f - first_frame) / rate``.
``timestamped``
    CSV with a header row: a time column (``time``, ``time_ns``, ``t``, ``timestamp``, also
    with ``_s``/``_ms``/``_us``/``_ns`` suffixes; unit from the suffix, else from magnitude)
    and either ``x,y,z,qx,qy,qz,qw`` or ``x,y,yaw`` (metres, radians).
``tum``
    ``t x y z qx qy qz qw`` separated by spaces, ``t`` in seconds, ``#`` comments.

Malformed files raise :class:`vprtool.errors.GroundTruthError` naming the file and line.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vprtool.core.geometry import quaternion_from_yaw, wrap_angle, yaw_from_quaternion
from vprtool.core.trajectory import Trajectory
from vprtool.errors import GroundTruthError
from vprtool.io.files import atomic_write_json, atomic_write_text, require_file, require_regular

FORMATS = ("auto", "vicon-tracker", "timestamped", "tum")
ROTATIONS = ("euler-xyz", "helical")
VICON_HEADERS = ("objects", "trajectories", "segments", "model outputs", "joints")
# Time column names: time / t / timestamp / stamp (also %time from rostopic), optionally with a
# unit suffix _s, _sec, _ms, _us or _ns.
TIME_NAME = re.compile(r"^(%?time|t|timestamp|stamp)(_(s|sec|ms|us|ns))?$")


def sidecar_path(csv_path: str | Path) -> Path:
    """Where the start time of a Vicon Tracker CSV is kept: ``<file>.start.json``."""
    p = Path(csv_path)
    return p.with_name(p.name + ".start.json")


# ================================================================================ writing


def _fmt_time_s(t_ns: int) -> str:
    sec, ns = divmod(int(t_ns), 1_000_000_000)
    return f"{sec}.{ns:09d}"


def write_timestamped_csv(path: str | Path, traj: Trajectory, z: float | NDArray[np.float64] = 0.0) -> Path:
    """Write ``time_ns,x,y,z,qx,qy,qz,qw`` (ns, metres, unit quaternion). ``z`` metres."""
    zz = np.broadcast_to(np.asarray(z, dtype=np.float64), (len(traj),))
    lines = ["time_ns,x,y,z,qx,qy,qz,qw"]
    for t, (x, y, yaw), zi in zip(traj.t_ns.tolist(), traj.poses.tolist(), zz.tolist(), strict=True):
        qx, qy, qz, qw = quaternion_from_yaw(yaw)
        # 10 µm and 1e-8 (about 2e-6 degrees) resolution: far below any pose error of interest.
        lines.append(f"{t},{x:.5f},{y:.5f},{zi:.5f},{qx:.8f},{qy:.8f},{qz:.8f},{qw:.8f}")
    p = Path(path)
    atomic_write_text(p, "\n".join(lines) + "\n")
    return p


def write_tum(path: str | Path, traj: Trajectory, z: float = 0.0) -> Path:
    """Write a TUM trajectory file: ``t x y z qx qy qz qw``, ``t`` in seconds (exact decimals)."""
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for t, (x, y, yaw) in zip(traj.t_ns.tolist(), traj.poses.tolist(), strict=True):
        qx, qy, qz, qw = quaternion_from_yaw(yaw)
        lines.append(f"{_fmt_time_s(t)} {x:.6f} {y:.6f} {z:.6f} {qx:.9f} {qy:.9f} {qz:.9f} {qw:.9f}")
    p = Path(path)
    atomic_write_text(p, "\n".join(lines) + "\n")
    return p


def write_vicon_tracker_csv(
    path: str | Path,
    traj: Trajectory,
    object_name: str = "robot",
    frame_rate: int = 100,
    start_time_ns: int | None = None,
    z: float | NDArray[np.float64] = 0.0,
    tilt_deg: NDArray[np.float64] | None = None,
) -> Path:
    """Write the Vicon Tracker CSV export layout plus the ``<file>.start.json`` sidecar.

    ``traj`` must be sampled on the ``frame_rate`` grid from ``start_time_ns`` (default: its
    first time); frame 1 is at ``start_time_ns``. ``z`` (m) is the marker height; ``tilt_deg``
    (n, 2) optional RX, RY in degrees (Euler XYZ), e.g. measurement noise.
    """
    start = traj.start_ns if start_time_ns is None else int(start_time_ns)
    period = 1e9 / frame_rate
    f = (traj.t_ns - start) / period
    frames = np.rint(f).astype(np.int64)
    if np.any(np.abs(f - frames) > 0.1) or np.any(frames < 0):
        raise GroundTruthError(
            f"{path}: trajectory is not sampled at {frame_rate} Hz from the start time; "
            "resample it onto the frame grid first"
        )
    zz = np.broadcast_to(np.asarray(z, dtype=np.float64), (len(traj),))
    tilt = (
        np.zeros((len(traj), 2))
        if tilt_deg is None
        else np.asarray(tilt_deg, dtype=np.float64).reshape(-1, 2)
    )
    name = f"{object_name}:{object_name}"
    lines = [
        "Objects",
        str(int(frame_rate)),
        f",,Global Angle {name},,,Global Translation {name},,",
        "Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ",
        ",,deg,deg,deg,mm,mm,mm",
    ]
    yaw_deg = np.degrees(traj.poses[:, 2])
    for i in range(len(traj)):
        x, y = traj.poses[i, 0] * 1000.0, traj.poses[i, 1] * 1000.0
        lines.append(
            f"{frames[i] + 1},0,{tilt[i, 0]:.6f},{tilt[i, 1]:.6f},{yaw_deg[i]:.6f},"
            f"{x:.3f},{y:.3f},{zz[i] * 1000.0:.3f}"
        )
    p = Path(path)
    atomic_write_text(p, "\n".join(lines) + "\n")
    atomic_write_json(
        sidecar_path(p), {"start_time_ns": int(start), "frame_rate": int(frame_rate), "object": object_name}
    )
    return p


# ================================================================================ reading


def _err(path: Path, line: int | None, msg: str) -> GroundTruthError:
    where = f"{path}" if line is None else f"{path}, line {line}"
    return GroundTruthError(f"{where}: {msg}")


def _parse_float(cell: str, path: Path, line: int, col: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise _err(path, line, f"column '{col}' holds {cell.strip()!r}, not a number") from None
    if not math.isfinite(v):
        raise _err(path, line, f"column '{col}' holds {cell.strip()!r}, not a finite number")
    return v


_DEC = re.compile(r"^\s*([+-]?)(\d*)(?:\.(\d*))?(?:[eE]([+-]?\d+))?\s*$")


def _parse_time_ns(cell: str, scale_exp: int, path: Path, line: int, col: str) -> int:
    """Parse a decimal time exactly (no float rounding) and scale by 10**scale_exp to ns."""
    m = _DEC.match(cell)
    if not m or (m.group(2) == "" and not m.group(3)):
        raise _err(path, line, f"column '{col}' holds {cell.strip()!r}, not a time")
    sign = -1 if m.group(1) == "-" else 1
    ip, fp = m.group(2) or "0", m.group(3) or ""
    exp = scale_exp + (int(m.group(4)) if m.group(4) else 0)
    digits = int(ip + fp) if (ip + fp) else 0
    shift = exp - len(fp)
    if shift >= 0:
        val = digits * 10**shift
    else:
        q, r = divmod(digits, 10**-shift)
        val = q + (1 if 2 * r >= 10**-shift else 0)
    return int(sign * val)


def _finish(
    path: Path, t_ns: list[int], poses: list[tuple[float, float, float]], lines: list[int], frame_id: str
) -> Trajectory:
    if not t_ns:
        raise _err(path, None, "holds no poses; is it the right file?")
    t = np.asarray(t_ns, dtype=np.int64)
    d = np.diff(t)
    bad = np.nonzero(d <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise _err(
            path,
            lines[i],
            f"time {t[i] * 1e-9:.9f} s is not after the previous row's {t[i - 1] * 1e-9:.9f} s; "
            "rows must be in strictly increasing time order",
        )
    p = np.asarray(poses, dtype=np.float64)
    p[:, 2] = wrap_angle(p[:, 2])
    return Trajectory(t, p, frame_id=frame_id)


def _read_text(path: Path) -> list[str]:
    require_file(path, "ground-truth file", GroundTruthError, "give a ground-truth file (CSV or TUM)")
    try:
        return path.read_text(encoding="utf-8-sig").splitlines()
    except UnicodeDecodeError:
        raise GroundTruthError(f"{path} is not a text file; give a CSV or TUM ground-truth file") from None
    except OSError as e:
        raise GroundTruthError(f"cannot read {path}: {e.strerror}") from None


def detect_format(path: str | Path) -> str:
    """``vicon-tracker``, ``timestamped`` or ``tum`` from the first lines of the file."""
    p = Path(path)
    lines = [ln for ln in _read_text(p)[:20]]
    nonempty = [ln.strip() for ln in lines if ln.strip()]
    if not nonempty:
        raise _err(p, None, "is empty")
    first = nonempty[0].split(",")[0].strip().lower()
    if first in VICON_HEADERS or any("sub frame" in ln.lower() for ln in nonempty[:8]):
        return "vicon-tracker"
    data = [ln for ln in nonempty if not ln.startswith("#")]
    if data and "," in data[0]:
        return "timestamped"
    return "tum"


def read_trajectory(
    path: str | Path,
    fmt: str = "auto",
    rotation: str = "euler-xyz",
    gt_start_ns: int | None = None,
    object_name: str | None = None,
    frame_id: str = "vicon",
) -> Trajectory:
    """Read a ground-truth file into a planar trajectory in the file's frame.

    ``fmt``: auto | vicon-tracker | timestamped | tum. ``rotation`` (Vicon only): euler-xyz
    (R = Rx·Ry·Rz, the Tracker default) or helical (rotation vector, degrees). ``gt_start_ns``:
    time of the first Vicon frame, overriding the sidecar. ``object_name``: which Vicon object
    (default: the first). Yaw is the heading of the body x axis projected on the ground plane.
    """
    p = Path(path)
    if fmt not in FORMATS:
        raise GroundTruthError(f"unknown ground-truth format {fmt!r}; use one of {', '.join(FORMATS)}")
    if rotation not in ROTATIONS:
        raise GroundTruthError(f"unknown rotation convention {rotation!r}; use euler-xyz or helical")
    kind = detect_format(p) if fmt == "auto" else fmt
    if kind == "vicon-tracker":
        return _read_vicon(p, rotation, gt_start_ns, object_name, frame_id)
    if kind == "timestamped":
        return _read_timestamped(p, frame_id)
    return _read_tum(p, frame_id)


# ---------------------------------------------------------------------------- vicon


def _rot_euler_xyz(
    rx: NDArray[np.float64], ry: NDArray[np.float64], rz: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """R = Rx(rx)·Ry(ry)·Rz(rz) (radians); returns (R00, R10)."""
    cy, cz = np.cos(ry), np.cos(rz)
    sx, cx, sy, sz = np.sin(rx), np.cos(rx), np.sin(ry), np.sin(rz)
    r00 = cy * cz
    r10 = cx * sz + sx * sy * cz
    return r00, r10


def _rot_helical(
    rx: NDArray[np.float64], ry: NDArray[np.float64], rz: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rodrigues' formula for a rotation vector (radians); returns (R00, R10)."""
    th = np.sqrt(rx * rx + ry * ry + rz * rz)
    safe = np.where(th > 1e-12, th, 1.0)
    kx, ky, kz = rx / safe, ry / safe, rz / safe
    c, s = np.cos(th), np.sin(th)
    v = 1.0 - c
    r00 = np.where(th > 1e-12, c + kx * kx * v, 1.0)
    r10 = np.where(th > 1e-12, ky * kx * v + kz * s, 0.0)
    return r00, r10


def _read_vicon(
    path: Path, rotation: str, gt_start_ns: int | None, object_name: str | None, frame_id: str
) -> Trajectory:
    lines = _read_text(path)
    cells = [ln.split(",") for ln in lines]
    # Locate the header block: "Objects" line, frame rate, object names, column labels, units.
    hdr = next((i for i, c in enumerate(cells[:30]) if len(c) >= 2 and c[0].strip().lower() == "frame"), None)
    if hdr is None:
        raise _err(
            path,
            None,
            "no 'Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ' header row in the first 30 lines; is this a Vicon CSV export?",
        )
    rate = None
    for i in range(hdr):
        c0 = cells[i][0].strip()
        if c0 and c0.lower() not in VICON_HEADERS:
            try:
                rate = float(c0)
                break
            except ValueError:
                continue
    if rate is None or not rate > 0:
        raise _err(
            path, None, "no frame rate line (a number under 'Objects') in the header block; add it (e.g. 100)"
        )
    labels = [c.strip().upper() for c in cells[hdr]]
    names_row = cells[hdr - 1] if hdr >= 1 else []
    # Objects start at each "RX" column; the object name is in the row above.
    starts = [
        j
        for j, lab in enumerate(labels)
        if lab == "RX" and labels[j : j + 6] == ["RX", "RY", "RZ", "TX", "TY", "TZ"]
    ]
    if not starts:
        raise _err(
            path, hdr + 1, f"expected columns RX,RY,RZ,TX,TY,TZ after Frame,Sub Frame; got {','.join(labels)}"
        )

    def _name(j: int) -> str:
        raw = names_row[j].strip() if j < len(names_row) else ""
        raw = re.sub(r"^global angle\s*", "", raw, flags=re.IGNORECASE)
        return raw.split(":")[0].strip()

    names = [_name(j) for j in starts]
    if object_name is None:
        col = starts[0]
    else:
        if object_name not in names:
            raise _err(
                path, hdr, f"no object {object_name!r}; the file has {', '.join(n or '?' for n in names)}"
            )
        col = starts[names.index(object_name)]
    # Units row: degrees and millimetres expected; radians/metres are converted.
    ang_scale, len_scale = math.pi / 180.0, 1e-3
    data_start = hdr + 1
    if data_start < len(cells):
        units = [c.strip().lower() for c in cells[data_start]]
        if not (units and units[0] and _is_number(units[0])):
            u_ang = units[col] if col < len(units) else "deg"
            u_len = units[col + 3] if col + 3 < len(units) else "mm"
            if u_ang in ("rad", "radians"):
                ang_scale = 1.0
            elif u_ang not in ("deg", "degrees", ""):
                raise _err(path, data_start + 1, f"unknown angle unit {u_ang!r}; expected deg")
            if u_len in ("m", "metres", "meters"):
                len_scale = 1.0
            elif u_len not in ("mm", "millimetres", "millimeters", ""):
                raise _err(path, data_start + 1, f"unknown length unit {u_len!r}; expected mm")
            data_start += 1
    if gt_start_ns is None:
        side = sidecar_path(path)
        if not side.exists():
            raise _err(
                path,
                None,
                f"a Vicon CSV holds no absolute time: give its start time (--gt-start) or put "
                f'{{"start_time_ns": ...}} in {side.name} beside it',
            )
        require_regular(side, "ground-truth sidecar", GroundTruthError)
        try:
            meta = json.loads(side.read_text())
            start = int(meta["start_time_ns"])
        except (ValueError, KeyError, TypeError):
            raise GroundTruthError(f"{side}: expected JSON with an integer 'start_time_ns'") from None
    else:
        start = int(gt_start_ns)

    frames: list[int] = []
    raw: list[tuple[float, ...]] = []
    line_no: list[int] = []
    for i in range(data_start, len(cells)):
        row = [c.strip() for c in cells[i]]
        if not any(row):
            continue
        if len(row) < col + 6:
            raise _err(path, i + 1, f"has {len(row)} columns, expected at least {col + 6}")
        vals = row[col : col + 6]
        if any(v == "" for v in vals):
            continue  # object not tracked in this frame
        try:
            fr = int(row[0])
        except ValueError:
            raise _err(path, i + 1, f"frame number {row[0]!r} is not an integer") from None
        nums = tuple(
            _parse_float(v, path, i + 1, lab)
            for v, lab in zip(vals, ("RX", "RY", "RZ", "TX", "TY", "TZ"), strict=True)
        )
        frames.append(fr)
        raw.append(nums)
        line_no.append(i + 1)
    if not frames:
        raise _err(path, None, "holds no tracked frames")
    a = np.asarray(raw, dtype=np.float64)
    rx, ry, rz = (a[:, k] * ang_scale for k in range(3))
    r00, r10 = _rot_euler_xyz(rx, ry, rz) if rotation == "euler-xyz" else _rot_helical(rx, ry, rz)
    yaw = np.arctan2(r10, r00)
    fr_arr = np.asarray(frames, dtype=np.int64)
    t = start + np.rint((fr_arr - fr_arr[0]) * (1e9 / rate)).astype(np.int64)
    poses = list(
        zip((a[:, 3] * len_scale).tolist(), (a[:, 4] * len_scale).tolist(), yaw.tolist(), strict=True)
    )
    for i in range(1, len(frames)):
        if frames[i] <= frames[i - 1]:
            raise _err(path, line_no[i], f"frame {frames[i]} does not come after frame {frames[i - 1]}")
    return _finish(path, t.tolist(), poses, line_no, frame_id)


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


# ---------------------------------------------------------------------- timestamped


def _time_unit(name: str) -> int | None:
    """Power of ten from the column-name suffix to ns; None if the name gives no unit."""
    n = name.lower()
    for suf, e in (("_ns", 0), ("_us", 3), ("_ms", 6), ("_sec", 9), ("_s", 9)):
        if n.endswith(suf):
            return e
    return None


def _read_timestamped(path: Path, frame_id: str) -> Trajectory:
    lines = _read_text(path)
    idx = [(i, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not idx:
        raise _err(path, None, "is empty")
    h_line, header = idx[0]
    names = [c.strip().lower() for c in header.split(",")]
    if _is_number(names[0]):
        raise _err(
            path,
            h_line + 1,
            "has no header row; the first row must name the columns (e.g. time_ns,x,y,z,qx,qy,qz,qw)",
        )
    tcol = next(
        (j for j, n in enumerate(names) if TIME_NAME.match(n) or TIME_NAME.match(n.split(".")[-1])), None
    )
    if tcol is None:
        raise _err(
            path, h_line + 1, f"no time column (time, time_ns, t or timestamp) in header {header.strip()!r}"
        )

    def find(*cands: str) -> int | None:
        for c in cands:
            if c in names:
                return names.index(c)
        return None

    cx, cy = find("x", "tx", "pos_x", "px"), find("y", "ty", "pos_y", "py")
    cqx, cqy, cqz, cqw = find("qx", "rx_q", "q_x"), find("qy", "q_y"), find("qz", "q_z"), find("qw", "q_w")
    cyaw = find("yaw", "theta", "heading")
    if cx is None or cy is None:
        raise _err(
            path,
            h_line + 1,
            f"no x/y columns in header {header.strip()!r}; need x,y,z,qx,qy,qz,qw or x,y,yaw",
        )
    use_quat = None not in (cqx, cqy, cqz, cqw)
    if not use_quat and cyaw is None:
        raise _err(
            path, h_line + 1, f"no orientation columns in header {header.strip()!r}; need qx,qy,qz,qw or yaw"
        )
    rows = [(i + 1, [c.strip() for c in ln.split(",")]) for i, ln in idx[1:]]
    ncol = len(names)
    unit = _time_unit(names[tcol])
    if unit is None:
        # Magnitude decides: epoch nanoseconds are ~1e18, epoch seconds ~1e9.
        sample = []
        for ln_no, r in rows[:50]:
            if len(r) > tcol and r[tcol]:
                sample.append(_parse_float(r[tcol], path, ln_no, names[tcol]))
        unit = 0 if sample and max(abs(v) for v in sample) > 1e12 else 9
    t_ns: list[int] = []
    poses: list[tuple[float, float, float]] = []
    line_no: list[int] = []
    for ln_no, r in rows:
        if len(r) != ncol:
            raise _err(path, ln_no, f"has {len(r)} columns, the header has {ncol}")
        t = _parse_time_ns(r[tcol], unit, path, ln_no, names[tcol])
        x = _parse_float(r[cx], path, ln_no, names[cx])
        y = _parse_float(r[cy], path, ln_no, names[cy])
        if use_quat:
            q = [_parse_float(r[c], path, ln_no, names[c]) for c in (cqx, cqy, cqz, cqw)]  # type: ignore[index]
            if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 0.05:
                raise _err(path, ln_no, f"quaternion {q} is not unit length")
            yaw = float(yaw_from_quaternion(*q))
        else:
            yaw = _parse_float(r[cyaw], path, ln_no, names[cyaw])  # type: ignore[index]
        t_ns.append(t)
        poses.append((x, y, yaw))
        line_no.append(ln_no)
    return _finish(path, t_ns, poses, line_no, frame_id)


# ------------------------------------------------------------------------------- tum


def _read_tum(path: Path, frame_id: str) -> Trajectory:
    lines = _read_text(path)
    t_ns: list[int] = []
    poses: list[tuple[float, float, float]] = []
    line_no: list[int] = []
    for i, ln in enumerate(lines):
        s = ln.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        if len(parts) != 8:
            raise _err(path, i + 1, f"has {len(parts)} values, a TUM line has 8 (t x y z qx qy qz qw)")
        t = _parse_time_ns(parts[0], 9, path, i + 1, "t")
        x, y = (_parse_float(parts[k], path, i + 1, n) for k, n in ((1, "x"), (2, "y")))
        q = [_parse_float(parts[k], path, i + 1, n) for k, n in ((4, "qx"), (5, "qy"), (6, "qz"), (7, "qw"))]
        if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 0.05:
            raise _err(path, i + 1, f"quaternion {q} is not unit length")
        t_ns.append(t)
        poses.append((x, y, float(yaw_from_quaternion(*q))))
        line_no.append(i + 1)
    return _finish(path, t_ns, poses, line_no, frame_id)
