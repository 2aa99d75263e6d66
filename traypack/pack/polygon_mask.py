"""Polygons rasterised conservatively: the cells a polygon's interior meets, so the mask always contains it.

Used for footprints given as polygons (the ESICUP benchmark instances): masks that do not overlap guarantee
that their polygons do not overlap, and a tight cover wastes the least area. Coordinates: polygon vertices in
the instance's units (x right, y up); masks follow the footprint convention (columns along +x, rows along -y,
row 0 the far edge), one cell = ``cell`` units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from traypack.footprint import Footprint
from traypack.pack.angles import cos_sin
from traypack.plan import Plan


def centres_inside(poly_uv: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bool (h, w): the cells whose centre (c + 0.5, r + 0.5) lies inside the polygon (even-odd rule, crossings of
    a ray toward -u). ``poly_uv``: float (n, 2) vertices in cell units (u along columns, v along rows)."""
    h, w = shape
    p = np.asarray(poly_uv, dtype=np.float64)
    n = len(p)
    out = np.zeros((h, w), dtype=bool)
    cy = (np.arange(h) + 0.5)[:, None]
    cx = (np.arange(w) + 0.5)[None, :]
    for k in range(n):
        (x0, y0), (x1, y1) = p[k], p[(k + 1) % n]
        if y0 != y1:
            out ^= ((y0 > cy) != (y1 > cy)) & (cx < x0 + (cy - y0) * (x1 - x0) / (y1 - y0))
    return out


def cover_cells(poly_uv: np.ndarray, shape: tuple[int, int], tol: float = 1e-9) -> np.ndarray:
    """Bool (h, w): the cells whose open square [c, c+1] x [r, r+1] meets the polygon's interior.

    ``poly_uv``: float (n, 2) vertices in cell units (u along columns, v along rows; a closing vertex equal to
    the first is allowed). A cell belongs when its centre lies inside (even-odd rule) or an edge crosses its
    interior (Liang-Barsky clipping against the square shrunk by ``tol`` cells). Cells the polygon only touches
    along a side or at a corner are left out: two polygons may share such a boundary without overlapping. The
    tolerance keeps float noise on a vertex that lies on a grid line (an edge exactly on a cell side, computed
    1e-16 inside the next cell) from adding a row of cells; a polygon can therefore reach up to ``tol`` cells
    into a cell its cover leaves out (1e-9 cells: nothing physical).
    """
    h, w = shape
    p = np.asarray(poly_uv, dtype=np.float64)
    if len(p) > 1 and np.allclose(p[0], p[-1]):
        p = p[:-1]
    n = len(p)
    out = centres_inside(p, shape)
    for k in range(n):  # cells an edge passes through
        (x0, y0), (x1, y1) = p[k], p[(k + 1) % n]
        c0, c1 = max(0, math.floor(min(x0, x1)) - 1), min(w, math.floor(max(x0, x1)) + 2)
        r0, r1 = max(0, math.floor(min(y0, y1)) - 1), min(h, math.floor(max(y0, y1)) + 2)
        if c1 <= c0 or r1 <= r0:
            continue
        lo = np.zeros((r1 - r0, c1 - c0))
        hi = np.ones((r1 - r0, c1 - c0))
        for d, a0, grid in ((x1 - x0, x0, np.arange(c0, c1, dtype=np.float64)[None, :]),
                            (y1 - y0, y0, np.arange(r0, r1, dtype=np.float64)[:, None])):
            a, b = grid + tol, grid + 1.0 - tol
            if d == 0.0:
                hi = np.where((a < a0) & (a0 < b), hi, -1.0)
            else:
                t1, t2 = (a - a0) / d, (b - a0) / d
                lo = np.maximum(lo, np.minimum(t1, t2))
                hi = np.minimum(hi, np.maximum(t1, t2))
        out[r0:r1, c0:c1] |= hi > lo
    return out


def polygon_area(poly: np.ndarray) -> float:
    """Area of a simple polygon (shoelace), in the square of its units."""
    p = np.asarray(poly, dtype=np.float64)
    return 0.5 * abs(float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])))


