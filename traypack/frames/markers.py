"""ArUco dictionaries and printable marker images (true size at a given DPI).

A dictionary is named like OpenCV's predefined ones (``DICT_6X6_250``) or given as a path to an OpenCV
FileStorage dictionary YAML (``nmarkers``, ``markersize``, ``marker_i`` bit strings, as
../shared/aruco/tutorial_dict.yml).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
from PIL import Image

from traypack.errors import BadInput
from traypack.inputs.sizing import MAX_IMAGE_PIXELS

if TYPE_CHECKING:
    from traypack.frames.calibration import TrayCalibration

MM_PER_INCH = 25.4


def predefined_names() -> list[str]:
    """Names of OpenCV's predefined ArUco dictionaries (``DICT_...``)."""
    return sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_") and n.upper() == n)


def load_dictionary(spec: str, base_dir: Path | None = None) -> cv2.aruco.Dictionary:
    """The ArUco dictionary named ``spec`` (``DICT_6X6_250``) or stored in the YAML file ``spec``.

    A relative path is looked up relative to ``base_dir`` first (the folder of the file that names it).
    """
    name = str(spec).strip()
    if name.upper().startswith("DICT_"):
        key = name.upper()
        if not hasattr(cv2.aruco, key):
            raise BadInput(f"unknown ArUco dictionary {name!r}",
                           f"use one of {', '.join(predefined_names()[:6])}, ... or a dictionary YAML file")
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))
    p = Path(name)
    if not p.is_absolute() and base_dir is not None and (base_dir / p).is_file():
        p = base_dir / p
    if not p.is_file():
        raise BadInput(f"dictionary {name!r} is neither a DICT_ name nor a file",
                       "pass e.g. DICT_6X6_250 or the path of a dictionary YAML")
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
        d = cv2.aruco.Dictionary()
        ok = fs.isOpened() and d.readDictionary(fs.root())
        fs.release()
    except cv2.error:  # OpenCV's parser raises on files that are not FileStorage YAML/XML
        ok = False
    if not ok or d.bytesList is None or len(d.bytesList) == 0:
        raise BadInput(f"{p} is not an ArUco dictionary YAML", "give a file with nmarkers, markersize and marker_i entries")
    return d


def dictionary_size(d: cv2.aruco.Dictionary) -> int:
    """Number of markers in a dictionary."""
    return int(d.bytesList.shape[0])


def check_marker_id(d: cv2.aruco.Dictionary, marker_id: int) -> None:
    """Refuse an id that the dictionary does not hold."""
    n = dictionary_size(d)
    if not 0 <= marker_id < n:
        raise BadInput(f"marker id {marker_id} is not in the dictionary (ids 0-{n - 1})", "pick an id in range")


def mm_to_px(mm: float, dpi: float) -> int:
    """Millimetres to a whole number of printer pixels at ``dpi``."""
    return round(mm / MM_PER_INCH * dpi)


def marker_image(d: cv2.aruco.Dictionary, marker_id: int, side_px: int) -> np.ndarray:
    """The marker (black border included) as a uint8 (side_px, side_px) image, 0 black / 255 white."""
    check_marker_id(d, marker_id)
    cells = d.markerSize + 2
    if side_px < cells:
        raise BadInput(f"marker of {side_px} px is too small for {cells} cells", "raise --size-mm or --dpi")
    # Draw at a whole number of pixels per cell, then resize with nearest neighbour to the exact side.
    per = max(1, int(np.ceil(side_px / cells)))
    img = cv2.aruco.generateImageMarker(d, marker_id, per * cells, borderBits=1)
    if img.shape[0] != side_px:
        img = cv2.resize(img, (side_px, side_px), interpolation=cv2.INTER_NEAREST)
    return img


