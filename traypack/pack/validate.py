"""Independent validity check of a plan: re-rasterise every placement from its pose and test the rules.

This deliberately does not use the planner's rasteriser or feasibility engine: it maps the centre of every
tray cell back into each footprint's mask with the placement transform of ../shared/DESIGN.md and tests
(cells coarser than the mask's pixels are sampled at f x f sub-cell points; a cell counts if any hits), and
- overlap: no cell centre inside two placed footprints (or inside one and a pre-occupied cell),
- containment: every cell centre inside a footprint lies on the usable floor, and the footprint's pixel
  corners stay within the tray (one cell of tolerance for the raster),
- finger clearance (with a hand): at each step the finger zones meet no footprint placed at an earlier step.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from traypack.footprint import Footprint
from traypack.pack.angles import cos_sin, rotate
from traypack.pack.hand import Hand
from traypack.pack.tray import Tray
from traypack.plan import Plan


@dataclass
class Validity:
    """Result of :func:`check_plan`: ``ok`` and the list of problems, one sentence each."""

    problems: list[str] = field(default_factory=list)
    cells: dict[str, np.ndarray] = field(default_factory=dict)  # name -> bool (rows, cols)

    @property
    def ok(self) -> bool:
        return not self.problems


def footprint_cells(fp: Footprint, x_mm: float, y_mm: float, yaw_deg: float, tray: Tray) -> np.ndarray:
    """Bool tray grid (rows, cols): cells whose centre falls inside ``fp`` placed at (x_mm, y_mm, yaw_deg)."""
    rows, cols = tray.shape
    res = tray.mm_per_px
    cu, cv = fp.centroid_px
    s = fp.mm_per_px
    h, w = fp.shape_px
    reach = 0.5 * np.hypot(h, w) * s + res  # bounding circle radius, mm
    c_lo = max(0, int((x_mm - reach) / res)); c_hi = min(cols, int((x_mm + reach) / res) + 1)
    r_lo = max(0, int((tray.width_mm - y_mm - reach) / res)); r_hi = min(rows, int((tray.width_mm - y_mm + reach) / res) + 1)
    out = np.zeros((rows, cols), dtype=bool)
    if c_hi <= c_lo or r_hi <= r_lo:
        return out
    f = max(1, int(np.ceil(res / s - 1e-9)))  # sub-cell samples for cells coarser than the mask's pixels
    cc, rr = np.meshgrid(np.arange(c_lo * f, c_hi * f), np.arange(r_lo * f, r_hi * f))
    px = (cc + 0.5) * (res / f) - x_mm
    py = (tray.width_mm - (rr + 0.5) * (res / f)) - y_mm
    ca, sa = cos_sin(yaw_deg)
    lx = ca * px + sa * py  # R(-yaw) @ p
    ly = -sa * px + ca * py
    u = np.floor(cu + lx / s).astype(np.int64)
    v = np.floor(cv - ly / s).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    sub = np.zeros(cc.shape, dtype=bool)
    sub[inside] = fp.mask[v[inside], u[inside]]
    if f > 1:
        sub = sub.reshape(r_hi - r_lo, f, c_hi - c_lo, f).any(axis=(1, 3))
    out[r_lo:r_hi, c_lo:c_hi] = sub
    if not out.any():  # smaller than a cell: it takes the cell under its centroid
        c, r = int(np.floor(x_mm / res)), int(np.floor((tray.width_mm - y_mm) / res))
        if 0 <= r < rows and 0 <= c < cols:
            out[r, c] = True
    return out


def _corners_mm(fp: Footprint, x_mm: float, y_mm: float, yaw_deg: float) -> np.ndarray:
    ys, xs = np.nonzero(fp.mask)
    cu, cv = fp.centroid_px
    s = fp.mm_per_px
    pts = np.concatenate([np.stack([(xs + dx - cu) * s, -(ys + dy - cv) * s], 1) for dx in (0, 1) for dy in (0, 1)])
    return rotate(pts, yaw_deg) + np.array([x_mm, y_mm])


def footprint_finger_cells(fp: Footprint, hand: Hand, x_mm: float, y_mm: float, yaw_deg: float,
                           tray: Tray) -> np.ndarray:
    """Bool tray grid (rows, cols): the cells whose centres lie in ``hand``'s finger zones for ``fp`` placed at
    (``x_mm``, ``y_mm``, ``yaw_deg``) in the tray frame (all False when the hand grasps it without zones)."""
    _, polys, _ = hand.grasp(fp)
    rows, cols = tray.shape
    out = np.zeros((rows, cols), dtype=bool)
    if polys is None:
        return out
    res = tray.mm_per_px
    cc, rr = np.meshgrid(np.arange(cols), np.arange(rows))
    px = (cc + 0.5) * res
    py = tray.width_mm - (rr + 0.5) * res
    for poly in polys:
        q = rotate(poly, yaw_deg) + np.array([x_mm, y_mm])
        inside = np.ones_like(out)
        for k in range(4):  # convex quad: inside every edge's half-plane (either winding)
            p0, p1 = q[k], q[(k + 1) % 4]
            cross = (p1[0] - p0[0]) * (py - p0[1]) - (p1[1] - p0[1]) * (px - p0[0])
            e0, e1 = q[1] - q[0], q[2] - q[1]
            inside &= cross * np.sign(e0[0] * e1[1] - e0[1] * e1[0]) >= 0
        out |= inside
    return out


def check_plan(plan: Plan, footprints: Mapping[str, Footprint] | Sequence[Footprint], tray: Tray,
               hand: Hand | None = None, gap_mm: float = 0.0) -> Validity:
    """Check every placed object of ``plan`` (see module docstring). ``footprints`` by name (or a list)."""
    fps = footprints if isinstance(footprints, Mapping) else {fp.name: fp for fp in footprints}
    v = Validity()
    usable = tray.usable()
    occupied = tray.occupied_grid()
    taken = occupied.copy()
    owner = np.full(tray.shape, -1, dtype=np.int64)
    placed = plan.placed
    gap_px = int(np.floor(gap_mm / tray.mm_per_px)) - 1  # one cell of raster tolerance
    for idx, p in enumerate(placed):
        fp = fps.get(p.name)
        if fp is None:
            v.problems.append(f"{p.name}: no footprint given for this placement")
            continue
        assert p.x_mm is not None and p.y_mm is not None and p.yaw_deg is not None
        if fp.mask_sha256() != p.mask_sha256:
            v.problems.append(f"{p.name}: mask sha256 differs from the plan's")
        cells = footprint_cells(fp, p.x_mm, p.y_mm, p.yaw_deg, tray)
        v.cells[p.name if p.name not in v.cells else f"{p.name}#{idx}"] = cells
        if not cells.any():
            v.problems.append(f"{p.name}: lies entirely off the tray")
            continue
        if (cells & ~usable).any():
            v.problems.append(f"{p.name}: {int((cells & ~usable).sum())} cells off the usable floor")
        corners = _corners_mm(fp, p.x_mm, p.y_mm, p.yaw_deg)
        tol = tray.mm_per_px
        if (corners[:, 0] < -tol).any() or (corners[:, 0] > tray.length_mm + tol).any() or \
           (corners[:, 1] < -tol).any() or (corners[:, 1] > tray.width_mm + tol).any():
            v.problems.append(f"{p.name}: overhangs the tray edge")
        if hand is not None:
            fingers = footprint_finger_cells(fp, hand, p.x_mm, p.y_mm, p.yaw_deg, tray)
            if (fingers & taken).any():
                hit = sorted({placed[j].name for j in np.unique(owner[fingers & taken]) if j >= 0})
                v.problems.append(f"{p.name}: finger zone hits {', '.join(hit) or 'a pre-occupied area'} at step {p.step}")
        clash = cells & taken
        if clash.any():
            hit = sorted({placed[j].name for j in np.unique(owner[clash]) if j >= 0})
            v.problems.append(f"{p.name}: overlaps {', '.join(hit) or 'a pre-occupied area'}")
        elif gap_px > 0:
            import cv2

            grown = cv2.dilate(cells.astype(np.uint8), cv2.getStructuringElement(
                cv2.MORPH_ELLIPSE, (2 * gap_px + 1, 2 * gap_px + 1))).astype(bool)
            if (grown & taken & ~occupied).any():
                v.problems.append(f"{p.name}: closer than the {gap_mm} mm gap to a neighbour")
        taken |= cells
        owner[cells] = idx
    return v
