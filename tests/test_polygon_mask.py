"""Polygon footprints: the cover contains the polygon and nothing more, at every quarter-turn yaw the planner
uses; placed polygons are checked for overlaps independently of the masks."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from traypack.pack import PackSettings, Tray, plan_objects
from traypack.pack.angles import cos_sin
from traypack.pack.polygon_mask import (cover_cells, placed_extent, placed_overlap, placed_polygons, polygon_area,
                                        polygon_cover, polygon_footprint)
from traypack.pack.raster import rasterise
from traypack.pack.validate import check_plan

# a concave L (edges off the cell grid), a thin sliver, a triangle with slanted edges (instance units)
POLYS = {
    "L": np.array([[0.0, 0.0], [3.3, 0.0], [3.3, 1.1], [1.2, 1.1], [1.2, 2.7], [0.0, 2.7]]),
    "sliver": np.array([[0.0, 0.0], [4.0, 0.3], [4.0, 0.35], [0.0, 0.05]]),
    "triangle": np.array([[0.2, 0.1], [2.9, 0.7], [1.1, 2.4]]),
}
CELL = 0.25


def _inside(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon (for the tests' own sampling)."""
    x, y = pts[:, 0], pts[:, 1]
    out = np.zeros(len(pts), dtype=bool)
    n = len(poly)
    for k in range(n):
        (x0, y0), (x1, y1) = poly[k], poly[(k + 1) % n]
        if y0 != y1:
            out ^= ((y0 > y) != (y1 > y)) & (x < x0 + (y - y0) * (x1 - x0) / (y1 - y0))
    return out


def _clip_area(poly: np.ndarray, c: int, r: int) -> float:
    """Area of the polygon clipped to the square [c, c+1] x [r, r+1] (Sutherland-Hodgman)."""
    pts = [tuple(p) for p in poly]
    for axis, bound, keep_ge in ((0, c, True), (0, c + 1, False), (1, r, True), (1, r + 1, False)):
        out = []
        for k in range(len(pts)):
            a, b = pts[k], pts[(k + 1) % len(pts)]
            ina = a[axis] >= bound if keep_ge else a[axis] <= bound
            inb = b[axis] >= bound if keep_ge else b[axis] <= bound
            if ina:
                out.append(a)
            if ina != inb:
                t = (bound - a[axis]) / (b[axis] - a[axis])
                out.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
        pts = out
        if not pts:
            return 0.0
    return polygon_area(np.array(pts))


@pytest.mark.parametrize("name", sorted(POLYS))
def test_cover_is_exactly_the_cells_the_interior_meets(name: str) -> None:
    mask, uv = polygon_cover(POLYS[name], CELL)
    h, w = mask.shape
    areas = np.array([[_clip_area(uv, c, r) for c in range(w)] for r in range(h)])
    assert np.array_equal(mask, areas > 1e-12)
    # the polygon's own area is preserved by the vertex mapping (cell units)
    assert math.isclose(polygon_area(uv), polygon_area(POLYS[name]) / CELL**2, rel_tol=1e-9)


def test_cover_leaves_out_cells_touched_only_on_a_side_or_corner() -> None:
    square = np.array([[1.0, 1.0], [3.0, 1.0], [3.0, 2.0], [1.0, 2.0]])  # cell units, on grid lines
    m = cover_cells(square, (4, 5))
    assert m.sum() == 2 and m[1, 1] and m[1, 2]
    diamond = np.array([[2.0, 0.0], [3.0, 1.0], [2.0, 2.0], [1.0, 1.0]])  # corners on cell corners
    assert cover_cells(diamond, (3, 4)).sum() == 4


def test_best_offset_aligns_long_edges_with_cell_sides() -> None:
    # a 2 x 3 cell rectangle with a thin spike half a cell to its left: at offset 0 (the spike's tip on a cell
    # side) the rectangle's sides fall mid-cell (3 columns x 3 rows); half a cell on, they lie on cell sides
    # (2 x 3) and the spike takes one cell more
    poly = np.array([[0.5, 0.0], [2.5, 0.0], [2.5, 3.0], [0.5, 3.0], [0.5, 1.6], [0.0, 1.5], [0.5, 1.4]]) * CELL
    assert polygon_cover(poly, CELL, offset_steps=1)[0].sum() == 9
    assert polygon_cover(poly, CELL, offset_steps=8)[0].sum() == 7
    # the same shape anywhere in the plane: the offsets are relative to its bounding box
    assert polygon_cover(poly + np.array([10.3, -7.1]), CELL)[0].sum() == 7


