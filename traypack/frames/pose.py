"""Pose of the tray target from detected markers: one marker (IPPE_SQUARE) or all markers at once.

Every seen marker of the tray calibration gives two IPPE_SQUARE candidates (``solvePnPGeneric``; the planar
mirror ambiguity). Each candidate is turned into a candidate ``T_camera_tray`` and refined with Levenberg-Marquardt
on the corners of *all* seen markers. Candidates that converge to the same rotation are one hypothesis; the best
hypothesis wins, and the solution counts as ambiguous when a distinct hypothesis fits nearly as well
(``second_rms < ambiguity_ratio * max(best_rms, noise_floor_px)``). One marker often cannot settle the
mirror ambiguity when seen head-on; several markers spread over the tray usually can.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from traypack.errors import BadInput
from traypack.frames.calibration import TrayCalibration
from traypack.frames.detect import MarkerDetection
from traypack.frames.intrinsics import CameraIntrinsics
from traypack.frames.transforms import (
    T_from_rvec_tvec,
    apply_T,
    inv_T,
    rotation_angle_deg,
    rvec_tvec_from_T,
)

AMBIGUITY_RATIO = 2.0
NOISE_FLOOR_PX = 0.3
SAME_HYPOTHESIS_DEG = 1.0


@dataclass
class TrayPoseEstimate:
    """Pose of the tray frame in the camera frame from one image.

    Attributes:
        T_camera_tray: (4, 4) float64, metres.
        reprojection_rms_px: RMS reprojection error over all used corners, pixels.
        per_marker_rms_px: marker id -> RMS reprojection error of its 4 corners, pixels.
        used_ids: ids of the tray markers used; ignored_ids: seen ids that the calibration does not list.
        second_rms_px: RMS of the best distinct (mirror) hypothesis, or None when every candidate agreed.
        ambiguous: True when the second hypothesis fits nearly as well as the best.
        corner_sigma_mm: predicted 1-sigma error (mm) at the worst tray corner from the pose covariance,
            with the observed reprojection RMS (floored at 0.1 px) as the pixel noise.
    """

    T_camera_tray: np.ndarray
    reprojection_rms_px: float
    per_marker_rms_px: dict[int, float]
    used_ids: list[int]
    ignored_ids: list[int]
    second_rms_px: float | None
    ambiguous: bool
    corner_sigma_mm: float
    detections: list[MarkerDetection] = field(default_factory=list)

    @property
    def ambiguity_ratio(self) -> float | None:
        """second_rms / best_rms (large is good), or None when there was no second hypothesis."""
        if self.second_rms_px is None:
            return None
        return float(self.second_rms_px / max(self.reprojection_rms_px, 1e-12))


def marker_candidates(det: MarkerDetection, size_mm: float, intr: CameraIntrinsics) -> list[tuple[np.ndarray, float]]:
    """Both IPPE_SQUARE solutions ``(T_camera_marker (4, 4) metres, rms px)`` for one marker, best first."""
    h = size_mm / 2000.0
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, det.corners.reshape(4, 1, 2), intr.K, intr.dist,
                                                flags=cv2.SOLVEPNP_IPPE_SQUARE)
    out = [(T_from_rvec_tvec(rvecs[i], tvecs[i]), float(np.asarray(errs).reshape(-1)[i])) for i in range(n)]
    return sorted(out, key=lambda c: c[1])


def reprojection_rms(T_camera_tray: np.ndarray, obj_tray: np.ndarray, img: np.ndarray, intr: CameraIntrinsics) -> float:
    """RMS distance (px) between ``img`` (N, 2) and the projections of ``obj_tray`` (N, 3) metres."""
    rvec, tvec = rvec_tvec_from_T(T_camera_tray)
    proj, _ = cv2.projectPoints(obj_tray, rvec, tvec, intr.K, intr.dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def project_points(T_camera_frame: np.ndarray, points: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Project points (N, 3) metres given in a frame into pixels (N, 2) float64, with distortion."""
    rvec, tvec = rvec_tvec_from_T(T_camera_frame)
    proj, _ = cv2.projectPoints(np.asarray(points, np.float64).reshape(-1, 3), rvec, tvec, intr.K, intr.dist)
    return proj.reshape(-1, 2)


def _refine(T0: np.ndarray, obj: np.ndarray, img: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    rvec, tvec = rvec_tvec_from_T(T0)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-10)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img.reshape(-1, 1, 2), intr.K, intr.dist, rvec, tvec, crit)
    T = T_from_rvec_tvec(rvec, tvec)
    return T if np.all(np.isfinite(T)) and T[2, 3] > 0 else T0


def corner_sigma_mm(T_camera_tray: np.ndarray, obj: np.ndarray, intr: CameraIntrinsics, sigma_px: float,
                    corners_tray: np.ndarray) -> float:
    """Predicted 1-sigma position error (mm) of the worst of ``corners_tray`` (M, 3) from the pose covariance."""
    rvec, tvec = rvec_tvec_from_T(T_camera_tray)
    _, jac = cv2.projectPoints(obj, rvec, tvec, intr.K, intr.dist)
    J = jac[:, :6]
    try:
        cov = np.linalg.inv(J.T @ J) * sigma_px**2
    except np.linalg.LinAlgError:
        return float("inf")
    # numerical derivative of the corner positions (camera frame) with respect to (rvec, tvec)
    x0 = np.concatenate([rvec.ravel(), tvec.ravel()])
    base = apply_T(T_camera_tray, corners_tray)
    eps = 1e-7
    G = np.zeros((base.size, 6))
    for k in range(6):
        x = x0.copy()
        x[k] += eps
        T = T_from_rvec_tvec(x[:3], x[3:])
        G[:, k] = (apply_T(T, corners_tray) - base).ravel() / eps
    C = G @ cov @ G.T
    per = [np.sqrt(np.trace(C[3 * i : 3 * i + 3, 3 * i : 3 * i + 3])) for i in range(len(corners_tray))]
    return float(max(per) * 1000.0)


