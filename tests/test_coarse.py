"""The coarse bound never cuts off a position the exact engine offers, and pruning by it leaves plans unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from tests.test_feasibility import blob_scene, random_blob
from traypack.footprint import Footprint
from traypack.pack.coarse import CoarseBound, coarse_grid, coarse_kernel
from traypack.pack.construct import EnginePool, construct
from traypack.pack.feasibility import FeasibilityEngine
from traypack.pack.hand import Hand
from traypack.pack.kernels import build_kernels, pad_for
from traypack.pack.raster import yaws
from traypack.pack.settings import PackSettings
from traypack.pack.strategies import Compact
from traypack.pack.tray import Tray


def _kernel_by_definition(k: np.ndarray, f: int) -> np.ndarray:
    kh, kw = k.shape
    hc, wc = (kh + f - 2) // f + 1, (kw + f - 2) // f + 1
    out = np.ones((hc, wc), bool)
    for i in range(hc):
        for j in range(wc):
            for sr in range(f):
                for sc in range(f):
                    rows = [f * i + t - sr for t in range(f)]
                    cols = [f * j + t - sc for t in range(f)]
                    hit = any(0 <= a < kh and 0 <= b < kw and k[a, b] for a in rows for b in cols)
                    out[i, j] &= hit
    return out


@pytest.mark.parametrize("f", [2, 3, 4])
def test_coarse_kernel_and_grid_follow_their_definitions(f: int) -> None:
    rng = np.random.default_rng(f)
    for _ in range(30):
        k = rng.random((int(rng.integers(1, 13)), int(rng.integers(1, 13)))) < 0.6
        assert np.array_equal(coarse_kernel(k, f).astype(bool), _kernel_by_definition(k, f))
        g = rng.random((int(rng.integers(1, 13)), int(rng.integers(1, 13)))) < 0.7
        h, w = g.shape
        blocks = np.zeros((-(-h // f) * f, -(-w // f) * f), bool)
        blocks[:h, :w] = g
        want = blocks.reshape(blocks.shape[0] // f, f, blocks.shape[1] // f, f).all(axis=(1, 3))
        assert np.array_equal(coarse_grid(g, f).astype(bool), want)


@pytest.mark.parametrize("seed", range(10))
def test_bound_is_below_every_exact_position(seed: int) -> None:
    """reach() <= the smallest right edge among the exact feasible positions; None only when there are none."""
    rng = np.random.default_rng(200 + seed)
    rows, cols = int(rng.integers(40, 70)), int(rng.integers(60, 110))
    floor = None
    if seed % 3 == 2:
        floor = np.ones((rows, cols), bool)
        floor[:, cols // 2 : cols // 2 + 2] = False
    tray = Tray(float(cols), float(rows), 1.0, float(rng.integers(0, 3)), floor=floor)
    fp = Footprint("blob", random_blob(rng, int(rng.integers(8, 18))), float(rng.uniform(0.7, 1.3)), 10.0)
    hand = Hand("t", 6.0, 3.0, 100.0) if seed % 2 else None
    settings = PackSettings(gap_mm=float(seed % 3), hand=hand)
    kernels = build_kernels(fp, tray, settings, yaws(8), dedupe=False).kernels
    eng = FeasibilityEngine(tray, pad_for(kernels))
    for f in (2, 3, 4):
        cb = CoarseBound(eng, factor=f)
        for density in (0.0, 0.01, 0.05, 0.3):
            occ = rng.random(tray.shape) < density
            earlier = later = None
            if seed % 2 and density:
                earlier = occ & (rng.random(tray.shape) < 0.5)
                later = rng.random(tray.shape) < 0.005
            eng.set_state(occ, earlier=earlier, later_fingers=later)
            cb.set_state(occ, earlier=earlier, later_fingers=later)
            for k in kernels:
                feas = eng.feasible(k)
                bound = cb.reach(k)
                if not feas.ok.size or not feas.ok.any():
                    continue
                assert bound is not None, f"f={f} density={density}: bound says infeasible"
                exact = int(np.flatnonzero(feas.ok.any(axis=0))[0]) + feas.c_off + k.bbox[1]
                assert bound <= exact


@pytest.mark.parametrize("hand", [None, Hand()])
def test_pruned_construction_equals_unpruned(hand: Hand | None) -> None:
    """The planner with the coarse bound builds the same layout as asking every yaw exactly."""
    tray = Tray(370.0, 290.0)
    _, fps, objs, rank, pool0 = blob_scene(5, hand, tray, (30, 70), 12)
    build = sorted(rank, key=lambda i: (-fps[i].area_mm2, rank[i]))
    full = pool0.full
    pruned = construct(objs, build, rank, pool0, Compact())

    class NoBound:  # the coarse bound replaced by "every kernel may reach the tray's start"
        f = 1

        f = 1

        def set_state(self, *a, **kw) -> None: ...
        def reach(self, k) -> int:
            return 0

    pool = EnginePool(FeasibilityEngine(tray, full.pad))
    pool.coarse = NoBound()  # type: ignore[assignment]
    every = construct(objs, build, rank, pool, Compact())
    assert [None if v is None else (v.kernel.yaw_deg, v.r0, v.c0) for v in pruned] == \
           [None if v is None else (v.kernel.yaw_deg, v.r0, v.c0) for v in every]
    assert sum(v is not None for v in pruned) >= 4
