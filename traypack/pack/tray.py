"""The Tray: the container the planner fills, and its raster grid.

Tray frame (../shared/DESIGN.md): origin at one inner corner of the floor, x along the long side, y along
the short side, z up; millimetres. The raster grid has ``rows = width / res`` and ``cols = length / res``;
grid cell (r, c) covers x in [c*res, (c+1)*res) and y in [width - (r+1)*res, width - r*res): columns run along
+x and row 0 is the far edge (y = width), like a photo of the tray from straight above.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.inputs.images import read_image
from traypack.inputs.sizing import MAX_TRAY_MM, check_grid
from traypack.keepout import KeepOut, keepout_cells


_SIZE = re.compile(r"\s*([0-9]*\.?[0-9]+)\s*[xX*]\s*([0-9]*\.?[0-9]+)\s*")


def is_tray_size(text: str) -> bool:
    """Whether ``text`` is written like a tray size ``LENGTHxWIDTH`` (not whether the sizes are allowed)."""
    return _SIZE.fullmatch(text or "") is not None


def parse_tray_size(text: str) -> tuple[float, float]:
    """Parse ``"370x290"`` (length x width, mm) into floats; bad text is BadInput."""
    m = _SIZE.fullmatch(text or "")
    if not m:
        raise BadInput(f"tray size {text!r} is not LENGTHxWIDTH in mm", "write it like --tray 370x290")
    length, width = float(m.group(1)), float(m.group(2))
    if not (0 < length <= MAX_TRAY_MM and 0 < width <= MAX_TRAY_MM):
        raise BadInput(f"tray size {text!r}: each side must be positive and at most {MAX_TRAY_MM:g} mm",
                       "write it like --tray 370x290")
    return length, width


def load_grid_image(path: str | Path, shape: tuple[int, int], what: str) -> np.ndarray:
    """Read a PNG as a bool grid (rows, cols): non-zero = True, resized (nearest) to ``shape`` if needed."""
    p = Path(path)
    img = read_image(p, f"{what} image", cv2.IMREAD_GRAYSCALE)
    if img.shape != shape:
        aspect_img = img.shape[1] / img.shape[0]
        aspect_tray = shape[1] / shape[0]
        if abs(aspect_img / aspect_tray - 1.0) > 0.02:
            raise BadInput(
                f"{what} image {p} is {img.shape[1]}x{img.shape[0]} px, not the tray's aspect ratio "
                f"({shape[1]}x{shape[0]} grid)", "draw it over the whole tray floor, far edge at the top")
        img = cv2.resize(img, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
    return img > 0


class CalibrationLike(Protocol):
    """What a tray calibration offers the planner (:class:`traypack.frames.calibration.TrayCalibration`)."""

    length_mm: float
    width_mm: float

    def keepouts(self) -> list[KeepOut]: ...

    def sha256(self) -> str: ...


@dataclass(frozen=True)
class Tray:
    """A tray: inner floor size, raster resolution, wall margin and optional shape/occupancy images.

    Attributes:
        length_mm: inner length along x (mm, > 0). Default 370 (the paper's tray).
        width_mm: inner width along y (mm, > 0). Default 290.
        mm_per_px: planning resolution, mm per grid cell (> 0). Default 1.0.
        margin_mm: keep-out band along every wall (mm, >= 0).
        floor: optional bool grid (rows, cols), True where the floor is usable (dividers/odd shapes False).
        occupied: optional bool grid (rows, cols), True where objects already stand.
        fine_factor: K > 1 marks a search grid over a tray grid K times finer (:func:`traypack.pack.fine.coarse_tray`):
            the planner's kernels are rasterised on the finer grid and pooled (``rasterise(..., pool=K)``).
        keepouts: floor no object may cover (:mod:`traypack.keepout`), e.g. the tray's markers and their
            quiet zones (:meth:`traypack.frames.calibration.TrayCalibration.keepouts`); plans record them.
        calibration_sha256: the tray calibration the keep-outs come from
            (:meth:`traypack.frames.calibration.TrayCalibration.sha256`), or None; plans record it.
    """

    length_mm: float = 370.0
    width_mm: float = 290.0
    mm_per_px: float = 1.0
    margin_mm: float = 0.0
    floor: np.ndarray | None = field(default=None, compare=False)
    occupied: np.ndarray | None = field(default=None, compare=False)
    fine_factor: int = 1
    keepouts: tuple[KeepOut, ...] = field(default=(), compare=False)
    calibration_sha256: str | None = None

    def __post_init__(self) -> None:
        for name in ("length_mm", "width_mm", "mm_per_px"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise BadInput(f"tray {name} must be positive, got {v}", "pass positive sizes, e.g. --tray 370x290")
        if not (np.isfinite(self.margin_mm) and self.margin_mm >= 0):
            raise BadInput(f"tray margin must be >= 0 mm, got {self.margin_mm}", "pass --margin-mm 0 or more")
        if not (isinstance(self.fine_factor, int) and self.fine_factor >= 1):
            raise ValueError(f"fine_factor must be an int >= 1, got {self.fine_factor!r}")
        check_grid(self.length_mm, self.width_mm, self.mm_per_px, "the tray grid", "--resolution")
        rows, cols = self.shape
        if rows < 1 or cols < 1:
            raise BadInput("the tray is smaller than one grid cell", "use a finer --resolution")
        if 2 * self.margin_mm >= min(self.length_mm, self.width_mm):
            raise BadInput(f"a {self.margin_mm} mm margin leaves no floor on a {self.length_mm:g}x{self.width_mm:g} tray",
                           "pass a smaller --margin-mm")
        object.__setattr__(self, "keepouts", tuple(self.keepouts))
        if not all(isinstance(k, KeepOut) for k in self.keepouts):
            raise TypeError("Tray.keepouts must hold KeepOut values")
        for name in ("floor", "occupied"):
            g = getattr(self, name)
            if g is not None:
                g = np.asarray(g, dtype=bool)
                if g.shape != self.shape:
                    raise BadInput(f"tray {name} grid is {g.shape}, expected {self.shape}", "resize it to the tray grid")
                object.__setattr__(self, name, g)
        if self.floor is not None and not self.usable().any():
            raise BadInput("the tray floor mask leaves no usable floor (all black, or all within the margin)",
                           "draw the usable floor in white on the --tray-mask, or pass a smaller --margin-mm")

    @classmethod
    def from_calibration(cls, calib: CalibrationLike, mm_per_px: float = 1.0, margin_mm: float = 0.0,
                         floor: np.ndarray | None = None, occupied: np.ndarray | None = None) -> Tray:
        """The tray a calibration describes: its inner size, its markers on the floor as keep-outs, its sha256."""
        return cls(calib.length_mm, calib.width_mm, mm_per_px, margin_mm, floor=floor, occupied=occupied,
                   keepouts=tuple(calib.keepouts()), calibration_sha256=calib.sha256())

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the planning grid."""
        return int(np.floor(self.width_mm / self.mm_per_px + 1e-9)), int(np.floor(self.length_mm / self.mm_per_px + 1e-9))

    @property
    def area_mm2(self) -> float:
        return self.length_mm * self.width_mm

    def usable(self) -> np.ndarray:
        """Bool grid (rows, cols): True where an object may stand (inside the margin, on the floor)."""
        rows, cols = self.shape
        m = int(np.ceil(self.margin_mm / self.mm_per_px - 1e-9))
        u = np.zeros((rows, cols), dtype=bool)
        u[m : rows - m, m : cols - m] = True
        if self.floor is not None:
            u &= self.floor
        if self.keepouts:
            u &= ~self.keepout_grid
        return u

    @cached_property
    def keepout_grid(self) -> np.ndarray:
        """Bool grid (rows, cols): cells taken by the keep-outs (:func:`traypack.keepout.keepout_cells`)."""
        return keepout_cells(self.keepouts, self.shape, self.mm_per_px, self.width_mm)

    def floor_grid(self) -> np.ndarray | None:
        """Bool grid (rows, cols) of the floor an object may stand on before the wall margin (the floor image
        less the keep-outs), or None when it is the whole rectangle."""
        if self.floor is None and not self.keepouts:
            return None
        g = self.floor.copy() if self.floor is not None else np.ones(self.shape, dtype=bool)
        if self.keepouts:
            g &= ~self.keepout_grid
        return g

    @property
    def walls_are_box(self) -> bool:
        """True when the usable region is a plain rectangle (no floor image, no keep-outs)."""
        return self.floor is None and not self.keepouts

    def occupied_grid(self) -> np.ndarray:
        """Bool grid (rows, cols) of what already stands on the tray (all False without a pre-occupied image)."""
        return self.occupied.copy() if self.occupied is not None else np.zeros(self.shape, dtype=bool)

    def to_json(self) -> dict[str, Any]:
        """The plan's ``tray`` object; ``keepouts`` and ``calibration_sha256`` only when the tray has them."""
        out: dict[str, Any] = {
            "length_mm": self.length_mm, "width_mm": self.width_mm, "mm_per_px": self.mm_per_px,
            "margin_mm": self.margin_mm, "has_floor_mask": self.floor is not None,
            "has_occupied_mask": self.occupied is not None,
        }
        if self.fine_factor > 1:
            out["fine_factor"] = self.fine_factor
        if self.calibration_sha256 is not None:
            out["calibration_sha256"] = self.calibration_sha256
        if self.keepouts:
            out["keepouts"] = [k.to_json() for k in self.keepouts]
        return out

    @classmethod
    def from_json(cls, d: Any) -> Tray:
        """The tray a plan was made on (size, resolution, margin, keep-outs, calibration). Floor and occupied
        images are not stored in plans: a plan made with one is BadInput here."""
        if not isinstance(d, dict):
            raise BadInput("the plan's tray is not an object", "pass a plan.json written by `traypack pack`")
        if d.get("has_floor_mask") or d.get("has_occupied_mask"):
            raise BadInput("the plan was made with a tray floor or occupied mask, which plan.json does not store",
                           "re-evaluate it with the library, passing the same Tray")
        try:
            keepouts = tuple(KeepOut.from_json(k) for k in d.get("keepouts") or [])
            sha = d.get("calibration_sha256")
            return cls(float(d["length_mm"]), float(d["width_mm"]), float(d.get("mm_per_px", 1.0)),
                       float(d.get("margin_mm") or 0.0), keepouts=keepouts,
                       calibration_sha256=None if sha is None else str(sha))
        except (KeyError, TypeError, ValueError) as exc:
            raise BadInput("the plan's tray has no length_mm/width_mm", "pass a plan.json written by `traypack pack`") from exc

    # -- grid <-> tray frame ---------------------------------------------------------------------------------
    def grid_to_mm(self, col: np.ndarray | float, row: np.ndarray | float) -> tuple[Any, Any]:
        """Continuous grid coordinates (col, row; cell centres at +0.5) to tray-frame (x_mm, y_mm)."""
        return np.multiply(col, self.mm_per_px), self.width_mm - np.multiply(row, self.mm_per_px)

    def mm_to_grid(self, x_mm: np.ndarray | float, y_mm: np.ndarray | float) -> tuple[Any, Any]:
        """Tray-frame (x_mm, y_mm) to continuous grid coordinates (col, row)."""
        return np.divide(x_mm, self.mm_per_px), np.divide(self.width_mm - np.asarray(y_mm), self.mm_per_px)