def estimate_tray_pose(detections: list[MarkerDetection], calib: TrayCalibration, intr: CameraIntrinsics,
                       ambiguity_ratio: float = AMBIGUITY_RATIO, noise_floor_px: float = NOISE_FLOOR_PX,
                       image_name: str = "image") -> TrayPoseEstimate:
    """``T_camera_tray`` from the markers seen in one image (see the module docstring).

    Raises BadInput when no marker of the tray is seen (naming the ids that were seen, if any).
    """
    used = [d for d in detections if calib.marker(d.id) is not None]
    ignored = sorted({d.id for d in detections if calib.marker(d.id) is None})
    if not used:
        if ignored:
            raise BadInput(f"{image_name}: markers {', '.join(map(str, ignored))} were found but the tray calibration "
                           f"lists only {', '.join(map(str, calib.ids))}",
                           "pass the tray calibration that matches the printed markers (ids and dictionary)")
        raise BadInput(f"{image_name}: no marker of the tray found", "point the camera at the tray markers "
                       f"(ids {', '.join(map(str, calib.ids))}, {calib.dictionary_spec}) and check the lighting")
    obj = np.concatenate([calib.marker(d.id).corners_tray() for d in used])  # type: ignore[union-attr]
    img = np.concatenate([d.corners for d in used])
    hyps: list[tuple[np.ndarray, float]] = []
    for d in used:
        spec = calib.marker(d.id)
        assert spec is not None
        for T_cm, _ in marker_candidates(d, spec.size_mm, intr):
            T = _refine(T_cm @ inv_T(spec.T_tray_marker), obj, img, intr) if len(used) > 1 else T_cm @ inv_T(spec.T_tray_marker)
            hyps.append((T, reprojection_rms(T, obj, img, intr)))
    hyps.sort(key=lambda h: h[1])
    best_T, best = hyps[0]
    others = [e for T, e in hyps[1:] if rotation_angle_deg(T, best_T) > SAME_HYPOTHESIS_DEG]
    second = min(others) if others else None
    ambiguous = second is not None and second < ambiguity_ratio * max(best, noise_floor_px)
    per_marker = {}
    for i, d in enumerate(used):
        spec = calib.marker(d.id)
        assert spec is not None
        per_marker[d.id] = reprojection_rms(best_T, spec.corners_tray(), img[4 * i : 4 * i + 4], intr)
    sig = corner_sigma_mm(best_T, obj, intr, max(best, 0.1), calib.tray_corners_m())
    return TrayPoseEstimate(best_T, best, per_marker, [d.id for d in used], ignored, second, bool(ambiguous), sig, used)


@dataclass
class CombinedPose:
    """Robust average of per-image estimates.

    Attributes:
        T_camera_tray: (4, 4) float64 metres, the average of the inlier images.
        inliers: indices of the images used; spread_*: how far the inlier images lie from the average
        (tray-corner distance max / RMS in mm, rotation max in degrees, translation max in mm).
    """

    T_camera_tray: np.ndarray
    inliers: list[int]
    spread_corner_max_mm: float
    spread_corner_rms_mm: float
    spread_rotation_max_deg: float
    spread_translation_max_mm: float


def combine_estimates(Ts: list[np.ndarray], corners_tray: np.ndarray, outlier_mm: float = 3.0) -> CombinedPose:
    """Robust average of several ``T_camera_tray`` (4, 4) of a static camera.

    Each image's tray corners (``corners_tray`` (M, 3) metres) are compared with the per-coordinate median over
    images; images farther (RMS over corners) than max(``outlier_mm``, 3 x 1.4826 x MAD) are dropped, the rest
    averaged (rotation: chordal L2 mean, ``Rotation.mean``; translation: mean).
    """
    P = np.stack([apply_T(T, corners_tray) for T in Ts])  # (n, M, 3)
    med = np.median(P, axis=0)
    d = np.sqrt(np.mean(np.sum((P - med) ** 2, axis=2), axis=1)) * 1000
    thr = max(outlier_mm, 3 * 1.4826 * float(np.median(d)))
    inl = [i for i in range(len(Ts)) if d[i] <= thr] or [int(np.argmin(d))]
    R = Rotation.from_matrix(np.stack([Ts[i][:3, :3] for i in inl])).mean()
    t = np.mean([Ts[i][:3, 3] for i in inl], axis=0)
    T = np.eye(4)
    T[:3, :3] = R.as_matrix()
    T[:3, 3] = t
    Pm = apply_T(T, corners_tray)
    dev = np.stack([np.linalg.norm(P[i] - Pm, axis=1) for i in inl]) * 1000
    return CombinedPose(T, inl, float(dev.max()), float(np.sqrt(np.mean(dev**2))),
                        max(rotation_angle_deg(Ts[i], T) for i in inl),
                        float(max(np.linalg.norm(Ts[i][:3, 3] - t) for i in inl) * 1000))
