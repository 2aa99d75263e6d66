"""Resuming a construction from a recorded prefix gives the layout a construction from scratch gives, and the
optimiser's order search never returns a layout worse than its start."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.test_feasibility import blob_scene
from traypack.pack.construct import BuildState, construct
from traypack.pack.hand import Hand
from traypack.pack.planner import layout_key
from traypack.pack.search.order_search import order_search
from traypack.pack.search.outcome import SearchStats
from traypack.pack.search.terminator import Terminator
from traypack.pack.strategies import Compact
from traypack.pack.tray import Tray


def _cells(lay):
    return [None if v is None else (v.kernel.yaw_deg, v.r0, v.c0) for v in lay]


def _setup(seed: int, hand: Hand | None):
    return blob_scene(seed, hand, Tray(260.0, 200.0), (25, 60), 8)


@pytest.mark.parametrize("seed,hand", [(0, None), (1, Hand("t", 20.0, 8.0, 80.0)), (2, None)])
def test_resumed_construction_equals_construction_from_scratch(seed: int, hand: Hand | None) -> None:
    rng, fps, objs, rank, pool = _setup(seed, hand)
    first = [int(i) for i in rng.permutation(len(fps))]
    states: list[BuildState] = []
    construct(objs, first, rank, pool, Compact(), states=states)
    assert [len(s.prefix) for s in states] == list(range(1, len(first)))
    for st in states:
        cut = len(st.prefix)
        tail = [int(i) for i in rng.permutation(first[cut:])]
        other = first[:cut] + tail
        resumed = construct(objs, other, rank, pool, Compact(), resume=st)
        scratch = construct(objs, other, rank, pool, Compact())
        assert _cells(resumed) == _cells(scratch)


def test_resume_refuses_a_state_of_another_prefix() -> None:
    rng, fps, objs, rank, pool = _setup(3, None)
    states: list[BuildState] = []
    construct(objs, [0, 1, 2, 3, 4, 5], rank, pool, Compact(), states=states)
    with pytest.raises(AssertionError):
        construct(objs, [1, 0, 2, 3, 4, 5], rank, pool, Compact(), resume=states[0])


@pytest.mark.parametrize("seed", [4, 5])
def test_order_search_is_never_worse_than_its_start_and_repeatable(seed: int) -> None:
    rng, fps, objs, rank, pool = _setup(seed, Hand("t", 20.0, 8.0, 80.0))
    start_order = sorted(range(len(fps)), key=lambda i: -fps[i].area_mm2)
    start = construct(objs, start_order, rank, pool, Compact())
    results = []
    for _ in range(2):
        term = Terminator(3e6, math.inf, 1.0)  # 3e6 units of work, no wall-clock cap
        order, lay = order_search(objs, start_order, rank, pool, start, term, np.random.default_rng(seed), SearchStats())
        assert layout_key(pool.full, lay) <= layout_key(pool.full, start)
        assert term.work > 0
        assert sorted(order) == sorted(start_order)
        results.append(_cells(lay))
    assert results[0] == results[1]
