"""Footprints rasterised onto the tray grid at a given yaw: the kernels the feasibility engine slides.

A kernel is a small bool raster at the tray resolution with the footprint's centroid at a known continuous
position (cx, cy) (grid coordinates col, row; cell centres at +0.5). Placing the kernel with its top-left
cell on tray grid cell (r0, c0) puts the centroid at grid point (c0 + cx, r0 + cy), i.e. at tray point
``x_mm = (c0 + cx) * res``, ``y_mm = width_mm - (r0 + cy) * res``.

A tray cell belongs to the footprint when its centre (or a point within 0.01 cell of it) maps, through the
placement transform of ../shared/DESIGN.md, into an object pixel of the mask; for cells coarser than the
mask's pixels, when any of f x f sub-cell sample points does (f = ceil(cell / mask pixel)). The canvas is sized from the
rotated mask's pixel corners, so rotation never clips the shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from traypack.footprint import Footprint
from traypack.pack.angles import cos_sin, rotate
from traypack.pack.arrays import nonzero2d
from traypack.pack.hand import Hand

_EPS = 0.01  # cells: extra sample offsets make the raster robust to float ties on cell boundaries


@dataclass(frozen=True)
class Kernel:
    """One footprint at one yaw on the tray grid.

    Attributes:
        yaw_deg: yaw of the placement (deg, counter-clockwise from +x).
        core: bool (kh, kw), the footprint's cells. Must stay inside the usable floor.
        body: bool (kh, kw), core dilated by the gap. Must not meet any object.
        hit: bool (kh, kw), body united with the finger zones. Must not meet objects placed before it.
        cx, cy: centroid in kernel continuous coordinates (col, row).
        bbox: (col0, col1, row0, row1) of ``core`` in the kernel, half-open.
        fingers: bool (kh, kw) finger zones, or None without a hand model.
    """

    yaw_deg: float
    core: np.ndarray
    body: np.ndarray
    hit: np.ndarray
    cx: float
    cy: float
    bbox: tuple[int, int, int, int]
    fingers: np.ndarray | None
    #: (kh, kw) of the kernel's arrays (set from ``core``; a field, not a property: the separator reads it often)
    shape: tuple[int, int] = field(init=False, compare=False)
    #: for a kernel pooled from a finer grid (``rasterise(..., pool=K)``): that grid's kernel, padded so that its
    #: top-left cell is this kernel's top-left cell's first (cell (r, c) here covers its cells K r .. K r + K - 1,
    #: K c .. K c + K - 1); None otherwise
    fine: Kernel | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "shape", (int(self.core.shape[0]), int(self.core.shape[1])))


def subsamples(fp: Footprint, res: float) -> int:
    """Samples per cell side: cells coarser than the mask's pixels are sampled at the mask's own spacing, so
    a thin part of the footprint is never lost between cell centres (a cell counts if any sample hits)."""
    return max(1, int(np.ceil(res / fp.mm_per_px - 1e-9)))


def _rot(yaw_deg: float) -> np.ndarray:
    c, s = cos_sin(yaw_deg)
    return np.array([[c, -s], [s, c]])


def sample_footprint(fp: Footprint, yaw_deg: float, res: float, col_mm: np.ndarray, row_mm: np.ndarray,
                     eps: float = _EPS) -> np.ndarray:
    """Which sample points lie on the footprint placed at the origin with ``yaw_deg``.

    ``col_mm`` (1, W) and ``row_mm`` (H, 1) are the sample offsets from the centroid in the tray frame
    (mm, x right, y up) of a regular grid. Returns bool (H, W). Each point is also tested at ``eps`` cells
    diagonally around it (a conservative raster: float ties on cell boundaries always count as inside).
    """
    r_inv = _rot(-yaw_deg)
    cu, cv = fp.centroid_px
    s = fp.mm_per_px
    h, w = fp.shape_px
    mask = fp.mask

    def test(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        u = np.floor(cu + (r_inv[0, 0] * dx + r_inv[0, 1] * dy) / s).astype(np.int64)
        v = np.floor(cv - (r_inv[1, 0] * dx + r_inv[1, 1] * dy) / s).astype(np.int64)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        out = np.zeros(inside.shape, dtype=bool)
        out[inside] = mask[v[inside], u[inside]]
        return out

    if eps <= 0:
        return test(col_mm, row_mm)
    out = _warp_nearest(fp, yaw_deg, res, col_mm, row_mm)
    # only cells next to the boundary can change: test the diagonal offsets there
    ring = cv2.dilate(out.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~out
    rr, cc = nonzero2d(ring)
    if rr.size:
        e = eps * res
        x0, y0 = col_mm[0, cc], row_mm[rr, 0]
        # An offset moves the source point by at most m pixels along u and along v: a cell whose centre lies
        # farther than m from every pixel edge maps all its offsets into the pixel of its centre, which the
        # warp got right (it errs only within ~1/1000 pixel of an edge): only the others are tested.
        m = e / s * (abs(r_inv[0, 0]) + abs(r_inv[0, 1])) + 1e-6
        uc = cu + (r_inv[0, 0] * x0 + r_inv[0, 1] * y0) / s
        vc = cv - (r_inv[1, 0] * x0 + r_inv[1, 1] * y0) / s
        near = (np.abs(uc - np.rint(uc)) <= m) | (np.abs(vc - np.rint(vc)) <= m)
        rr, cc, x0, y0 = rr[near], cc[near], x0[near], y0[near]
        # the four diagonal offsets of every remaining ring cell, tested in one call: (4, n)
        dx = x0[None, :] + np.array([e, e, -e, -e])[:, None]
        dy = y0[None, :] + np.array([e, -e, e, -e])[:, None]
        extra = test(dx, dy).any(axis=0)
        out[rr[extra], cc[extra]] = True
    return out


def _warp_nearest(fp: Footprint, yaw_deg: float, res: float, col_mm: np.ndarray, row_mm: np.ndarray) -> np.ndarray:
    """Centre sampling of the regular grid ``col_mm`` (1, W) x ``row_mm`` (H, 1) with cv2.warpAffine (nearest).

    Equal to the exact test except within ~1/1000 source pixel of a boundary; the caller re-tests the cells
    next to the result's boundary exactly, with offsets, so the final raster stays conservative.
    """
    r_inv = _rot(-yaw_deg)
    cu, cv = fp.centroid_px
    k = 1.0 / fp.mm_per_px
    x0, dxj = float(col_mm[0, 0]), (float(col_mm[0, 1] - col_mm[0, 0]) if col_mm.shape[1] > 1 else res)
    y0, dyi = float(row_mm[0, 0]), (float(row_mm[1, 0] - row_mm[0, 0]) if row_mm.shape[0] > 1 else -res)
    a, b, c, d = r_inv[0, 0], r_inv[0, 1], r_inv[1, 0], r_inv[1, 1]
    # source pixel-index coordinates (centres at integers) of destination cell (j, i)
    m = np.array([
        [a * k * dxj, b * k * dyi, cu - 0.5 + k * (a * x0 + b * y0)],
        [-c * k * dxj, -d * k * dyi, cv - 0.5 - k * (c * x0 + d * y0)],
    ])
    h, w = row_mm.shape[0], col_mm.shape[1]
    out = cv2.warpAffine(fp.mask.astype(np.uint8), m, (w, h), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.astype(bool)


def extent_mm(fp: Footprint, yaw_deg: float) -> np.ndarray:
    """Rotated mask pixel corners relative to the centroid (mm, tray frame): (N, 2)."""
    cu, cv = fp.centroid_px
    hull = (fp.hull_px - np.array([cu, cv])) * np.array([1.0, -1.0]) * fp.mm_per_px
    return rotate(hull, yaw_deg)


def rasterise(fp: Footprint, yaw_deg: float, res: float, gap_mm: float = 0.0, hand: Hand | None = None,
              fingers_mm: np.ndarray | None = None, offset: tuple[float, float] | None = None,
              pool: int = 1) -> Kernel:
    """Rasterise ``fp`` at ``yaw_deg`` on a grid of ``res`` mm per cell, with clearance ``gap_mm``.

    ``fingers_mm``: finger polygons in the footprint frame (2, 4, 2) from :meth:`Hand.grasp`, or None.
    ``offset``: (dx, dy) in cells, 0 <= d < 1: shift the centroid within its cell, so that kernel positions
    reach sub-cell centroid positions the plain kernel cannot (the canvas grows by one cell to hold it).
    ``pool``: K > 1 rasterises on the grid K times finer (``res / K``) and marks a cell where any of its K x K
    fine cells is marked (every part: core, body, hit, fingers), so that the kernel, placed anywhere, covers
    the finer grid's kernel at the same pose (kept in ``Kernel.fine``; see :mod:`traypack.pack.fine`).
    """
    if pool > 1:
        return _pooled(fp, yaw_deg, res, gap_mm, fingers_mm, offset, pool)
    pts = extent_mm(fp, yaw_deg)
    fingers_t = None
    if fingers_mm is not None:
        fingers_t = rotate(fingers_mm, yaw_deg)  # (2, 4, 2) in tray orientation
        pts = np.concatenate([pts, fingers_t.reshape(-1, 2)])
    gap_px = int(np.ceil(gap_mm / res - 1e-9)) if gap_mm > 0 else 0
    pad = gap_px + 2
    xmin, ymin = pts.min(axis=0)
    xmax, ymax = pts.max(axis=0)
    dx, dy = offset if offset is not None else (0.0, 0.0)
    extra = 1 if offset is not None else 0
    cx = -xmin / res + pad + dx
    cy = ymax / res + pad + dy
    # 1e-9: an extent a rounding error above a whole number of cells does not grow the canvas (the pad holds it)
    kw = int(np.ceil((xmax - xmin) / res - 1e-9)) + 2 * pad + extra
    kh = int(np.ceil((ymax - ymin) / res - 1e-9)) + 2 * pad + extra
    f = subsamples(fp, res)
    sub = (np.arange(kw * f) + 0.5) / f
    col_mm = ((sub - cx) * res)[None, :]
    row_mm = (-((np.arange(kh * f) + 0.5) / f - cy) * res)[:, None]
    core = sample_footprint(fp, yaw_deg, res / f, col_mm, row_mm)
    if f > 1:
        core = core.reshape(kh, f, kw, f).any(axis=(1, 3))
    if not core.any():  # smaller than a cell: it still takes the cell under its centroid
        core[min(kh - 1, int(cy)), min(kw - 1, int(cx))] = True
    if gap_px > 0:
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * gap_px + 1, 2 * gap_px + 1))
        body = cv2.dilate(core.astype(np.uint8), disk).astype(bool)
    else:
        body = core.copy()
    hit = body.copy()
    fingers = None
    if fingers_t is not None:
        fingers = finger_cells(fingers_t, res, cx, cy, (kh, kw))
        hit |= fingers
    xs = np.flatnonzero(core.any(axis=0))
    ys = np.flatnonzero(core.any(axis=1))
    bbox = (int(xs[0]), int(xs[-1]) + 1, int(ys[0]), int(ys[-1]) + 1)
    return Kernel(yaw_deg=float(yaw_deg), core=core, body=body, hit=hit, cx=float(cx), cy=float(cy), bbox=bbox, fingers=fingers)


#: Empty cells kept around a pooled kernel's canvas (the fine raster's own margin pools into at most one cell)
POOL_MARGIN = 2


def _pooled(fp: Footprint, yaw_deg: float, res: float, gap_mm: float, fingers_mm: np.ndarray | None,
            offset: tuple[float, float] | None, k: int) -> Kernel:
    """:func:`rasterise` with ``pool=k``: the kernel on the grid ``k`` times finer (with the sub-cell part of
    ``offset`` times ``k``, if any), shifted by the whole fine cells (0 .. k - 1 along each axis) whose pooled
    core has the fewest cells (ties: the smallest shifts), padded to whole cells with ``POOL_MARGIN`` more cells on
    every side and pooled with any."""
    fine_off = None
    if offset is not None:
        ox, oy = offset[0] * k, offset[1] * k
        fine_off = (ox - math.floor(ox), oy - math.floor(oy))
    kf = rasterise(fp, yaw_deg, res / k, gap_mm, fingers_mm=fingers_mm, offset=fine_off)
    kh, kw = kf.shape

    def grow(a: np.ndarray, sx: int, sy: int, tail: int = 0) -> np.ndarray:
        """``a`` shifted by (sx, sy) fine cells, with ``tail`` more after it, on a canvas of whole cells."""
        out = np.zeros((-(-(kh + sy + tail) // k) * k, -(-(kw + sx + tail) // k) * k), dtype=bool)
        out[sy : sy + kh, sx : sx + kw] = a
        return out

    def pool_any(a: np.ndarray) -> np.ndarray:
        return a.reshape(a.shape[0] // k, k, a.shape[1] // k, k).any(axis=(1, 3))

    best = min(((int(np.count_nonzero(pool_any(grow(kf.core, sx, sy)))), sy, sx)
                for sy in range(k) for sx in range(k)))
    _, sy, sx = best
    # POOL_MARGIN empty cells around the pooled canvas, as the plain kernels have: the contact ring of the Compact
    # score is computed within the canvas, and a core on the canvas edge would lose its ring there
    m = POOL_MARGIN * k
    sx, sy = sx + m, sy + m
    parts = {n: grow(getattr(kf, n), sx, sy, m) for n in ("core", "body", "hit")}
    fingers = None if kf.fingers is None else grow(kf.fingers, sx, sy, m)
    c0, c1, r0, r1 = kf.bbox
    fine = Kernel(yaw_deg=kf.yaw_deg, cx=kf.cx + sx, cy=kf.cy + sy, bbox=(c0 + sx, c1 + sx, r0 + sy, r1 + sy),
                  fingers=fingers, **parts)
    core = pool_any(parts["core"])
    xs = np.flatnonzero(core.any(axis=0))
    ys = np.flatnonzero(core.any(axis=1))
    return Kernel(yaw_deg=kf.yaw_deg, core=core, body=pool_any(parts["body"]), hit=pool_any(parts["hit"]),
                  cx=fine.cx / k, cy=fine.cy / k, bbox=(int(xs[0]), int(xs[-1]) + 1, int(ys[0]), int(ys[-1]) + 1),
                  fingers=None if fingers is None else pool_any(fingers), fine=fine)


def finger_cells(polys_mm: np.ndarray, res: float, cx: float, cy: float, shape: tuple[int, int],
                 eps_mm: float = 1e-6) -> np.ndarray:
    """Bool (kh, kw): the kernel cells whose centre lies inside one of the convex finger quads.

    ``polys_mm``: float (n, 4, 2), the quads in tray orientation relative to the centroid (mm, x right, y up);
    the centroid sits at kernel continuous coordinates (cx, cy) (col, row). The test is the independent checker's
    (:func:`traypack.pack.validate.check_plan`: a cell centre on the inner side of every edge, either winding),
    widened by ``eps_mm`` so that float ties on an edge count as inside: the raster is never smaller than the
    checker's at any pose the kernel can take.
    """
    kh, kw = shape
    out = np.zeros(shape, dtype=bool)
    # plain floats per quad and edge: the arrays are small, so fewer numpy calls is what makes it fast
    for quad in np.asarray(polys_mm, dtype=np.float64).tolist():
        xs, ys = [p[0] for p in quad], [p[1] for p in quad]
        # only the cells of the quad's bounding box (one cell of slack) are tested
        c0, c1 = max(0, math.floor(min(xs) / res + cx - 1)), min(kw, math.ceil(max(xs) / res + cx + 1))
        r0, r1 = max(0, math.floor(-max(ys) / res + cy - 1)), min(kh, math.ceil(-min(ys) / res + cy + 1))
        if c1 <= c0 or r1 <= r0:
            continue
        px = (np.arange(c0, c1) + (0.5 - cx)) * res  # cell centres relative to the centroid (mm)
        py = -(np.arange(r0, r1) + (0.5 - cy)) * res
        (x0, y0), (x1, y1), (x2, y2) = quad[0], quad[1], quad[2]
        wind = 1.0 if (x1 - x0) * (y2 - y1) - (y1 - y0) * (x2 - x1) >= 0 else -1.0
        inside = np.ones((r1 - r0, c1 - c0), dtype=bool)
        for k in range(4):
            (ax, ay), (bx, by) = quad[k], quad[(k + 1) % 4]
            dx, dy = (bx - ax) * wind, (by - ay) * wind
            # cross(d, p - a) = dx (py - ay) - dy (px - ax) >= -eps |d|
            inside &= np.add.outer(dx * py, -dy * px) >= dx * ay - dy * ax - eps_mm * math.hypot(dx, dy)
        out[r0:r1, c0:c1] |= inside
    return out


def yaws(n: int) -> list[float]:
    """``n`` evenly spaced yaws in degrees, starting at 0: n=24 gives every 15 degrees."""
    if n < 1:
        from traypack.errors import BadInput

        raise BadInput(f"--rotations must be at least 1, got {n}", "pass e.g. --rotations 24")
    return [360.0 * i / n for i in range(n)]
