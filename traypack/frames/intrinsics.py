"""Camera intrinsics: read OpenCV FileStorage YAML or ROS camera_info YAML, write OpenCV YAML.

Pixel coordinates follow OpenCV: the centre of the top-left pixel is (0, 0), u to the right, v down.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.inputs.documents import parse_yaml
from traypack.inputs.text import read_text


@dataclass(frozen=True)
class CameraIntrinsics:
    """A pinhole camera with OpenCV distortion.

    Attributes:
        K: (3, 3) float64 camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels.
        dist: (N,) float64 distortion coefficients (k1, k2, p1, p2[, k3, ...]); N in {0, 4, 5, 8, 12, 14}.
        width, height: image size in pixels the calibration belongs to, or None when the file does not say.
        source: where it was read from (for messages).
    """

    K: np.ndarray
    dist: np.ndarray
    width: int | None = None
    height: int | None = None
    source: str = ""

    def check_image(self, shape: tuple[int, ...], image_name: str = "image") -> None:
        """Refuse an image (shape (H, W[, C])) whose size does not fit these intrinsics.

        With a stored size the sizes must be equal; without one the principal point must lie in the middle 40 %
        of the image in both directions (a 1280x960 calibration on a 640x480 image fails that).
        """
        h, w = int(shape[0]), int(shape[1])
        fix = "pass the intrinsics calibrated for this camera and resolution"
        if self.width is not None and self.height is not None:
            if (w, h) != (self.width, self.height):
                raise BadInput(f"{image_name} is {w}x{h} px but the intrinsics {self.source} are for "
                               f"{self.width}x{self.height}", fix)
            return
        cx, cy = self.K[0, 2], self.K[1, 2]
        if not (0.3 * w <= cx <= 0.7 * w and 0.3 * h <= cy <= 0.7 * h):
            raise BadInput(f"{image_name} is {w}x{h} px but the intrinsics {self.source} put the principal point at "
                           f"({cx:.0f}, {cy:.0f})", fix)

    def to_opencv_yaml(self, extra: dict[str, float | int | str] | None = None) -> str:
        """OpenCV FileStorage YAML text with camera_matrix, distortion_coefficients, image_width/height and extras."""
        fs = cv2.FileStorage("camera.yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
        if self.width is not None and self.height is not None:
            fs.write("image_width", int(self.width))
            fs.write("image_height", int(self.height))
        fs.write("camera_matrix", np.asarray(self.K, np.float64))
        fs.write("distortion_coefficients", np.asarray(self.dist, np.float64).reshape(1, -1))
        for k, v in (extra or {}).items():
            fs.write(k, v)
        return fs.releaseAndGetString()


def _check(K: np.ndarray, dist: np.ndarray, src: str) -> tuple[np.ndarray, np.ndarray]:
    K = np.asarray(K, np.float64)
    dist = np.asarray(dist, np.float64).reshape(-1)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1) > 1e-9:
        raise BadInput(f"{src}: camera_matrix is not a 3x3 pinhole matrix with fx, fy > 0", "fix the intrinsics file")
    if dist.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
        raise BadInput(f"{src}: {dist.size} distortion coefficients (expected 4, 5, 8, 12 or 14)", "fix the intrinsics file")
    return K, dist


def _ros_matrix(v: Any, n: int, what: str, src: str) -> np.ndarray:
    data = v.get("data") if isinstance(v, dict) else v
    try:
        arr = np.asarray(data, np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise BadInput(f"{src}: {what} is not a list of numbers", "fix the camera_info YAML") from exc
    if n and arr.size != n:
        raise BadInput(f"{src}: {what} has {arr.size} numbers, expected {n}", "fix the camera_info YAML")
    return arr


def _from_ros(doc: dict[str, Any], src: str) -> CameraIntrinsics:
    if "camera_matrix" in doc:  # camera_calibration_parsers format
        K = _ros_matrix(doc["camera_matrix"], 9, "camera_matrix", src).reshape(3, 3)
        D = _ros_matrix(doc.get("distortion_coefficients", []), 0, "distortion_coefficients", src)
        w, h = doc.get("image_width"), doc.get("image_height")
        model = doc.get("distortion_model", "plumb_bob")
    else:  # sensor_msgs/CameraInfo as `rostopic echo` prints it
        K = _ros_matrix(doc.get("K", doc.get("k")), 9, "K", src).reshape(3, 3)
        D = _ros_matrix(doc.get("D", doc.get("d", [])), 0, "D", src)
        w, h = doc.get("width"), doc.get("height")
        model = doc.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial", "", None):
        raise BadInput(f"{src}: distortion model {model!r} is not supported", "use plumb_bob or rational_polynomial")
    K, D = _check(K, D, src)
    return CameraIntrinsics(K, D, _size(w, "width", src), _size(h, "height", src), src)


def _size(v: Any, what: str, src: str) -> int | None:
    """An image width/height from a calibration file: a whole number of pixels 1..100000, or None when absent."""
    if v in (None, 0, ""):
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or v != int(v) or not 1 <= v <= 100_000:
        raise BadInput(f"{src}: image {what} {v!r} is not a whole number of pixels", "fix the intrinsics file")
    return int(v)


def read_intrinsics(path: str | Path) -> CameraIntrinsics:
    """Read intrinsics from an OpenCV FileStorage YAML/XML (camera_matrix, distortion_coefficients) or a ROS
    camera_info YAML (camera_matrix: {data}, or K/D as `rostopic echo` prints). Bad input when unreadable."""
    p = Path(path)
    src = str(p)
    text = read_text(p, f"intrinsics file {p}", "pass the camera's OpenCV or ROS camera_info YAML")
    if text.lstrip().startswith("%YAML") or p.suffix.lower() == ".xml" or "!!opencv-matrix" in text:
        try:
            fs = cv2.FileStorage(src, cv2.FILE_STORAGE_READ)
        except cv2.error as exc:
            raise BadInput(f"{p} is not readable as OpenCV FileStorage", "pass an OpenCV calibration YAML") from exc
        try:
            if not fs.isOpened():
                raise BadInput(f"{p} is not readable as OpenCV FileStorage", "pass an OpenCV calibration YAML")
            K = fs.getNode("camera_matrix").mat()
            D = fs.getNode("distortion_coefficients").mat()
            if K is None:
                raise BadInput(f"{p} has no camera_matrix", "pass an OpenCV calibration YAML with camera_matrix")
            w_node, h_node = fs.getNode("image_width"), fs.getNode("image_height")
            w = w_node.real() if not w_node.empty() else None
            h = h_node.real() if not h_node.empty() else None
        except cv2.error as exc:
            raise BadInput(f"{p} is not readable as OpenCV FileStorage", "pass an OpenCV calibration YAML") from exc
        finally:
            fs.release()
        K, D = _check(K, np.zeros(0) if D is None else D, src)
        return CameraIntrinsics(K, D, _size(w, "width", src), _size(h, "height", src), src)
    doc = parse_yaml(text, str(p), "pass an OpenCV or camera_info YAML")
    if not isinstance(doc, dict) or not ({"camera_matrix", "K", "k"} & set(doc)):
        raise BadInput(f"{p} holds no camera matrix", "pass an OpenCV or ROS camera_info YAML")
    return _from_ros(doc, src)


def pinhole(width: int, height: int, f_px: float, dist: np.ndarray | None = None) -> CameraIntrinsics:
    """An ideal camera of the given size with the principal point at the image centre ((W-1)/2, (H-1)/2)."""
    K = np.array([[f_px, 0, (width - 1) / 2], [0, f_px, (height - 1) / 2], [0, 0, 1]], float)
    return CameraIntrinsics(K, np.zeros(5) if dist is None else np.asarray(dist, float), width, height, "synthetic")
