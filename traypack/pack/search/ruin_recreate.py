"""Ruin and recreate, the optimiser's second phase: remove some objects and re-insert them one by one
(:class:`traypack.pack.search.inserter.Inserter`), in a random or largest-first order.

It runs for the whole budget while an object is left out, otherwise up to the order search's share (so only when
the order search ended early). Moves of four kinds:

- *repair* (while objects are left out): re-insert them, with up to ``ruin_max`` others removed;
- *compress*: the limit one cell below the used length; remove every object reaching past it, plus up to
  ``ruin_max`` others drawn by their right edges, and re-insert them under it;
- *explore*: remove 1 to ``ruin_max`` random objects and re-insert them under the current length; kept when the
  sum of squared right edges (a proxy that pushes everything toward x = 0) grows by at most a threshold that
  decays to 0 over the budget;
- *refine*: re-insert one object with its yaw changed by a few degrees (finer than the planner's yaw steps) and
  at half-cell sub-pixel offsets, rasterised on demand.

Every better layout is re-verified on the full tray with the exact test before it is kept.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from traypack.pack.feasibility import FeasibilityEngine, exact_ok
from traypack.pack.layout import Layout, Placed
from traypack.pack.raster import Kernel
from traypack.pack.search.config import SearchConfig
from traypack.pack.search.inserter import Inserter
from traypack.pack.search.outcome import SearchStats
from traypack.pack.search.terminator import Terminator


def ruin_and_recreate(ins: Inserter, placeable: list[int], start: Layout, full: FeasibilityEngine,
                      order: Sequence[int], term: Terminator, limit: float, rng: np.random.Generator,
                      stats: SearchStats, cfg: SearchConfig) -> tuple[Layout, int]:
    """Moves from ``start`` until ``term`` has spent ``limit`` work or is out of time. Returns (the best layout,
    the objects it leaves out)."""
    pad = ins.pad
    cur = start.copy()
    cur_missing, cur_len, cur_proxy = cur.missing(placeable), cur.right(pad), _proxy(cur, pad)
    best, best_missing, best_proxy = start.copy(), cur_missing, cur_proxy
    while not term.out_of_work(limit):
        if term.clock_out():
            break
        stats.moves += 1
        thresh = cfg.explore_temp * (1.0 - term.work / term.budget)
        kind, lim, ruin = _pick(cur, placeable, rng.random(), rng, pad + ins.crop_cols, cur_len, cfg)
        if rng.random() < cfg.largest_first_p:
            ruin.sort(key=lambda j: (-ins.objs[j].footprint.area_mm2, j))
        else:
            rng.shuffle(ruin)
        cand = _recreate(ins, cur, ruin, kind, lim, rng, cfg)
        if cand is None:
            continue
        c_missing, c_len, c_proxy = cand.missing(placeable), cand.right(pad), _proxy(cand, pad)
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
        if not exact_ok(full, cand, order):
            stats.rejected_by_check += 1
            continue
        best, best_missing, best_proxy = cand.copy(), c_missing, c_proxy
        stats.improvements += 1
    return best, best_missing


def _pick(cur: Layout, placeable: list[int], u: float, rng: np.random.Generator, whole: int, cur_len: int,
          cfg: SearchConfig) -> tuple[str, int, list[int]]:
    """The next move from ``cur`` by draw ``u``: (its kind, its right-edge limit, the objects it removes);
    ``whole``: the limit of the whole (cropped) tray, for repairs."""
    missing_now = [i for i in placeable if cur[i] is None]
    if missing_now:
        placed_now = [i for i in placeable if cur[i] is not None]
        n_ruin = int(rng.integers(0, min(cfg.ruin_max, len(placed_now)) + 1)) if placed_now else 0
        ruin = list(rng.choice(placed_now, size=n_ruin, replace=False)) if n_ruin else []
        return "repair", whole, [int(x) for x in ruin] + missing_now
    if u < cfg.compress_below:
        limit = cur_len - 1
        ruin = [i for i in placeable if cur.placement(i).right > limit]
        others = [i for i in placeable if i not in ruin]
        if others:
            extra_n = int(rng.integers(0, min(cfg.ruin_max, len(others)) + 1))
            if extra_n:
                w = np.array([float(cur.placement(i).right) for i in others])
                w = w / w.sum()
                ruin += [int(x) for x in rng.choice(others, size=extra_n, replace=False, p=w)]
        return "compress", limit, ruin
    if u < cfg.explore_below or len(placeable) == 1:
        n_ruin = int(rng.integers(1, min(cfg.ruin_max, len(placeable)) + 1))
        return "explore", cur_len, [int(x) for x in rng.choice(placeable, size=n_ruin, replace=False)]
    return "refine", cur_len, [int(rng.choice(placeable))]


def _recreate(ins: Inserter, cur: Layout, ruin: list[int], kind: str, limit: int, rng: np.random.Generator,
              cfg: SearchConfig) -> Layout | None:
    """``cur`` with the objects ``ruin`` removed and re-inserted in that order under ``limit``; None when one
    finds no place (a repair keeps going: the objects it cannot place stay out)."""
    cand = cur.copy()
    for i in ruin:
        cand[i] = None
    for i in ruin:
        v = ins.insert(cand, i, _kernel_choice(ins, i, cur[i], kind, rng, cfg), limit)
        if v is None and kind != "repair":
            return None
        cand[i] = v
    return cand


def _kernel_choice(ins: Inserter, i: int, current: Placed | None, kind: str, rng: np.random.Generator,
                   cfg: SearchConfig) -> list[Kernel]:
    """Kernels to try for object ``i`` in one move: a random subset of its yaws (always with its current
    kernel); for a refine move, its current yaw perturbed by a few degrees at sub-cell offsets."""
    base = ins.objs[i].kernels
    if kind == "refine" and current is not None:
        k0 = current.kernel
        out = [k0]
        for _ in range(cfg.refine_draws):
            dyaw = float(rng.choice(cfg.refine_yaws_deg))
            dx, dy = float(rng.choice(cfg.refine_offsets)), float(rng.choice(cfg.refine_offsets))
            if dyaw == 0.0 and dx == 0.0 and dy == 0.0:
                continue
            k = ins.kernel_variant(i, k0.yaw_deg + dyaw, dx, dy)
            if ins.fits_padding(k):
                out.append(k)
        return out
    n = cfg.insert_yaws
    if len(base) <= n:
        out = list(base)
    else:
        idx = rng.choice(len(base), size=n, replace=False)
        out = [base[int(j)] for j in sorted(idx)]
    if current is not None and all(k is not current.kernel for k in out):
        out.append(current.kernel)
    return out


def _proxy(layout: Layout, pad: int) -> float:
    """Secondary search score: sum of squared right edges (cells from the origin side)."""
    return float(sum((v.right - pad) ** 2 for _, v in layout.placed()))

