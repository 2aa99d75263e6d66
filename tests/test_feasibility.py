"""The DFT feasibility engine equals the naive sliding-window AND scan, on random trays."""

from __future__ import annotations

import numpy as np
import pytest

from traypack.footprint import Footprint
from traypack.pack.feasibility import FeasibilityEngine, naive_feasible
from traypack.pack.hand import Hand
from traypack.pack.kernels import pad_for
from traypack.pack.raster import rasterise
from traypack.pack.tray import Tray


def random_blob(rng: np.random.Generator, size: int) -> np.ndarray:
    m = np.zeros((size, size), bool)
    for _ in range(rng.integers(1, 4)):
        cx, cy = rng.uniform(0.3, 0.7, 2) * size
        r = rng.uniform(0.15, 0.3) * size
        yy, xx = np.mgrid[0:size, 0:size]
        m |= (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    m[size // 3 : size // 2, 2 : size - 2] |= rng.random() < 0.5  # sometimes a bar
    return m


def blob_scene(seed: int, hand: Hand | None, tray: Tray, sizes: tuple[int, int], rotations: int, n: int = 6):
    """``n`` random blobs (1 mm/px, heights 20-200 mm) with their kernels on ``tray``: (rng, footprints, kernels
    per object, execution rank per object, an EnginePool on the whole tray)."""
    from traypack.pack.construct import EnginePool
    from traypack.pack.kernels import build_kernels
    from traypack.pack.order import execution_order
    from traypack.pack.raster import yaws
    from traypack.pack.settings import PackSettings

    rng = np.random.default_rng(seed)
    fps = [Footprint(f"o{i}", random_blob(rng, int(rng.integers(*sizes))), 1.0, float(rng.integers(20, 200)))
           for i in range(n)]
    settings = PackSettings(hand=hand)
    objs = [build_kernels(fp, tray, settings, yaws(rotations)) for fp in fps]
    rank = {i: r for r, i in enumerate(execution_order(fps, "height"))}
    pool = EnginePool(FeasibilityEngine(tray, pad_for([k for o in objs for k in o.kernels])))
    return rng, fps, objs, rank, pool


@pytest.mark.parametrize("seed", range(8))
def test_engine_matches_naive_scan(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(30, 60)), int(rng.integers(40, 80))
    floor = None
    if seed % 2:
        floor = np.ones((rows, cols), bool)
        floor[:, cols // 2 : cols // 2 + 2] = False  # a divider
        floor[: rows // 4, : cols // 5] = False  # an odd corner
    tray = Tray(float(cols), float(rows), 1.0, float(rng.integers(0, 3)), floor=floor)
    fp = Footprint("blob", random_blob(rng, int(rng.integers(8, 16))), float(rng.uniform(0.7, 1.3)), 10.0)
    hand = Hand("t", 6.0, 3.0, 100.0) if seed % 3 else None
    fingers = hand.grasp(fp)[1] if hand else None
    kernels = [rasterise(fp, yaw, 1.0, gap_mm=float(seed % 3), fingers_mm=fingers) for yaw in (0.0, 37.0, 90.0)]
    eng = FeasibilityEngine(tray, pad_for(kernels))
    occ = rng.random((rows, cols)) < rng.uniform(0.002, 0.02)
    eng.set_state(occ)
    for k in kernels:
        fast = eng.feasible(k)
        slow = naive_feasible(eng, k)
        assert fast.ok.shape == slow.shape
        assert np.array_equal(fast.ok, slow), f"seed {seed}, yaw {k.yaw_deg}"
    # with an execution order that differs from the building order: earlier objects and later fingers
    earlier = occ & (rng.random((rows, cols)) < 0.5)
    later = np.zeros(eng.grid_shape, bool)
    later[eng.pad + rows // 3 : eng.pad + rows // 2, eng.pad + 5 : eng.pad + 12] = True
    eng.set_state(occ, earlier=earlier, later_fingers=later)
    for k in kernels:
        assert np.array_equal(eng.feasible(k).ok, naive_feasible(eng, k))


def test_sixty_percent_full_tray_one_query() -> None:
    """The benchmark situation at test size: a 60%-full 370x290 tray, one footprint, one yaw, exact."""
    rng = np.random.default_rng(7)
    tray = Tray()
    occ = np.zeros(tray.shape, bool)
    while occ.mean() < 0.6:
        r, c = rng.integers(0, tray.shape[0]), rng.integers(0, tray.shape[1])
        occ[max(0, r - 12) : r + 12, max(0, c - 12) : c + 12] = True
    fp = Footprint("d", random_blob(rng, 30), 1.0, 5.0)
    k = rasterise(fp, 15.0, 1.0)
    eng = FeasibilityEngine(tray, pad_for([k]))
    eng.set_state(occ)
    fast = eng.feasible(k)
    # spot-check against the definition: every feasible position and a sample of infeasible ones
    rr, cc = np.nonzero(fast.ok)
    for r, c in zip(rr[:200], cc[:200]):
        assert eng.fits_at(k, r + fast.r_off, c + fast.c_off)
    rr, cc = np.nonzero(~fast.ok)
    pick = rng.choice(rr.size, size=min(500, rr.size), replace=False)
    for r, c in zip(rr[pick], cc[pick]):
        assert not eng.fits_at(k, r + fast.r_off, c + fast.c_off)
    assert fast.ok.any() and (~fast.ok).any()


def test_kernel_contains_every_centre_sampled_cell() -> None:
    """The rasteriser is conservative: it never drops a cell whose centre lies on the footprint."""
    from traypack.pack.raster import sample_footprint

    rng = np.random.default_rng(3)
    for _ in range(10):
        fp = Footprint("b", random_blob(rng, 25), float(rng.uniform(0.5, 2.0)), 1.0)
        yaw = float(rng.uniform(0, 360))
        k = rasterise(fp, yaw, 1.0)
        kh, kw = k.shape
        exact = sample_footprint(fp, yaw, 1.0, ((np.arange(kw) + 0.5 - k.cx))[None], (-(np.arange(kh) + 0.5 - k.cy))[:, None], eps=0)
        assert not (exact & ~k.core).any()
        assert k.core.sum() <= exact.sum() * 1.1 + 10


@pytest.mark.parametrize("seed", range(4))
def test_cropped_engine_agrees_with_full_tray(seed: int) -> None:
    """A crop toward x = 0 answers exactly the positions whose kernel lies inside it."""
    rng = np.random.default_rng(100 + seed)
    tray = Tray(120.0, 70.0, 1.0, 1.0)
    fp = Footprint("blob", random_blob(rng, 14), 1.0, 10.0)
    kernels = [rasterise(fp, yaw, 1.0, gap_mm=1.0) for yaw in (0.0, 50.0)]
    full = FeasibilityEngine(tray, pad_for(kernels))
    crop = FeasibilityEngine(tray, pad_for(kernels), cols=60)
    occ = rng.random(tray.shape) < 0.01
    full.set_state(occ)
    crop.set_state(occ)
    for k in kernels:
        a, b = full.feasible(k), crop.feasible(k)
        assert (a.r_off, a.c_off) == (b.r_off, b.c_off)
        assert np.array_equal(a.ok[:, : b.ok.shape[1]], b.ok)
        assert b.ok.shape[1] == 60 - k.shape[1] - b.c_off + 1
        assert np.array_equal(b.ok, naive_feasible(crop, k))


def test_nothing_executed_earlier_leaves_the_fingers_free() -> None:
    """Building out of execution order with no object executed earlier: only the body is tested, the fingers may
    stand on objects executed later (they are not there yet), and the answer still equals the AND scan."""
    rng = np.random.default_rng(11)
    tray = Tray(80.0, 50.0, 1.0, 1.0)
    fp = Footprint("blob", random_blob(rng, 12), 1.0, 10.0)
    fingers = Hand("t", 6.0, 4.0, 100.0).grasp(fp)[1]
    kernels = [rasterise(fp, yaw, 1.0, gap_mm=1.0, fingers_mm=fingers) for yaw in (0.0, 30.0)]
    eng = FeasibilityEngine(tray, pad_for(kernels))
    occ = rng.random(tray.shape) < 0.01
    eng.set_state(occ, earlier=np.zeros(tray.shape, bool))
    for k in kernels:
        with_empty = eng.feasible(k).ok
        assert np.array_equal(with_empty, naive_feasible(eng, k))
    eng.set_state(occ)  # everything executed earlier: the fingers must avoid it all
    assert sum(eng.feasible(k).ok.sum() for k in kernels) < sum(
        FeasibilityEngine(tray, pad_for(kernels)).feasible(k).ok.sum() for k in kernels)
