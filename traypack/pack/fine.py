"""Two-level search: search on a grid K times coarser than the tray's, then compact on the tray's own grid.

The tray's grid (``Tray.mm_per_px``) stays the grid a plan is valid on (:func:`traypack.pack.validate.check_plan`).
With ``PackSettings.search_res_mm`` a whole multiple K >= 2 of it, :func:`traypack.pack.optimise.optimise` runs
its search on :func:`coarse_tray` (K x K tray cells per search cell, so the DFTs are K² times smaller), maps the
result onto the tray's grid (:func:`to_fine`: every object keeps its pose exactly) and slides the objects toward
x = 0 there (:func:`slide`), where the footprints are rasterised finely: each search-grid kernel covers its
tray-grid kernel, so the search's layouts leave up to a search cell of air around every object, which the slide
takes back. The slide is deterministic (no random draws, no clock). Then :func:`shorten` reduces the used length
cell by cell on the tray's grid, as the search's strip-length reduction does on its own, with small local moves
only: what no object can take back alone, several moving together can.

Frames and grids: see :mod:`traypack.pack.tray` (columns along +x from the origin side, row 0 the far edge) and
:mod:`traypack.pack.feasibility` (padded grids). Search cell (r, c) covers tray cells K r .. K r + K - 1 and
K c .. K c + K - 1 (both grids start at x = 0 and at the far edge y = width).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.pack.feasibility import FeasibilityEngine
from traypack.pack.layout import Layout, Placed
from traypack.pack.raster import Kernel
from traypack.pack.separator import Separator
from traypack.pack.tray import Tray

#: Share of the time budget kept back from the search for the tray-grid phase (kernels, mapping, slide, checks).
FINE_SHARE = 0.03
#: The slide's window: up to SLIDE_COLS search cells to the left and SLIDE_ROWS up or down per move.
SLIDE_COLS = 3
SLIDE_ROWS = 2
#: Passes of the slide over all objects at most (it stops earlier when a pass moves nothing).
SLIDE_PASSES = 50
#: Share of the time budget for :func:`shorten` (taken from the search, charged as work like the search).
SHORTEN_SHARE = 0.05
#: Work per unit the separator charges in :func:`shorten` (a local move's window cells and bookkeeping; see
#: :data:`traypack.pack.separator.LOCAL_WORK`), in the budget's units (``WORK_PER_SECOND``).
SHORTEN_WORK = 0.12
#: Reach of a local move of :func:`shorten`, in search cells (k tray cells each).
SHORTEN_REACH = 2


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


def direct_ok(engine: FeasibilityEngine, layout: Layout, order: Sequence[int]) -> bool:
    """Whether ``layout`` is feasible on ``engine``'s full padded grid in execution ``order``, by the engine's
    own definition (:meth:`FeasibilityEngine.fits_at`: the core on the usable floor, the hit zone off the
    pre-occupied floor and every object executed earlier), with direct AND tests only (no DFT)."""
    objects = engine.padded(engine.tray.occupied_grid())
    gh, gw = engine.grid_shape
    for i in order:
        v = layout[i]
        if v is None:
            continue
        kern = v.kernel
        kh, kw = kern.shape
        if v.r0 < 0 or v.c0 < 0 or v.r0 + kh > gh or v.c0 + kw > gw:
            return False
        win = v.window
        if (engine.walls[win] & kern.core).any() or (objects[win] & kern.hit).any():
            return False
        objects[win] |= kern.core
    return True


def slide(engine: FeasibilityEngine, layout: Layout, rank: dict[int, int], k: int) -> tuple[Layout, int]:
    """Move every object, leftmost first, to the feasible position with the smallest column within
    ``SLIDE_COLS * k`` cells to its left and ``SLIDE_ROWS * k`` rows up or down (ties: the least row change, then
    the smaller row); repeat until a pass moves nothing (at most ``SLIDE_PASSES`` passes). Feasible is
    :func:`direct_ok`'s definition, pair by pair: the hit zone of the later object in execution order (``rank``)
    off the earlier one's core, every core on the usable floor, every hit zone off the pre-occupied floor.
    Returns the new layout (padded cells of ``engine``) and the number of moves; a feasible layout stays
    feasible."""
    lay = layout.copy()
    idx = [i for i, _ in lay.placed()]
    if not idx:
        return lay, 0
    gh = engine.grid_shape[0]
    walls = engine.walls.astype(np.float32)
    base = engine.padded(engine.tray.occupied_grid()).astype(np.float32)
    f32: dict[tuple[int, str], np.ndarray] = {}

    def part(kern: Kernel, name: str) -> np.ndarray:
        key = (id(kern), name)
        a = f32.get(key)
        if a is None:
            a = f32[key] = getattr(kern, name).astype(np.float32)
        return a

    xc, yr = SLIDE_COLS * k, SLIDE_ROWS * k
    # every object's canvas box (top row, left column, bottom, right; padded cells), kept as the objects move
    box = np.array([[v.r0, v.c0, v.r0 + v.kernel.shape[0], v.c0 + v.kernel.shape[1]] for _, v in lay.placed()],
                   dtype=np.int64)
    pos = {i: n for n, i in enumerate(idx)}
    # an object is tested again only when something moved within its window since its last test (the test would
    # otherwise see the same cells and find the same answer)
    dirty = np.ones(len(idx), dtype=bool)

    def touch(r_a: int, c_a: int, r_b: int, c_b: int) -> None:
        """Mark the objects whose window meets the box [r_a, r_b) x [c_a, c_b)."""
        dirty[(box[:, 0] - yr < r_b) & (box[:, 2] + yr > r_a) & (box[:, 1] - xc < c_b) & (box[:, 3] > c_a)] = True

    moves = 0
    for _ in range(SLIDE_PASSES):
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
            earlier = base[ra:rb, ca:cb].copy()  # what i's hit zone must avoid
            later = np.zeros_like(earlier)  # what i's core must avoid (hit zones of later objects)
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
                    earlier[dst] += part(kj, "core")[src]
                else:
                    later[dst] += part(kj, "hit")[src]
            cost = cv2.matchTemplate(earlier, part(kern, "hit"), cv2.TM_CCORR)
            cost += cv2.matchTemplate(later + walls[ra:rb, ca:cb], part(kern, "core"), cv2.TM_CCORR)
            rr, cc = np.nonzero(cost < 0.5)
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
            work: float, rng: np.random.Generator, deadline: float = math.inf) -> tuple[Layout, int, int, bool]:
    """Strip-length reduction on the tray's grid: set the limit one cell short of ``layout``'s used length, push
    the objects past it inside (:meth:`Separator.shrink`), remove the overlaps with local moves only (each object
    at its own kernel, within ``SHORTEN_REACH * k`` cells of where it is) and keep the result when it is
    feasible (:func:`direct_ok` in execution ``order``); repeat until ``work`` (in the budget's units, see
    ``SHORTEN_WORK``) is spent or ``time.perf_counter()`` passes ``deadline``. ``layout`` must be feasible.

    Returns (the shortest feasible layout, attempts, attempts that succeeded, stopped by the clock). Every
    object keeps its kernel (yaw and sub-cell offset), so the slide's and the plan's kernels are the search's."""
    feas = layout.copy()
    placeable = [i for i, _ in feas.placed()]
    if not placeable or work <= 0:
        return feas, 0, 0, False
    spent = [0.0]

    def charge(w: float) -> None:
        spent[0] += SHORTEN_WORK * w

    def out_of_work() -> bool:
        return spent[0] >= work or time.perf_counter() > deadline

    base = engine.padded(engine.tray.occupied_grid())
    kernels = [[v.kernel] if v is not None else [] for v in feas]
    sep = Separator(engine, base, kernels, rank, placeable, charge, yaw_samples=0, local_p=1.0,
                    radius=SHORTEN_REACH * k)
    cells = float(engine.grid_shape[0] * engine.grid_shape[1])
    length = right_edge(feas)
    attempts = done = 0
    while not out_of_work():
        target = length - 1
        trial = sep.shrink(feas, target, rng)
        if right_edge(trial) > target:
            break  # an object cannot move left of the target at all
        attempts += 1
        charge(cells)  # every attempt costs work, so the loop always ends
        res, ok = sep.separate(trial, target, rng, out_of_work)
        if ok and right_edge(res) <= target and direct_ok(engine, res, order):
            feas, length = res, right_edge(res)
            done += 1
    return feas, attempts, done, time.perf_counter() > deadline
