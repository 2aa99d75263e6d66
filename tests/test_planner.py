"""Planner behaviour: validity (checked independently), determinism, strategies, experiment I."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import disc_mask, rect_mask
from traypack.db import MaskDB
from traypack.footprint import Footprint
from traypack.pack import HSR, Hand, PackSettings, Tray, plan_objects
from traypack.pack.validate import check_plan, footprint_cells
from traypack.plan import Plan, dumps_plan

SEVEN = ["007_tuna_fish_can", "061_foam_brick", "010_potted_meat_can", "005_tomato_soup_can",
         "006_mustard_bottle", "025_mug", "003_cracker_box"]


def no_timing(plan: Plan) -> str:
    plan.timing_ms = {}
    return dumps_plan(plan)


@st.composite
def footprint_sets(draw):
    n = draw(st.integers(1, 6))
    fps = []
    for i in range(n):
        kind = draw(st.sampled_from(["rect", "disc", "L"]))
        a, b = draw(st.integers(6, 60)), draw(st.integers(6, 60))
        if kind == "rect":
            m = rect_mask(a, b)
        elif kind == "disc":
            m = disc_mask(a)
        else:
            m = rect_mask(a, b)
            m[: m.shape[0] // 2, : m.shape[1] // 2] = False
            if not m.any():
                m = rect_mask(a, b)
        fps.append(Footprint(f"o{i}", m, draw(st.sampled_from([0.5, 1.0, 1.5])), draw(st.floats(5, 200))))
    return fps


@given(
    fps=footprint_sets(),
    length=st.integers(60, 200), width=st.integers(50, 150),
    res=st.sampled_from([1.0, 2.0]), margin=st.sampled_from([0.0, 3.0]),
    strategy=st.sampled_from(["compact", "bottom-left", "first-fit"]),
    gap=st.sampled_from([0.0, 2.0]), rotations=st.sampled_from([1, 4, 12]),
    hand=st.sampled_from([None, Hand("t", 20.0, 8.0, 80.0)]),
    preoccupied=st.booleans(),
)
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_plans_are_valid_and_deterministic(fps, length, width, res, margin, strategy, gap, rotations, hand, preoccupied):
    tray = Tray(float(length), float(width), res, margin)
    if preoccupied:
        occ = np.zeros(tray.shape, bool)
        occ[: tray.shape[0] // 3, : tray.shape[1] // 4] = True
        tray = Tray(float(length), float(width), res, margin, occupied=occ)
    s = PackSettings(strategy=strategy, gap_mm=gap, rotations=rotations, hand=hand)
    plan = plan_objects(fps, tray, s)
    v = check_plan(plan, fps, tray, hand=hand, gap_mm=gap)
    assert v.ok, v.problems
    assert plan.metrics["placed"] == len(plan.placed)
    steps = [p.step for p in plan.placed]
    assert steps == list(range(len(steps)))
    heights = [p.height_mm for p in plan.placed]
    assert heights == sorted(heights)  # lowest first
    assert no_timing(plan) == no_timing(plan_objects(fps, tray, s))


def test_unplaceable_objects_have_reasons() -> None:
    huge = Footprint("huge", rect_mask(500, 400), 1.0, 10.0)
    wide = Footprint("wide", rect_mask(200, 150), 1.0, 10.0)  # narrowest 150 mm > HSR's 137 mm
    ok = Footprint("ok", rect_mask(50, 40), 1.0, 10.0)
    plan = plan_objects([huge, wide, ok], Tray(), PackSettings())
    by = {p.name: p for p in plan.placements}
    assert by["ok"].placed
    assert not by["huge"].placed and "larger than the tray" in by["huge"].reason
    assert not by["wide"].placed and "maximum opening" in by["wide"].reason
    assert plan.metrics["placed"] == 1 and plan.metrics["requested"] == 3


def test_pose_convention_matches_design() -> None:
    """(x, y, yaw) maps mask pixel centres exactly as DESIGN.md says: check an asymmetric L at 90 deg."""
    m = rect_mask(40, 20)
    m[2:12, 2:12] = False  # notch at the top-left of the mask (far edge, x low)
    fp = Footprint("L", m, 1.0, 10.0)
    tray = Tray(200.0, 150.0)
    plan = plan_objects([fp], tray, PackSettings(strategy="bottom-left", rotations=4, hand=None, gap_mm=0))
    p = plan.placed[0]
    cells = footprint_cells(fp, p.x_mm, p.y_mm, p.yaw_deg, tray)
    # forward-map every mask pixel centre with the DESIGN.md formula and check it lands in a marked cell
    cu, cv = fp.centroid_px
    ys, xs = np.nonzero(fp.mask)
    a = np.deg2rad(p.yaw_deg)
    d = np.stack([(xs + 0.5 - cu), -(ys + 0.5 - cv)], 1)
    pts = d @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]).T + [p.x_mm, p.y_mm]
    cols = np.floor(pts[:, 0]).astype(int)
    rows = np.floor(tray.width_mm - pts[:, 1]).astype(int)
    assert cells[rows, cols].mean() > 0.99
    # bottom-left puts the footprint against x = 0 and y = 0
    assert cols.min() == 0 and rows.max() == tray.shape[0] - 1


def test_finger_clearance_blocks_tight_neighbours() -> None:
    a = Footprint("low", rect_mask(60, 40), 1.0, 20.0)
    b = Footprint("high", rect_mask(60, 40), 1.0, 50.0)
    tray = Tray(140.0, 45.0)  # room for two boxes side by side along x, not for fingers between them
    no_hand = plan_objects([a, b], tray, PackSettings(hand=None, gap_mm=0))
    assert no_hand.metrics["placed"] == 2
    hand = Hand("h", 30.0, 15.0, 100.0)
    with_hand = plan_objects([a, b], tray, PackSettings(hand=hand, gap_mm=0))
    assert check_plan(with_hand, [a, b], tray, hand=hand).ok
    # fingers close across the 40 mm width (along y): they need 15 mm above and below, which the tray's
    # walls allow (fingers reach over the rim) -- so both still fit; make them close along x instead
    a2 = Footprint("low", rect_mask(40, 44), 1.0, 20.0)
    b2 = Footprint("high", rect_mask(40, 44), 1.0, 50.0)
    tray2 = Tray(85.0, 45.0)
    assert plan_objects([a2, b2], tray2, PackSettings(hand=None, gap_mm=0)).metrics["placed"] == 2
    p = plan_objects([a2, b2], tray2, PackSettings(hand=hand, gap_mm=0, rotations=1))
    assert p.metrics["placed"] == 1
    assert "finger" in p.unplaced[0].reason


def test_experiment_one_on_real_footprints(ycb_db) -> None:
    """Paper, experiment I: fixed-point deposition stores at most 6 of 7 (a 102 mm can gives 3 x 2 slots)."""
    names = ["002_master_chef_can", "007_tuna_fish_can", "061_foam_brick", "010_potted_meat_can",
             "005_tomato_soup_can", "006_mustard_bottle", "025_mug"]
    with MaskDB.open(ycb_db) as db:
        fps = db.footprints(names)
    tray = Tray()
    fixed = plan_objects(fps, tray, PackSettings(strategy="fixed-slots"))
    assert fixed.metrics["slots"] == 6
    assert fixed.metrics["placed"] <= 6
    assert fixed.metrics["collisions"] + fixed.metrics["falls"] >= 1
    bad = fixed.unplaced[0]
    assert "collision" in bad.reason and "slot 0" in bad.reason
    assert fixed.metrics["remaining_usable_ratio"] == 0.0
    default = plan_objects(fps, tray, PackSettings())
    assert default.metrics["placed"] == 7
    assert check_plan(default, fps, tray, hand=HSR, gap_mm=2.0).ok
    assert 0.3 < default.metrics["remaining_usable_ratio"]


def test_default_is_denser_than_baselines(ycb_db) -> None:
    with MaskDB.open(ycb_db) as db:
        fps = db.footprints(SEVEN)
    used = {s: plan_objects(fps, Tray(), PackSettings(strategy=s, hand=None)).metrics["used_length_mm"]
            for s in ("compact", "bottom-left", "first-fit")}
    assert used["compact"] < used["bottom-left"] < used["first-fit"]
    assert used["compact"] <= 200.0  # the foundation issue's density target, --hand none


def test_preoccupied_cells_are_avoided() -> None:
    tray0 = Tray(100.0, 60.0)
    occ = np.zeros(tray0.shape, bool)
    occ[:, :50] = True  # left half taken
    tray = Tray(100.0, 60.0, occupied=occ)
    fp = Footprint("b", rect_mask(40, 40), 1.0, 10.0)
    plan = plan_objects([fp], tray, PackSettings(hand=None, gap_mm=0))
    assert plan.placed and plan.placed[0].x_mm > 50 + 19
    assert check_plan(plan, [fp], tray).ok
    two = plan_objects([fp, fp], tray, PackSettings(hand=None, gap_mm=0))
    assert two.metrics["placed"] == 1


@pytest.mark.parametrize("res", [1.0, 2.0, 0.7])
def test_kernel_fingers_cover_the_checkers_finger_cells(res: float) -> None:
    """At any integer placement of any kernel (sub-cell variants included), the planner's finger raster holds
    every cell the independent checker counts as finger zone, so a plan the planner finds clear is clear."""
    from traypack.pack.raster import rasterise
    from traypack.pack.validate import footprint_finger_cells

    rng = np.random.default_rng(int(res * 10))
    tray = Tray(160.0, 120.0, res)
    hands = [Hand("t", 20.0, 8.0, 80.0), Hand("thin", 7.3, 3.1, 90.0)]
    for trial in range(40):
        w, h = int(rng.integers(6, 60)), int(rng.integers(6, 60))
        m = rect_mask(w, h) if trial % 3 else disc_mask(max(w, h))
        if trial % 4 == 1:
            m[: m.shape[0] // 2, : m.shape[1] // 2] = False
        fp = Footprint(f"o{trial}", m, float(rng.choice([0.5, 1.0, 1.5])), 10.0)
        hand = hands[trial % 2]
        fingers_mm = hand.grasp(fp)[1]
        if fingers_mm is None:
            continue
        yaw = float(rng.uniform(0, 360)) if trial % 2 else float(rng.choice([0.0, 90.0, 15.0]))
        off = None if trial % 5 else (float(rng.choice([0.0, 0.5])), float(rng.choice([0.0, 0.5])))
        k = rasterise(fp, yaw, res, 2.0, fingers_mm=fingers_mm, offset=off)
        kh, kw = k.shape
        rows, cols = tray.shape
        r0, c0 = int(rng.integers(0, max(1, rows - kh))), int(rng.integers(0, max(1, cols - kw)))
        grid = np.zeros((rows + 2 * kh, cols + 2 * kw), bool)
        grid[r0 + kh : r0 + 2 * kh, c0 + kw : c0 + 2 * kw] = k.fingers
        planner = grid[kh : kh + rows, kw : kw + cols]
        x_mm, y_mm = (c0 + k.cx) * res, tray.width_mm - (r0 + k.cy) * res
        checker = footprint_finger_cells(fp, hand, x_mm, y_mm, yaw, tray)
        assert checker.any() or not planner.any()
        assert not (checker & ~planner).any(), (trial, int((checker & ~planner).sum()))
        # and no more than ties on an edge: every extra cell touches the checker's zone
        import cv2

        near = cv2.dilate(checker.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        assert not (planner & ~near).any()