def polygon_cover(poly_xy: np.ndarray, cell: float, offset_steps: int = 8,
                  border: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The tightest cover mask of a polygon over sub-cell positions.

    ``poly_xy``: float (n, 2) vertices (x right, y up, any units); ``cell``: cell size in those units. The
    polygon's bounding-box corner (min x, max y) is put at ``offset_steps`` x ``offset_steps`` sub-cell
    offsets, each rasterised with :func:`cover_cells`; the offset with the fewest cells wins (ties: the first).
    Edges that run along cell boundaries then cost no extra cells. Returns (mask bool (h, w) with ``border``
    empty cells around the polygon's box, the polygon's vertices in the mask's cell coordinates float (n, 2):
    u along columns, v along rows, cell (r, c) spanning [c, c + 1] x [r, r + 1]).
    """
    p = np.asarray(poly_xy, dtype=np.float64)
    q = np.stack([(p[:, 0] - p[:, 0].min()) / cell, (p[:, 1].max() - p[:, 1]) / cell], axis=1)
    best: tuple[int, np.ndarray, np.ndarray] | None = None
    for iu in range(offset_steps):
        for iv in range(offset_steps):
            du, dv = iu / offset_steps, iv / offset_steps
            w = int(math.ceil(q[:, 0].max() + du - 1e-12)) + 2 * border
            h = int(math.ceil(q[:, 1].max() + dv - 1e-12)) + 2 * border
            uv = q + np.array([border + du, border + dv])
            m = cover_cells(uv, (h, w))
            n = int(np.count_nonzero(m))
            if best is None or n < best[0]:
                best = (n, m, uv)
    assert best is not None
    return best[1], best[2]


def polygon_footprint(name: str, poly_xy: np.ndarray, cell: float, height: float = 1.0,
                      offset_steps: int = 8) -> Footprint:
    """A :class:`Footprint` whose mask (``cell`` units per pixel) is the tightest cover of the polygon
    (:func:`polygon_cover`); the polygon lies inside the mask wherever the footprint is placed, at any yaw
    that maps the grid onto itself (multiples of 90 degrees)."""
    mask, _ = polygon_cover(poly_xy, cell, offset_steps)
    return Footprint(name, mask, cell, height)


def placed_polygons(plan: Plan, fps: Sequence[Footprint], polys: Sequence[np.ndarray]) -> list[np.ndarray | None]:
    """Each placement's polygon in the tray frame (the footprints' units, e.g. mm), (n, 2) float64 x, y; ``None``
    for an unplaced object. ``polys[i]``: footprint ``i``'s polygon in its mask's cell coordinates (n, 2), as
    :func:`polygon_cover` reports them; ``plan.placements`` in the order of ``fps``. The footprint convention:
    mask point (u, v) goes to (x, y) + R(yaw) ((u - cu) s, -(v - cv) s), s the cell size."""
    assert len(plan.placements) == len(fps)
    out: list[np.ndarray | None] = []
    for pl, fp, uv in zip(plan.placements, fps, polys):
        if not pl.placed:
            out.append(None)
            continue
        s = fp.mm_per_px
        cu, cv = fp.centroid_px
        c, si = cos_sin(pl.yaw_deg)
        lx, ly = (uv[:, 0] - cu) * s, -(uv[:, 1] - cv) * s
        out.append(np.stack([pl.x_mm + c * lx - si * ly, pl.y_mm + si * lx + c * ly], 1))
    return out


def placed_extent(plan: Plan, fps: Sequence[Footprint], polys: Sequence[np.ndarray]) -> tuple[float, float, float, float]:
    """Bounding box (x_min, x_max, y_min, y_max) of the plan's placed polygons in the tray frame (the footprints'
    units): the strip length the layout itself needs is x_max - x_min (a translation along x keeps it valid),
    which is at most the masks' used length (each mask contains its polygon)."""
    xy = np.concatenate([q for q in placed_polygons(plan, fps, polys) if q is not None])
    return float(xy[:, 0].min()), float(xy[:, 0].max()), float(xy[:, 1].min()), float(xy[:, 1].max())


def placed_overlap(plan: Plan, fps: Sequence[Footprint], polys: Sequence[np.ndarray], sub: int = 8) -> float:
    """Area (the footprints' units², e.g. mm²) where two of the plan's placed polygons overlap, sampled
    independently of the masks. Arguments as :func:`placed_polygons`; each placed polygon is drawn by centre
    sampling (even-odd) at ``s / sub`` on a grid shifted by an irrational fraction of a sample, so polygons that
    only share an edge do not count."""
    s = fps[0].mm_per_px
    step = s / sub
    shift = 1.0 / (1000.0 * math.pi)
    drawn: list[tuple[int, int, np.ndarray]] = []
    for q in placed_polygons(plan, fps, polys):
        if q is None:
            continue
        xy = q / step - shift
        c0, r0 = int(math.floor(xy[:, 0].min())), int(math.floor(xy[:, 1].min()))
        c1, r1 = int(math.ceil(xy[:, 0].max())) + 1, int(math.ceil(xy[:, 1].max())) + 1
        # sample (r, c) has centre (c + 0.5, r + 0.5) in these units
        drawn.append((r0, c0, centres_inside(xy - np.array([c0, r0]), (r1 - r0, c1 - c0))))
    rmin = min(r for r, _, _ in drawn)
    cmin = min(c for _, c, _ in drawn)
    rmax = max(r + m.shape[0] for r, _, m in drawn)
    cmax = max(c + m.shape[1] for _, c, m in drawn)
    count = np.zeros((rmax - rmin, cmax - cmin), dtype=np.uint8)
    for r, c, m in drawn:
        count[r - rmin : r - rmin + m.shape[0], c - cmin : c - cmin + m.shape[1]] += m
    return float(np.count_nonzero(count > 1)) * step * step
