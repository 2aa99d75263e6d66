"""Two-level search: search on a grid K times coarser than the tray's, then compact on the tray's own grid.

The tray's grid (``Tray.mm_per_px``) stays the grid a plan is valid on (:func:`traypack.pack.validate.check_plan`).
With ``PackSettings.search_res_mm`` a whole multiple K >= 2 of it, :func:`traypack.pack.optimise.optimise` runs
its search on :func:`coarse_tray` (K x K tray cells per search cell, so the DFTs are K² times smaller), maps the
result onto the tray's grid (:func:`to_fine`: every object keeps its pose exactly) and slides the objects toward
x = 0 there (:func:`slide`), where the footprints are rasterised finely: each search-grid kernel covers its
tray-grid kernel, so the search's layouts leave up to a search cell of air around every object, which the slide
takes back. The slide is deterministic (no random draws, no clock). Then :func:`shorten` reduces the used length
cell by cell on the tray's grid, as the search's strip-length reduction does on its own, with small local moves
only: what no object can take back alone, several moving together can. :mod:`traypack.pack.search.two_grid` runs
these steps after the search.

Frames and grids: see :mod:`traypack.pack.tray` (columns along +x from the origin side, row 0 the far edge) and
:mod:`traypack.pack.feasibility` (padded grids). Search cell (r, c) covers tray cells K r .. K r + K - 1 and
K c .. K c + K - 1 (both grids start at x = 0 and at the far edge y = width).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.pack.feasibility import FeasibilityEngine, direct_ok
from traypack.pack.layout import Layout, Placed
from traypack.pack.raster import Kernel
from traypack.pack.search.config import SearchConfig
from traypack.pack.search.strip import shorten_strip
from traypack.pack.search.terminator import Terminator
from traypack.pack.separator import Separator
from traypack.pack.tray import Tray


def search_factor(search_res_mm: float | None, tray_res_mm: float) -> int:
    """K: search cells are K x K tray cells. 1 when ``search_res_mm`` is None or the tray's own resolution.
    BadInput when it is not a whole multiple (within 1e-6) of the tray's resolution."""
    if search_res_mm is None:
        return 1
    q = search_res_mm / tray_res_mm
    k = int(round(q))
    if k < 1 or abs(q - k) > 1e-6 * max(1.0, q):
        raise BadInput(f"--search-resolution {search_res_mm:g} mm is not a whole multiple of the tray's "
                       f"--resolution {tray_res_mm:g} mm", f"pass e.g. --search-resolution {2 * tray_res_mm:g}")
    return k


def coarse_tray(tray: Tray, k: int) -> Tray:
    """The tray on the search grid (``k`` x ``k`` tray cells per cell, ``k * tray.mm_per_px`` mm): a search cell
    is usable only when all its tray cells are, and occupied when any of them is. Tray cells past the last whole
    search cell (far from the origin side and along y = 0) are left to the tray-grid phase."""
    if tray.fine_factor != 1:
        raise ValueError("coarse_tray takes a tray grid, not a search grid")
    res = tray.mm_per_px * k
    rows = int(math.floor(tray.width_mm / res + 1e-9))
    cols = int(math.floor(tray.length_mm / res + 1e-9))

    def pool(g: np.ndarray | None, how: str) -> np.ndarray | None:
        if g is None:
            return None
        sub = np.asarray(g, dtype=bool)[: rows * k, : cols * k].reshape(rows, k, cols, k)
        return sub.all(axis=(1, 3)) if how == "all" else sub.any(axis=(1, 3))

    return Tray(tray.length_mm, tray.width_mm, res, tray.margin_mm, floor=pool(tray.floor_grid(), "all"),
                occupied=pool(tray.occupied, "any"), fine_factor=k)


