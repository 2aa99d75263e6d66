"""Construction: place the objects one by one, each at the position a strategy chooses among every feasible one.

With the default strategy (:class:`traypack.pack.strategies.Compact`) each step first bounds every yaw on a coarse
grid (:mod:`traypack.pack.coarse`) and asks a crop of the tray toward x = 0 (:class:`EnginePool`), keeping only
answers that are provably the whole tray's. The optimiser's order search resumes constructions from recorded
prefixes (:class:`BuildState`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from traypack.pack.coarse import CoarseBound
from traypack.pack.feasibility import FeasibilityEngine, Feasible
from traypack.pack.kernels import ObjectKernels
from traypack.pack.layout import Layout, Placed
from traypack.pack.raster import Kernel
from traypack.pack.strategies import Choice, PackState


class EnginePool:
    """Feasibility engines cropped toward x = 0 (widths rounded up to a multiple of ``step`` cells and then to a
    fast DFT size), sharing one
    tray: a layout that fills the tray from x = 0 only needs the columns up to its used length plus one object,
    and a narrower grid is a cheaper DFT. Each engine keeps its own kernel-spectrum cache."""

    def __init__(self, full: FeasibilityEngine, step: int = 8) -> None:
        self.full = full
        self.step = step
        self._crops: dict[int, FeasibilityEngine] = {}
        self.coarse = CoarseBound(full)

    def engines(self) -> list[FeasibilityEngine]:
        """The full tray's engine, then every crop made so far (in the order they were made)."""
        return [self.full, *self._crops.values()]

    def crop(self, cols: int) -> FeasibilityEngine:
        cols = int(np.ceil(cols / self.step) * self.step)
        cols = cv2.getOptimalDFTSize(cols)  # the engine's DFT is then exactly as wide as its grid
        if cols >= self.full.full_shape[1]:
            return self.full
        eng = self._crops.get(cols)
        if eng is None:
            eng = FeasibilityEngine(self.full.tray, self.full.pad, cols=cols)
            self._crops[cols] = eng
        return eng


@dataclass
class BuildState:
    """What :func:`construct` has built after a prefix of its building order (to resume from)."""

    prefix: tuple[int, ...]
    layout: Layout
    cores: np.ndarray
    used_hi: int
    placed: list[int]


def construct(objs: Sequence[ObjectKernels], build: Sequence[int], rank: dict[int, int],
              engine: FeasibilityEngine | EnginePool, choose: Any, resume: BuildState | None = None,
              states: list[BuildState] | None = None) -> Layout:
    """Place the objects in ``build`` order; ``rank[i]`` is object i's execution step.

    With an :class:`EnginePool` and the :class:`Compact` strategy each step first bounds every yaw's reach on
    the pool's coarse grid (:mod:`traypack.pack.coarse`; yaws that cannot be chosen are never asked exactly),
    then asks a crop of the tray just wide enough for the best bound (or the used length plus this object);
    the answer is kept only when it is provably the one the whole tray would give (every position outside the
    crop ends further right than the chosen one plus the strategy's tolerance), else the whole tray is asked.

    ``resume``: a state recorded by an earlier call whose ``prefix`` starts ``build``: the steps of that prefix are
    taken from it instead of being recomputed (the result is the same). ``states``: when given, the state after
    every step is appended to it (for later calls to resume from).

    Returns the layout (padded cells of the full tray's engine); None for the objects with no position.
    """
    pool = engine if isinstance(engine, EnginePool) else None
    full = pool.full if pool else engine
    assert isinstance(full, FeasibilityEngine)
    tray = full.tray
    base = full.padded(tray.occupied_grid())
    layout = Layout.empty(len(objs))
    cores = np.zeros(full.grid_shape, dtype=bool)
    used_hi = full.pad
    placed: list[int] = []
    start = 0
    if resume is not None:
        assert tuple(build[: len(resume.prefix)]) == resume.prefix, "resume from a prefix of this building order"
        layout, cores, used_hi, placed = resume.layout.copy(), resume.cores.copy(), resume.used_hi, list(resume.placed)
        start = len(resume.prefix)
    tol = getattr(choose, "tol_px", None)
    for step, i in enumerate(build):
        if step < start:
            continue
        if states is not None and step > start:
            states.append(BuildState(tuple(build[:step]), layout.copy(), cores.copy(), used_hi, list(placed)))
        o = objs[i]
        if o.reason or not o.kernels:
            continue
        earlier_g, later_f = _clearance(layout, placed, rank, i, base)
        bounds = None
        if pool is not None and tol is not None:
            pool.coarse.set_state(base | cores, earlier=earlier_g, later_fingers=later_f)
            bounds = [pool.coarse.reach(k) for k in o.kernels]
            if all(b is None for b in bounds):
                continue  # fits nowhere for sure
        choice = _choose(full, pool, o.kernels, bounds, base | cores, earlier_g, later_f, used_hi, choose, tol)
        if choice is None:
            continue
        k, r0, c0 = choice.kernel, choice.r0, choice.c0
        kh, kw = k.shape
        cores[r0 : r0 + kh, c0 : c0 + kw] |= k.core
        used_hi = max(used_hi, c0 + k.bbox[1])
        layout[i] = Placed(k, r0, c0)
        placed.append(i)
    return layout


