"""Signed distance fields of footprints, finger zones and the tray's usable floor, for continuous geometry.

The raster planner works on grid cells; the placement-error model (:mod:`traypack.pack.risk`) and the clearance
optimiser (:mod:`traypack.pack.spread`) need distances instead: how far a point is from a footprint, and in which
direction it moves away. A :class:`ShapeField` holds one shape in its own frame (mm, x right, y up; for a
footprint the origin is the mask centroid, as a placement's reference point in ../shared/DESIGN.md):

- ``sdf``: float32 (H, W), the signed distance in mm to the shape's outline on a regular grid of ``h_mm``
  spacing (negative inside), exact to about a tenth of the spacing; sample (row r, col c) sits at frame point
  ``(x0_mm + c * h_mm, y0_mm - r * h_mm)``. Beyond the grid every point counts as at least ``reach_mm`` away.
- ``boundary``: float64 (N, 2), points on the outline at most ``h_mm`` apart (the mask's pixel edges).

Footprint outlines are the union of the mask's pixel squares, as the independent checkers of
:mod:`traypack.pack.validate` see them. A :class:`FloorField` is the same for the tray's usable floor in the tray
frame (positive on the floor, negative off it: walls, margin, floor mask, marker keep-outs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from traypack.footprint import Footprint

#: grid spacing of the fields, at most (mm)
FIELD_STEP_MM = 0.5
#: how far outside a shape its field is computed (mm); farther points count as this far
FIELD_REACH_MM = 40.0


@dataclass(frozen=True)
class ShapeField:
    """One shape's signed distance field and outline points in its own frame (see the module docstring)."""

    sdf: np.ndarray
    x0_mm: float
    y0_mm: float
    h_mm: float
    boundary: np.ndarray
    radius_mm: float
    reach_mm: float
    #: for a footprint: its mask (bool (H, W)), centroid (cu, cv) in pixel coordinates and mm per pixel, for the
    #: exact point-in-footprint test :meth:`inside`; None for other shapes
    mask: np.ndarray | None = None
    origin_px: tuple[float, float] = (0.0, 0.0)
    px_mm: float = 1.0

    def inside(self, pts: np.ndarray) -> np.ndarray:
        """bool (...): which frame points ``pts`` (..., 2) lie on a mask pixel, the test of
        :func:`traypack.pack.validate.footprint_cells` (a footprint's field only)."""
        if self.mask is None:
            raise ValueError("inside() needs a footprint's field")
        h, w = self.mask.shape
        cu, cv = self.origin_px
        u = np.floor(cu + pts[..., 0] / self.px_mm).astype(np.int64)
        v = np.floor(cv - pts[..., 1] / self.px_mm).astype(np.int64)
        ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        out = np.zeros(ok.shape, dtype=bool)
        out[ok] = self.mask[v[ok], u[ok]]
        return out

    def lookup(self, pts: np.ndarray) -> np.ndarray:
        """Signed distance (mm, float32) at frame points ``pts`` float (..., 2), bilinear; ``reach_mm`` beyond."""
        return _remap(self.sdf, pts, self.x0_mm, self.y0_mm, self.h_mm, self.reach_mm)

    def gradient(self, pts: np.ndarray) -> np.ndarray:
        """Unit direction (..., 2) in which the signed distance grows fastest at frame points ``pts``."""
        return _gradient(self.sdf, pts, self.x0_mm, self.y0_mm, self.h_mm)


@dataclass(frozen=True)
class FloorField:
    """The usable floor's signed distance in the tray frame (mm, positive on usable floor)."""

    sdf: np.ndarray
    x0_mm: float
    y0_mm: float
    h_mm: float

    def lookup(self, pts: np.ndarray) -> np.ndarray:
        """Signed distance to the floor's edge (mm, float32) at tray points ``pts`` (..., 2); off the field:
        far off the floor."""
        return _remap(self.sdf, pts, self.x0_mm, self.y0_mm, self.h_mm, -FIELD_REACH_MM)

    def gradient(self, pts: np.ndarray) -> np.ndarray:
        """Unit direction (..., 2) toward the inside of the usable floor at tray points ``pts``."""
        return _gradient(self.sdf, pts, self.x0_mm, self.y0_mm, self.h_mm)


def _remap(sdf: np.ndarray, pts: np.ndarray, x0: float, y0: float, h: float, border: float) -> np.ndarray:
    pts = np.asarray(pts, dtype=np.float64)
    shape = pts.shape[:-1]
    flat = pts.reshape(-1, 2)
    mx = ((flat[:, 0] - x0) / h).astype(np.float32).reshape(1, -1)
    my = ((y0 - flat[:, 1]) / h).astype(np.float32).reshape(1, -1)
    out = np.empty(flat.shape[0], np.float32)
    # cv2.remap takes at most 32767 columns per call
    step = 32000
    for s in range(0, flat.shape[0], step):
        out[s : s + step] = cv2.remap(sdf, mx[:, s : s + step], my[:, s : s + step], cv2.INTER_LINEAR,
                                      borderMode=cv2.BORDER_CONSTANT, borderValue=float(border))[0]
    return out.reshape(shape)


