"""Overlay picture for a person: detected markers, the tray frame and outline, and every planned footprint,
projected into the camera image with the estimated ``T_camera_tray`` (so a misplaced plan shows at a glance)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import cv2
import numpy as np

from traypack.footprint import Footprint
from traypack.frames.calibration import TrayCalibration
from traypack.frames.detect import MarkerDetection
from traypack.frames.intrinsics import CameraIntrinsics
from traypack.frames.pose import project_points
from traypack.frames.transforms import rvec_tvec_from_T
from traypack.plan import Placement, Plan


def footprint_outline_tray_mm(fp: Footprint, p: Placement) -> list[np.ndarray]:
    """Outer contours of ``fp``'s mask placed by ``p``, each (N, 2) float64 tray mm (DESIGN.md placement map)."""
    assert p.x_mm is not None and p.y_mm is not None and p.yaw_deg is not None
    m = np.ascontiguousarray(fp.mask.astype(np.uint8))
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cu, cv = fp.centroid_px
    a = np.radians(p.yaw_deg)
    out = []
    for c in contours:
        uv = c.reshape(-1, 2).astype(np.float64) + 0.5
        du, dv = (uv[:, 0] - cu) * fp.mm_per_px, -(uv[:, 1] - cv) * fp.mm_per_px
        out.append(np.column_stack([p.x_mm + np.cos(a) * du - np.sin(a) * dv, p.y_mm + np.sin(a) * du + np.cos(a) * dv]))
    return out


def _densify(poly_mm: np.ndarray, step_mm: float = 5.0, closed: bool = True) -> np.ndarray:
    pts = np.vstack([poly_mm, poly_mm[:1]]) if closed else poly_mm
    out = []
    for a, b in itertools.pairwise(pts):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step_mm)))
        out.append(a + (b - a) * np.linspace(0, 1, n, endpoint=False)[:, None])
    out.append(pts[-1:])
    return np.vstack(out)


def _polyline(img: np.ndarray, T: np.ndarray, intr: CameraIntrinsics, poly_mm: np.ndarray, color: tuple[int, int, int],
              thickness: int = 2) -> None:
    d = _densify(poly_mm)
    uv = project_points(T, np.column_stack([d / 1000.0, np.zeros(len(d))]), intr)
    if np.all(np.isfinite(uv)):
        cv2.polylines(img, [np.round(uv * 16).astype(np.int32).reshape(-1, 1, 2)], False, color, thickness,
                      cv2.LINE_AA, shift=4)


def draw_overlay(image: np.ndarray, intr: CameraIntrinsics, calib: TrayCalibration, T_camera_tray: np.ndarray,
                 detections: Sequence[MarkerDetection], plan: Plan | None = None,
                 footprints: Sequence[Footprint] | None = None, caption: str = "") -> np.ndarray:
    """A BGR uint8 copy of ``image`` ((H, W) or (H, W, 3) uint8) with the overlay drawn on it.

    Green: detected markers (ids); blue/green/red: the tray axes (x, y, z, 5 cm); yellow: the tray's inner
    outline; magenta: each placed footprint's outline (when ``footprints`` holds it) or a cross at its
    centroid, labelled with step and name.
    """
    img = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image[:, :, :3].copy()
    if detections:
        cv2.aruco.drawDetectedMarkers(img, [d.corners.reshape(1, 4, 2).astype(np.float32) for d in detections],
                                      np.array([[d.id] for d in detections], np.int32), (0, 255, 0))
    L, W = calib.length_mm, calib.width_mm
    _polyline(img, T_camera_tray, intr, np.array([[0, 0], [L, 0], [L, W], [0, W]], float), (0, 255, 255), 2)
    rvec, tvec = rvec_tvec_from_T(T_camera_tray)
    cv2.drawFrameAxes(img, intr.K, intr.dist, rvec, tvec, 0.05, 2)
    by_name = {f.name: f for f in (footprints or [])}
    if plan is not None:
        for p in plan.placed:
            assert p.x_mm is not None and p.y_mm is not None
            fp = by_name.get(p.name)
            if fp is not None:
                for c in footprint_outline_tray_mm(fp, p):
                    _polyline(img, T_camera_tray, intr, c, (255, 0, 255), 2)
            uv = project_points(T_camera_tray, np.array([[p.x_mm / 1000, p.y_mm / 1000, 0.0]]), intr)[0]
            if np.all(np.isfinite(uv)):
                at = (round(float(uv[0])), round(float(uv[1])))
                cv2.drawMarker(img, at, (255, 0, 255), cv2.MARKER_CROSS, 14, 2)
                cv2.putText(img, f"{p.step}:{p.name}", (at[0] + 6, at[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                            (255, 0, 255), 1, cv2.LINE_AA)
    if caption:
        (tw, th), base = cv2.getTextSize(caption, cv2.FONT_HERSHEY_SIMPLEX, 0.6, 1)
        cv2.rectangle(img, (4, 24 - th - 6), (16 + tw, 24 + base + 2), (0, 0, 0), -1)
        cv2.putText(img, caption, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return img
