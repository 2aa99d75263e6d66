"""Camera intrinsics from ChArUco photos (``cv2.aruco.CharucoDetector`` + ``cv2.calibrateCamera``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.frames.intrinsics import CameraIntrinsics
from traypack.frames.markers import load_dictionary
from traypack.inputs.images import read_image

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class CharucoBoardSpec:
    """A ChArUco board: squares_x by squares_y squares of ``square_mm``, markers of ``marker_mm``, a dictionary."""

    squares_x: int = 5
    squares_y: int = 7
    square_mm: float = 40.0
    marker_mm: float = 20.0
    dictionary: str = "DICT_6X6_250"
    legacy_pattern: bool = False

    def board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board (lengths in metres)."""
        if self.squares_x < 2 or self.squares_y < 2 or not 0 < self.marker_mm < self.square_mm:
            raise BadInput("the ChArUco board needs >= 2x2 squares and 0 < marker size < square size",
                           "pass e.g. --squares-x 5 --squares-y 7 --square-mm 40 --marker-mm 20")
        b = cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_mm / 1000, self.marker_mm / 1000,
                                   load_dictionary(self.dictionary))
        b.setLegacyPattern(self.legacy_pattern)
        return b


@dataclass
class CharucoCalibration:
    """Result: intrinsics, RMS reprojection error (px), and per-image corner counts (name -> corners, 0 = unused)."""

    intrinsics: CameraIntrinsics
    rms_px: float
    corners_per_image: dict[str, int]


def detect_charuco(image: np.ndarray, spec: CharucoBoardSpec) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco corners of one image: (image points (N, 2) float32 px, object points (N, 3) float32 m)."""
    board = spec.board()
    det = cv2.aruco.CharucoDetector(board)
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    ch_corners, ch_ids, _, _ = det.detectBoard(gray)
    if ch_ids is None or len(ch_ids) == 0:
        return np.zeros((0, 2), np.float32), np.zeros((0, 3), np.float32)
    obj, img = board.matchImagePoints(ch_corners, ch_ids)  # type: ignore[call-overload]
    return img.reshape(-1, 2).astype(np.float32), obj.reshape(-1, 3).astype(np.float32)


def calibrate_charuco(images: list[tuple[str, np.ndarray]], spec: CharucoBoardSpec, min_corners: int = 8,
                      min_images: int = 3) -> CharucoCalibration:
    """Calibrate from (name, image) pairs of one camera; images with fewer than ``min_corners`` are skipped.

    Raises BadInput for mixed image sizes or fewer than ``min_images`` usable photos.
    """
    if not images:
        raise BadInput("no ChArUco photos given", "put .png/.jpg photos of the board in the folder")
    sizes = {(im.shape[1], im.shape[0]) for _, im in images}
    if len(sizes) > 1:
        raise BadInput(f"the photos have different sizes {sorted(sizes)}", "calibrate one camera resolution at a time")
    (w, h), = sizes
    objs, imgs, counts = [], [], {}
    for name, im in images:
        ip, op = detect_charuco(im, spec)
        counts[name] = len(ip) if len(ip) >= min_corners else 0
        if len(ip) >= min_corners:
            imgs.append(ip.reshape(-1, 1, 2))
            objs.append(op.reshape(-1, 1, 3))
    if len(objs) < min_images:
        raise BadInput(f"only {len(objs)} photo(s) show at least {min_corners} ChArUco corners, {min_images} needed",
                       "take more photos of the whole board from different angles (and check --squares-x/-y, sizes, --dict)")
    rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, (w, h), None, None)
    return CharucoCalibration(CameraIntrinsics(K, dist.reshape(-1), w, h, "charuco"), float(rms), counts)


def read_images(folder: Path) -> list[tuple[str, np.ndarray]]:
    """All images (sorted by name) in ``folder``; bad input when the folder is missing or holds none."""
    if not folder.is_dir():
        raise BadInput(f"no folder {folder}", "pass the folder holding the ChArUco photos")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    out = []
    for p in files:
        out.append((p.name, read_image(p, "ChArUco photo", cv2.IMREAD_COLOR)))
    if not out:
        raise BadInput(f"{folder} holds no images ({', '.join(IMAGE_SUFFIXES)})", "put photos of the board there")
    return out