def to_fine(layout: Layout, coarse_pad: int, k: int, fine_pad: int) -> Layout:
    """The search-grid ``layout`` (cells of a grid padded by ``coarse_pad``; kernels pooled with ``pool=k``, see
    :func:`traypack.pack.raster.rasterise`) on the tray grid padded by ``fine_pad``: each object's tray-grid
    kernel (``Kernel.fine``) at the same pose (centroid x, y in mm and yaw), exactly. ``fine_pad`` must hold the
    tray-grid kernels (:func:`traypack.pack.planner.pad_for`)."""
    out = Layout.empty(len(layout))
    for i, v in layout.placed():
        if v.kernel.fine is None:
            raise ValueError("to_fine needs kernels pooled from the tray grid (rasterise(..., pool=k))")
        out[i] = Placed(v.kernel.fine, k * (v.r0 - coarse_pad) + fine_pad, k * (v.c0 - coarse_pad) + fine_pad)
    return out


class _Canvas:
    """What the slide draws a move's window from: the walls, the pre-occupied floor and every object's kernel box
    (top row, left column, bottom, right; padded cells), float32 parts of each kernel computed once."""

    def __init__(self, engine: FeasibilityEngine, lay: Layout) -> None:
        self.walls = engine.walls.astype(np.float32)
        self.base = engine.padded(engine.tray.occupied_grid()).astype(np.float32)
        self.box = np.array([[v.r0, v.c0, v.r0 + v.kernel.shape[0], v.c0 + v.kernel.shape[1]]
                             for _, v in lay.placed()], dtype=np.int64)
        self._f32: dict[tuple[int, str], np.ndarray] = {}

    def part(self, kern: Kernel, name: str) -> np.ndarray:
        """Kernel ``kern``'s ``name`` ("core" or "hit") as float32 (kh, kw) 0/1."""
        key = (id(kern), name)
        a = self._f32.get(key)
        if a is None:
            a = self._f32[key] = getattr(kern, name).astype(np.float32)
        return a

    def free(self, lay: Layout, idx: list[int], rank: dict[int, int], i: int, ra: int, rb: int, ca: int,
             cb: int) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of the feasible top-left cells of object ``i``'s kernel in the window rows [ra, rb) x
        columns [ca, cb) (offsets from (ra, ca)), the other objects where ``lay`` has them."""
        kern = lay.placement(i).kernel
        earlier = self.base[ra:rb, ca:cb].copy()  # what i's hit zone must avoid
        later = np.zeros_like(earlier)  # what i's core must avoid (hit zones of later objects)
        box = self.box
        near = (box[:, 0] < rb) & (box[:, 2] > ra) & (box[:, 1] < cb) & (box[:, 3] > ca)
        for n in np.flatnonzero(near):
            j = idx[int(n)]
            if j == i:
                continue
            pj = lay.placement(j)
            kj, rj, cj = pj.kernel, pj.r0, pj.c0
            hj, wj = kj.shape
            r_lo, r_hi, c_lo, c_hi = max(ra, rj), min(rb, rj + hj), max(ca, cj), min(cb, cj + wj)
            src = (slice(r_lo - rj, r_hi - rj), slice(c_lo - cj, c_hi - cj))
            dst = (slice(r_lo - ra, r_hi - ra), slice(c_lo - ca, c_hi - ca))
            if rank[j] < rank[i]:
                earlier[dst] += self.part(kj, "core")[src]
            else:
                later[dst] += self.part(kj, "hit")[src]
        cost = cv2.matchTemplate(earlier, self.part(kern, "hit"), cv2.TM_CCORR)
        cost += cv2.matchTemplate(later + self.walls[ra:rb, ca:cb], self.part(kern, "core"), cv2.TM_CCORR)
        rr, cc = np.nonzero(cost < 0.5)
        return rr, cc


def slide(engine: FeasibilityEngine, layout: Layout, rank: dict[int, int], k: int,
          config: SearchConfig | None = None) -> tuple[Layout, int]:
    """Move every object, leftmost first, to the feasible position with the smallest column within
    ``slide_cols * k`` cells to its left and ``slide_rows * k`` rows up or down (``config``; ties: the least row
    change, then the smaller row); repeat until a pass moves nothing (at most ``slide_passes`` passes). Feasible
    is :func:`~traypack.pack.feasibility.direct_ok`'s definition, pair by pair: the hit zone of the later object in
    execution order (``rank``) off the earlier one's core, every core on the usable floor, every hit zone off the
    pre-occupied floor. Returns the new layout (padded cells of ``engine``) and the number of moves; a feasible
    layout stays feasible."""
    cfg = config or SearchConfig()
    lay = layout.copy()
    idx = [i for i, _ in lay.placed()]
    if not idx:
        return lay, 0
    gh = engine.grid_shape[0]
    canvas = _Canvas(engine, lay)
    box = canvas.box  # kept as the objects move
    xc, yr = cfg.slide_cols * k, cfg.slide_rows * k
    pos = {i: n for n, i in enumerate(idx)}
    # an object is tested again only when something moved within its window since its last test (the test would
    # otherwise see the same cells and find the same answer)
    dirty = np.ones(len(idx), dtype=bool)

    def touch(r_a: int, c_a: int, r_b: int, c_b: int) -> None:
        """Mark the objects whose window meets the box [r_a, r_b) x [c_a, c_b)."""
        dirty[(box[:, 0] - yr < r_b) & (box[:, 2] + yr > r_a) & (box[:, 1] - xc < c_b) & (box[:, 3] > c_a)] = True

    moves = 0
    for _ in range(cfg.slide_passes):
        moved = 0
        for i in sorted(idx, key=lambda j: (lay.placement(j).left, j)):
            if not dirty[pos[i]]:
                continue
            dirty[pos[i]] = False
            v = lay.placement(i)
            kern, r0, c0 = v.kernel, v.r0, v.c0
            kh, kw = kern.shape
            ra, rb = max(0, r0 - yr), min(gh, r0 + kh + yr)
            ca, cb = max(0, c0 - xc), c0 + kw
            if rb - ra < kh:
                continue
            rr, cc = canvas.free(lay, idx, rank, i, ra, rb, ca, cb)
            if rr.size == 0:
                continue
            nr, nc = rr + ra, cc + ca
            pick = int(np.lexsort((nr, np.abs(nr - r0), nc))[0])
            if nc[pick] < c0:
                lay[i] = Placed(kern, int(nr[pick]), int(nc[pick]))
                touch(r0, c0, r0 + kh, c0 + kw)
                box[pos[i]] = (nr[pick], nc[pick], nr[pick] + kh, nc[pick] + kw)
                touch(int(nr[pick]), int(nc[pick]), int(nr[pick]) + kh, int(nc[pick]) + kw)
                moved += 1
        moves += moved
        if not moved:
            break
    return lay, moves


def right_edge(layout: Layout) -> int:
    """The padded column one past the rightmost core cell of ``layout`` (0 when nothing is placed)."""
    return layout.right(0)


def shorten(engine: FeasibilityEngine, layout: Layout, rank: dict[int, int], order: Sequence[int], k: int,
            term: Terminator, rng: np.random.Generator, config: SearchConfig | None = None) -> tuple[Layout, int, int]:
    """Strip-length reduction on the tray's grid (:func:`traypack.pack.search.strip.shorten_strip`) with local
    moves only: each object at its own kernel, within ``shorten_reach * k`` cells of where it is (``config``),
    a result kept when it is feasible (:func:`~traypack.pack.feasibility.direct_ok` in execution ``order``),
    until ``term`` stops it (the separator's work charged ``shorten_work`` per unit). ``layout`` must be feasible.

    Returns (the shortest feasible layout, attempts, attempts that succeeded). Every object keeps its kernel (yaw
    and sub-cell offset), so the slide's and the plan's kernels are the search's."""
    cfg = config or SearchConfig()
    feas = layout.copy()
    placeable = [i for i, _ in feas.placed()]
    if not placeable or term.out_of_work():
        return feas, 0, 0

    def charge(w: float) -> None:
        term.spent(cfg.shorten_work * w)

    base = engine.padded(engine.tray.occupied_grid())
    kernels = [[v.kernel] if v is not None else [] for v in feas]
    sep = Separator(engine, base, kernels, rank, placeable, charge, yaw_samples=0, local_p=1.0,
                    radius=cfg.shorten_reach * k, config=cfg.separator)
    cells = float(engine.grid_shape[0] * engine.grid_shape[1])
    out = shorten_strip(sep, feas, lambda lay: direct_ok(engine, lay, order), term, rng, cfg.shorten_work * cells)
    return out.layout, out.attempts, out.shortened
