"""The anytime optimiser: start from the constructive plan, search for a denser one, return the best valid plan.

Library entry point::

    from traypack.pack.optimise import optimise
    plan = optimise(footprints, Tray(), PackSettings(), time_budget_s=1.0, seed=0)

Objective (smaller is better, compared lexicographically; see docs/density.md):
1. the number of requested objects left unplaced,
2. the used length along x from the origin side (mm, the rightmost footprint cell),
3. minus the area of the largest free axis-aligned rectangle (mm²).

Search, in three phases (shares of the budget: :func:`order_share`, then the rest):
- the start is exactly the constructive plan of :func:`traypack.pack.planner.plan_objects` (default strategy),
  so the result is never worse than it;
- *order search* (:func:`_order_search`): local search over the building order (swap two objects, or move one),
  each order decoded by the constructive planner itself (coarse-bound pruning, the Compact choice), resumed from
  the first step the move changed. Without a hand model the decoder lays each object long side along x (rows
  across the tray); with a hand model it tries every yaw (the rows leave the fingers no room). The best
  layout becomes the start of the next phases;
- *ruin and recreate* (for the whole budget while an object is left out; otherwise only up to the order
  search's share, i.e. when the order search ended early, having decoded every order), moves of three kinds:
  - a *compress* move sets the strip limit one cell below the current used length, removes every object that
    reaches past it (plus up to two random others) and re-inserts them in a random order with a fast version of
    the Compact strategy (smallest used length, then contact with walls and neighbours), under the limit;
  - an *explore* move removes 1-3 random objects and re-inserts them under the current length; it is kept when
    the sum of squared right edges (a proxy that pushes everything toward x = 0) does not grow by more than a
    decaying threshold;
  - a *refine* move re-inserts one object with its yaw perturbed by a few degrees (finer than the planner's
    ``--rotations`` steps) and at half-cell sub-pixel offsets, rasterised on demand.
  Objects can be (re)inserted in any build order: each insertion keeps the finger clearance of the execution
  order (its fingers avoid objects executed earlier, and it stays off the fingers of objects executed later),
  exactly like :func:`traypack.pack.planner.construct`. Every improvement is re-verified on the full tray with
  the exact feasibility test and with the independent raster check :func:`traypack.pack.validate.check_plan`;
- *strip-length reduction* (:func:`_reduce_length` with :class:`traypack.pack.separator.Separator`, the rest of the budget).

Two grids (``PackSettings.search_res_mm``, ``--search-resolution``; :mod:`traypack.pack.fine`): the search above
runs on a grid K times coarser than the tray's, with each footprint rasterised on the tray's grid and pooled
(``rasterise(..., pool=K)``); its best layout is mapped onto the tray's grid at the same poses, slid toward
x = 0 there (deterministic, no random draws), shortened cell by cell with the separator's local moves
(:func:`traypack.pack.fine.shorten`, ``SHORTEN_SHARE`` of the budget, charged as work) and slid again. The plan
is valid on the tray's grid and never longer than the search grid's layout, which is never worse than the
search grid's constructive plan.

Determinism: the search does not stop on the clock. The budget is converted into a fixed amount of *work*
(``WORK_PER_SECOND`` DFT-pixel units per second of budget: every all-positions query, contact map and state
spectrum costs the number of cells of its DFT grid times the phase's factor, ``QUERY_WORK`` in the order search,
``INSERT_WORK`` in ruin and recreate, ``SEP_WORK`` in the separator, calibrated so that a second of budget is
about as long in every phase), so the plan is a function of (footprints, tray, settings, budget, seed) alone,
on any machine (its rotations are CPU-independent, :mod:`traypack.pack.angles`). A wall-clock safety cap
(``wall_cap_s``, default 3 x budget + 2 s) stops a run on a much slower machine early; the plan then records
``"stopped_by": "clock"`` and is only as deterministic as the clock. ``time_budget_s`` counts the search only,
after the constructive start.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.feasibility import FeasibilityEngine
from traypack.pack.fine import (FINE_SHARE, SHORTEN_SHARE, coarse_tray, direct_ok, search_factor, shorten, slide,
                                to_fine)
from traypack.pack.freespace import largest_free_rect
from traypack.pack.layout import Layout, Placed
from traypack.pack.construct import BuildState, EnginePool, construct
from traypack.pack.kernels import ObjectKernels, object_kernels, pad_for
from traypack.pack.order import construction_orders, execution_order
from traypack.pack.planner import layout_key, layout_to_plan, plan_objects
from traypack.pack.settings import PackSettings
from traypack.pack.raster import Kernel, rasterise, yaws
from traypack.pack.separator import Separator
from traypack.pack.spectra import KernelSpectra, real_spectrum
from traypack.pack.strategies import Compact, contact_ring
from traypack.pack.tray import Tray
from traypack.pack.validate import check_plan
from traypack.plan import Plan

#: DFT-grid cells processed per second of budget (calibrated on the 2-core development machine, quiet, so that a
#: 1 s budget takes about 1 s of search there; the result does not depend on the machine's speed).
WORK_PER_SECOND = 2.0e7

#: Share of the budget spent on the search over building orders (first phase), for lists of up to
#: ``LONG_LIST`` objects; longer lists give it ``ORDER_SHARE_LONG``: their order search stalls early, and the
#: separator makes more of the rest (ESICUP at 60 s, 20-99 objects: mean gap to sparrow's published medians
#: 7.55 points at 0.5, 7.02 at 0.3, 6.85 at 0.15; at 0.3 and 0.15 six of the nine long instances ended equal; one
#: grid, 0.05: 6.22 against 6.20 over three seeds). With two grids (the benchmark's ``search_res_mm``) 0.05 is
#: better: five seeds, one worker, 5.54 points against 5.80; two workers 5.04 against 5.21 (fu still at the half
#: share, ``LONG_LIST`` 16; with 11 below: 5.48 and 5.07, docs/density.md); 0
#: (no order search) 5.67 / 5.45 on seeds 2 / 3, against 5.90 / 5.25 at 0.05.
#: On the seven YCB objects 0.3 was worse (48 seeds at 1 s: 207.5 / 219.7 mm with HSR at gap 0 / 2 against
#: 205.8 / 217.8).
ORDER_SHARE = 0.5
ORDER_SHARE_LONG = 0.05
#: 11 (16 before): ESICUP's fu (12 objects) at 60 s, five seeds, 86.77% against 86.13 with the half share (4 of 5
#: seeds better; the better of seeds 0-1 86.03 against 86.26); capacity (lists of 12-15 objects in some draws)
#: 10.42 objects against 10.40. The YCB seven and every list of up to 11 objects keep the half share.
LONG_LIST = 11

#: The order search's moves pick the two places they change with weights (place index + 1) ** this: the search
#: works mostly on the end of the building order, where the rows are completed, and such a change is cheaper to
#: decode (the decoder resumes from the first changed place). It decodes fewer distinct orders, not more (seven
#: YCB objects, seeds 0-2, gap 0 and 2: 37-60 in its half second against 64-78 with uniform places; the rest of
#: its work goes to proposals of orders decoded before, a coarse query each). Measured at 1 s, the four cases of the seven YCB objects (gap 0 / 2,
#: without and with HSR), 48 seeds: 179.6 / 183.1 / 206.0 / 219.0 mm against 179.9 / 187.4 / 213.1 / 218.0
#: with uniform places (the sum 787.7 against 798.5; bias 2: 790.3, 4: 785.6, 5: 786.7); the catalog's seven,
#: 48 seeds: 0.4-0.5 mm a case longer (bias 4: 0.9); ESICUP at 60 s: 11.35 points from the published medians
#: against 10.70 (one run per instance; single instances moved by up to 3 points either way between variants).
ORDER_LATE_BIAS = 3.0


def order_share(n: int) -> float:
    """Share of the budget of the order search for a list of ``n`` objects (``ORDER_SHARE`` or
    ``ORDER_SHARE_LONG``). Ruin and recreate ends at the same share, so it only runs when the order search ended
    early (every order decoded) or left an object out (it then repairs for the whole budget); otherwise the
    separator takes the rest: it made more of the same budget than ruin and recreate up to three quarters (seven
    YCB objects, gap 0 and 2, with and without the HSR hand, 12 seeds: the means 0.2-2.3 mm shorter)."""
    return ORDER_SHARE if n <= LONG_LIST else ORDER_SHARE_LONG


#: Work per DFT-grid cell of one all-positions query of the constructive planner (its spectra, strategy and
#: bookkeeping included), so that a second of budget is about as long in every phase (measured, seven YCB
#: objects, with and without the HSR hand: 0.15-0.18 us per unit of work in each order-search decoder, 0.16-0.19
#: in the separator).
QUERY_WORK = 0.17

#: A state spectrum (one forward DFT of the grid, :meth:`FeasibilityEngine.set_state`) counts as this many
#: queries. Without it, decoders that ask few kernels per step (the long-side one: two) were charged for 70% of
#: their time (0.26 us per unit of work against 0.18 for every yaw).
STATE_WORK = 1.0

#: Work per DFT-grid cell of the transforms of one insertion (:meth:`_Search.insert`, ruin and recreate), so that
#: a second of budget is as long as in the other phases: the insertions' time per unit of work, measured on the
#: first six capacity draws of the benchmark (the shortest lists the constructive plan leaves one out of, with and
#: without the HSR hand), was 0.022 us at 0.22 and 0.043 us at 0.11, against 0.045 in the separator on the same
#: machine; at 1.0 (before) an insertion was charged about nine times its share of the clock.
INSERT_WORK = 0.11

#: The CLI's default search budget (s).
DEFAULT_TIME_BUDGET_S = 1.0

@dataclass
class SearchStats:
    """What the search did (recorded in the plan's ``settings.optimiser``)."""

    moves: int = 0
    improvements: int = 0
    work: float = 0.0
    stopped_by: str = "work"
    start_used_length_mm: float = 0.0
    rejected_by_check: int = 0


def rasterise_offset(fp: Footprint, yaw_deg: float, res: float, gap_mm: float, fingers_mm: np.ndarray | None,
                     dx: float, dy: float, pool: int = 1) -> Kernel:
    """Like :func:`traypack.pack.raster.rasterise`, with the centroid shifted by (dx, dy) cells (0 <= d < 1).

    A kernel at top-left (r0, c0) then puts the centroid at grid point (c0 + cx, r0 + cy) with fractional
    parts that the integer grid of the plain kernels cannot reach: sub-pixel positions. Same conservative
    sampling (a cell belongs to the footprint when its centre or a point within 0.01 cell maps into the mask).
    """
    return rasterise(fp, yaw_deg, res, gap_mm, fingers_mm=fingers_mm, offset=(dx, dy), pool=pool)


class _Search:
    """State of one optimisation run: kernels, the search engine (tray cropped to the start's used length),
    spectra caches and the work counter."""

    def __init__(self, fps: Sequence[Footprint], tray: Tray, settings: PackSettings, objs: list[ObjectKernels],
                 rank: dict[int, int], full: FeasibilityEngine, start: Layout, rng: np.random.Generator) -> None:
        self.fps, self.tray, self.settings, self.objs, self.rank, self.full = fps, tray, settings, objs, rank, full
        self.rng = rng
        self.pad = full.pad
        p = self.pad
        cols = tray.shape[1]
        right = start.right(p)
        m_px = int(math.ceil(tray.margin_mm / tray.mm_per_px - 1e-9))
        complete = all(v is not None for o, v in zip(objs, start) if o.reason is None and o.kernels)
        crop_cols = min(cols, right - p + m_px) if complete else cols
        self.crop_cols = crop_cols
        if crop_cols < cols:
            fgrid = tray.floor_grid()
            ctray = Tray(crop_cols * tray.mm_per_px, tray.width_mm, tray.mm_per_px, tray.margin_mm,
                         floor=None if fgrid is None else fgrid[:, :crop_cols],
                         occupied=None if tray.occupied is None else tray.occupied[:, :crop_cols],
                         fine_factor=tray.fine_factor)
        else:
            ctray = tray
        self.engine = FeasibilityEngine(ctray, p)
        self.base = self.engine.padded(ctray.occupied_grid())
        self.work = 0.0
        self.cell_cost = float(self.engine.dft_shape[0] * self.engine.dft_shape[1])
        self._rings = KernelSpectra(self.engine.dft_shape, transform=contact_ring)
        self._ring_cells: dict[int, int] = {}
        self.extra: dict[tuple[int, float, float, float], Kernel] = {}
        self.fingers_mm: dict[int, np.ndarray | None] = {}
        for i, o in enumerate(objs):
            if o.reason is None and settings.hand is not None:
                self.fingers_mm[i] = settings.hand.grasp(o.footprint)[1]
            else:
                self.fingers_mm[i] = None

    # -- spectra ---------------------------------------------------------------------------------------------
    def ring_spec(self, k: Kernel) -> tuple[np.ndarray, int]:
        """Spectrum of kernel ``k``'s contact ring (:func:`traypack.pack.strategies.contact_ring`), and its cells."""
        n = self._ring_cells.get(id(k))
        if n is None:
            n = self._ring_cells[id(k)] = int(np.count_nonzero(contact_ring(k.core)))
        return self._rings.get(k, "core"), n

    def kernel_variant(self, i: int, yaw: float, dx: float, dy: float) -> Kernel:
        """Object ``i`` at ``yaw`` with sub-cell centroid offset (dx, dy), rasterised once and cached."""
        key = (i, round(yaw % 360.0, 4), dx, dy)
        k = self.extra.get(key)
        if k is None:
            fp = self.objs[i].footprint
            k = rasterise_offset(fp, yaw % 360.0, self.tray.mm_per_px, self.settings.gap_mm, self.fingers_mm[i], dx, dy,
                                 self.tray.fine_factor)
            self.extra[key] = k
        return k

    def fits_padding(self, k: Kernel) -> bool:
        """Whether kernel ``k`` fits in the engine's padding (variants may be a little larger than the base)."""
        kh, kw = k.shape
        c0, c1, r0, r1 = k.bbox
        return max(c0, kw - c1, r0, kh - r1) <= self.pad

    # -- one insertion -----------------------------------------------------------------------------------------
    def insert(self, layout: Layout, i: int, kernels: Sequence[Kernel], limit: int) -> Placed | None:
        """Best position of object ``i`` among ``kernels`` with the rest of ``layout`` fixed, right edge
        (padded column, exclusive) at most ``limit``; the fast Compact score. None when nothing fits."""
        eng = self.engine
        cores = self.base.copy()
        later = False
        earlier = self.base.copy()
        later_f = np.zeros(eng.grid_shape, dtype=bool)
        used_hi = self.pad
        for j, v in layout.placed():
            if j == i:
                continue
            k, win = v.kernel, v.window
            cores[win] |= k.core
            used_hi = max(used_hi, v.right)
            if self.rank[j] < self.rank[i]:
                earlier[win] |= k.core
            else:
                later = True
                if k.fingers is not None:
                    later_f[win] |= k.fingers
        if later:
            eng.set_state(cores, earlier=earlier, later_fingers=later_f)
            self.work += 3 * INSERT_WORK * self.cell_cost
        else:
            eng.set_state(cores)
            self.work += INSERT_WORK * self.cell_cost
        occ_spec: np.ndarray | None = None
        cands = []
        best_len = None
        for k in kernels:
            f = eng.feasible(k)
            self.work += INSERT_WORK * self.cell_cost
            if f.ok.size == 0:
                continue
            cols_ok = f.ok.any(axis=0)
            right = np.arange(f.ok.shape[1]) + f.c_off + k.bbox[1]
            cols_ok &= right <= limit
            if not cols_ok.any():
                continue
            m = int(max(right[cols_ok].min(), used_hi))
            cands.append((f, m))
            best_len = m if best_len is None else min(best_len, m)
        if not cands:
            return None
        assert best_len is not None
        best: tuple[float, Kernel, int, int] | None = None
        tol = 4
        # contact maps (one inverse DFT each) only for the kernels reaching the shortest lengths
        cands = sorted((c for c in cands if c[1] <= best_len + tol), key=lambda c: c[1])[:CONTACT_KERNELS]
        for f, m in cands:
            k = f.kernel
            if occ_spec is None:
                occ_spec = real_spectrum(eng.objects | eng.walls, eng.dft_shape)
                self.work += INSERT_WORK * self.cell_cost
            ring_spec, ring_cells = self.ring_spec(k)
            prod = cv2.mulSpectrums(occ_spec, ring_spec, 0, conjB=True)
            corr = cv2.dft(prod, flags=cv2.DFT_INVERSE | cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE)
            self.work += INSERT_WORK * self.cell_cost
            nr, nc = f.ok.shape
            contact = corr[f.r_off : f.r_off + nr, f.c_off : f.c_off + nc]
            n_ring = max(1.0, float(ring_cells))
            c0s = np.arange(nc) + f.c_off
            r0s = np.arange(nr) + f.r_off
            right_s = c0s + k.bbox[1]
            new_len = np.maximum(right_s, used_hi)
            col_term = (new_len - best_len) * 0.05 + 1e-4 * (c0s + k.bbox[0])
            col_term = np.where((right_s <= limit) & (new_len <= best_len + tol), col_term, np.inf)
            score = col_term[None, :] - contact / n_ring - 1e-7 * (r0s + k.bbox[3])[:, None]
            score = np.where(f.ok, score, np.inf)
            j = int(np.argmin(score))
            rr, cc = divmod(j, nc)
            s = float(score[rr, cc])
            if not np.isfinite(s):
                continue
            if best is None or s < best[0]:
                best = (s, k, int(r0s[rr]), int(c0s[cc]))
        if best is None:
            return None
        return Placed(best[1], best[2], best[3])


CONTACT_KERNELS = 4  # kernels per insertion whose contact map is computed (those reaching the shortest lengths)
SEP_YAWS = 2  # random yaws tried per separator move, besides the current one
SEP_WORK = 0.12  # work per DFT-grid cell of the separator's transforms (its bookkeeping included), see QUERY_WORK
DISRUPT_P = 0.5  # after a failed attempt, share of attempts that start from a disrupted layout


def _reduce_length(search: _Search, placeable: list[int], start: Layout, budget: float, full: FeasibilityEngine,
                   order: Sequence[int], rng: np.random.Generator, stats: SearchStats, t_start: float,
                   cap: float) -> Layout:
    """Strip-length reduction (the last phase): set the limit one cell below the best feasible length, separate
    the overlaps (:class:`traypack.pack.separator.Separator`), keep the layout when it is feasible (exact test;
    the left-biased moves often end several cells shorter); after the first failure, start ``DISRUPT_P`` of the
    attempts from a disrupted copy (two objects swapped)."""
    pad = search.pad

    def charge(w: float) -> None:
        search.work += SEP_WORK * w

    sep = Separator(search.engine, search.base, [o.kernels for o in search.objs], search.rank, placeable, charge,
                    yaw_samples=SEP_YAWS)

    def out_of_work() -> bool:
        return search.work >= budget or time.perf_counter() - t_start > cap

    feas = start.copy()
    length = feas.right(pad)
    fails = 0
    while not out_of_work():
        stats.moves += 1
        target = length - 1
        src = sep.disrupt(feas, rng) if fails and rng.random() < DISRUPT_P else feas
        trial = sep.shrink(src, target, rng)
        if trial.right(pad) > target:
            break  # an object cannot move left of the target at all: no shorter layout exists
        search.work += search.cell_cost  # every attempt costs work, so the loop always ends
        res, ok = sep.separate(trial, target, rng, out_of_work)
        if ok and res.right(pad) <= target and _exact_ok(full, res, order):
            feas, length = res, res.right(pad)
            stats.improvements += 1
        else:
            fails += 1
    if time.perf_counter() - t_start > cap:
        stats.stopped_by = "clock"
    return feas


def _pool_work(pool: EnginePool) -> float:
    """Work (DFT-grid cells, see the module docstring) of every query a pool's engines have answered so far."""
    engines = pool.engines()
    fine = sum((e.queries + STATE_WORK * e.spectra) * e.dft_shape[0] * e.dft_shape[1] for e in engines)
    coarse = (pool.coarse.queries + STATE_WORK * pool.coarse.spectra) * pool.coarse.dft_shape[0] * pool.coarse.dft_shape[1]
    return QUERY_WORK * float(fine + coarse)


def _order_search(objs: Sequence[ObjectKernels], build0: list[int], rank: dict[int, int], pool: EnginePool,
                  layout0: Layout, work_budget: float, rng: np.random.Generator,
                  stats: SearchStats, deadline: float = math.inf,
                  long_along_x: bool = False) -> tuple[list[int], Layout, float]:
    """Local search over building orders, each decoded by the constructive planner (Compact): with every other
    yaw step, or with ``long_along_x`` only the yaws of :func:`_long_side_along_x`.

    A move swaps two objects of the current order or moves one to another place; the layout is rebuilt from the
    first changed place on (the steps before it are resumed, not recomputed). A candidate replaces the current
    order when it is no worse by (objects left out, used length), or, with probability 0.1, when it is at most
    two cells longer (to leave plateaus). Stops when the work is spent, every order has been tried, or the
    clock passes ``deadline`` (``time.perf_counter()`` seconds). Returns (best order, its layout, work spent).

    :func:`optimise` decodes long side along x without a hand model and with every yaw with one. Measured, 12
    seeds at 1 s: with the HSR hand the long-side rows were 2.5-7 mm longer (seven YCB objects, the catalog's
    seven): the fingers find no room between them. Without a hand the long-side decoder alone beat a race of three
    decoders (long side, the same screened on a 2 mm grid, every yaw) on the seven YCB objects, 48 seeds: 179.9 /
    187.4 mm (gap 0 / 2) against 180.9 / 188.4; the catalog's seven 158.0 / 160.3 against 158.3 / 160.2; ESICUP at
    10 s, mean gap 12.40 points against 12.57.
    """
    full = pool.full
    w0 = _pool_work(pool)
    objs_all = objs
    if long_along_x:
        objs = objs_all = _long_side_along_x(objs)
    else:
        objs = _coarser_yaws(objs)  # twice the moves for the same work; measured no worse on the YCB sets
    cur = list(build0)
    cur_states: list[BuildState] = []
    choose = Compact()  # one instance: its per-kernel caches serve every decoding
    cur_lay = construct(objs, cur, rank, pool, choose, states=cur_states)
    cur_key = layout_key(full, cur_lay)
    best, best_lay, best_key = list(build0), layout0, layout_key(full, layout0)
    if cur_key < best_key:
        best, best_lay, best_key = list(cur), cur_lay, cur_key
    n = len(cur)
    seen = {tuple(cur)}
    every = math.factorial(n) if n <= 8 else math.inf
    late_p = np.arange(1, n + 1, dtype=float) ** ORDER_LATE_BIAS  # place k of the order: weight k ** bias
    late_p /= late_p.sum()
    floor_work = 0.0  # every move costs at least one coarse query, so the loop always ends
    while n > 1 and len(seen) < every and _pool_work(pool) - w0 + floor_work < work_budget:
        if time.perf_counter() > deadline:
            stats.stopped_by = "clock"
            break
        floor_work += QUERY_WORK * pool.coarse.dft_shape[0] * pool.coarse.dft_shape[1]
        cand = list(cur)
        i, j = (int(x) for x in rng.choice(n, size=2, replace=False, p=late_p))
        if rng.random() < 0.5:
            cand[i], cand[j] = cand[j], cand[i]
        else:
            cand.insert(j, cand.pop(i))
        key_t = tuple(cand)
        if key_t in seen:
            continue  # an order decoded before: no move (it still costs the floor, so the loop ends)
        seen.add(key_t)
        stats.moves += 1
        first = next(p for p in range(n) if cand[p] != cur[p])
        resume = next((st for st in cur_states if len(st.prefix) == first), None)
        states: list[BuildState] = [] if resume is None else [st for st in cur_states if len(st.prefix) <= first]
        lay = construct(objs, cand, rank, pool, choose, resume=resume, states=states)
        key = layout_key(full, lay)
        if key <= cur_key or (key[0] == cur_key[0] and key[1] <= cur_key[1] + 2 and rng.random() < 0.1):
            cur, cur_lay, cur_key, cur_states = cand, lay, key, states
            if key < best_key:
                best, best_lay, best_key = list(cand), lay, key
                stats.improvements += 1
    if best != build0 and not long_along_x:  # the best order decoded again with every yaw: kept when better still
        lay = construct(objs_all, best, rank, pool, Compact())
        if layout_key(full, lay) < best_key:
            best_lay = lay
    return best, best_lay, _pool_work(pool) - w0 + floor_work


def _long_side_along_x(objs: Sequence[ObjectKernels]) -> list[ObjectKernels]:
    """The objects restricted to the yaws that lay them long side along x: the kernel whose core is thinnest
    across the tray (fewest rows) and the kernels half a turn from it. Built this way, the greedy decoder stacks
    the objects in rows across the tray's width instead of turning each one to its locally shortest yaw; on the
    seven YCB objects the best of all building orders is 179 mm this way (gap 0), 183 mm with every yaw."""
    out = []
    for o in objs:
        ks = o.kernels
        if len(ks) < 2:
            out.append(o)
            continue
        k0 = min(ks, key=lambda k: (k.bbox[3] - k.bbox[2], k.yaw_deg))
        keep = [k for k in ks if min((k.yaw_deg - k0.yaw_deg) % 180.0, 180.0 - (k.yaw_deg - k0.yaw_deg) % 180.0) < 1e-6]
        out.append(ObjectKernels(o.footprint, keep, o.reason, o.grasp_deg))
    return out


def _coarser_yaws(objs: Sequence[ObjectKernels]) -> list[ObjectKernels]:
    """The objects with every other yaw step of their kernels (yaws that are multiples of twice the smallest
    step), for the order search; objects with few kernels keep them all."""
    out = []
    for o in objs:
        ys = sorted({round(k.yaw_deg % 360.0, 6) for k in o.kernels})
        if len(o.kernels) < 4 or len(ys) < 2:
            out.append(o)
            continue
        step = min(b - a for a, b in zip(ys, ys[1:]))
        keep = [k for k in o.kernels if abs(((k.yaw_deg - ys[0]) / (2 * step)) - round((k.yaw_deg - ys[0]) / (2 * step))) < 1e-6]
        out.append(ObjectKernels(o.footprint, keep or list(o.kernels), o.reason, o.grasp_deg))
    return out


def _proxy(layout: Layout, pad: int) -> float:
    """Secondary search score: sum of squared right edges (cells from the origin side)."""
    return float(sum((v.right - pad) ** 2 for _, v in layout.placed()))


def _free_area(engine: FeasibilityEngine, layout: Layout) -> float:
    """Largest free rectangle (cells) of the full tray with ``layout``'s cores drawn."""
    g = layout.draw(engine.grid_shape)
    p = engine.pad
    rows, cols = engine.tray.shape
    free = engine.tray.usable() & ~g[p : p + rows, p : p + cols] & ~engine.tray.occupied_grid()
    _, _, nr, nc = largest_free_rect(free)
    return float(nr * nc)


def _exact_ok(engine: FeasibilityEngine, layout: Layout, order: Sequence[int]) -> bool:
    """Re-check ``layout`` on the full tray in execution order with the exact AND test (incl. fingers)."""
    tray = engine.tray
    objects = engine.padded(tray.occupied_grid())
    if engine.pad < max((max(k.bbox[0], k.shape[1] - k.bbox[1], k.bbox[2], k.shape[0] - k.bbox[3])
                         for k in (v.kernel for _, v in layout.placed())), default=0):
        return False
    for i in order:
        v = layout[i]
        if v is None:
            continue
        engine.set_state(objects)
        if not engine.fits_at(v.kernel, v.r0, v.c0):
            return False
        objects = objects.copy()
        objects[v.window] |= v.kernel.core
    return True


def optimise(footprints: Sequence[Footprint], tray: Tray | None = None, settings: PackSettings | None = None,
             time_budget_s: float = 1.0, seed: int = 0, wall_cap_s: float | None = None) -> Plan:
    """Plan ``footprints`` with the constructive planner, then search for ``time_budget_s`` seconds' worth of
    work (see the module docstring) with random seed ``seed``; return the best valid plan (never worse than
    the constructive one by the objective; with ``settings.search_res_mm``, the constructive plan on the search
    grid). ``time_budget_s <= 0`` returns the constructive plan itself.

    ``wall_cap_s``: wall-clock safety cap of the search in seconds (default ``3 * budget + 2``); pass
    ``math.inf`` for a run that is deterministic whatever the machine's load.
    """
    tray = tray or Tray()
    settings = settings or PackSettings()
    if not (np.isfinite(time_budget_s) and time_budget_s >= 0):
        raise BadInput(f"--time-budget must be >= 0 seconds, got {time_budget_s}", "pass e.g. --time-budget 1")
    if wall_cap_s is not None and not wall_cap_s > 0:
        raise BadInput(f"--wall-cap must be > 0 seconds, got {wall_cap_s}", "pass e.g. --wall-cap 10, or inf for none")
    if time_budget_s == 0 or settings.strategy != "compact":
        return plan_objects(footprints, tray, settings)
    if not footprints:
        raise BadInput("no objects to plan", "name at least one object, or pass --objects-file")
    k = search_factor(settings.search_res_mm, tray.mm_per_px)
    if k > 1:
        return _two_level(footprints, tray, settings, k, time_budget_s, seed, wall_cap_s)
    r = _search(footprints, tray, settings, time_budget_s, seed, wall_cap_s)
    plan = layout_to_plan(footprints, tray, settings, r.objs, r.order, r.full, r.best, r.timing,
                          _info(r.stats, time_budget_s, seed))
    if r.best is not r.start:
        validity = check_plan(plan, footprints, tray, hand=settings.hand, gap_mm=settings.gap_mm)
        if not validity.ok:  # never expected: the exact test passed; fall back to the constructive start
            r.stats.rejected_by_check += 1
            r.stats.improvements = 0
            plan = layout_to_plan(footprints, tray, settings, r.objs, r.order, r.full, r.start, r.timing,
                                  _info(r.stats, time_budget_s, seed))
    return plan


@dataclass
class _Result:
    """One search's outcome: the kernels, execution order and full-tray engine it used, its best and start
    layouts (padded cells of ``full``), what it did, and its timing (ms)."""

    objs: list[ObjectKernels]
    order: list[int]
    full: FeasibilityEngine
    best: Layout
    start: Layout
    stats: SearchStats
    timing: dict[str, float]


def _info(st: SearchStats, time_budget_s: float, seed: int) -> dict[str, Any]:
    return {"optimiser": {"time_budget_s": time_budget_s, "seed": seed, "moves": st.moves,
                          "improvements": st.improvements, "stopped_by": st.stopped_by,
                          "start_used_length_mm": st.start_used_length_mm}}


def _search(footprints: Sequence[Footprint], tray: Tray, settings: PackSettings, time_budget_s: float, seed: int,
            wall_cap_s: float | None) -> _Result:
    """The three phases on ``tray``'s grid (see the module docstring)."""
    t0 = time.perf_counter()
    order = execution_order(footprints, settings.order)
    yaw_list = yaws(settings.rotations)
    objs = object_kernels(footprints, tray, settings, yaw_list)
    pad0 = pad_for([k for o in objs for k in o.kernels])
    rank = {i: r for r, i in enumerate(order)}
    # the start: the best of all constructive building orders (plan_objects stops at the first that places every
    # object), so the start is never worse than plan_objects' layout
    engine0 = FeasibilityEngine(tray, pad0)
    best_key: tuple[float, ...] | None = None
    start0 = Layout()
    pool0 = EnginePool(engine0)
    best_build: list[int] = []
    for build in construction_orders(footprints, order):
        lay = construct(objs, build, rank, pool0, Compact())
        key = layout_key(engine0, lay)
        if best_key is None or key < best_key:
            best_key, start0, best_build = key, lay, list(build)
    stats = SearchStats()
    assert best_key is not None
    stats.start_used_length_mm = float(max(best_key[1] - pad0, 0)) * tray.mm_per_px  # the constructive start
    order_work = 0.0
    share = order_share(len(footprints))
    if share > 0 and len(footprints) > 1:
        cap0 = wall_cap_s if wall_cap_s is not None else 3.0 * time_budget_s + 2.0
        # without a hand the decoder lays every object long side along x (see _order_search); with one, every yaw
        _, start0, order_work = _order_search(objs, best_build, rank, pool0, start0,
                                              share * time_budget_s * WORK_PER_SECOND,
                                              np.random.default_rng([seed, 1]), stats,
                                              deadline=time.perf_counter() + share * cap0,
                                              long_along_x=settings.hand is None)
    extra_pad = 2  # room for the sub-cell / finer-yaw kernel variants of refine moves
    pad = pad0 + extra_pad
    full = FeasibilityEngine(tray, pad)
    start = Layout(None if v is None else v.at(v.r0 + extra_pad, v.c0 + extra_pad) for v in start0)
    t_start = time.perf_counter()
    rng = np.random.default_rng(seed)
    placeable = [i for i, o in enumerate(objs) if o.reason is None and o.kernels]
    best = start.copy()
    if placeable and len(placeable) > 0:
        search = _Search(footprints, tray, settings, objs, rank, full, start, rng)
        search.work = order_work
        budget = time_budget_s * WORK_PER_SECOND
        cap = wall_cap_s if wall_cap_s is not None else 3.0 * time_budget_s + 2.0
        cur = start.copy()
        cur_missing = cur.missing(placeable)
        cur_len = cur.right(pad)
        cur_proxy = _proxy(cur, pad)
        best_missing = cur_missing
        best_proxy = cur_proxy
        temp0 = 0.02
        rr_budget = budget if cur_missing else share * budget
        while search.work < rr_budget:
            if time.perf_counter() - t_start > cap:
                stats.stopped_by = "clock"
                break
            stats.moves += 1
            frac = search.work / budget
            thresh = temp0 * (1.0 - frac)
            u = rng.random()
            missing_now = [i for i in placeable if cur[i] is None]
            cand = cur.copy()
            if missing_now:
                kind = "repair"
                limit = pad + search.crop_cols
                placed_now = [i for i in placeable if cur[i] is not None]
                n_ruin = int(rng.integers(0, min(3, len(placed_now)) + 1)) if placed_now else 0
                ruin = list(rng.choice(placed_now, size=n_ruin, replace=False)) if n_ruin else []
                ruin = [int(x) for x in ruin] + missing_now
            elif u < 0.45:
                kind = "compress"
                limit = cur_len - 1
                ruin = [i for i in placeable if (v := cur[i]) is not None and v.right > limit]
                others = [i for i in placeable if i not in ruin]
                if others:
                    extra_n = int(rng.integers(0, min(3, len(others)) + 1))
                    if extra_n:
                        w = np.array([float(cur.placement(i).right) for i in others])
                        w = w / w.sum()
                        ruin += [int(x) for x in rng.choice(others, size=extra_n, replace=False, p=w)]
            elif u < 0.85 or len(placeable) == 1:
                kind = "explore"
                limit = cur_len
                n_ruin = int(rng.integers(1, min(3, len(placeable)) + 1))
                ruin = [int(x) for x in rng.choice(placeable, size=n_ruin, replace=False)]
            else:
                kind = "refine"
                limit = cur_len
                ruin = [int(rng.choice(placeable))]
            if rng.random() < 0.5:
                ruin.sort(key=lambda j: (-objs[j].footprint.area_mm2, j))  # largest first
            else:
                rng.shuffle(ruin)
            for i in ruin:
                cand[i] = None
            ok = True
            for i in ruin:
                ks = _kernel_choice(search, objs, i, cur[i], kind, rng)
                v = search.insert(cand, i, ks, limit)
                if v is None:
                    ok = False
                    if kind != "repair":
                        break
                cand[i] = v
            if not ok and kind != "repair":
                continue
            c_missing = cand.missing(placeable)
            c_len = cand.right(pad)
            c_proxy = _proxy(cand, pad)
            accept = (c_missing, c_len) < (cur_missing, cur_len) or (
                (c_missing, c_len) == (cur_missing, cur_len) and c_proxy <= cur_proxy * (1.0 + thresh))
            if not accept:
                continue
            cur, cur_missing, cur_len, cur_proxy = cand, c_missing, c_len, c_proxy
            b_len = best.right(pad)
            better = (c_missing, c_len) < (best_missing, b_len) or (
                (c_missing, c_len) == (best_missing, b_len) and c_proxy < best_proxy)
            if not better:
                continue
            if not _exact_ok(full, cand, order):
                stats.rejected_by_check += 1
                continue
            best, best_missing, best_proxy = cand.copy(), c_missing, c_proxy
            stats.improvements += 1
        if not best_missing and stats.stopped_by == "work":
            best = _reduce_length(search, placeable, best, budget, full, order, rng, stats, t_start, cap)
        stats.work = search.work
        if best is not start and layout_key(full, best) == layout_key(full, start) and \
                _free_area(full, best) < _free_area(full, start):
            best = start  # same count and length, smaller free rectangle: the start stays
            stats.improvements = 0
    t_end = time.perf_counter()
    timing = {"construct": round((t_start - t0) * 1e3, 2), "search": round((t_end - t_start) * 1e3, 2),
              "total": round((t_end - t0) * 1e3, 2)}
    return _Result(objs, order, full, best, start, stats, timing)


def _two_level(footprints: Sequence[Footprint], tray: Tray, settings: PackSettings, k: int, time_budget_s: float,
               seed: int, wall_cap_s: float | None) -> Plan:
    """The search on the grid ``k`` times coarser (:func:`traypack.pack.fine.coarse_tray`, ``1 - FINE_SHARE -
    SHORTEN_SHARE`` of the budget and of the cap), its best layout mapped onto ``tray``'s grid at the same poses,
    slid toward x = 0 there, shortened (``SHORTEN_SHARE`` of the budget) and slid again (:mod:`traypack.pack.fine`).
    The plan is valid on ``tray``'s grid; should the mapped layout not
    be (never seen: each search-grid kernel covers its tray-grid kernel), the constructive plan on ``tray``'s
    grid is returned instead."""
    t0 = time.perf_counter()
    cap = wall_cap_s if wall_cap_s is not None else 3.0 * time_budget_s + 2.0
    share = 1.0 - FINE_SHARE - SHORTEN_SHARE
    r = _search(footprints, coarse_tray(tray, k), replace(settings, search_res_mm=None),
                share * time_budget_s, seed, share * cap)
    t1 = time.perf_counter()
    res = tray.mm_per_px
    info = _info(r.stats, time_budget_s, seed)
    opt = info["optimiser"]
    opt["search_res_mm"] = k * res
    opt["search_used_length_mm"] = float(max(r.best.right(r.full.pad) - r.full.pad, 0)) * k * res

    def fallback(why: str) -> Plan:  # never expected: the constructive plan on the tray's grid
        plan = plan_objects(footprints, tray, settings)
        opt["fallback"] = why + ": the constructive plan"
        plan.settings.update(info)
        return plan

    pad = pad_for([v.kernel.fine for _, v in r.best.placed() if v.kernel.fine is not None])
    start = to_fine(r.best, r.full.pad, k, pad)
    full = FeasibilityEngine(tray, pad)
    if not direct_ok(full, start, r.order):
        return fallback("the search's layout is not feasible on the tray's grid")
    opt["mapped_used_length_mm"] = float(max(start.right(pad) - pad, 0)) * res  # before the slide
    rank = {i: n for n, i in enumerate(r.order)}
    best, moves = slide(full, start, rank, k)
    if not direct_ok(full, best, r.order):  # never expected: the slide keeps feasibility
        best, moves = start, 0
    opt["slid_used_length_mm"] = float(max(best.right(pad) - pad, 0)) * res
    short, attempts, done, clock = shorten(full, best, rank, r.order, k,
                                           SHORTEN_SHARE * time_budget_s * WORK_PER_SECOND,
                                           np.random.default_rng((seed, 1)), t0 + cap)
    if done:
        short, more = slide(full, short, rank, k)
        if direct_ok(full, short, r.order):  # never expected otherwise: shorten and slide keep feasibility
            best, moves = short, moves + more
    opt["shorten_attempts"], opt["shorten_done"] = attempts, done
    if clock:
        opt["stopped_by"] = "clock"
    opt["slide_moves"] = moves
    t2 = time.perf_counter()
    timing = {"construct": r.timing["construct"], "search": r.timing["search"],
              "fine": round((t2 - t1) * 1e3, 2), "total": round((t2 - t0) * 1e3, 2)}
    for lay in (best, start):
        plan = layout_to_plan(footprints, tray, settings, r.objs, r.order, full, lay, timing, info)
        if check_plan(plan, footprints, tray, hand=settings.hand, gap_mm=settings.gap_mm).ok:
            return plan
    return fallback("the independent check refused the search's layout")


def _kernel_choice(search: _Search, objs: Sequence[ObjectKernels], i: int, current: Placed | None,
                   kind: str, rng: np.random.Generator) -> list[Kernel]:
    """Kernels to try for object ``i`` in one move: a random subset of its yaws (always with its current
    kernel); for a refine move, its current yaw perturbed by a few degrees at sub-cell offsets."""
    base = objs[i].kernels
    if kind == "refine" and current is not None:
        k0 = current.kernel
        out = [k0]
        for _ in range(4):
            dyaw = float(rng.choice([-7.5, -5.0, -2.5, 2.5, 5.0, 7.5, 0.0]))
            dx, dy = float(rng.choice([0.0, 0.5])), float(rng.choice([0.0, 0.5]))
            if dyaw == 0.0 and dx == 0.0 and dy == 0.0:
                continue
            k = search.kernel_variant(i, k0.yaw_deg + dyaw, dx, dy)
            if search.fits_padding(k):
                out.append(k)
        return out
    n = 8
    if len(base) <= n:
        out = list(base)
    else:
        idx = rng.choice(len(base), size=n, replace=False)
        out = [base[int(j)] for j in sorted(idx)]
    if current is not None and all(k is not current.kernel for k in out):
        out.append(current.kernel)
    return out
