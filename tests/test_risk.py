"""The placement-error model (traypack.pack.risk): every trial's verdict against an independent re-rasterising
check, common random numbers, its statistics, and its speed-independent behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import rect_mask
from tests.report_scenes import catalog_db, footprints
from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack import PackSettings, Tray, plan_objects
from traypack.pack.fields import footprint_field
from traypack.pack.risk import PlacementError, RiskModel, TrayGrid, plan_risk, wilson_upper
from traypack.pack.validate import footprint_cells
from traypack.plan import Placement, Plan


@pytest.fixture(scope="module")
def fps(tmp_path_factory: pytest.TempPathFactory) -> list[Footprint]:
    return footprints(catalog_db(tmp_path_factory.mktemp("cat")))


@pytest.fixture(scope="module")
def tight_plan(fps: list[Footprint]) -> Plan:
    plan = plan_objects(fps, Tray(), PackSettings(hand=None, gap_mm=2.0))
    assert plan.metrics["placed"] == 7
    return plan


def independent_flags(plan: Plan, fps: dict[str, Footprint], tray: Tray, dxy: np.ndarray, dyaw: np.ndarray,
                      trials: int) -> tuple[np.ndarray, np.ndarray]:
    """Collision / overhang per trial by re-rasterising every perturbed footprint on a padded copy of the tray
    grid with the plan checker's cell-centre rule (validate.footprint_cells): no fields, no screening."""
    pad = 60.0
    res = tray.mm_per_px
    big = Tray(tray.length_mm + 2 * pad, tray.width_mm + 2 * pad, res)
    p_cells = int(round(pad / res))
    usable = np.zeros(big.shape, bool)
    rows, cols = tray.shape
    usable[p_cells : p_cells + rows, p_cells : p_cells + cols] = tray.usable()
    coll, over = np.zeros(trials, bool), np.zeros(trials, bool)
    for t in range(trials):
        count = np.zeros(big.shape, np.int16)
        for i, p in enumerate(plan.placed):
            c = footprint_cells(fps[p.name], p.x_mm + dxy[t, i, 0] + pad, p.y_mm + dxy[t, i, 1] + pad,
                                p.yaw_deg + dyaw[t, i], big)
            over[t] |= bool((c & ~usable).any())
            count += c
        coll[t] = bool((count > 1).any())
    return coll, over


@pytest.mark.parametrize(("sigma", "yaw"), [(1.0, 0.2), (2.4, 0.5)])
def test_every_trial_agrees_with_an_independent_raster(tight_plan: Plan, fps: list[Footprint], sigma: float,
                                                        yaw: float) -> None:
    by_name = {f.name: f for f in fps}
    tray = Tray(margin_mm=3.0)
    model = RiskModel([footprint_field(by_name[p.name]) for p in tight_plan.placed], TrayGrid.of(tray),
                      PlacementError(sigma, yaw), trials=120, seed=5)
    poses = np.array([[p.x_mm, p.y_mm, p.yaw_deg] for p in tight_plan.placed])
    f = model.flags(poses)
    coll, over = independent_flags(tight_plan, by_name, tray, model.dxy, model.dyaw, 120)
    assert coll.any() and over.any()  # the case tests something: a tight plan fails often
    assert np.array_equal(f.collision.any(axis=1), coll)
    assert np.array_equal(f.overhang.any(axis=1), over)


def test_pre_occupied_cells_count_as_collisions() -> None:
    """A box 3 mm from a pre-occupied block collides with it in some trials, and never on an empty tray."""
    box = Footprint("box", rect_mask(40, 40), 1.0, 10.0)
    occ = np.zeros(Tray().shape, bool)
    occ[125:165, 143:183] = True  # x 143..183 mm, y 125..165 mm
    plan = Plan(tray=Tray().to_json(), strategy="given", order="given", metrics={},
                placements=[Placement("box", 0, True, None, 120.0, 145.0, 0.0, 10.0, box.mask_sha256())])
    e = PlacementError(2.0, 0.5)
    r = plan_risk(plan, [box], Tray(occupied=occ), e, trials=2000)
    r_free = plan_risk(plan, [box], Tray(), e, trials=2000)
    assert r_free.p_collision == 0.0 and r_free.p_either == 0.0
    assert 0.01 < r.p_collision < 0.5 and r.p_overhang == 0.0


