"""The order search, the optimiser's first phase: local search over the building order, each order decoded by
the constructive planner itself (:func:`traypack.pack.construct.construct` with the Compact choice).

A move swaps two objects of the current order or moves one to another place, the two places drawn mostly near
the end of the order (weights (place + 1) ** ``order_late_bias``), where the rows are completed and a change is
cheaper to decode: the layout is rebuilt from the first changed place on, the steps before it resumed. Without a
hand model the decoder lays every object long side along x (:func:`long_side_along_x`: rows across the tray);
with one it uses every other yaw step (:func:`coarser_yaws`), and the best order is decoded once more with every
yaw.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from traypack.pack.construct import BuildState, EnginePool, construct
from traypack.pack.kernels import ObjectKernels
from traypack.pack.layout import Layout
from traypack.pack.planner import layout_key
from traypack.pack.search.config import SearchConfig
from traypack.pack.search.outcome import SearchStats
from traypack.pack.search.terminator import Terminator
from traypack.pack.strategies import Compact


def pool_work(pool: EnginePool, cfg: SearchConfig) -> float:
    """Work of every query and state spectrum a pool's engines (fine and coarse) have computed so far."""
    fine = sum((e.queries + cfg.state_work * e.spectra) * e.dft_shape[0] * e.dft_shape[1] for e in pool.engines())
    c = pool.coarse
    coarse = (c.queries + cfg.state_work * c.spectra) * c.dft_shape[0] * c.dft_shape[1]
    return cfg.query_work * float(fine + coarse)


def order_search(objs: Sequence[ObjectKernels], build0: list[int], rank: dict[int, int], pool: EnginePool,
                 layout0: Layout, term: Terminator, rng: np.random.Generator, stats: SearchStats,
                 limit: float | None = None, long_along_x: bool = False,
                 config: SearchConfig | None = None) -> tuple[list[int], Layout]:
    """Search from building order ``build0`` (its layout ``layout0``, padded cells of ``pool.full``) until
    ``term`` is out of work up to ``limit`` (default its budget) or out of time, or every order was decoded; the
    work is charged to ``term`` when it ends. A candidate replaces the current order when it is no worse by
    (objects left out, used length), or, with probability ``order_plateau_p``, when it is at most
    ``order_plateau_cells`` longer (to leave plateaus). Returns (the best order, its layout)."""
    cfg = config or SearchConfig()
    full = pool.full
    w0 = pool_work(pool, cfg)
    objs_all = objs
    if long_along_x:
        objs = objs_all = long_side_along_x(objs)
    else:
        objs = coarser_yaws(objs)  # twice the moves for the same work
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
    every = math.factorial(n) if n <= cfg.order_exhaustive_n else math.inf
    late_p = np.arange(1, n + 1, dtype=float) ** cfg.order_late_bias  # place k of the order: weight k ** bias
    late_p /= late_p.sum()
    floor_work = 0.0  # every move costs at least one coarse query, so the loop always ends
    while n > 1 and len(seen) < every and not term.out_of_work(limit, pending=pool_work(pool, cfg) - w0 + floor_work):
        if term.clock_out():
            break
        floor_work += cfg.query_work * pool.coarse.dft_shape[0] * pool.coarse.dft_shape[1]
        cand = _neighbour(cur, late_p, rng, cfg)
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
        if key <= cur_key or (key[0] == cur_key[0] and key[1] <= cur_key[1] + cfg.order_plateau_cells
                              and rng.random() < cfg.order_plateau_p):
            cur, cur_lay, cur_key, cur_states = cand, lay, key, states
            if key < best_key:
                best, best_lay, best_key = list(cand), lay, key
                stats.improvements += 1
    if best != build0 and not long_along_x:  # the best order decoded again with every yaw: kept when better still
        lay = construct(objs_all, best, rank, pool, Compact())
        if layout_key(full, lay) < best_key:
            best_lay = lay
    term.spent(pool_work(pool, cfg) - w0 + floor_work)
    return best, best_lay


def _neighbour(cur: list[int], late_p: np.ndarray, rng: np.random.Generator, cfg: SearchConfig) -> list[int]:
    """A move from order ``cur``: two places drawn with weights ``late_p``, swapped or one moved to the other."""
    cand = list(cur)
    i, j = (int(x) for x in rng.choice(len(cur), size=2, replace=False, p=late_p))
    if rng.random() < cfg.order_swap_p:
        cand[i], cand[j] = cand[j], cand[i]
    else:
        cand.insert(j, cand.pop(i))
    return cand


def long_side_along_x(objs: Sequence[ObjectKernels]) -> list[ObjectKernels]:
    """The objects restricted to the yaws that lay them long side along x: the kernel whose core is thinnest
    across the tray (fewest rows) and the kernels half a turn from it. Built this way, the greedy decoder stacks
    the objects in rows across the tray's width instead of turning each one to its locally shortest yaw."""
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


def coarser_yaws(objs: Sequence[ObjectKernels]) -> list[ObjectKernels]:
    """The objects with every other yaw step of their kernels (yaws that are multiples of twice the smallest
    step), for the order search; objects with few kernels keep them all."""
    out = []
    for o in objs:
        ys = sorted({round(k.yaw_deg % 360.0, 6) for k in o.kernels})
        if len(o.kernels) < 4 or len(ys) < 2:
            out.append(o)
            continue
        step = min(b - a for a, b in zip(ys, ys[1:]))
        keep = [k for k in o.kernels
                if abs(((k.yaw_deg - ys[0]) / (2 * step)) - round((k.yaw_deg - ys[0]) / (2 * step))) < 1e-6]
        out.append(ObjectKernels(o.footprint, keep or list(o.kernels), o.reason, o.grasp_deg))
    return out