def _gradient(sdf: np.ndarray, pts: np.ndarray, x0: float, y0: float, h: float) -> np.ndarray:
    pts = np.asarray(pts, dtype=np.float64)
    e = h
    off = np.array([[e, 0.0], [-e, 0.0], [0.0, e], [0.0, -e]])
    v = _remap(sdf, pts[None, ...] + off.reshape((4,) + (1,) * (pts.ndim - 1) + (2,)), x0, y0, h, 0.0)
    g = np.stack([v[0] - v[1], v[2] - v[3]], axis=-1).astype(np.float64)
    n = np.linalg.norm(g, axis=-1, keepdims=True)
    return np.where(n > 1e-9, g / np.maximum(n, 1e-12), 0.0)


def signed_distance(inside: np.ndarray, h_mm: float) -> np.ndarray:
    """Signed distance (mm, float32, negative inside) at the centres of a grid of square cells of side ``h_mm``,
    to the outline of the union of the ``inside`` cells (bool (H, W)); cells beyond the grid count as outside."""
    m = np.pad(inside.astype(np.uint8), 1)
    d_out = cv2.distanceTransform(1 - m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_in = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    # centre-to-centre distances to the nearest cell of the other kind, less half a cell: to the cells' edge
    sdf = np.where(m > 0, -(d_in - 0.5), d_out - 0.5) * h_mm
    return sdf[1:-1, 1:-1].astype(np.float32)


def _upsampled(grid: np.ndarray, cell_mm: float, step_mm: float, reach_mm: float) -> tuple[np.ndarray, float, int, int]:
    """``grid`` (bool (H, W) of cells ``cell_mm`` wide) resampled to sub-cells at most ``step_mm`` wide and padded
    by ``reach_mm`` of False: (the fine grid, its spacing h in mm, sub-cells per cell k, padding in sub-cells)."""
    k = max(1, int(math.ceil(cell_mm / step_mm - 1e-9)))
    h = cell_mm / k
    pad = int(math.ceil(reach_mm / h)) + 2
    fine = np.repeat(np.repeat(grid.astype(bool), k, axis=0), k, axis=1)
    return np.pad(fine, pad), h, k, pad


def _pixel_edges(mask: np.ndarray, k: int) -> np.ndarray:
    """Points on the outline of the union of ``mask``'s pixel squares, in pixel-corner coordinates (col, row):
    every pixel edge between object and background, sampled at its ends and ``k - 1`` points between."""
    m = np.pad(mask.astype(bool), 1)
    pts = []
    t = np.arange(k) / k
    # horizontal edges: between rows r-1 and r (in the padded mask), from corner (c, r) to (c + 1, r)
    rr, cc = np.nonzero(m[1:, :] != m[:-1, :])
    if rr.size:
        pts.append(np.stack([(cc[:, None] + t[None, :]).ravel(), np.repeat(rr + 1.0, k)], axis=1))
    rr, cc = np.nonzero(m[:, 1:] != m[:, :-1])
    if rr.size:
        pts.append(np.stack([np.repeat(cc + 1.0, k), (rr[:, None] + t[None, :]).ravel()], axis=1))
    out = np.concatenate(pts) - 1.0  # back to the unpadded mask's corner coordinates
    return np.unique(np.round(out, 6), axis=0)


def footprint_field(fp: Footprint, step_mm: float = FIELD_STEP_MM, reach_mm: float = FIELD_REACH_MM) -> ShapeField:
    """The :class:`ShapeField` of ``fp`` in its own frame (centroid origin, x right, y up, mm)."""
    return mask_field(fp.mask, fp.mm_per_px, fp.centroid_px, step_mm, reach_mm)


def mask_field(mask: np.ndarray, mm_per_px: float, origin_px: tuple[float, float], step_mm: float = FIELD_STEP_MM,
               reach_mm: float = FIELD_REACH_MM) -> ShapeField:
    """The field of the union of ``mask``'s pixel squares (bool (H, W), columns along +x, rows along -y), with the
    frame origin at pixel coordinates ``origin_px`` (col, row; pixel centres at +0.5)."""
    s = float(mm_per_px)
    fine, h, k, pad = _upsampled(mask, s, step_mm, reach_mm)
    sdf = signed_distance(fine, h)
    cu, cv = origin_px
    # fine sample (r, c) has its centre at pixel coordinates ((c - pad + 0.5) / k, (r - pad + 0.5) / k)
    x0 = ((0.5 - pad) / k - cu) * s
    y0 = -((0.5 - pad) / k - cv) * s
    corners = _pixel_edges(mask, k)
    boundary = np.stack([(corners[:, 0] - cu) * s, -(corners[:, 1] - cv) * s], axis=1)
    radius = float(np.sqrt((boundary**2).sum(axis=1)).max())
    return ShapeField(sdf, x0, y0, h, boundary, radius, reach_mm, mask.astype(bool), (float(cu), float(cv)), s)


def polygon_field(polys_mm: np.ndarray, step_mm: float = FIELD_STEP_MM, reach_mm: float = FIELD_REACH_MM) -> ShapeField:
    """The field of the union of convex polygons ``polys_mm`` float (n, k, 2) given in the frame (mm, y up),
    e.g. the hand's finger zones in a footprint's frame (:meth:`traypack.pack.hand.Hand.grasp`)."""
    polys = np.asarray(polys_mm, dtype=np.float64)
    lo = polys.reshape(-1, 2).min(axis=0)
    hi = polys.reshape(-1, 2).max(axis=0)
    h = step_mm
    pad = int(math.ceil(reach_mm / h)) + 2
    cols = int(math.ceil((hi[0] - lo[0]) / h)) + 2 * pad
    rows = int(math.ceil((hi[1] - lo[1]) / h)) + 2 * pad
    x0 = lo[0] - pad * h + 0.5 * h
    y0 = hi[1] + pad * h - 0.5 * h
    xs = x0 + np.arange(cols) * h
    ys = y0 - np.arange(rows) * h
    px, py = np.meshgrid(xs, ys)
    inside = np.zeros((rows, cols), bool)
    for q in polys:
        wind = 1.0 if (q[1, 0] - q[0, 0]) * (q[2, 1] - q[1, 1]) - (q[1, 1] - q[0, 1]) * (q[2, 0] - q[1, 0]) >= 0 else -1.0
        cell = np.ones_like(inside)
        for i in range(len(q)):
            a, b = q[i], q[(i + 1) % len(q)]
            cell &= wind * ((b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])) >= 0
        inside |= cell
    sdf = signed_distance(inside, h)
    # the outline: each polygon's edges sampled at most h apart, the points inside another polygon dropped
    pts = []
    for q in polys:
        for i in range(len(q)):
            a, b = q[i], q[(i + 1) % len(q)]
            n = max(1, int(math.ceil(np.hypot(*(b - a)) / h)))
            t = np.arange(n)[:, None] / n
            pts.append(a + t * (b - a))
    boundary = np.concatenate(pts)
    radius = float(np.sqrt((boundary**2).sum(axis=1)).max())
    return ShapeField(sdf, float(x0), float(y0), h, boundary, radius, reach_mm)


