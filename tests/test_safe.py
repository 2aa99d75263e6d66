"""Risk-aware planning (traypack.pack.safe, `pack --placement-sigma-mm`): plans that meet the risk bound under an
independent estimate, state their risk honestly, and say what does not fit within it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.conftest import GOLDEN, REPO
from tests.report_scenes import catalog_db, footprints
from tests.test_risk import independent_flags
from traypack.pack import HSR, PackSettings, Tray
from traypack.pack.risk import PlacementError, plan_risk
from traypack.pack.safe import RiskSettings, plan_with_risk
from traypack.pack.validate import check_plan
from traypack.plan import read_plan

runner = CliRunner()
ERR = PlacementError(2.4, 0.5)
DEMO = [n for n in (REPO / "data" / "demo_objects.txt").read_text().split() if n[:3].isdigit()]


def read_fps(db: Path) -> list:  # type: ignore[type-arg]
    from traypack.db import MaskDB

    with MaskDB.open(db) as d:
        return d.footprints(DEMO)


def run(*args: object):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def cat(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    db = catalog_db(tmp_path_factory.mktemp("cat"))
    return db, footprints(db)


@pytest.fixture(scope="module")
def safe_run(cat, tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """`pack` of the demo objects with the shipped HSR profile (error 2.4 mm / 0.5 deg): (result, plan.json)."""
    db, _ = cat
    out = tmp_path_factory.mktemp("safe") / "plan.json"
    r = run("pack", "--db", db, "--objects-file", REPO / "data" / "demo_objects.txt", "--robot", "hsr",
            "--time-budget", "0.2", "--wall-cap", "inf", "--out", out)
    return r, out


@pytest.fixture(scope="module")
def safe_plan(safe_run):  # type: ignore[no-untyped-def]
    r, out = safe_run
    assert r.exit_code == 0, r.output
    return read_plan(out)


def test_the_plan_meets_the_bound_under_an_independent_estimate(cat, safe_plan) -> None:  # type: ignore[no-untyped-def]
    _, fps = cat
    plan = safe_plan
    assert plan.metrics["placed"] == 7
    assert check_plan(plan, fps, Tray(), hand=HSR, gap_mm=2.0).ok
    r = plan.metrics["risk"]
    assert r["p_either"] <= 0.05 and r["sigma_mm"] == 2.4 and r["yaw_sigma_deg"] == 0.5
    # an independent re-rasterising Monte-Carlo on fresh draws
    by_name = {f.name: f for f in fps}
    rng = np.random.default_rng(987)
    n, T = len(plan.placed), 400
    dxy = rng.normal(0, 2.4, (T, n, 2))
    dyaw = rng.normal(0, 0.5, (T, n))
    coll, over = independent_flags(plan, by_name, Tray(), dxy, dyaw, T)
    p = float((coll | over).mean())
    assert p <= 0.05 + 0.035, p  # the bound, and three standard errors of 400 trials
    assert abs(p - r["p_either"]) <= 0.05


def test_the_plan_is_shorter_than_the_uniform_rung_it_started_from(cat, safe_plan) -> None:  # type: ignore[no-untyped-def]
    """Every uniform-clearance candidate that met the bound was at least as long as the chosen plan."""
    steps = safe_plan.settings["risk_planner"]["steps"]
    used = safe_plan.metrics["used_length_mm"]
    met = [s for s in steps if s["stage"] in ("probe", "search") and s["p_either"] <= 0.03]
    assert met, steps
    assert all(s["used_length_mm"] >= used for s in met), (used, met)


def test_stated_risk_is_the_risk_of_the_plan_as_written(cat, safe_plan) -> None:  # type: ignore[no-untyped-def]
    """metrics.risk is exactly what the risk model gives the written plan with the stated seed and trials."""
    _, fps = cat
    r = safe_plan.metrics["risk"]
    again = plan_risk(safe_plan, fps, Tray(), ERR, trials=r["trials"], seed=r["seed"])
    assert again.to_json() == r


def test_same_inputs_same_plan(cat) -> None:  # type: ignore[no-untyped-def]
    """Work-counted budgets and seeded draws: run twice, in this process and with the searches in two worker
    processes, the same plan."""
    _, fps = cat
    few = [f for f in fps if f.name in ("007_tuna_fish_can", "061_foam_brick", "025_mug")]
    a, b = (plan_with_risk(few, Tray(), PackSettings(hand=HSR), RiskSettings(ERR), time_budget_s=0.05, seed=3,
                           wall_cap_s=float("inf"), workers=w) for w in (1, 2))
    strip = lambda p: {k: v for k, v in p.to_json().items() if k != "timing_ms"}  # noqa: E731
    assert strip(a) == strip(b)
    assert a.metrics["risk"]["seed"] == 3


def test_what_does_not_fit_within_the_risk_is_said(cat, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """On a small tray not every object fits within the bound: exit 1, the objects left out named (in the plan and on
    stderr) with their reason, in the request's order, and the plan that remains meets the bound."""
    db, _ = cat
    out = tmp_path / "plan.json"
    r = run("pack", "--db", db, "--objects-file", REPO / "data" / "demo_objects.txt", "--tray", "230x200",
            "--hand", "none", "--placement-sigma-mm", "3", "--time-budget", "0.1", "--wall-cap", "inf", "--out", out)
    assert r.exit_code == 1, r.output
    plan = read_plan(out)
    unplaced = [p for p in plan.placements if not p.placed]
    assert plan.metrics["placed"] + len(unplaced) == plan.metrics["requested"] == 7
    left = [p for p in unplaced if p.reason.startswith("left out to stay within the max risk 0.05")]
    assert left and plan.settings["risk_left_out"] == ", ".join(p.name for p in left)
    # the others do not fit even without the error, and keep that reason
    assert all("no free position" in p.reason for p in unplaced if p not in left)
    assert "left out to stay within --max-risk 0.05: " + plan.settings["risk_left_out"] in r.output
    assert [p.name for p in plan.placements] == DEMO  # the request's order
    assert plan.metrics["risk"]["p_either"] <= 0.05 and plan.settings["risk_planner"]["met"]
    assert check_plan(plan, read_fps(db), Tray(230, 200), gap_mm=2.0).ok


