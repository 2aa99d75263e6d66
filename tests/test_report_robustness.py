"""Monte-Carlo robustness of a plan and the safe-gap search (traypack.report.robustness)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.report_scenes import catalog_db, footprints
from traypack.pack import PackSettings, Tray, plan_objects
from traypack.pack.validate import check_plan
from traypack.report.robustness import (
    perturb,
    safe_gap,
    settings_from_plan,
    wilson_upper,
)


@pytest.fixture(scope="module")
def plan_fps(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    fps = footprints(catalog_db(tmp_path_factory.mktemp("cat")))
    plan = plan_objects(fps, Tray(), PackSettings(hand=None))
    assert plan.metrics["placed"] == 7
    return plan, {f.name: f for f in fps}


def test_sigma_zero_gives_zero_for_a_valid_plan(plan_fps) -> None:  # type: ignore[no-untyped-def]
    plan, fps = plan_fps
    assert check_plan(plan, fps, Tray()).ok
    r = perturb(plan, fps, 0.0, trials=50)
    assert r.p_collision == 0.0 and r.p_overhang == 0.0 and r.p_fail == 0.0
    assert all(o.p_either == 0.0 for o in r.objects)
    assert r.yaw_sigma_deg == 0.0


def test_probability_rises_with_sigma(plan_fps) -> None:  # type: ignore[no-untyped-def]
    plan, fps = plan_fps
    p = [perturb(plan, fps, s, trials=200, seed=2).p_collision for s in (0.3, 1.5, 6.0)]
    assert p[0] < p[1] < p[2], p
    assert p[2] > 0.5


def test_gap_search_meets_the_bound_when_re_evaluated(plan_fps) -> None:  # type: ignore[no-untyped-def]
    plan, fps = plan_fps
    sigma = 1.5
    g = safe_gap(plan, fps, sigma, trials=200, seed=0, target=0.05, step_mm=2.0, max_gap_mm=20.0)
    assert g.gap_mm is not None, g.note
    assert g.gap_mm > plan.settings["gap_mm"]  # the plan's own 2 mm gap is not enough at 1.5 mm
    assert g.placed == 7 and g.cost_mm is not None and g.cost_mm >= 0
    # re-evaluate independently: re-plan at that gap, fresh draws
    replanned = plan_objects(list(fps.values()), Tray(), settings_from_plan(plan, g.gap_mm))
    assert replanned.metrics["placed"] == 7
    r = perturb(replanned, fps, sigma, trials=400, seed=12345)
    assert r.p_collision <= 0.05, r.p_collision
    # and the gap just below it (on the search grid) does not meet the bound
    below = [t for t in g.tries if t.gap_mm < g.gap_mm]
    assert below and all(t.upper95 > 0.05 for t in below)


def test_no_safe_gap_is_reported_with_its_reason(plan_fps) -> None:  # type: ignore[no-untyped-def]
    plan, fps = plan_fps
    g = safe_gap(plan, fps, 25.0, trials=60, max_gap_mm=6.0)
    assert g.gap_mm is None and "no gap up to" in g.note


def test_wilson_upper_bound() -> None:
    assert wilson_upper(0, 200) == pytest.approx(0.0133, abs=1e-3)
    assert wilson_upper(10, 200) > 0.05 > 10 / 200 - 0.01
    assert wilson_upper(0, 0) == 1.0
    assert np.isclose(wilson_upper(200, 200), 1.0)