def floor_field(usable: np.ndarray, mm_per_px: float, width_mm: float, step_mm: float = FIELD_STEP_MM) -> FloorField:
    """The :class:`FloorField` of a tray's usable grid (bool (rows, cols), cell (r, c) covering x in [c, c + 1) *
    res and y in [width - (r + 1) res, width - r res), :class:`traypack.pack.tray.Tray`); everything beyond the
    grid is off the floor."""
    fine, h, _, pad = _upsampled(usable, float(mm_per_px), step_mm, FIELD_REACH_MM)
    sdf = -signed_distance(fine, h)
    x0 = (0.5 - pad) * h
    y0 = width_mm - (0.5 - pad) * h
    return FloorField(sdf, x0, y0, h)


def place(pts: np.ndarray, x: np.ndarray | float, y: np.ndarray | float, yaw_deg: np.ndarray | float) -> np.ndarray:
    """Frame points ``pts`` (N, 2) placed at poses (x, y, yaw) (mm, degrees; scalars or arrays of shape S):
    tray points of shape S + (N, 2)."""
    a = np.deg2rad(np.asarray(yaw_deg, dtype=np.float64))[..., None]
    c, s = np.cos(a), np.sin(a)
    px, py = pts[:, 0], pts[:, 1]
    out = np.empty(np.broadcast_shapes(np.shape(a)[:-1]) + pts.shape)
    out[..., 0] = c * px - s * py + np.asarray(x, dtype=np.float64)[..., None]
    out[..., 1] = s * px + c * py + np.asarray(y, dtype=np.float64)[..., None]
    return out


def to_frame(pts: np.ndarray, x: np.ndarray | float, y: np.ndarray | float, yaw_deg: np.ndarray | float) -> np.ndarray:
    """Tray points ``pts`` (..., N, 2) expressed in the frame of a shape placed at (x, y, yaw) (broadcast over
    the leading dimensions)."""
    a = np.deg2rad(np.asarray(yaw_deg, dtype=np.float64))[..., None]
    c, s = np.cos(a), np.sin(a)
    dx = pts[..., 0] - np.asarray(x, dtype=np.float64)[..., None]
    dy = pts[..., 1] - np.asarray(y, dtype=np.float64)[..., None]
    out = np.empty(np.broadcast_shapes(dx.shape) + (2,))
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    return out