def printable_marker(d: cv2.aruco.Dictionary, marker_id: int, size_mm: float, dpi: float,
                     margin_mm: float = 10.0, label: str | None = None) -> np.ndarray:
    """A page image (uint8 gray) with the marker ``size_mm`` wide at ``dpi`` and a white quiet zone of ``margin_mm``."""
    if size_mm <= 0 or dpi <= 0 or margin_mm < 0:
        raise BadInput("size, dpi and margin must be positive", "pass e.g. --size-mm 50 --dpi 300")
    side = mm_to_px(size_mm, dpi)
    m = mm_to_px(margin_mm, dpi)
    page = np.full((side + 2 * m, side + 2 * m), 255, np.uint8)
    page[m : m + side, m : m + side] = marker_image(d, marker_id, side)
    # a small grey label in the bottom margin, outside the one-cell quiet zone the detector needs
    cell = side / (d.markerSize + 2)
    room = m - cell - 0.1 * m
    if label and room >= 10:
        scale = min(room / 30.0, side / 400.0)
        (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        if tw <= side + m and th + base <= room:
            cv2.putText(page, label, (m, page.shape[0] - int(0.1 * m) - base), cv2.FONT_HERSHEY_SIMPLEX, scale, 150,
                        max(1, int(scale * 1.5)), cv2.LINE_AA)
    return page


def png_with_dpi(image: np.ndarray, dpi: float) -> bytes:
    """PNG bytes of a uint8 image that carry ``dpi`` (pHYs chunk) so it prints at true size."""
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", dpi=(dpi, dpi), optimize=False)
    return buf.getvalue()


def tray_sheet(calib: TrayCalibration, dpi: float, margin_mm: float = 10.0) -> tuple[np.ndarray, tuple[float, float]]:
    """A printable sheet (uint8 gray) with every marker of a flat tray calibration at its place, true size.

    Also draws the tray's inner outline (thin grey) and its origin, so the sheet can be aligned with the tray.
    Returns the image and the tray-frame point (x_mm, y_mm) at the sheet's top-left corner.
    Only markers lying in the tray plane facing up (yaw about z only) can be printed on one sheet.
    """
    if not calib.coplanar():
        raise BadInput("the tray calibration has markers off the tray plane or tilted", "print those markers one by one with --id")
    d = calib.dictionary()
    pts = [np.array([[0, 0], [calib.length_mm, 0], [calib.length_mm, calib.width_mm], [0, calib.width_mm]], float)]
    pts += [m.corners_tray()[:, :2] * 1000 for m in calib.markers]
    allp = np.vstack(pts)
    x0, y1 = allp[:, 0].min() - margin_mm, allp[:, 1].max() + margin_mm
    x1, y0 = allp[:, 0].max() + margin_mm, allp[:, 1].min() - margin_mm
    ppm = dpi / MM_PER_INCH
    W, H = int(np.ceil((x1 - x0) * ppm)), int(np.ceil((y1 - y0) * ppm))
    if not (W * H <= MAX_IMAGE_PIXELS):
        raise BadInput(f"the sheet would be {W}x{H} px, more than {MAX_IMAGE_PIXELS / 1e6:g} Mpx", "lower --dpi")
    sheet = np.full((H, W), 255, np.uint8)

    def to_px(p_mm: np.ndarray) -> np.ndarray:
        return np.column_stack([(p_mm[:, 0] - x0) * ppm - 0.5, (y1 - p_mm[:, 1]) * ppm - 0.5])

    outline = to_px(pts[0])
    cv2.polylines(sheet, [np.round(outline * 16).astype(np.int32).reshape(-1, 1, 2)], True, 170, 1, cv2.LINE_AA, shift=4)
    o = to_px(np.zeros((1, 2)))[0]
    cv2.drawMarker(sheet, (round(o[0]), round(o[1])), 120, cv2.MARKER_CROSS, max(8, int(10 * ppm)), 1)
    for m in calib.markers:
        side = mm_to_px(m.size_mm, dpi)
        img = marker_image(d, m.id, side)
        # map marker-image pixel centres to sheet pixels through the marker's pose (rotation about z only)
        c = m.T_tray_marker[:2, 3] * 1000
        R = m.T_tray_marker[:2, :2]
        s = m.size_mm / side
        # marker image (col, row) -> marker frame mm: ((col + .5) s - L/2, L/2 - (row + .5) s)
        A = np.array([[s, 0, 0.5 * s - m.size_mm / 2], [0, -s, m.size_mm / 2 - 0.5 * s], [0, 0, 1]])
        B = np.eye(3)
        B[:2, :2], B[:2, 2] = R, c
        P = np.array([[ppm, 0, -x0 * ppm - 0.5], [0, -ppm, y1 * ppm - 0.5], [0, 0, 1]])
        M = (P @ B @ A)[:2]
        cv2.warpAffine(img, M, (W, H), dst=sheet, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_TRANSPARENT)
    return sheet, (float(x0), float(y1))
