"""From a segmented image mask to a registered Footprint: undistort, rescale, crop, check, store.

- :func:`footprint_mask`: image mask (H, W) bool -> canonical-resolution top-view mask (tight box + 2 px),
  columns +x and rows -y exactly as the photo (a camera looking straight down sees the floor as DESIGN.md
  draws it; no flip is needed).
- :func:`refusals`: the reasons to refuse a segmentation (overridable with ``--force``).
- :class:`ImageStore`: source images kept beside the DB, content-addressed by sha256.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from traypack.collect.camera import CameraIntrinsics
from traypack.collect.scale import Scale
from traypack.collect.segment import Segmentation
from traypack.errors import BadInput
from traypack.plan import write_atomic
from traypack.footprint import crop_mask

#: Area difference (relative) to the same object's area already in the DB that is refused.
AREA_TOLERANCE = 0.30
#: A second detection / component at least this fraction of the first one's area makes the result ambiguous.
LARGE_COMPONENT_FRAC = 0.3


def undistort_mask(mask: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """The mask (H, W) bool as an ideal pinhole camera with the same camera matrix would have seen it."""
    if not camera.has_distortion:
        return mask
    h, w = mask.shape
    K = camera.camera_matrix
    mx, my = cv2.initUndistortRectifyMap(K, camera.dist_coeffs, None, K, (w, h), cv2.CV_32FC1)
    out = cv2.remap(mask.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out >= 0.5


def footprint_mask(mask: np.ndarray, scale: Scale, mm_per_px: float = 1.0,
                   camera: CameraIntrinsics | None = None) -> np.ndarray:
    """Resample an image mask to ``mm_per_px`` (the DB's canonical resolution), cropped with a 2 px border.

    Args:
        mask: bool (H, W) silhouette in the photo.
        scale: mm per pixel of the photo at the object's top (x: columns, y: rows).
        mm_per_px: output resolution (mm per output pixel).
        camera: intrinsics; when they have distortion coefficients the mask is undistorted first.

    Returns:
        bool (h, w) mask at ``mm_per_px``: area-preserving resampling (pixel coverage >= 0.5).
    """
    m = np.asarray(mask, bool)
    if camera is not None:
        m = undistort_mask(m, camera)
    if not m.any():
        raise BadInput("the mask is empty after undistortion", "check the intrinsics file")
    x, y, w, h = cv2.boundingRect(m.astype(np.uint8))
    pad = 2
    sub = np.pad(m[y : y + h, x : x + w], pad).astype(np.float32)
    fx = scale.mm_per_px_x / mm_per_px
    fy = scale.mm_per_px_y / mm_per_px
    out_w = max(1, round(sub.shape[1] * fx))
    out_h = max(1, round(sub.shape[0] * fy))
    interp = cv2.INTER_AREA if fx < 1 and fy < 1 else cv2.INTER_LINEAR
    res = cv2.resize(sub, (out_w, out_h), interpolation=interp) >= 0.5
    if not res.any():
        raise BadInput(f"the object is smaller than one {mm_per_px} mm pixel", "check the scale options")
    return crop_mask(res, border_px=2)


def touches_border(mask: np.ndarray, margin_px: int = 1) -> bool:
    """True when the mask has a pixel within ``margin_px`` of the image edge (the object may be cut off)."""
    k = max(1, margin_px)
    return bool(mask[:k].any() or mask[-k:].any() or mask[:, :k].any() or mask[:, -k:].any())


def large_components(mask: np.ndarray, frac: float = LARGE_COMPONENT_FRAC) -> int:
    """Number of connected components of ``mask`` at least ``frac`` of the largest one's area."""
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return 0
    areas = stats[1:, cv2.CC_STAT_AREA]
    return int(np.count_nonzero(areas >= frac * areas.max()))


def refusals(results: list[Segmentation], chosen: int, area_mm2: float | None, db_area_mm2: float | None,
             each_detection: bool = False) -> list[str]:
    """Reasons to refuse ``results[chosen]`` (empty list: fine).

    - no detection (``results`` empty; this one ``--force`` cannot override),
    - the mask touches the image border (object cut off),
    - several large components: another detection, or another part of the mask, at least 30% of its area
      (not checked with ``each_detection``, where every detection is its own object),
    - an area more than 30% off the same object's area already in the DB.
    """
    if not results:
        return ["no detection above threshold"]
    seg = results[chosen]
    out = []
    if touches_border(seg.mask):
        out.append("mask touches the image border (object cut off?)")
    if not each_detection:
        a0 = int(np.count_nonzero(seg.mask))
        others = [r for i, r in enumerate(results) if i != chosen and np.count_nonzero(r.mask) >= LARGE_COMPONENT_FRAC * a0]
        parts = large_components(seg.mask)
        if others or parts > 1:
            n = 1 + len(others) if others else parts
            out.append(f"several large components ({n}); give a box, or --force to take the best")
    if area_mm2 is not None and db_area_mm2 is not None and db_area_mm2 > 0:
        rel = area_mm2 / db_area_mm2 - 1.0
        if abs(rel) > AREA_TOLERANCE:
            out.append(f"area {area_mm2:.0f} mm² is {rel:+.0%} off the {db_area_mm2:.0f} mm² already in the DB")
    return out


class ImageStore:
    """Source images beside the DB: ``<db stem>.images/<sha256><ext>`` (content-addressed, written atomically)."""

    def __init__(self, db_path: str | os.PathLike[str]) -> None:
        p = Path(db_path)
        self.db_dir = p.resolve().parent
        self.root = p.resolve().parent / f"{p.stem}.images"

    def relpath(self, sha256: str, ext: str) -> str:
        """Path of the stored copy relative to the DB's folder (what the DB records)."""
        return f"{self.root.name}/{sha256}{ext}"

    def put(self, sha256: str, ext: str, data: bytes) -> tuple[str, bool]:
        """Store ``data``; returns (relative path, created?). An existing copy is left as it is."""
        rel = self.relpath(sha256, ext)
        dest = self.db_dir / rel
        if dest.exists():
            return rel, False
        self.root.mkdir(exist_ok=True)
        write_atomic(dest, data)
        return rel, True

    def remove(self, rel: str) -> None:
        """Remove a copy this run created (its registration failed)."""
        (self.db_dir / rel).unlink(missing_ok=True)
        try:
            self.root.rmdir()  # only when empty
        except OSError:
            pass
