"""A minimal reader of OpenCV FileStorage camera files (``camera_matrix`` + optional ``distortion_coefficients``).

Self-contained on purpose (the frames stage has its own, fuller reader): it reads what ``collect`` needs to
turn pixels into millimetres, e.g. ../shared/aruco/tutorial_camera_params.yml::

    %YAML:1.0
    camera_matrix: !!opencv-matrix {rows: 3, cols: 3, dt: d, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_coefficients: !!opencv-matrix {rows: 5, cols: 1, dt: d, data: [k1, k2, p1, p2, k3]}
    image_width: 640        # optional
    image_height: 480       # optional
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from traypack.errors import BadInput


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of one camera.

    Attributes:
        camera_matrix: float64 (3, 3) K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels, OpenCV image
            coordinates (pixel i has its centre at i).
        dist_coeffs: float64 (N,) OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]); zeros when absent.
        image_size: (width, height) in pixels the calibration was made at, or None when the file does not say.
        path: the file it was read from.
        sha256: sha256 (hex) of the file's bytes.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int] | None
    path: str
    sha256: str

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.camera_matrix[1, 1])

    @property
    def principal_point(self) -> tuple[float, float]:
        """(cx, cy) in pixels."""
        return float(self.camera_matrix[0, 2]), float(self.camera_matrix[1, 2])

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist_coeffs != 0))

    def check_image_size(self, width: int, height: int, what: str) -> None:
        """Refuse an image whose size differs from the calibrated one (when the file states it)."""
        if self.image_size is not None and self.image_size != (width, height):
            raise BadInput(
                f"{what} is {width}x{height} px but the intrinsics in {self.path} are for "
                f"{self.image_size[0]}x{self.image_size[1]} px",
                "use the camera file calibrated at this resolution",
            )


def read_camera_file(path: str | os.PathLike[str]) -> CameraIntrinsics:
    """Read ``camera_matrix`` (and ``distortion_coefficients``, ``image_width``/``image_height`` when present).

    Raises BadInput for a missing or unreadable file, or a missing / malformed / non-positive camera matrix.
    """
    p = Path(path)
    fix = "pass an OpenCV FileStorage YAML with a 3x3 camera_matrix (as written by cv2.calibrateCamera tools)"
    if not p.is_file():
        raise BadInput(f"no intrinsics file {p}", fix)
    data = p.read_bytes()
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_AUTO)
    except (cv2.error, SystemError) as exc:  # OpenCV raises SystemError for text it cannot parse
        raise BadInput(f"{p} is not a readable OpenCV camera file", fix) from exc
    try:
        if not fs.isOpened():
            raise BadInput(f"{p} is not a readable OpenCV camera file", fix)
        node = fs.getNode("camera_matrix")
        K = None if node.empty() else node.mat()
        if K is None or np.asarray(K).shape != (3, 3):
            raise BadInput(f"{p} has no 3x3 camera_matrix", fix)
        K = np.asarray(K, dtype=np.float64)
        dn = fs.getNode("distortion_coefficients")
        if dn.empty():
            dn = fs.getNode("dist_coeffs")
        D = np.zeros(5) if dn.empty() or dn.mat() is None else np.asarray(dn.mat(), dtype=np.float64).ravel()
        wn, hn = fs.getNode("image_width"), fs.getNode("image_height")
        size = (int(wn.real()), int(hn.real())) if not wn.empty() and not hn.empty() else None
    finally:
        fs.release()
    if not (np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0):
        raise BadInput(f"{p}: camera_matrix has non-positive focal lengths", fix)
    return CameraIntrinsics(K, D, size, str(p), hashlib.sha256(data).hexdigest())
