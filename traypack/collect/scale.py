"""True scale: how many millimetres one image pixel covers at the height where the silhouette is measured.

A camera looking straight down from height H (mm above the floor, camera centre) with focal length f (pixels)
sees a plane at height z at f / (H - z) pixels per mm. An upright object of height h seen from above shows
its top face largest (it is closest), and for an object under the camera its silhouette *is* its top face's
outline. So the silhouette is measured at the object's top::

    mm_per_px = (H - h) / f          (x and y separately: (H - h) / fx, (H - h) / fy)

Measuring it at the floor instead, H / f, would make a 200 mm tall object seen from 500 mm come out
500 / 300 = 1.67 times too long in each direction (2.8 times the area).

Three sources of scale, all giving a :class:`Scale` at the object's top:

- ``--mm-per-px``: given directly (the user vouches that it holds at the object's top),
- ``--camera cam.yml --camera-height-mm H``: pinhole, as above,
- ``--aruco-mm S --camera-height-mm H``: an ArUco marker of side S mm lying on the floor in the same image
  gives the floor scale s_floor = S / side_px = H / f; the top's scale is s_floor · (H - h) / H.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from traypack.collect.camera import CameraIntrinsics
from traypack.errors import BadInput


@dataclass(frozen=True)
class Scale:
    """The scale of a silhouette in an image.

    Attributes:
        mm_per_px_x: mm per pixel along image columns (+x) at the object's top.
        mm_per_px_y: mm per pixel along image rows at the object's top.
        method: "mm-per-px", "camera" or "aruco".
        details: JSON-ready inputs of the computation (camera height, focal lengths, marker side, ...).
    """

    mm_per_px_x: float
    mm_per_px_y: float
    method: str
    details: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"mm_per_px_x": self.mm_per_px_x, "mm_per_px_y": self.mm_per_px_y, "method": self.method,
                **self.details}


def check_heights(camera_height_mm: float, object_height_mm: float, name: str, allow_zero: bool = False) -> None:
    """Refuse a non-positive camera height or an object that reaches the camera (both mm).

    ``allow_zero``: the height may be 0 (an outline measured at the floor)."""
    if not (np.isfinite(camera_height_mm) and camera_height_mm > 0):
        raise BadInput(f"camera height must be a positive number of mm, got {camera_height_mm}",
                       "pass --camera-height-mm with the camera centre's height above the floor (e.g. 500)")
    if not (np.isfinite(object_height_mm) and (object_height_mm > 0 or (allow_zero and object_height_mm == 0))):
        raise BadInput(f"height of '{name}' must be a positive number of mm, got {object_height_mm}",
                       "give the object's standing height (--height-mm or the manifest's height_mm)")
    if object_height_mm >= camera_height_mm:
        raise BadInput(
            f"'{name}' is {object_height_mm} mm tall, not below the camera at {camera_height_mm} mm",
            "check --camera-height-mm (camera centre above the floor, mm) and the object's height",
        )


def scale_from_mm_per_px(mm_per_px: float) -> Scale:
    """A scale given directly (mm per pixel at the object's top, > 0)."""
    if not (np.isfinite(mm_per_px) and mm_per_px > 0):
        raise BadInput(f"--mm-per-px must be a positive number, got {mm_per_px}", "pass the image scale, e.g. 0.6")
    return Scale(float(mm_per_px), float(mm_per_px), "mm-per-px", {})


def scale_from_camera(camera: CameraIntrinsics, camera_height_mm: float, object_height_mm: float,
                      name: str = "object") -> Scale:
    """Pinhole scale at the object's top: (H - h) / fx and (H - h) / fy (mm per pixel)."""
    check_heights(camera_height_mm, object_height_mm, name, allow_zero=True)
    d = camera_height_mm - object_height_mm
    return Scale(d / camera.fx, d / camera.fy, "camera",
                 {"camera_height_mm": camera_height_mm, "object_height_mm": object_height_mm,
                  "fx": camera.fx, "fy": camera.fy, "intrinsics": camera.path, "intrinsics_sha256": camera.sha256})


ARUCO_DICTS = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_")) if hasattr(cv2, "aruco") else []


@dataclass(frozen=True)
class MarkerDetection:
    """An ArUco marker found in an image: its id and corners, float32 (4, 2) pixels (OpenCV order)."""

    marker_id: int
    corners: np.ndarray

    @property
    def side_px(self) -> float:
        """Mean length of the four sides, pixels."""
        c = self.corners
        return float(np.mean([np.linalg.norm(c[i] - c[(i + 1) % 4]) for i in range(4)]))


def detect_floor_marker(image: np.ndarray, dictionary: str = "DICT_4X4_50") -> MarkerDetection | None:
    """The largest ArUco marker in ``image`` (H, W, 3) uint8 RGB, or None; uses cv2.aruco directly."""
    if dictionary not in ARUCO_DICTS:
        raise BadInput(f"unknown ArUco dictionary {dictionary!r}", "use one of " + ", ".join(ARUCO_DICTS[:6]) + ", ...")
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)),
                                  cv2.aruco.DetectorParameters())
    corners, ids, _ = det.detectMarkers(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY))
    if ids is None or len(ids) == 0:
        return None
    found = [MarkerDetection(int(i), np.asarray(c, np.float32).reshape(4, 2)) for c, i in zip(corners, ids.ravel(), strict=True)]
    return max(found, key=lambda m: m.side_px)


def scale_from_marker(marker: MarkerDetection, marker_mm: float, camera_height_mm: float,
                      object_height_mm: float, name: str = "object") -> Scale:
    """Scale at the object's top from a floor marker of side ``marker_mm``: (S / side_px) · (H - h) / H."""
    if not (np.isfinite(marker_mm) and marker_mm > 0):
        raise BadInput(f"--aruco-mm must be a positive number, got {marker_mm}", "pass the marker's printed side in mm")
    check_heights(camera_height_mm, object_height_mm, name, allow_zero=True)
    floor = marker_mm / marker.side_px
    top = floor * (camera_height_mm - object_height_mm) / camera_height_mm
    return Scale(top, top, "aruco", {"camera_height_mm": camera_height_mm, "object_height_mm": object_height_mm,
                                     "marker_id": marker.marker_id, "marker_mm": marker_mm,
                                     "marker_side_px": round(marker.side_px, 3), "floor_mm_per_px": floor})