def _clearance(layout: Layout, placed: list[int], rank: dict[int, int], i: int,
               base: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The finger clearance of placing object ``i`` among the ``placed`` ones when some of them are executed after
    it: (what its fingers must avoid: pre-occupied cells and the cores of objects executed earlier, the finger
    zones of objects executed later it must leave free), padded bool grids of ``base``'s shape; (None, None)
    when every placed object is executed earlier."""
    if not any(rank[j] > rank[i] for j in placed):
        return None, None
    earlier_g = base.copy()
    later_f = np.zeros(base.shape, dtype=bool)
    for j in placed:
        v = layout.placement(j)
        if rank[j] < rank[i]:
            earlier_g[v.window] |= v.kernel.core
        elif v.kernel.fingers is not None:
            later_f[v.window] |= v.kernel.fingers
    return earlier_g, later_f


def _choose(full: FeasibilityEngine, pool: EnginePool | None, kernels: Sequence[Kernel],
            bounds: list[int | None] | None, objects: np.ndarray, earlier: np.ndarray | None,
            later_fingers: np.ndarray | None, used_hi: int, choose: Any, tol: int | None) -> Choice | None:
    """The strategy's choice among every feasible position of ``kernels`` on the tray with ``objects`` (and the
    finger clearance ``earlier`` / ``later_fingers``). With coarse ``bounds`` (pool and Compact), a crop just wide
    enough is asked first and its answer kept when it is provably the whole tray's."""
    engines = [full]
    overhang = max(k.shape[1] - k.bbox[1] for k in kernels)
    if pool is not None and tol is not None and bounds is not None:
        width = min(k.bbox[1] - k.bbox[0] for k in kernels)
        need = used_hi + width
        # the coarse bound of the best yaw is a few cells (the coarse factor, twice) below its exact reach
        reach = max(min(b for b in bounds if b is not None), used_hi) + 2 * pool.coarse.f + 2
        eng = pool.crop(min(need, reach) + tol + overhang + 1)
        if eng is not full:
            engines = [eng, full]
    choice: Choice | None = None
    for eng in engines:
        eng.set_state(objects, earlier=earlier, later_fingers=later_fingers)
        if bounds is None:
            feas = [eng.feasible(k) for k in kernels]
        else:
            assert tol is not None
            feas = _pruned_queries(eng, kernels, bounds, used_hi, tol)
        choice = choose(eng, feas, PackState(used_hi=used_hi))
        if eng is full:
            break
        if choice is not None and tol is not None:
            new_len = max(used_hi, choice.c0 + choice.kernel.bbox[1])
            if new_len + tol <= eng.cols - overhang:
                break  # provably the whole tray's answer
    return choice


def _pruned_queries(eng: FeasibilityEngine, kernels: Sequence[Kernel], bounds: Sequence[int | None], used_hi: int,
                    tol: int) -> list[Feasible]:
    """Exact answers for the kernels that can matter to a strategy taking the smallest used length within
    ``tol`` cells (:class:`Compact`): kernels are asked in order of their coarse lower bound
    (:mod:`traypack.pack.coarse`) until the next bound exceeds the best exact used length plus ``tol``; the
    rest could not be chosen. Returned in the kernels' own order, so ties are broken as without pruning."""
    order = sorted((max(b, used_hi), j) for j, b in enumerate(bounds) if b is not None)
    got: dict[int, Feasible] = {}
    best: int | None = None
    for lb, j in order:
        if best is not None and lb > best + tol:
            break
        f = eng.feasible(kernels[j])
        got[j] = f
        if f.ok.size and f.ok.any():
            cols = np.flatnonzero(f.ok.any(axis=0))
            m = max(int(cols[0]) + f.c_off + f.kernel.bbox[1], used_hi)
            best = m if best is None else min(best, m)
    return [got[j] for j in sorted(got)]