def two_boxes(gap_mm: float) -> tuple[Plan, list[Footprint]]:
    a = Footprint("a", rect_mask(40, 40), 1.0, 10.0)
    b = Footprint("b", rect_mask(40, 40), 1.0, 20.0)
    x0 = 100.0
    pl = [Placement("a", 0, True, None, x0, 145.0, 0.0, 10.0, a.mask_sha256()),
          Placement("b", 1, True, None, x0 + 40.0 + gap_mm, 145.0, 0.0, 20.0, b.mask_sha256())]
    return Plan(tray=Tray().to_json(), strategy="given", order="given", placements=pl, metrics={}), [a, b]


def test_two_boxes_match_the_normal_tail() -> None:
    """Two 40 mm squares side by side, no yaw error: they collide when their relative shift along x closes the gap
    (the raster counts a shared cell centre, so the gap is effectively up to a cell wider): P(collision) lies between
    the normal tails of gap and gap + 1 mm at sigma * sqrt(2)."""
    from scipy.stats import norm

    for gap in (2.0, 5.0):
        plan, boxes = two_boxes(gap)
        r = plan_risk(plan, boxes, Tray(), PlacementError(2.0, 0.0), trials=20000, seed=1)
        s = 2.0 * math.sqrt(2.0)
        lo, hi = norm.sf((gap + 1.0) / s), norm.sf(gap / s)
        se = math.sqrt(hi * (1 - hi) / 20000)
        assert lo - 4 * se <= r.p_collision <= hi + 4 * se, (gap, r.p_collision, lo, hi)
        assert r.p_overhang == 0.0


def test_common_random_numbers_and_determinism(tight_plan: Plan, fps: list[Footprint]) -> None:
    e = PlacementError(1.5, 0.3)
    a = plan_risk(tight_plan, fps, Tray(), e, trials=400, seed=3)
    b = plan_risk(tight_plan, fps, Tray(), e, trials=400, seed=3)
    assert a.to_json() == b.to_json()
    c = plan_risk(tight_plan, fps, Tray(), e, trials=400, seed=4)
    assert c.to_json() != a.to_json()


def test_zero_error_zero_risk_and_bounds(tight_plan: Plan, fps: list[Footprint]) -> None:
    r = plan_risk(tight_plan, fps, Tray(), PlacementError(0.0, 0.0), trials=100)
    assert r.p_either == 0.0 and r.failures == 0
    assert r.p_either_upper95 == pytest.approx(wilson_upper(0, 100))
    j = r.to_json()
    assert set(j) >= {"sigma_mm", "yaw_sigma_deg", "trials", "p_collision", "p_overhang", "p_either", "p_either_upper95"}
    assert len(j["objects"]) == 7


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed_a=st.integers(0, 10_000), seed_b=st.integers(10_001, 20_000), sigma=st.sampled_from([1.0, 2.0, 3.0]))
def test_stated_risk_within_its_interval_of_a_rerun(tight_plan: Plan, fps: list[Footprint], seed_a: int,
                                                    seed_b: int, sigma: float) -> None:
    """The risk stated with one seed and a re-run with another agree within their binomial uncertainty."""
    e = PlacementError(sigma, 0.4)
    a = plan_risk(tight_plan, fps, Tray(margin_mm=2.0), e, trials=600, seed=seed_a)
    b = plan_risk(tight_plan, fps, Tray(margin_mm=2.0), e, trials=600, seed=seed_b)
    for pa, pb in ((a.p_collision, b.p_collision), (a.p_overhang, b.p_overhang), (a.p_either, b.p_either)):
        p = (pa + pb) / 2
        se = math.sqrt(max(p * (1 - p), 1e-4) * 2 / 600)
        assert abs(pa - pb) <= 4.5 * se, (pa, pb)


def test_bad_errors_and_trials_are_refused() -> None:
    for bad in (-1.0, float("nan"), float("inf"), 1e9):
        with pytest.raises(BadInput):
            PlacementError(bad, 0.0)
        with pytest.raises(BadInput):
            PlacementError(1.0, bad)
    plan, boxes = two_boxes(3.0)
    with pytest.raises(BadInput):
        plan_risk(plan, boxes, Tray(), PlacementError(1.0), trials=0)
    with pytest.raises(BadInput):
        plan_risk(plan, boxes[:1], Tray(), PlacementError(1.0), trials=10)  # a footprint missing
