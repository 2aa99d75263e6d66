"""Strip-length reduction, the optimiser's last phase: shorten the strip one cell at a time by overlap
minimisation (:class:`traypack.pack.separator.Separator`, sparrow's separation).

Each attempt sets the limit one cell below the best feasible used length, pushes the objects past it inside
(:meth:`Separator.shrink`), separates the overlaps and keeps the result when it is feasible (the moves prefer the
origin side, so a success often ends several cells shorter). After a failure an attempt may start from a
disrupted copy (two objects swapped), which changes the layout's structure.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from traypack.pack.feasibility import FeasibilityEngine, exact_ok
from traypack.pack.layout import Layout
from traypack.pack.search.config import SearchConfig
from traypack.pack.search.outcome import SearchStats
from traypack.pack.search.terminator import Terminator
from traypack.pack.separator import Separator


@dataclass
class StripOutcome:
    """What :func:`shorten_strip` did."""

    layout: Layout  #: the shortest feasible layout found
    attempts: int  #: separations tried
    shortened: int  #: of them, those that gave a shorter feasible layout
    blocked: bool  #: it stopped because an object cannot move left of the target at all


def shorten_strip(sep: Separator, layout: Layout, fits: Callable[[Layout], bool], term: Terminator,
                  rng: np.random.Generator, attempt_work: float, disrupt_p: float = 0.0) -> StripOutcome:
    """Shorten feasible ``layout`` (every object of ``sep.placeable`` placed) until ``term`` stops it; ``fits``
    decides feasibility, each attempt charges ``attempt_work`` besides the separator's own work (so the loop
    always ends), and after a failed attempt ``disrupt_p`` of the attempts start from a disrupted copy."""
    feas = layout.copy()
    length = feas.right(0)
    attempts = done = fails = 0
    blocked = False
    while not term.done():
        target = length - 1
        src = sep.disrupt(feas, rng) if disrupt_p > 0 and fails and rng.random() < disrupt_p else feas
        trial = sep.shrink(src, target, rng)
        if trial.right(0) > target:
            blocked = True  # no shorter layout exists
            break
        attempts += 1
        term.spent(attempt_work)
        res, ok = sep.separate(trial, target, rng, term.done)
        if ok and res.right(0) <= target and fits(res):
            feas, length = res, res.right(0)
            done += 1
        else:
            fails += 1
    term.clock_out()
    return StripOutcome(feas, attempts, done, blocked)


def reduce_length(engine: FeasibilityEngine, base: np.ndarray, kernels: Sequence[Sequence], rank: dict[int, int],
                  placeable: list[int], start: Layout, full: FeasibilityEngine, order: Sequence[int],
                  term: Terminator, rng: np.random.Generator, stats: SearchStats, cfg: SearchConfig) -> Layout:
    """The search grid's strip-length reduction: the separator on ``engine`` (the search's, cropped; ``base``
    its pre-occupied cells, ``kernels`` each object's yaws), every success re-checked on ``full`` with the
    exact test in execution ``order``. Returns the shortest feasible layout."""
    cells = float(engine.dft_shape[0] * engine.dft_shape[1])
    sep = Separator(engine, base, kernels, rank, placeable, lambda w: term.spent(cfg.sep_work * w),
                    yaw_samples=cfg.sep_yaws, config=cfg.separator)
    out = shorten_strip(sep, start, lambda lay: exact_ok(full, lay, order), term, rng, cells, cfg.disrupt_p)
    stats.moves += out.attempts + out.blocked
    stats.improvements += out.shortened
    return out.layout
