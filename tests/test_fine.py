"""The two-level search (traypack/pack/fine.py): pooled kernels cover the tray grid's kernels, the slide keeps
plans feasible and ends where no object can move left, and `--search-resolution` plans are valid on the tray's
grid, deterministic and no longer than the search grid's own layout."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import disc_mask, rect_mask
from tests.test_planner import footprint_sets, no_timing
from traypack.db import MaskDB
from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack import Hand, PackSettings, Tray
from traypack.pack.feasibility import FeasibilityEngine, direct_ok, exact_ok
from traypack.pack.fine import coarse_tray, right_edge, search_factor, shorten, slide, to_fine
from traypack.pack.kernels import pad_for
from traypack.pack.layout import Layout, Placed
from traypack.pack.optimise import optimise
from traypack.pack.raster import rasterise
from traypack.pack.search.config import SearchConfig
from traypack.pack.search.terminator import Terminator
from traypack.pack.strategies import contact_ring
from traypack.pack.validate import check_plan

HAND = Hand("t", 20.0, 8.0, 80.0)
SLIDE_COLS, SLIDE_ROWS = SearchConfig().slide_cols, SearchConfig().slide_rows


def work(units: float) -> Terminator:
    """A terminator of ``units`` of work and no wall-clock cap."""
    return Terminator(units, math.inf, 1.0)


def blocks(a: np.ndarray, k: int) -> np.ndarray:
    """Each cell of ``a`` as k x k cells."""
    return np.kron(a.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)


@given(kind=st.sampled_from(["rect", "disc", "L"]), a=st.integers(5, 40), b=st.integers(5, 40),
       mpp=st.sampled_from([0.5, 0.7, 1.0, 1.5]), res=st.sampled_from([0.5, 1.0]), k=st.integers(2, 4),
       yaw=st.sampled_from([0.0, 15.0, 90.0, 137.5, 180.0, 300.0]), gap=st.sampled_from([0.0, 2.0]),
       hand=st.booleans(), offset=st.sampled_from([None, (0.5, 0.0), (0.25, 0.75)]))
@settings(max_examples=60, deadline=None)
def test_pooled_kernel_covers_the_fine_kernel_at_the_same_pose(kind, a, b, mpp, res, k, yaw, gap, hand, offset):
    m = disc_mask(a) if kind == "disc" else rect_mask(a, b)
    if kind == "L":
        m[: m.shape[0] // 2, : m.shape[1] // 2] = False
    fp = Footprint("o", m, mpp, 10.0)
    fingers = HAND.grasp(fp)[1] if hand else None
    kc = rasterise(fp, yaw, res * k, gap, fingers_mm=fingers, offset=offset, pool=k)
    kf = kc.fine
    assert kf is not None and kf.shape == (kc.shape[0] * k, kc.shape[1] * k)
    assert (kf.cx, kf.cy) == pytest.approx((kc.cx * k, kc.cy * k), abs=1e-9)  # the same pose
    for part in ("core", "body", "hit"):
        assert not (getattr(kf, part) & ~blocks(getattr(kc, part), k)).any(), part
        # pooled with any: every coarse cell holds a fine cell
        assert (getattr(kf, part).reshape(kc.shape[0], k, kc.shape[1], k).any(axis=(1, 3)) == getattr(kc, part)).all()
    if kf.fingers is not None:
        assert not (kf.fingers & ~blocks(kc.fingers, k)).any()
    # empty cells all around, as the plain kernels have: the contact ring of the Compact score is whole
    assert contact_ring(kc.core).sum() == contact_ring(np.pad(kc.core, 1)).sum()
    # the fine kernel is the footprint rasterised on the fine grid: the same cells as a direct rasterisation
    if offset is None:
        direct = rasterise(fp, yaw, res, gap, fingers_mm=fingers)
        assert int(kf.core.sum()) == int(direct.core.sum()) and int(kf.hit.sum()) == int(direct.hit.sum())


def test_coarse_tray_pools_floor_and_occupancy() -> None:
    floor = np.ones((30, 50), bool)
    floor[7, 11] = False  # one fine cell off the floor takes its whole search cell
    occ = np.zeros((30, 50), bool)
    occ[20, 33] = True  # one occupied fine cell occupies its search cell
    t = Tray(50.0, 30.0, 1.0, 2.0, floor=floor, occupied=occ)
    c = coarse_tray(t, 4)
    assert c.shape == (7, 12) and c.mm_per_px == 4.0 and c.fine_factor == 4
    assert c.floor is not None and c.occupied is not None
    assert not c.floor[1, 2] and c.floor.sum() == 7 * 12 - 1
    assert c.occupied[5, 8] and c.occupied.sum() == 1
    # a search cell is usable only where all its tray cells are (margin included)
    assert not (blocks(c.usable(), 4) & ~t.usable()[:28, :48]).any()
    assert search_factor(None, 1.0) == 1 and search_factor(3.0, 1.5) == 2
    with pytest.raises(BadInput, match="whole multiple"):
        search_factor(2.5, 1.0)


def random_boxes(rng: np.random.Generator, n: int) -> list[Footprint]:
    """``n`` rectangles of 8-29 x 8-29 cells at 1 mm per cell."""
    return [Footprint(f"o{i}", rect_mask(int(rng.integers(8, 30)), int(rng.integers(8, 30))), 1.0, 1.0)
            for i in range(n)]


def random_layout(rng: np.random.Generator, tray: Tray, fps: list[Footprint], k: int, gap: float,
                  hand: Hand | None) -> tuple[Layout, FeasibilityEngine, list[int]]:
    """Objects dropped one by one at random feasible search-grid cells (in execution order = list order),
    mapped to the tray grid: a feasible tray-grid layout with air around the objects."""
    ct = coarse_tray(tray, k)
    kern = [rasterise(fp, float(rng.choice([0.0, 30.0, 90.0])), ct.mm_per_px, gap,
                      fingers_mm=hand.grasp(fp)[1] if hand else None, pool=k) for fp in fps]
    pad_c = pad_for(kern)
    eng_c = FeasibilityEngine(ct, pad_c)
    objects = eng_c.padded(ct.occupied_grid())
    lay = Layout()
    cells: list[Placed | None] = []
    for kc in kern:
        eng_c.set_state(objects)
        ok = eng_c.feasible(kc)
        rr, cc = np.nonzero(ok.ok)
        if rr.size == 0:
            cells.append(None)
            continue
        j = int(rng.integers(rr.size))
        v = Placed(kc, int(rr[j]) + ok.r_off, int(cc[j]) + ok.c_off)
        cells.append(v)
        objects[v.window] |= kc.core
    lay = Layout(cells)
    pad = pad_for([v.kernel.fine for _, v in lay.placed()])
    fine = to_fine(lay, pad_c, k, pad)
    eng = FeasibilityEngine(tray, pad)
    for v, w in zip(lay, fine):  # the same poses on both grids
        if v is not None:
            assert eng.pose_mm(w.kernel, w.r0, w.c0) == pytest.approx(eng_c.pose_mm(v.kernel, v.r0, v.c0), abs=1e-9)
    return fine, eng, list(range(len(fps)))


@pytest.mark.parametrize("seed", range(6))
def test_slide_keeps_feasibility_and_ends_where_nothing_moves_left(seed) -> None:
    rng = np.random.default_rng(seed)
    hand = HAND if seed % 2 else None
    gap = 2.0 if seed % 3 == 0 else 0.0
    fps = [Footprint(f"o{i}", rect_mask(int(rng.integers(8, 30)), int(rng.integers(8, 30))) if i % 2 else
                     disc_mask(int(rng.integers(8, 26))), 1.0, float(i + 1)) for i in range(5)]
    occ = np.zeros((60, 120), bool)
    occ[:10, 60:75] = True
    tray = Tray(120.0, 60.0, 1.0, 1.0, occupied=occ)
    k = 3
    lay, eng, order = random_layout(rng, tray, fps, k, gap, hand)
    assert direct_ok(eng, lay, order) and exact_ok(eng, lay, order)
    rank = {i: n for n, i in enumerate(order)}
    out, moves = slide(eng, lay, rank, k)
    assert direct_ok(eng, out, order) and exact_ok(eng, out, order)
    assert moves > 0  # random drops leave room
    for i, v in out.placed():
        kern, r0, c0 = v.kernel, v.r0, v.c0
        assert c0 <= lay.placement(i).c0  # only ever to the left
        # brute force: no position within the window with a smaller column is feasible
        for r in range(r0 - SLIDE_ROWS * k, r0 + SLIDE_ROWS * k + 1):
            for c in range(c0 - SLIDE_COLS * k, c0):
                trial = out.copy()
                trial[i] = Placed(kern, r, c)
                assert not direct_ok(eng, trial, order), (i, r, c)


def test_shorten_keeps_feasibility_kernels_and_never_lengthens() -> None:
    """From slid random layouts (with and without the hand, gaps and a pre-occupied corner): the result is
    feasible in execution order, each object keeps its kernel, the used length never grows, the same rng seed
    gives the same layout, and some layouts the slide left do get shorter (objects moving together)."""
    shorter = 0
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        hand = HAND if seed % 2 else None
        gap = 2.0 if seed % 3 == 0 else 0.0
        fps = [Footprint(f"o{i}", rect_mask(int(rng.integers(8, 30)), int(rng.integers(8, 30))) if i % 2 else
                         disc_mask(int(rng.integers(8, 26))), 1.0, float(i + 1)) for i in range(6)]
        occ = np.zeros((60, 120), bool)
        occ[:8, :12] = True
        tray = Tray(120.0, 60.0, 1.0, 1.0, occupied=occ)
        k = 3
        lay, eng, order = random_layout(rng, tray, fps, k, gap, hand)
        rank = {i: n for n, i in enumerate(order)}
        slid, _ = slide(eng, lay, rank, k)
        terms = [work(2.0e6) for _ in range(2)]
        outs = [shorten(eng, slid, rank, order, k, t, np.random.default_rng(seed)) for t in terms]
        out, attempts, done = outs[0]
        assert outs[1] == outs[0]  # deterministic per rng seed
        assert terms[0].stopped_by == "work" and attempts >= done >= 0
        assert direct_ok(eng, out, order) and exact_ok(eng, out, order)
        assert all((a is None) == (b is None) and (a is None or a.kernel is b.kernel) for a, b in zip(slid, out))
        assert right_edge(out) <= right_edge(slid)
        assert (right_edge(out) < right_edge(slid)) == (done > 0)
        shorter += done > 0
    assert shorter >= 6, shorter


def test_shorten_stops_on_work_and_clock() -> None:
    rng = np.random.default_rng(5)
    lay, eng, order = random_layout(rng, Tray(120.0, 60.0, 1.0), random_boxes(rng, 5), 2, 0.0, None)
    rank = {i: n for n, i in enumerate(order)}
    none = work(0.0)
    assert shorten(eng, lay, rank, order, 2, none, np.random.default_rng(0)) == (lay, 0, 0)
    assert none.stopped_by == "work"
    late = work(1.0e9)
    late.deadline = 0.0  # long past
    out, attempts, done = shorten(eng, lay, rank, order, 2, late, np.random.default_rng(0))
    assert out == lay and done == 0 and late.stopped_by == "clock"


def test_direct_check_agrees_with_the_exact_check() -> None:
    rng = np.random.default_rng(7)
    lay, eng, order = random_layout(rng, Tray(90.0, 50.0, 1.0), random_boxes(rng, 4), 2, 2.0, HAND)
    seen = set()
    for _ in range(60):
        trial = lay.copy()
        i = int(rng.integers(len(trial)))
        v = trial[i]
        if v is None:
            continue
        trial[i] = v.at(v.r0 + int(rng.integers(-6, 7)), v.c0 + int(rng.integers(-6, 7)))
        a = direct_ok(eng, trial, order)
        assert a == exact_ok(eng, trial, order)
        seen.add(a)
    assert seen == {True, False}


@given(fps=footprint_sets(), length=st.integers(60, 160), width=st.integers(50, 120),
       k=st.sampled_from([2, 3]), gap=st.sampled_from([0.0, 2.0]), margin=st.sampled_from([0.0, 3.0]),
       hand=st.sampled_from([None, HAND]), preoccupied=st.booleans(), seed=st.integers(0, 3))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_two_level_plans_are_valid_on_the_tray_grid(fps, length, width, k, gap, margin, hand, preoccupied, seed):
    tray = Tray(float(length), float(width), 1.0, margin)
    if preoccupied:
        occ = np.zeros(tray.shape, bool)
        occ[: tray.shape[0] // 3, : tray.shape[1] // 4] = True
        tray = Tray(float(length), float(width), 1.0, margin, occupied=occ)
    s = PackSettings(gap_mm=gap, rotations=4, hand=hand, search_res_mm=float(k))
    plan = optimise(fps, tray, s, time_budget_s=0.05, seed=seed, wall_cap_s=math.inf)
    v = check_plan(plan, fps, tray, hand=hand, gap_mm=gap)
    assert v.ok, v.problems
    opt = plan.settings["optimiser"]
    assert "fallback" not in opt
    assert opt["search_res_mm"] == float(k)
    assert plan.metrics["used_length_mm"] <= opt["search_used_length_mm"] + 1e-9
    heights = [p.height_mm for p in plan.placed]
    assert heights == sorted(heights)


def test_two_level_is_deterministic_and_tighter_than_its_search_grid() -> None:
    """Polygon-like shapes at 0.5 mm on a 0.5 mm tray, searched at 2 mm: the slide takes back the air the
    coarse kernels leave (the plan's used length below the search grid's), the same plan for the same seed."""
    rng = np.random.default_rng(3)
    fps = []
    for i in range(8):
        m = disc_mask(int(rng.integers(30, 70))) if i % 2 else rect_mask(int(rng.integers(30, 90)), int(rng.integers(30, 70)))
        fps.append(Footprint(f"o{i}", m, 0.5, 10.0))
    tray = Tray(200.0, 80.0, 0.5)
    s = PackSettings(gap_mm=0.0, rotations=4, hand=None, search_res_mm=2.0)
    a = optimise(fps, tray, s, time_budget_s=0.3, seed=1, wall_cap_s=math.inf)
    b = optimise(fps, tray, s, time_budget_s=0.3, seed=1, wall_cap_s=math.inf)
    assert no_timing(a) == no_timing(b)
    assert check_plan(a, fps, tray).ok
    opt = a.settings["optimiser"]
    assert opt["slide_moves"] > 0
    assert a.metrics["used_length_mm"] < opt["search_used_length_mm"]
    assert a.metrics["used_length_mm"] <= opt["slid_used_length_mm"] <= opt["mapped_used_length_mm"]
    assert opt["shorten_attempts"] >= opt["shorten_done"] >= 0
    assert a.tray["mm_per_px"] == 0.5 and "fine_factor" not in a.tray


def test_cli_search_resolution(tmp_path) -> None:
    from typer.testing import CliRunner

    from cli.main import app
    from traypack.plan import read_plan

    db = tmp_path / "m.sqlite"
    with MaskDB.create(db) as d:
        for i in range(4):
            d.add(Footprint(f"b{i}", rect_mask(60 + 14 * i, 50 + 8 * i), 0.5, 10.0 + i))
    runner = CliRunner()

    def pack(*extra: str, out: str = "p.json"):
        return runner.invoke(app, ["pack", "--db", str(db), "b0", "b1", "b2", "b3", "--tray", "160x100",
                                   "--resolution", "0.5", "--hand", "none", "--out", str(tmp_path / out), *extra])

    r = pack("--search-resolution", "1.5", "--time-budget", "0.2", "--wall-cap", "inf", out="a.json")
    assert r.exit_code == 0, r.output
    p = read_plan(tmp_path / "a.json")
    assert p.settings["search_res_mm"] == 1.5 and p.settings["optimiser"]["search_res_mm"] == 1.5
    with MaskDB.open(db) as d:
        fps = d.footprints(["b0", "b1", "b2", "b3"])
    assert check_plan(p, fps, Tray(160.0, 100.0, 0.5), gap_mm=2.0).ok
    for args, needle in ((["--search-resolution", "1.2"], "whole multiple"),
                         (["--search-resolution", "0"], "search-resolution"),
                         (["--search-resolution", "-1"], "search-resolution")):
        r = pack(*args, out="bad.json")
        lines = [ln for ln in r.output.strip().splitlines() if ln]
        assert r.exit_code == 2 and len(lines) == 1 and needle in lines[0], r.output
        assert not (tmp_path / "bad.json").exists()