def test_objects_that_cannot_be_held_keep_their_reason(cat) -> None:  # type: ignore[no-untyped-def]
    """An object wider than the hand opens is unplaced with that reason and does not cost the others their place."""
    from tests.conftest import rect_mask
    from traypack.footprint import Footprint

    _, fps = cat
    plate = Footprint("plate", rect_mask(150, 150), 1.0, 40.0)
    few = [f for f in fps if f.name in ("007_tuna_fish_can", "061_foam_brick", "025_mug")] + [plate]
    plan = plan_with_risk(few, Tray(), PackSettings(hand=HSR), RiskSettings(ERR), time_budget_s=0.05, seed=0,
                          wall_cap_s=float("inf"))
    by = {p.name: p for p in plan.placements}
    assert not by["plate"].placed and "maximum opening" in by["plate"].reason
    assert all(by[n].placed for n in ("007_tuna_fish_can", "061_foam_brick", "025_mug"))
    assert plan.metrics["risk"]["p_either"] <= 0.05 and "risk_left_out" not in plan.settings


def test_risk_aware_plan_on_a_marker_tray(cat, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The tray's marker on the floor gets clearance too: all seven objects placed within the bound, none on the
    marker's keep-out."""
    import yaml

    db, fps = cat
    tray = tmp_path / "tray.yml"
    tray.write_text(yaml.safe_dump({"tray": {"length_mm": 370, "width_mm": 290}, "dictionary": "DICT_6X6_250",
                                    "marker_size_mm": 100, "markers": [{"id": 0, "position_mm": [70, 70, 0]}]}))
    out = tmp_path / "plan.json"
    r = run("pack", "--db", db, "--objects-file", REPO / "data" / "demo_objects.txt", "--tray", tray, "--robot", "hsr",
            "--time-budget", "0.1", "--wall-cap", "inf", "--out", out)
    assert r.exit_code == 0, r.output
    plan = read_plan(out)
    assert plan.metrics["placed"] == 7 and plan.metrics["risk"]["p_either"] <= 0.05
    t = Tray.from_json(plan.tray)
    assert t.keepouts and check_plan(plan, fps, t, hand=HSR, gap_mm=2.0).ok


def test_cli_risk_flags_profile_and_bad_input(cat, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    db, _ = cat
    out = tmp_path / "p.json"
    names = ["007_tuna_fish_can", "061_foam_brick", "025_mug"]
    r = run("pack", "--db", db, *names, "--placement-sigma-mm", "2", "--time-budget", "0.1", "--out", out)
    assert r.exit_code == 0, r.output
    assert "risk at placement error 2 mm" in r.output
    plan = json.loads(out.read_text())
    assert plan["metrics"]["risk"]["p_either"] <= 0.05
    assert plan["settings"]["risk_planner"]["max_risk"] == 0.05
    # the shipped HSR profile: its hand and its error
    r = run("pack", "--db", db, *names, "--robot", "hsr", "--time-budget", "0.1", "--out", out)
    assert r.exit_code == 0, r.output
    plan = json.loads(out.read_text())
    assert plan["metrics"]["risk"]["sigma_mm"] == 2.4 and plan["settings"]["hand"]["finger_width_mm"] == 40.0
    # error 0: today's plan, no risk stated
    r = run("pack", "--db", db, *names, "--time-budget", "0.1", "--out", out)
    assert r.exit_code == 0 and "risk" not in json.loads(out.read_text())["metrics"]
    # another strategy with an error declared states its risk too
    r = run("pack", "--db", db, *names, "--strategy", "first-fit", "--placement-sigma-mm", "2", "--out", out)
    assert r.exit_code in (0, 1) and "risk" in json.loads(out.read_text())["metrics"]
    out.unlink()
    for bad in (["--max-risk", "0"], ["--max-risk", "1.5"], ["--placement-sigma-mm", "-1"],
                ["--placement-yaw-sigma-deg", "nan"], ["--robot", "nosuchrobot"], ["--robot", str(tmp_path / "x.yaml")],
                ["--risk-trials", "5"]):
        r = run("pack", "--db", db, *names, *bad, "--out", out)
        assert r.exit_code == 2, (bad, r.output)
        assert r.output.count("error:") == 1 and not out.exists(), (bad, r.output)
    prof = tmp_path / "robot.yaml"
    for text, words in (("hand: none\nplacement_error: {sigma_mm: x}", "sigma_mm"),
                        ("placement_error: {sigma_mm: 2}", "has no hand"),
                        ("hand: hsr\nplacement_error: {sigma_mm: 2, yaw: 3}", "unknown key(s) yaw"),
                        ("hand: hsr\nplacement_error: 2", "must be a mapping"),
                        ("hand: {finger_width_mm: 40}\nplacement_error: {sigma_mm: 2}", "hand has no"),
                        ("hand: claw\nplacement_error: {sigma_mm: 2}", "hand 'claw'")):
        prof.write_text("schema: traypack.robot/1\nname: r\n" + text + "\n")
        r = run("pack", "--db", db, *names, "--robot", prof, "--out", out)
        assert r.exit_code == 2 and words in r.output and not out.exists(), (text, r.output)
    prof.write_text("schema: traypack.robot/1\nname: r\nhand: hsr\nplacement_error: {sigma_mm: 1.5}\n")
    r = run("pack", "--db", db, *names, "--robot", prof, "--time-budget", "0.05", "--out", out)
    assert r.exit_code == 0, r.output
    plan = json.loads(out.read_text())
    assert plan["settings"]["robot"]["name"] == "r" and plan["metrics"]["risk"]["sigma_mm"] == 1.5
    assert plan["settings"]["hand"]["max_opening_mm"] == 137.0 and "robot r: placement error 1.5 mm" in r.output


def test_golden_risk_aware_plan(safe_run, regen_golden: bool) -> None:  # type: ignore[no-untyped-def]
    """The demo objects with the HSR profile: poses to 0.05 mm, the used length and the stated risk as stored."""
    r, out = safe_run
    assert r.exit_code == 0, r.output
    assert "risk at placement error 2.4 mm / 0.5 deg" in r.output
    got = json.loads(out.read_text())
    got.pop("timing_ms", None)
    g = GOLDEN / "pack" / "plan_risk_hsr.json"
    if regen_golden:
        g.write_text(json.dumps(got, indent=2) + "\n")
        pytest.skip("golden file regenerated")
    assert g.exists(), f"missing golden {g}: run pytest --regen-golden once"
    want = json.loads(g.read_text())
    assert got["metrics"]["used_length_mm"] == want["metrics"]["used_length_mm"]
    for a, b in zip(got["placements"], want["placements"], strict=True):
        assert (a["name"], a["step"], a["placed"], a["yaw_deg"]) == (b["name"], b["step"], b["placed"], b["yaw_deg"])
        assert abs(a["x_mm"] - b["x_mm"]) <= 0.05 and abs(a["y_mm"] - b["y_mm"]) <= 0.05
    for k in ("p_collision", "p_overhang", "p_either", "p_either_upper95"):
        assert abs(got["metrics"]["risk"][k] - want["metrics"]["risk"][k]) <= 0.005, k