@pytest.mark.parametrize("yaw", [0.0, 90.0, 180.0, 270.0])
@pytest.mark.parametrize("name", sorted(POLYS))
def test_kernels_contain_the_rotated_polygon(name: str, yaw: float) -> None:
    """Every point of the polygon, moved like the footprint's mask, lies in a core cell of the kernel."""
    poly = POLYS[name]
    fp = polygon_footprint(name, poly, CELL)
    _, uv = polygon_cover(poly, CELL)
    k = rasterise(fp, yaw, CELL)
    rng = np.random.default_rng(0)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    pts = rng.uniform(lo, hi, size=(20000, 2))
    pts = pts[_inside(uv, pts)]
    assert len(pts) > 500
    cu, cv = fp.centroid_px
    c, s = cos_sin(yaw)
    lx, ly = (pts[:, 0] - cu) * CELL, -(pts[:, 1] - cv) * CELL  # footprint frame (units, y up)
    x, y = c * lx - s * ly, s * lx + c * ly
    col = np.floor(k.cx + x / CELL).astype(int)
    row = np.floor(k.cy - y / CELL).astype(int)
    assert k.core[row, col].all()
    assert k.core.sum() == fp.mask.sum()  # quarter turns map the grid onto itself: no cell gained or lost


def _fps_and_polys() -> tuple[list, list[np.ndarray]]:
    fps, polys = [], []
    for name, poly in sorted(POLYS.items()):
        fp = polygon_footprint(name, poly, CELL)
        uv = polygon_cover(poly, CELL)[1]
        for _ in range(3):
            fps.append(fp)
            polys.append(uv)
    return fps, polys


def test_planned_polygons_do_not_overlap_and_a_moved_one_does() -> None:
    fps, polys = _fps_and_polys()
    tray = Tray(12.0, 4.0, CELL)
    plan = plan_objects(fps, tray, PackSettings(hand=None, gap_mm=0.0, rotations=4))
    assert plan.metrics["placed"] == len(fps)
    assert check_plan(plan, fps, tray).ok
    assert placed_overlap(plan, fps, polys) == 0.0
    # two copies of the L on the same pose overlap by the L's whole area (within the sampling)
    i, j = 0, 1
    assert fps[i].name == fps[j].name == "L"
    pls = list(plan.placements)
    pls[j] = dataclasses.replace(pls[j], x_mm=pls[i].x_mm, y_mm=pls[i].y_mm, yaw_deg=pls[i].yaw_deg)
    moved = dataclasses.replace(plan, placements=pls)
    area = polygon_area(POLYS["L"])
    assert placed_overlap(moved, fps, polys) == pytest.approx(area, rel=0.05)


def test_esicup_polygons_fit_their_covers(shared_dir: Path) -> None:
    """The real benchmark polygons (../shared/esicup): the cover holds every polygon, at 400 cells across."""
    path = shared_dir / "esicup" / "jakobs1.json"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    d = json.loads(path.read_text())
    cell = float(d["strip_height"]) / 400
    for it in d["items"][:8]:
        poly = np.asarray(it["shape"]["data"], dtype=np.float64)
        mask, uv = polygon_cover(poly, cell)
        pts = np.random.default_rng(1).uniform(uv.min(axis=0), uv.max(axis=0), size=(5000, 2))
        pts = pts[_inside(uv, pts)]
        assert mask[np.floor(pts[:, 1]).astype(int), np.floor(pts[:, 0]).astype(int)].all()
        assert mask.sum() * cell**2 >= polygon_area(poly)


def test_placed_polygons_are_rigid_copies_inside_the_used_length() -> None:
    fps, polys = _fps_and_polys()
    tray = Tray(12.0, 4.0, CELL)
    plan = plan_objects(fps, tray, PackSettings(hand=None, gap_mm=0.0, rotations=4))
    placed = placed_polygons(plan, fps, polys)
    for fp, q in zip(fps, placed):
        assert q is not None
        assert polygon_area(q) == pytest.approx(polygon_area(POLYS[fp.name]), rel=1e-9)
    x0, x1, y0, y1 = placed_extent(plan, fps, polys)
    used = plan.metrics["used_length_mm"]
    # each mask contains its polygon and the cover is tight: the polygons end inside the last used column
    # (the plan rounds positions to 1e-4 units)
    tol = 1e-4
    assert -tol <= x0 < CELL
    assert used - CELL < x1 <= used + tol
    assert -tol <= y0 and y1 <= tray.width_mm + tol
