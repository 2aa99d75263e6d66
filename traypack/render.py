"""Pictures of plans: the tray seen from above, each footprint in its own colour, numbered in order.

Image convention as everywhere: columns along +x, rows along -y (the far edge y = width at the top).
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from traypack.footprint import Footprint
from traypack.pack.tray import Tray
from traypack.pack.validate import footprint_cells
from traypack.plan import Plan

# a fixed qualitative palette (RGB), so pictures are stable
PALETTE = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
    (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207), (174, 199, 232), (255, 187, 120),
    (152, 223, 138), (255, 152, 150), (197, 176, 213), (196, 156, 148), (247, 182, 210), (219, 219, 141),
]


def _text(img: np.ndarray, s: str, org: tuple[int, int], scale: float = 0.45, color=(20, 20, 20), thick: int = 1) -> None:
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, thick, cv2.LINE_AA)


def render_plan(plan: Plan, footprints: Mapping[str, Footprint], px_per_mm: float = 2.0,
                title: str | None = None) -> np.ndarray:
    """Draw ``plan``: returns an RGB uint8 image (H, W, 3), tray at ``px_per_mm`` plus a caption band."""
    t = plan.tray
    tray = Tray(float(t["length_mm"]), float(t["width_mm"]), 1.0 / px_per_mm, 0.0)
    rows, cols = tray.shape
    border = 24
    unplaced = plan.unplaced
    caption_h = 46 + 18 * len(unplaced)
    img = np.full((rows + 2 * border + caption_h, cols + 2 * border, 3), 255, np.uint8)
    floor = img[border : border + rows, border : border + cols]
    floor[:] = (236, 232, 222)
    # 5 cm grid
    step = int(round(50 * px_per_mm))
    floor[:, ::step] = (222, 217, 205)
    floor[::step, :] = (222, 217, 205)
    # keep-out floor (the tray's markers with their quiet zones): hatched grey, labelled
    for k in t.get("keepouts") or []:
        poly = np.array(k.get("polygon_mm") or [], dtype=np.float64)
        if poly.ndim != 2 or len(poly) < 3:
            continue
        pts = np.stack([poly[:, 0] * px_per_mm, (tray.width_mm - poly[:, 1]) * px_per_mm], axis=1)
        pts_i = np.round(pts).astype(np.int32)
        shade = floor.copy()
        cv2.fillPoly(shade, [pts_i], (200, 200, 200))
        hatch = np.zeros(floor.shape[:2], np.uint8)
        cv2.fillPoly(hatch, [pts_i], 255)
        ys, xs = np.nonzero(hatch)
        stripe = ((xs + ys) // 6) % 2 == 0
        shade[ys[stripe], xs[stripe]] = (170, 170, 170)
        floor[:] = shade
        cv2.polylines(floor, [pts_i], True, (90, 90, 90), 1, cv2.LINE_AA)
        c = pts.mean(axis=0)
        _text(floor, str(k.get("label", "keep-out")), (int(c[0]) - 30, int(c[1]) + 4), 0.4, (40, 40, 40))
    margin = float(t.get("margin_mm") or 0.0)
    if margin > 0:
        m = int(round(margin * px_per_mm))
        cv2.rectangle(floor, (m, m), (cols - 1 - m, rows - 1 - m), (190, 180, 160), 1)
    centres = []
    for n, p in enumerate(plan.placed):
        fp = footprints.get(p.name)
        color = PALETTE[n % len(PALETTE)]
        if fp is not None and p.x_mm is not None:
            cells = footprint_cells(fp, p.x_mm, p.y_mm, p.yaw_deg, tray)
            floor[cells] = (np.array(color) * 0.55 + 255 * 0.45).astype(np.uint8)
            cnts, _ = cv2.findContours(cells.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(floor, cnts, -1, color, 2)
        if p.x_mm is not None:
            centres.append((p, color))
    for p, color in centres:
        cx = int(round(p.x_mm * px_per_mm))
        cy = int(round((tray.width_mm - p.y_mm) * px_per_mm))
        cv2.circle(floor, (cx, cy), 11, (255, 255, 255), -1, cv2.LINE_AA)
        cv2.circle(floor, (cx, cy), 11, color, 2, cv2.LINE_AA)
        label = str((p.step or 0) + 1)
        (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
        _text(floor, label, (cx - tw // 2, cy + th // 2), 0.45, (20, 20, 20), 1)
    cv2.rectangle(img, (border - 1, border - 1), (border + cols, border + rows), (60, 60, 60), 2)
    # axes: origin at the bottom-left inner corner
    oy = border + rows
    cv2.arrowedLine(img, (border, oy + 10), (border + 40, oy + 10), (200, 0, 0), 1, tipLength=0.25)
    _text(img, "x", (border + 44, oy + 14), 0.4, (200, 0, 0))
    cv2.arrowedLine(img, (border - 10, oy), (border - 10, oy - 40), (0, 150, 0), 1, tipLength=0.25)
    _text(img, "y", (border - 14, oy - 44), 0.4, (0, 150, 0))
    m = plan.metrics
    head = title or f"{plan.strategy}: {m.get('placed')}/{m.get('requested')} placed"
    info = (f"used length {m.get('used_length_mm', 0):.0f} mm | fill {100 * m.get('fill_ratio', 0):.0f}% | "
            f"remaining usable {100 * m.get('remaining_usable_ratio', 0):.0f}% | tray {t['length_mm']:g}x{t['width_mm']:g} mm")
    y = border + rows + 30
    _text(img, head, (border + 60, y), 0.5, (0, 0, 0), 1)
    _text(img, info, (border + 60, y + 18), 0.42, (60, 60, 60))
    for i, p in enumerate(unplaced):
        _text(img, f"not placed: {p.name} - {p.reason}"[:140], (border, y + 40 + 18 * i), 0.42, (180, 0, 0))
    return img


def encode_png(rgb: np.ndarray) -> bytes:
    """An RGB image (H, W, 3) uint8 as PNG bytes."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 6])
    assert ok
    return buf.tobytes()


def write_png(path: str, rgb: np.ndarray) -> None:
    """Write an RGB image atomically as PNG."""
    from traypack.outputs import write_atomic

    write_atomic(path, encode_png(rgb))
