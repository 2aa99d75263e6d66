"""ArUco marker detection with ``cv2.aruco.ArucoDetector``.

Corners come out in OpenCV's pixel convention (centre of the top-left pixel at (0, 0)), ordered TL, TR, BR, BL
of the printed marker. OpenCV's AprilTag corner refinement reports corners in the AprilTag convention (pixel
centres at +0.5): measured on rendered markers with exact ground truth and on
../shared/aruco/singlemarkersoriginal.jpg against the sub-pixel method, its corners sit (+0.5, +0.5) px off, so
:data:`APRILTAG_OFFSET_PX` is subtracted from them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from traypack.errors import BadInput

APRILTAG_OFFSET_PX = 0.5
REFINEMENT_METHODS = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}


@dataclass(frozen=True)
class MarkerDetection:
    """One detected marker: its id and corners (4, 2) float64 pixels, TL, TR, BR, BL."""

    id: int
    corners: np.ndarray


def detector_parameters(corner_refinement: str = "apriltag") -> cv2.aruco.DetectorParameters:
    """DetectorParameters with the named corner refinement (none | subpix | contour | apriltag)."""
    key = corner_refinement.lower()
    if key not in REFINEMENT_METHODS:
        raise BadInput(f"corner refinement {corner_refinement!r} is unknown", f"use one of {', '.join(REFINEMENT_METHODS)}")
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = REFINEMENT_METHODS[key]
    return p


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 grayscale from a (H, W), (H, W, 3) BGR or (H, W, 4) BGRA uint8 image."""
    if image.ndim == 2:
        return image
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


class MarkerDetector:
    """Detects markers of one dictionary; build once, call :meth:`detect` per image.

    The AprilTag refinement of OpenCV works on the whole image and costs about 1 s on a 1280x960 frame, so with
    ``"apriltag"`` markers are first found without refinement and then detected again, refined, in a crop around
    each one (same corners as a full-image run, a fraction of the time); ``crop=False`` turns that off.
    """

    def __init__(self, dictionary: cv2.aruco.Dictionary, corner_refinement: str = "apriltag",
                 parameters: cv2.aruco.DetectorParameters | None = None, crop: bool = True) -> None:
        self.corner_refinement = corner_refinement.lower()
        method = detector_parameters(self.corner_refinement).cornerRefinementMethod
        base = parameters if parameters is not None else cv2.aruco.DetectorParameters()
        self.crop = crop and self.corner_refinement == "apriltag"
        params = _copy_params(base)
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE if self.crop else method
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)
        refine = _copy_params(base)
        refine.cornerRefinementMethod = method
        refine.minMarkerPerimeterRate = 0.01
        refine.maxMarkerPerimeterRate = 8.0
        self._refiner = cv2.aruco.ArucoDetector(dictionary, refine)

    def detect(self, image: np.ndarray) -> list[MarkerDetection]:
        """Markers in ``image`` ((H, W) or (H, W, 3) uint8), sorted by id."""
        gray = to_gray(image)
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return []
        out = []
        for i, c in zip(ids.ravel(), corners, strict=True):
            c = np.asarray(c, np.float64).reshape(4, 2)
            if self.crop:
                c = self._refine_in_crop(gray, int(i), c)
            elif self.corner_refinement == "apriltag":
                c = c - APRILTAG_OFFSET_PX
            out.append(MarkerDetection(int(i), c))
        return sorted(out, key=lambda m: m.id)

    def _refine_in_crop(self, gray: np.ndarray, marker_id: int, c: np.ndarray) -> np.ndarray:
        side = float(np.max(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1)))
        pad = int(np.ceil(0.35 * side)) + 8
        h, w = gray.shape
        x0, y0 = max(int(np.floor(c[:, 0].min())) - pad, 0), max(int(np.floor(c[:, 1].min())) - pad, 0)
        x1, y1 = min(int(np.ceil(c[:, 0].max())) + pad + 1, w), min(int(np.ceil(c[:, 1].max())) + pad + 1, h)
        rc, rids, _ = self._refiner.detectMarkers(np.ascontiguousarray(gray[y0:y1, x0:x1]))
        if rids is not None:
            best = None
            for j, cc in zip(rids.ravel(), rc, strict=True):
                cand = np.asarray(cc, np.float64).reshape(4, 2) + (x0, y0) - APRILTAG_OFFSET_PX
                dist = float(np.max(np.linalg.norm(cand - c, axis=1)))
                if int(j) == marker_id and dist < 3.0 and (best is None or dist < best[0]):
                    best = (dist, cand)
            if best is not None:
                return best[1]
        return c  # refinement lost the marker in the crop: keep the unrefined corners


def _copy_params(p: cv2.aruco.DetectorParameters) -> cv2.aruco.DetectorParameters:
    q = cv2.aruco.DetectorParameters()
    for name in dir(p):
        if not name.startswith("_") and not callable(getattr(p, name)):
            try:
                setattr(q, name, getattr(p, name))
            except (AttributeError, TypeError):
                pass
    return q


def read_detector_parameters(path: str) -> cv2.aruco.DetectorParameters:
    """DetectorParameters from an OpenCV YAML such as ../shared/aruco/detector_params.yml."""
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise BadInput(f"cannot read detector parameters {path}", "pass an OpenCV DetectorParameters YAML")
    p = cv2.aruco.DetectorParameters()
    ok = p.readDetectorParameters(fs.root())
    fs.release()
    if not ok:
        raise BadInput(f"{path} holds no detector parameters", "pass an OpenCV DetectorParameters YAML")
    return p
