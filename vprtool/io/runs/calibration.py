"""The Vicon→map calibration: its YAML file, and the TF of a calibration run's bag.

The transform is ``(x, y, yaw)``, **the pose of the Vicon world frame in the map frame**
(metres, radians): ``p_map = R(yaw) p_vicon + (x, y)`` and ``yaw_map = yaw_vicon + yaw``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from vprtool.core.calibration import CALIB_SAMPLES, Se2Fit, fit_calibration_run
from vprtool.errors import BagError, GroundTruthError
from vprtool.io.files import atomic_write_text, require_regular
from vprtool.io.runs._json import JsonObject

if TYPE_CHECKING:
    from vprtool.core.tf import TfBuffer
    from vprtool.core.trajectory import Trajectory


@dataclass(frozen=True)
class Calibration:
    """The Vicon→map transform used: ``pose`` = pose of the Vicon frame in ``map`` (m, rad).

    ``source``: ``file`` (a YAML, ``path``), ``estimated`` (from the calibration run ``bag`` +
    ``gt``) or ``identity``. Residuals (metres / degrees) and ``n`` pose pairs only for
    ``estimated``.
    """

    pose: tuple[float, float, float]
    source: str
    path: str | None = None
    bag: str | None = None
    gt: str | None = None
    n: int | None = None
    rms_m: float | None = None
    max_m: float | None = None
    yaw_rms_deg: float | None = None

    def to_dict(self) -> JsonObject:
        """JSON object of every field, the pose as ``{x, y, yaw}``."""
        d = dataclasses.asdict(self)
        d["pose"] = {"x": self.pose[0], "y": self.pose[1], "yaw": self.pose[2]}
        return d


IDENTITY = Calibration(pose=(0.0, 0.0, 0.0), source="identity")


def read_calibration(path: Path) -> Calibration:
    """Read a calibration YAML (or JSON): the pose of the Vicon world frame in ``map``.

    Accepted forms (``yaw`` in radians, or ``yaw_deg`` in degrees; x, y in metres)::

        x: 1.20
        y: -0.40
        yaw: 0.30

    or the same keys nested under ``vicon_to_map:`` (as :func:`calibration_yaml` writes, so
    an estimated calibration can be reused). GroundTruthError for anything else.
    """
    require_regular(Path(path), "calibration file", GroundTruthError)
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as e:
        raise GroundTruthError(f"cannot read calibration {path}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise GroundTruthError(f"calibration {path} is not valid YAML: {str(e).splitlines()[0]}") from None
    if isinstance(data, dict) and isinstance(data.get("vicon_to_map"), dict):
        data = data["vicon_to_map"]
    if not isinstance(data, dict):
        raise GroundTruthError(
            f"calibration {path} must be a mapping with x, y, yaw (or vicon_to_map: {{x, y, yaw}})"
        )
    try:
        x = float(data["x"])
        y = float(data["y"])
        if "yaw" in data:
            yaw = float(data["yaw"])
        elif "yaw_deg" in data:
            yaw = math.radians(float(data["yaw_deg"]))
        else:
            raise KeyError("yaw")
    except KeyError as e:
        raise GroundTruthError(
            f"calibration {path} lacks '{e.args[0]}': give x, y (m) and yaw (rad) or yaw_deg (deg), "
            "the pose of the Vicon frame in the map"
        ) from None
    except (TypeError, ValueError):
        raise GroundTruthError(f"calibration {path}: x, y and yaw must be numbers") from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise GroundTruthError(f"calibration {path}: x, y and yaw must be finite")
    return Calibration(pose=(x, y, yaw), source="file", path=str(path))


def calibration_yaml(cal: Calibration) -> str:
    """YAML text of a calibration (readable back by :func:`read_calibration`); the source and
    residuals go into comments."""
    lines = [
        "# Pose of the Vicon (motion-capture) world frame in the map frame:",
        "#   p_map = R(yaw) * p_vicon + (x, y);  yaw_map = yaw_vicon + yaw",
        f"# source: {cal.source}" + (f" ({cal.path or cal.bag})" if (cal.path or cal.bag) else ""),
    ]
    if cal.rms_m is not None:
        lines.append(f"# residual: rms {cal.rms_m:.4f} m, max {cal.max_m:.4f} m over {cal.n} pose pairs")
    body = {"vicon_to_map": {"x": cal.pose[0], "y": cal.pose[1], "yaw": cal.pose[2]}}
    return "\n".join(lines) + "\n" + yaml.safe_dump(body, sort_keys=False)


def write_calibration(path: Path, cal: Calibration) -> Path:
    """Write :func:`calibration_yaml` to ``path`` atomically."""
    atomic_write_text(Path(path), calibration_yaml(cal))
    return Path(path)


def read_bag_tf(bag: Path) -> tuple[TfBuffer, int, int]:
    """The TF buffer of a calibration run's bag and the bag's time span ``(start_ns, end_ns)``.

    GroundTruthError (a calibration problem to the user) when the bag cannot be read.
    """
    from vprtool.io.bags import open_bag

    try:
        with open_bag(bag) as reader:
            return reader.read_tf(), int(reader.start_ns), int(reader.end_ns)
    except BagError as e:
        raise GroundTruthError(f"calibration bag: {e}") from None


def calibrate_from_run(
    bag: Path,
    gt: Trajectory,
    n_samples: int = CALIB_SAMPLES,
    map_frame: str = "map",
    base_frame: str = "base_link",
) -> Se2Fit:
    """Estimate the Vicon→map transform from a calibration run: TF ``map_frame → base_frame``
    of ``bag`` against its ground truth ``gt`` (Vicon frame) at ``n_samples`` times of their
    overlap (:func:`vprtool.core.calibration.fit_calibration_run`). GroundTruthError when it
    cannot."""
    tf, b0, b1 = read_bag_tf(bag)
    return fit_calibration_run(tf, (b0, b1), gt, n_samples, map_frame, base_frame, bag_name=str(bag))


def run_frames(bag: Path, map_frame: str | None = None, base_frame: str | None = None) -> tuple[str, str]:
    """The map and base frames of a calibration run: given (``frames.map``/``--base-frame``),
    else ``map`` and the base frame the bag's odometry or TF names (``base_footprint`` on a
    Nav2 robot), else ``base_link``."""
    if base_frame:
        return (map_frame or "map").lstrip("/"), base_frame.lstrip("/")
    from vprtool.io.bags import open_bag
    from vprtool.io.roles import auto_base_frame

    try:
        with open_bag(bag) as reader:
            found = auto_base_frame(reader) or auto_base_frame(reader, "odom", reader.read_tf())
    except BagError as e:
        raise GroundTruthError(f"calibration bag: {e}") from None
    return (map_frame or "map").lstrip("/"), (found or "base_link").lstrip("/")


def estimate_calibration(
    bag: Path, gt_path: Path, gt: Trajectory, map_frame: str | None = None, base_frame: str | None = None
) -> Calibration:
    """:func:`calibrate_from_run` as a :class:`Calibration` (``source`` ``estimated``, with
    residuals), with the frames of :func:`run_frames`; errors name the calibration run."""
    mf, bf = run_frames(bag, map_frame, base_frame)
    try:
        fit = calibrate_from_run(bag, gt, map_frame=mf, base_frame=bf)
    except GroundTruthError as e:
        raise GroundTruthError(f"calibration run ({bag}, {gt_path}): {e}") from None
    return Calibration(
        pose=(float(fit.pose[0]), float(fit.pose[1]), float(fit.pose[2])),
        source="estimated",
        bag=str(bag),
        gt=str(gt_path),
        n=fit.n,
        rms_m=fit.rms_m,
        max_m=fit.max_m,
        yaw_rms_deg=None if fit.yaw_rms_rad is None else math.degrees(fit.yaw_rms_rad),
    )
