"""The Footprint: one object's binary top-view mask at a known scale, with its height and provenance.

Conventions (../shared/DESIGN.md): the mask is a top view; columns run along +x, rows along -y (row 0 is the
far edge). The footprint's reference point is the centroid of its mask. A placement (x_mm, y_mm, yaw_deg) maps
the mask pixel centre (u + 0.5, v + 0.5) to the tray point
``(x_mm, y_mm) + R(yaw) @ ((u + 0.5 - cu) * s, -(v + 0.5 - cv) * s)`` where (cu, cv) is the centroid in pixel
coordinates (pixel centres at +0.5) and s the mm per pixel.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import cv2
import numpy as np

from traypack.errors import BadInput


def encode_mask_png(mask: np.ndarray) -> bytes:
    """Encode a boolean/0-255 mask (H, W) as a deterministic 8-bit grayscale PNG holding 0 and 255 only."""
    m = np.where(np.asarray(mask) > 0, 255, 0).astype(np.uint8)
    ok, buf = cv2.imencode(".png", m, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:  # pragma: no cover - OpenCV only fails on empty input, refused earlier
        raise BadInput("could not encode the mask as PNG", "pass a non-empty 2-D mask")
    return buf.tobytes()


MAX_NOT_BINARY = 0.05  # largest share of a mask's pixels that may be neither black nor its one "on" level
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def decode_mask_png(data: bytes, what: str = "mask") -> np.ndarray:
    """Decode PNG bytes into a boolean mask (H, W); any non-zero pixel (of any channel) is object.

    Raises BadInput for bytes that are not a PNG image, an image larger than
    :data:`traypack.inputs.sizing.MAX_MASK_PIXELS` (checked from the header, before decoding), an image that is
    not a mask (a colour image, or one where more than :data:`MAX_NOT_BINARY` of the pixels are grey levels
    between black and the "on" level: a photo) or an empty (all-zero) mask. An alpha channel that is not fully
    opaque is the mask.
    """
    from traypack.inputs.images import check_pixels, image_info
    from traypack.inputs.sizing import MAX_MASK_PIXELS

    if not data:
        raise BadInput(f"{what} is empty (0 bytes)", "give a PNG file with the object in white on black")
    if not data.startswith(PNG_SIGNATURE):
        raise BadInput(f"{what} is not a PNG file", "give a PNG file with the object in white on black")
    try:
        info = image_info(data, what)
    except BadInput:
        raise BadInput(f"{what} is not a readable PNG image", "give a PNG file with the object in white on black") from None
    check_pixels(info, what, MAX_MASK_PIXELS)
    arr = np.frombuffer(data, dtype=np.uint8)
    img = cv2.imdecode(arr, cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise BadInput(f"{what} is not a readable PNG image", "give a PNG file with the object in white on black")
    fix = "give a black-and-white mask (object white, background black); segment photos with `traypack collect`"
    if img.ndim == 3:
        if img.shape[2] == 4:  # a transparent background counts as background
            alpha = img[:, :, 3] > 0
            if not alpha.all():
                return _non_empty(alpha, what)
        colour = img[:, :, :3]
        spread = colour.max(axis=2).astype(np.int16) - colour.min(axis=2)
        if np.count_nonzero(spread > 8) > MAX_NOT_BINARY * spread.size:
            raise BadInput(f"{what} is a colour image, not a mask", fix)
        grey = colour.max(axis=2)
    else:
        grey = img
    top = grey.max()
    between = np.count_nonzero((grey != 0) & (grey != top))
    if between > MAX_NOT_BINARY * grey.size:
        raise BadInput(f"{what} is not a mask: {100 * between / grey.size:.0f}% of its pixels are grey levels "
                       "between black and white (a photo?)", fix)
    return _non_empty(grey > 0, what)


def _non_empty(mask: np.ndarray, what: str) -> np.ndarray:
    if not mask.any():
        raise BadInput(f"{what} has no object pixels (all black)", "give a mask with the object in white")
    return mask


def crop_mask(mask: np.ndarray, border_px: int = 2) -> np.ndarray:
    """Crop a boolean mask (H, W) to its tight bounding box plus ``border_px`` empty pixels on every side."""
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        raise BadInput("mask has no object pixels", "give a mask with the object in white")
    crop = mask[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]
    return np.pad(crop, border_px, constant_values=False)


@dataclass(frozen=True)
class Footprint:
    """One object's footprint.

    Attributes:
        name: unique object name (the DB key), e.g. ``"025_mug"``.
        mask: bool array (H, W), True where the object is; top view, columns +x, rows -y.
        mm_per_px: size of one mask pixel in millimetres (> 0).
        height_mm: standing height of the object in millimetres (> 0); the planner places lowest first.
        ycb_id: YCB id when the object is a YCB object, else None.
        prompt: text prompt used to segment it (also a human-readable label).
        provenance: where the mask came from (source image sha256/path, segmenter name and settings, ...).
    """

    name: str
    mask: np.ndarray
    mm_per_px: float
    height_mm: float
    ycb_id: str | None = None
    prompt: str | None = None
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name or not self.name.strip():
            raise BadInput("object name is empty", "give every object a non-empty name")
        m = np.asarray(self.mask)
        if m.ndim != 2 or m.size == 0:
            raise BadInput(f"mask of '{self.name}' is not a 2-D image", "give a single-channel PNG mask")
        if m.dtype != bool:
            m = m > 0
        if not m.any():
            raise BadInput(f"mask of '{self.name}' has no object pixels", "give a mask with the object in white")
        object.__setattr__(self, "mask", m)
        if not (np.isfinite(self.mm_per_px) and self.mm_per_px > 0):
            raise BadInput(
                f"mm per pixel of '{self.name}' must be a positive number, got {self.mm_per_px}",
                "pass --mm-per-px with the mask's scale (e.g. 1.0)",
            )
        if not (np.isfinite(self.height_mm) and self.height_mm > 0):
            raise BadInput(
                f"height of '{self.name}' must be a positive number of mm, got {self.height_mm}",
                "pass --height-mm with the object's standing height",
            )

    # -- geometry -------------------------------------------------------------------------------------------
    @property
    def shape_px(self) -> tuple[int, int]:
        """(height, width) of the mask in pixels."""
        h, w = self.mask.shape
        return int(h), int(w)

    @cached_property
    def area_px(self) -> int:
        """Number of object pixels."""
        return int(np.count_nonzero(self.mask))

    @property
    def area_mm2(self) -> float:
        """Object area in mm²."""
        return self.area_px * self.mm_per_px**2

    @cached_property
    def centroid_px(self) -> tuple[float, float]:
        """(cu, cv): mask centroid in pixel coordinates, column then row, pixel centres at +0.5."""
        ys, xs = np.nonzero(self.mask)
        return float(xs.mean() + 0.5), float(ys.mean() + 0.5)

    def points_mm(self) -> np.ndarray:
        """Object pixel centres relative to the centroid, in mm, x right and y up: float64 (N, 2)."""
        ys, xs = np.nonzero(self.mask)
        cu, cv = self.centroid_px
        s = self.mm_per_px
        return np.stack([(xs + 0.5 - cu) * s, -(ys + 0.5 - cv) * s], axis=1)

    @cached_property
    def hull_px(self) -> np.ndarray:
        """Convex hull of the object pixels' corners, pixel coordinates (col, row): float64 (K, 2)."""
        m = self.mask.astype(np.uint8)
        # pixel corners of boundary pixels are enough for the hull
        edge = m & ~cv2.erode(m, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
        ys, xs = np.nonzero(edge)
        corners = np.concatenate([np.stack([xs + dx, ys + dy], axis=1) for dx in (0, 1) for dy in (0, 1)])
        return cv2.convexHull(corners.astype(np.float32)).reshape(-1, 2).astype(np.float64)

    def narrowest_width_mm(self) -> tuple[float, float]:
        """(width_mm, angle_deg): the footprint's narrowest width and the direction it is measured along.

        The direction is an angle in the footprint's own frame (x right, y up, counter-clockwise from +x),
        the axis along which a parallel gripper would close. Computed from the minimum-area rectangle of
        the pixel squares, so a 60 mm box measures 60 mm.
        """
        s = self.mm_per_px
        hull = self.hull_px * np.array([1.0, -1.0])  # y up
        (_, _), (w, h), ang = cv2.minAreaRect(hull.astype(np.float32))
        # cv2 returns the angle of the side of length w; the closing direction is along the short side.
        ang_w = float(ang)
        if w <= h:
            return float(w) * s, ang_w % 180.0
        return float(h) * s, (ang_w + 90.0) % 180.0

    # -- identity -------------------------------------------------------------------------------------------
    def mask_png(self) -> bytes:
        """The mask as the canonical PNG blob stored in the DB (0/255, 8-bit grayscale)."""
        return encode_mask_png(self.mask)

    def mask_sha256(self) -> str:
        """sha256 (hex) of the canonical PNG blob; the plan records it to tie a placement to its mask."""
        return self._mask_sha256

    @cached_property
    def _mask_sha256(self) -> str:
        # computed once: a footprint's mask is not changed after construction (like area_px and centroid_px)
        return hashlib.sha256(self.mask_png()).hexdigest()

    def describe(self) -> dict[str, Any]:
        """A JSON-ready summary (no pixels)."""
        h, w = self.shape_px
        return {
            "name": self.name,
            "ycb_id": self.ycb_id,
            "prompt": self.prompt,
            "height_mm": self.height_mm,
            "mm_per_px": self.mm_per_px,
            "mask_width_px": w,
            "mask_height_px": h,
            "area_mm2": round(self.area_mm2, 3),
            "provenance": json.loads(json.dumps(self.provenance)),
        }
