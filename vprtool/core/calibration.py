"""Closed-form least-squares SE(2) between two planar frames (2-D Kabsch/Umeyama, no scale).

Used to put motion-capture (Vicon) ground truth into the ``map`` frame: given the same robot
positions seen in a ``src`` frame (Vicon world) and in a ``dst`` frame (``map``), find the rigid
transform ``T = (x, y, yaw)`` — the pose of the ``src`` frame in the ``dst`` frame — minimising

    sum_i w_i |R(yaw) p_i + t - q_i|^2  +  heading_weight * sum_i w_i |R(yaw) u_i - v_i|^2

where ``p_i``/``q_i`` are positions (metres) and ``u_i``/``v_i`` optional unit heading vectors
of the same poses. The heading term has no translation, so the problem stays the classic
2-D Kabsch problem: the optimal rotation is ``atan2(S, C)`` of the weighted cross/dot sums of
the centred point sets (plus heading pairs), and the translation follows from the centroids.
Applying it: ``pose_dst = se2_compose(T, pose_src)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.geometry import angle_diff, se2_compose, wrap_angle
from vprtool.core.tf import TfBuffer
from vprtool.core.trajectory import Trajectory
from vprtool.errors import GroundTruthError, TfError

FloatArray = NDArray[np.float64]

MIN_CORRESPONDENCES = 3
# Below this spread (metres, RMS distance from the centroid) the points carry no rotation
# information and the fit would only reflect noise.
MIN_SPREAD_M = 1e-3
# Pose pairs drawn from a calibration run: plenty for a 3-parameter fit, cheap to look up.
CALIB_SAMPLES = 200


@dataclass(frozen=True)
class Se2Fit:
    """Result of :func:`fit_se2`.

    ``pose`` is ``(x, y, yaw)`` (metres, radians): the pose of the ``src`` frame in the
    ``dst`` frame, so ``q ≈ R(yaw) p + (x, y)``. Residuals are in metres (positions) and
    radians (headings, when given); ``n`` is the number of correspondences used.
    """

    pose: FloatArray
    rms_m: float
    max_m: float
    n: int
    yaw_rms_rad: float | None = None
    residuals_m: FloatArray | None = None

    def apply(self, poses_src: ArrayLike) -> FloatArray:
        """Map poses ``(…, 3)`` from the ``src`` frame into the ``dst`` frame."""
        return apply_se2(self.pose, poses_src)


def apply_se2(transform: ArrayLike, poses_src: ArrayLike) -> FloatArray:
    """``transform ⊕ pose`` for poses ``(…, 3)``: express ``src``-frame poses in ``dst``."""
    p = np.asarray(poses_src, dtype=np.float64)
    t = np.asarray(transform, dtype=np.float64).reshape(3)
    return se2_compose(np.broadcast_to(t, p.shape), p)


def _as_xy(a: ArrayLike, what: str) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise GroundTruthError(f"{what} must be an (N, 2) or (N, 3) array, got shape {arr.shape}")
    return np.ascontiguousarray(arr[:, :2])


def fit_se2(
    src: ArrayLike,
    dst: ArrayLike,
    weights: ArrayLike | None = None,
    src_yaw: ArrayLike | None = None,
    dst_yaw: ArrayLike | None = None,
    heading_weight: float = 0.0,
) -> Se2Fit:
    """Least-squares rigid SE(2) ``T`` with ``dst ≈ T ⊕ src`` (closed form, exact without noise).

    ``src``, ``dst``: corresponding positions ``(N, 2)`` (or poses ``(N, 3)``; only x, y are
    used unless yaws are given) in metres. ``weights``: optional non-negative per-pair weights.
    ``src_yaw``/``dst_yaw``: optional headings (radians) of the same poses; they enter the
    rotation estimate with ``heading_weight`` (square metres per unit heading vector; 0 uses
    positions only) and always give the reported heading residual ``yaw_rms_rad``.

    Non-finite pairs are dropped. Raises GroundTruthError with fewer than 3 usable pairs, or
    when the positions do not spread out (all at one place) and no heading term can fix the
    rotation.
    """
    p = _as_xy(src, "src")
    q = _as_xy(dst, "dst")
    if p.shape[0] != q.shape[0]:
        raise GroundTruthError(f"src and dst have different lengths ({p.shape[0]} vs {q.shape[0]})")
    n_all = p.shape[0]
    w = np.ones(n_all) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.size != n_all:
        raise GroundTruthError(f"weights has {w.size} entries for {n_all} correspondences")
    if np.any(w < 0):
        raise GroundTruthError("weights must be non-negative")
    have_yaw = src_yaw is not None and dst_yaw is not None
    ya = np.zeros(n_all)
    yb = np.zeros(n_all)
    if have_yaw:
        ya = np.asarray(src_yaw, dtype=np.float64).reshape(-1)
        yb = np.asarray(dst_yaw, dtype=np.float64).reshape(-1)
        if ya.size != n_all or yb.size != n_all:
            raise GroundTruthError("src_yaw/dst_yaw must have one heading per correspondence")
    ok = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(q), axis=1) & np.isfinite(w) & (w > 0)
    if have_yaw:
        ok &= np.isfinite(ya) & np.isfinite(yb)
    n = int(ok.sum())
    if n < MIN_CORRESPONDENCES:
        raise GroundTruthError(
            f"calibration needs at least {MIN_CORRESPONDENCES} usable pose pairs, got {n}; "
            "use a calibration run that overlaps the ground truth in time and moves the robot around"
        )
    p, q, w, ya, yb = p[ok], q[ok], w[ok], ya[ok], yb[ok]
    wn = w / w.sum()
    cp = wn @ p
    cq = wn @ q
    pc = p - cp
    qc = q - cq
    # Weighted sums of cross and dot products of the centred pairs: the 2-D Kabsch solution.
    s = float(np.sum(wn * (pc[:, 0] * qc[:, 1] - pc[:, 1] * qc[:, 0])))
    c = float(np.sum(wn * (pc[:, 0] * qc[:, 0] + pc[:, 1] * qc[:, 1])))
    spread = float(np.sqrt(np.sum(wn * np.sum(pc**2, axis=1))))
    if have_yaw and heading_weight > 0:
        dyaw = yb - ya
        s += heading_weight * float(np.sum(wn * np.sin(dyaw)))
        c += heading_weight * float(np.sum(wn * np.cos(dyaw)))
    elif spread < MIN_SPREAD_M:
        raise GroundTruthError(
            f"calibration positions spread only {spread * 1000:.2f} mm: the rotation between the "
            "frames is undetermined; drive the robot around during the calibration run"
        )
    if abs(s) < 1e-15 and abs(c) < 1e-15:
        raise GroundTruthError("calibration is degenerate (rotation undetermined)")
    yaw = float(np.arctan2(s, c))
    cs, sn = np.cos(yaw), np.sin(yaw)
    rot = np.array([[cs, -sn], [sn, cs]])
    t = cq - rot @ cp
    pose = np.array([t[0], t[1], float(wrap_angle(yaw))])
    res = np.linalg.norm(p @ rot.T + t - q, axis=1)
    yaw_rms: float | None = None
    if have_yaw:
        dy = angle_diff(yb, wrap_angle(ya + yaw))
        yaw_rms = float(np.sqrt(np.sum(wn * dy**2)))
    return Se2Fit(
        pose=pose,
        rms_m=float(np.sqrt(np.sum(wn * res**2))),
        max_m=float(res.max()),
        n=n,
        yaw_rms_rad=yaw_rms,
        residuals_m=res,
    )


def fit_se2_poses(src_poses: ArrayLike, dst_poses: ArrayLike, heading_weight: float = 0.0) -> Se2Fit:
    """:func:`fit_se2` for pose pairs ``(N, 3)`` ``(x, y, yaw)``: positions fix the transform,
    headings are reported as a residual (and used for the rotation when ``heading_weight`` > 0).
    """
    a = np.asarray(src_poses, dtype=np.float64)
    b = np.asarray(dst_poses, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or b.ndim != 2 or b.shape[1] != 3:
        raise GroundTruthError(f"poses must be (N, 3) arrays, got {a.shape} and {b.shape}")
    return fit_se2(a[:, :2], b[:, :2], src_yaw=a[:, 2], dst_yaw=b[:, 2], heading_weight=heading_weight)


def fit_calibration_run(
    tf: TfBuffer,
    bag_span_ns: tuple[int, int],
    gt: Trajectory,
    n_samples: int = CALIB_SAMPLES,
    map_frame: str = "map",
    base_frame: str = "base_link",
    bag_name: str = "",
) -> Se2Fit:
    """Vicon→map transform from a calibration run: ``n_samples`` times evenly over the overlap
    of the bag's span ``(start_ns, end_ns)`` and the ground truth ``gt`` (Vicon frame), TF
    ``map_frame → base_frame`` looked up in ``tf`` at each, ground truth interpolated there,
    closed-form SE(2) fit of the positions (:func:`fit_se2_poses`).

    Times where TF cannot be looked up are skipped. Raises GroundTruthError (``bag_name`` in the
    message) for no overlap or fewer than 3 usable pose pairs.
    """
    b0, b1 = bag_span_ns
    lo, hi = max(b0, gt.start_ns), min(b1, gt.end_ns)
    if hi <= lo:
        raise GroundTruthError(
            f"calibration ground truth [{gt.start_ns * 1e-9:.3f}, {gt.end_ns * 1e-9:.3f}] s does not overlap "
            f"the calibration bag {bag_name} [{b0 * 1e-9:.3f}, {b1 * 1e-9:.3f}] s; check the pairing or --gt-start"
        )
    ts = np.unique(np.linspace(lo, hi, n_samples).round().astype(np.int64))
    map_poses: list[FloatArray] = []
    keep: list[int] = []
    for t in ts:
        try:
            map_poses.append(tf.lookup(map_frame, base_frame, int(t)))
        except TfError:
            continue
        keep.append(int(t))
    if len(keep) < MIN_CORRESPONDENCES:
        raise GroundTruthError(
            f"calibration needs at least {MIN_CORRESPONDENCES} usable poses, got {len(keep)}: the calibration "
            f"bag {bag_name} has too few TF {map_frame}→{base_frame} lookups inside the ground truth's time span; "
            "use a run with a localized robot (TF map→odom→base_link) that overlaps the ground truth"
        )
    vicon = gt.interpolate(np.asarray(keep, dtype=np.int64))
    return fit_se2_poses(vicon, np.asarray(map_poses))
