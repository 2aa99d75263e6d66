"""The raster separator: its overlap is zero exactly when the exact engine accepts the pair, a separation that
reports success leaves a layout the exact engine accepts in execution order, shrink and disrupt stay in range."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import disc_mask, rect_mask
from traypack.footprint import Footprint
from traypack.pack.feasibility import FeasibilityEngine, exact_ok
from traypack.pack.hand import Hand
from traypack.pack.kernels import build_kernels, pad_for
from traypack.pack.layout import Layout, Placed
from traypack.pack.raster import yaws
from traypack.pack.separator import BIG, Separator, SeparatorConfig, depth_weights
from traypack.pack.settings import PackSettings
from traypack.pack.tray import Tray

HAND = Hand("t", 20.0, 8.0, 80.0)


def _objects(hand: Hand | None, gap: float, tray: Tray) -> list:
    fps = [Footprint("box", rect_mask(40, 26), 1.0, 10.0), Footprint("disc", disc_mask(30), 1.0, 20.0),
           Footprint("slab", rect_mask(56, 14), 1.0, 30.0), Footprint("cube", rect_mask(22, 22), 1.0, 40.0)]
    el = rect_mask(34, 34)
    el[:17, :17] = False
    fps.append(Footprint("ell", el, 1.0, 50.0))
    s = PackSettings(hand=hand, gap_mm=gap, rotations=8)
    return [build_kernels(fp, tray, s, yaws(8)) for fp in fps]


def _separator(hand: Hand | None, gap: float, tray: Tray | None = None):
    tray = tray or Tray(160.0, 120.0)
    objs = _objects(hand, gap, tray)
    pad = pad_for([k for o in objs for k in o.kernels])
    eng = FeasibilityEngine(tray, pad)
    base = eng.padded(tray.occupied_grid())
    rank = {i: i for i in range(len(objs))}  # execution order = index order (heights ascend)
    spent: list[float] = []
    sep = Separator(eng, base, [o.kernels for o in objs], rank, list(range(len(objs))), spent.append)
    return sep, eng, objs, spent


def test_depth_weights() -> None:
    core = np.zeros((15, 21), bool)
    core[2:13, 3:20] = True
    w = depth_weights(core)
    assert w.dtype == np.float32 and w.shape == core.shape
    assert np.all(w[~core] == 0.0)
    assert np.all(w[core] >= 1.0) and float(w.max()) <= SeparatorConfig().depth_cap
    assert w[2, 10] == 1.0 and w[7, 3] == 1.0  # outline cells weigh 1
    assert w[7, 11] > w[4, 11] > w[2, 11]  # deeper cells weigh more


@pytest.mark.parametrize("hand,gap", [(None, 0.0), (None, 2.0), (HAND, 0.0), (HAND, 2.0)])
def test_pair_overlap_is_zero_exactly_when_the_exact_engine_accepts(hand, gap) -> None:
    sep, eng, objs, _ = _separator(hand, gap)
    rng = np.random.default_rng(int(gap) + (0 if hand is None else 10))
    zero = nonzero = 0
    for _ in range(300):
        i, j = sorted(int(x) for x in rng.choice(len(objs), size=2, replace=False))
        ki = objs[i].kernels[int(rng.integers(len(objs[i].kernels)))]
        kj = objs[j].kernels[int(rng.integers(len(objs[j].kernels)))]
        vi = sep.clamp(Placed(ki, int(rng.integers(0, 80)), int(rng.integers(0, 110))))
        vj = sep.clamp(Placed(kj, vi.r0 + int(rng.integers(-40, 41)), vi.c0 + int(rng.integers(-50, 51))))
        lay = Layout.empty(len(objs))
        lay[i], lay[j] = vi, vj
        o = sep.pair(lay, i, j)
        ok = exact_ok(eng, Layout([vi, vj]), [0, 1])  # i executes before j
        assert (o == 0.0) == ok, (i, j, vi, vj, o)
        zero += ok
        nonzero += not ok
    assert zero > 20 and nonzero > 20  # both cases were exercised


@pytest.mark.parametrize("hand,gap", [(None, 0.0), (None, 2.0), (HAND, 2.0)])
def test_successful_separation_is_feasible_in_execution_order(hand, gap) -> None:
    sep, eng, objs, spent = _separator(hand, gap)
    p = eng.pad
    # every object piled near the origin corner: heavy overlaps
    lay = Layout(sep.clamp(Placed(o.kernels[0], p + 10 + 3 * i, p + 5 + 4 * i)) for i, o in enumerate(objs))
    assert sep.losses(lay)[2] > 0
    limit = p + 150
    rng = np.random.default_rng(0)
    res, ok = sep.separate(lay, limit, rng, lambda: False, strikes=4, no_improve=20)
    assert ok
    assert sep.losses(res)[2] == 0
    assert all(v.right <= limit for v in res)
    assert exact_ok(eng, res, list(range(len(objs))))  # execution order = index order
    assert spent and sum(spent) > 0  # the work of every transform was charged


def test_shrink_and_disrupt_stay_in_range() -> None:
    sep, eng, objs, _ = _separator(None, 0.0)
    p = eng.pad
    lay = Layout(sep.clamp(Placed(o.kernels[0], p + 20 * (i % 2) + 5, p + 30 * i)) for i, o in enumerate(objs))
    right = max(v.right for v in lay)
    rng = np.random.default_rng(3)
    for _ in range(20):
        limit = right - int(rng.integers(1, 20))
        out = sep.shrink(lay, limit, rng)
        assert all(v.right <= limit for v in out)
        for a, b in zip(lay, out):
            assert b.kernel is a.kernel and b.r0 == a.r0 and b.c0 <= a.c0  # only moved left
            r_lo, r_hi, c_lo, c_hi = eng.valid_range(a.kernel)
            assert c_lo <= b.c0 < c_hi
        d = sep.disrupt(lay, rng)
        moved = [i for i, (a, b) in enumerate(zip(lay, d)) if a != b]
        assert len(moved) <= 2
        for v in d:
            r_lo, r_hi, c_lo, c_hi = eng.valid_range(v.kernel)
            assert r_lo <= v.r0 < r_hi and c_lo <= v.c0 < c_hi


def _brute_score(sep: Separator, lay, i: int, k, r0: int, c0: int) -> float:
    """The weighted overlap a move of object ``i`` minimises, summed cell by cell (no transforms), plus the
    separator's tie-breaks: earlier (or, without fingers, all) objects' depth weights under i's hit, later
    objects' hits on i's depth weights, pre-occupied cells at BIG."""
    kh, kw = k.shape
    cost = float(BIG) * float(np.count_nonzero(sep.base[r0 : r0 + kh, c0 : c0 + kw] & k.hit))
    if not sep.eng.tray.walls_are_box:  # a floor image: its unusable cells under the core
        cost += float(BIG) * float(np.count_nonzero(sep.eng.walls[r0 : r0 + kh, c0 : c0 + kw] & k.core))
    for j in sep.placeable:
        if j == i:
            continue
        kj, rj, cj = lay[j].kernel, lay[j].r0, lay[j].c0
        g = np.zeros(sep.eng.grid_shape, np.float32)
        w = sep.w.get((min(i, j), max(i, j)), 1.0)
        if sep.symmetric or sep.rank[j] < sep.rank[i]:
            g[rj : rj + kj.shape[0], cj : cj + kj.shape[1]] = sep.depth(kj)
            cost += w * float(g[r0 : r0 + kh, c0 : c0 + kw][k.hit].sum())
        else:
            g[rj : rj + kj.shape[0], cj : cj + kj.shape[1]] = kj.hit
            cost += w * float((g[r0 : r0 + kh, c0 : c0 + kw] * sep.depth(k)).sum())
    cost = 0.0 if cost < 0.5 else cost
    return cost + SeparatorConfig().left_bias * (c0 + k.bbox[1]) - 1e-6 * (r0 + k.bbox[3])


def _notched_tray() -> Tray:
    """160 x 120 mm with a divider across part of the floor and a pre-occupied block (1 mm cells)."""
    floor = np.ones((120, 160), dtype=bool)
    floor[40:46, 20:90] = False
    occ = np.zeros((120, 160), dtype=bool)
    occ[5:25, 30:50] = True
    return Tray(160.0, 120.0, floor=floor, occupied=occ)


@pytest.mark.parametrize("hand,gap,notched", [(None, 0.0, False), (HAND, 2.0, False), (None, 0.0, True)])
def test_local_move_is_the_best_position_in_its_window(hand, gap, notched) -> None:
    sep, eng, objs, spent = _separator(hand, gap, _notched_tray() if notched else None)
    sep.yaw_samples = 0  # the current kernel only, so the brute force sees the same candidates
    p = eng.pad
    rng = np.random.default_rng(5)
    overlapping = 0
    for trial in range(10):
        # piled in a corner, so every window holds overlaps
        lay = Layout(sep.clamp(Placed(o.kernels[int(rng.integers(len(o.kernels)))], p + int(rng.integers(0, 30)),
                                      p + int(rng.integers(0, 40)))) for o in objs)
        i = trial % len(objs)
        sep.w = {(min(i, j), max(i, j)): 1.0 + 0.7 * j for j in range(len(objs)) if j != i}  # guided-search weights
        k, r0, c0 = lay[i].kernel, lay[i].r0, lay[i].c0
        limit = p + 140
        radius = 6
        n0 = len(spent)
        moved = sep.move_local(lay, i, limit, rng, radius)
        k2, r2, c2 = moved.kernel, moved.r0, moved.c0
        assert k2 is k and len(spent) > n0
        assert abs(r2 - r0) <= radius and abs(c2 - c0) <= radius and c2 + k.bbox[1] <= limit
        r_lo, r_hi, c_lo, c_hi = eng.valid_range(k)
        window = [(r, c) for r in range(max(r_lo, r0 - radius), min(r_hi, r0 + radius + 1))
                  for c in range(max(c_lo, c0 - radius), min(c_hi, c0 + radius + 1)) if c + k.bbox[1] <= limit]
        best = min(_brute_score(sep, lay, i, k, r, c) for r, c in window)
        overlapping += best > 0.5
        assert _brute_score(sep, lay, i, k, r2, c2) == pytest.approx(best, abs=1e-3)
        # a window over the whole grid finds what the global (DFT) move finds
        g = sep.move(lay, i, limit, rng)
        loc = sep.move_local(lay, i, limit, rng, 10**6)
        assert _brute_score(sep, lay, i, loc.kernel, loc.r0, loc.c0) == \
            pytest.approx(_brute_score(sep, lay, i, g.kernel, g.r0, g.c0), abs=1e-3)
    assert overlapping >= 3  # windows where no position is free were part of it


@pytest.mark.parametrize("hand", [None, HAND])
def test_losses_after_moves_equal_a_fresh_separators(hand) -> None:
    """The losses reuse each pair's last overlap while neither object moved: after every move (some objects
    staying put, one changing kernel or cell) they must equal those of a separator that computes all afresh."""
    tray = Tray(160.0, 120.0)
    sep, eng, objs, _ = _separator(hand, 2.0, tray)
    p = eng.pad
    rng = np.random.default_rng(5)
    lay = Layout(sep.clamp(Placed(o.kernels[0], p + 10 + 3 * i, p + 5 + 4 * i)) for i, o in enumerate(objs))
    for step in range(40):
        i = int(rng.integers(len(objs)))
        k = objs[i].kernels[int(rng.integers(len(objs[i].kernels)))]
        lay[i] = sep.clamp(Placed(k, lay[i].r0 + int(rng.integers(-6, 7)), lay[i].c0 + int(rng.integers(-6, 7))))
        sep.w = {key: 1.0 + 0.5 * (step % 3) for key in sep.losses(lay)[1]}  # weights as a separation grows them
        fresh, _, _, _ = _separator(hand, 2.0, tray)
        fresh.w = dict(sep.w)
        assert sep.losses(lay) == fresh.losses(lay)


def test_a_separation_starts_from_the_last_ones_weights_times_keep_w() -> None:
    """A failed separation leaves grown pair weights; the next separation of the same separator starts from them
    times keep_w (those falling to 1 dropped), and a feasible layout leaves them as they start."""
    sep, eng, objs, _ = _separator(None, 0.0)
    p = eng.pad
    lay = Layout(sep.clamp(Placed(o.kernels[0], p + 10 + 3 * i, p + 5 + 4 * i)) for i, o in enumerate(objs))
    rounds = iter(range(60))
    # a limit too short for the objects' area: the separation cannot succeed; stopped after 60 checks
    _, ok = sep.separate(lay, p + 40, np.random.default_rng(1), lambda: next(rounds, None) is None)
    assert not ok
    grown = dict(sep.w)
    assert grown and max(grown.values()) > 1.0 / SeparatorConfig().keep_w
    other, _, _, _ = _separator(None, 0.0)
    apart, ok = other.separate(lay, p + 150, np.random.default_rng(0), lambda: False)
    assert ok and sep.losses(apart)[2] == 0
    res, ok = sep.separate(apart, p + 400, np.random.default_rng(2), lambda: False)
    assert ok and res == apart
    keep = SeparatorConfig().keep_w
    assert sep.w == {key: w * keep for key, w in grown.items() if w * keep > 1.0}
