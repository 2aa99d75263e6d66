"""``--engine sparrow``: polygons contain their masks; sparrow's plans pass our own raster validity check."""

from __future__ import annotations

import importlib.util

import cv2
import numpy as np
import pytest

from tests.conftest import disc_mask, rect_mask
from tests.test_planner import SEVEN
from traypack.db import MaskDB
from traypack.footprint import Footprint
from traypack.pack import HSR, PackSettings, Tray
from traypack.pack.sparrow import plan_sparrow, polygonise
from traypack.pack.validate import check_plan

needs_spyrrow = pytest.mark.skipif(importlib.util.find_spec("spyrrow") is None,
                                   reason="spyrrow is not installed: pip install 'traypack[sparrow]'")


def _l_shape() -> np.ndarray:
    m = rect_mask(50, 40)
    m[2:22, 2:27] = False
    return m


@pytest.mark.parametrize("mask", [rect_mask(40, 25), disc_mask(31), _l_shape()], ids=["rect", "disc", "L"])
@pytest.mark.parametrize("s", [0.5, 1.0])
def test_polygon_contains_every_mask_pixel(mask: np.ndarray, s: float) -> None:
    fp = Footprint("o", mask, s, 10.0)
    poly = polygonise(fp).astype(np.float32).reshape(-1, 1, 2)
    ys, xs = np.nonzero(fp.mask)
    cu, cv = fp.centroid_px
    for dx in (0, 1):
        for dy in (0, 1):
            for x, y in zip((xs + dx - cu) * s, -(ys + dy - cv) * s):
                assert cv2.pointPolygonTest(poly, (float(x), float(y)), True) > 0


@needs_spyrrow
def test_sparrow_plans_pass_the_raster_check() -> None:
    fps = [Footprint("box", rect_mask(60, 40), 1.0, 30.0), Footprint("disc", disc_mask(45), 1.0, 10.0),
           Footprint("L", _l_shape(), 1.0, 20.0), Footprint("small", rect_mask(25, 20), 1.0, 40.0)]
    tray = Tray(200.0, 100.0, margin_mm=2.0)
    plan = plan_sparrow(fps, tray, PackSettings(hand=HSR, gap_mm=2.0), time_budget_s=1, seed=1)
    assert plan.strategy == "sparrow"
    assert plan.metrics["placed"] == 4
    assert check_plan(plan, fps, tray, hand=None, gap_mm=2.0).ok
    for p in plan.placed:  # finger clearance reported per step, not enforced
        assert isinstance(p.extra["finger_clearance_ok"], bool)
    assert [p.height_mm for p in plan.placed] == sorted(p.height_mm for p in plan.placed)


@needs_spyrrow
def test_sparrow_on_the_seven_ycb_objects(ycb_db) -> None:
    with MaskDB.open(ycb_db) as db:
        fps = db.footprints(SEVEN)
    plan = plan_sparrow(fps, Tray(), PackSettings(hand=None), time_budget_s=1, seed=0)
    assert plan.metrics["placed"] == 7
    assert check_plan(plan, fps, Tray(), gap_mm=2.0).ok


@needs_spyrrow
def test_sparrow_refuses_a_preoccupied_tray() -> None:
    from traypack.errors import BadInput

    occ = np.zeros((290, 370), bool)
    occ[:10, :10] = True
    with pytest.raises(BadInput, match="pre-occupied"):
        plan_sparrow([Footprint("b", rect_mask(10, 10), 1.0, 1.0)], Tray(occupied=occ), PackSettings())


def test_missing_spyrrow_is_bad_input(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without the optional package: one line telling how to install it (spyrrow's import made to fail)."""
    import sys

    from traypack.errors import BadInput

    monkeypatch.setitem(sys.modules, "spyrrow", None)
    with pytest.raises(BadInput, match=r"pip install 'traypack\[sparrow\]'"):
        plan_sparrow([Footprint("b", rect_mask(10, 10), 1.0, 1.0)], Tray(), PackSettings())


@needs_spyrrow
def test_cli_engine_sparrow(tmp_path) -> None:
    from typer.testing import CliRunner

    from cli.main import app
    from traypack.plan import read_plan

    db = tmp_path / "m.sqlite"
    fps = [Footprint("box", rect_mask(60, 40), 1.0, 30.0), Footprint("disc", disc_mask(45), 1.0, 10.0)]
    with MaskDB.create(db) as d:
        for fp in fps:
            d.add(fp)
    out = tmp_path / "p.json"
    r = CliRunner().invoke(app, ["pack", "--db", str(db), "box", "disc", "--engine", "sparrow", "--time-budget", "1",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    plan = read_plan(out)
    assert plan.strategy == "sparrow" and plan.metrics["placed"] == 2
    assert check_plan(plan, fps, Tray(), gap_mm=2.0).ok


@needs_spyrrow
def test_sparrow_reports_objects_larger_than_the_tray() -> None:
    fps = [Footprint("huge", rect_mask(300, 250), 1.0, 10.0), Footprint("ok", rect_mask(40, 30), 1.0, 20.0)]
    tray = Tray(200.0, 120.0)
    plan = plan_sparrow(fps, tray, PackSettings(hand=None), time_budget_s=1, seed=0)
    by = {p.name: p for p in plan.placements}
    assert by["ok"].placed and not by["huge"].placed and "larger than the tray" in by["huge"].reason
    assert check_plan(plan, fps, tray, gap_mm=2.0).ok
