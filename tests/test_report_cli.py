"""`traypack report` as a user runs it: outputs, exit codes, bad input writes nothing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.report_scenes import (
    DEMO7,
    catalog_db,
    footprints,
    photo,
    shifted,
    write_photo_inputs,
)
from traypack.pack import PackSettings, Tray, plan_objects
from traypack.plan import write_plan

runner = CliRunner()


def run(*args: object):  # type: ignore[no-untyped-def]
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    folder = tmp_path_factory.mktemp("rc")
    db = catalog_db(folder)
    fps = footprints(db)
    plan = plan_objects(fps, Tray(margin_mm=12.0), PackSettings(gap_mm=20.0, hand=None))
    write_plan(plan, folder / "plan.json")
    return folder, db, plan, fps


def test_report_of_plans(env, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    folder, db, plan, fps = env
    fs = plan_objects(fps[:3], Tray(), PackSettings(strategy="fixed-slots"))
    write_plan(fs, tmp_path / "slots.json")
    out = tmp_path / "rep"
    r = run("report", folder / "plan.json", tmp_path / "slots.json", "--db", db, "--out", out)
    assert r.exit_code == 0, r.output
    assert "report.html" in r.output
    for f in ("report.html", "report.json", "plan_plan.png", "plan_slots.png"):
        assert (out / f).is_file(), f
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 2


def test_report_compare_and_robustness(env, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    folder, db, plan, fps = env
    out = tmp_path / "cmp"
    r = run("report", "--compare", "--db", db, *DEMO7, "--out", out, "--shift-sigma-mm", "2", "--trials", "40",
            "--no-gap-search", "--hand", "none")
    assert r.exit_code == 0, r.output
    assert "objects stored" in (out / "report.html").read_text().lower() or "stored" in r.output
    data = json.loads((out / "report.json").read_text())
    rows = {row["strategy"]: row for row in data["compare"]["rows"]}
    assert rows["compact"]["stored"] == 7 and rows["fixed-slots"]["stored"] == 6
    assert len(data["robustness"]) == 3
    assert (out / "compare.png").is_file()


def test_report_actual(env, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    folder, db, plan, fps = env
    rng = np.random.default_rng(3)
    truth = {p.name: (float(rng.uniform(-6, 6)), float(rng.uniform(-6, 6))) for p in plan.placed}
    img, intr, calib = photo(shifted(plan, truth), fps, seed=2)
    ph, cam, tr = write_photo_inputs(tmp_path / "in", img, intr, calib)
    out = tmp_path / "act"
    r = run("report", folder / "plan.json", "--db", db, "--actual", ph, "--camera", cam, "--tray", tr, "--out", out)
    assert r.exit_code == 0, r.output
    j = json.loads((out / "actual.json").read_text())
    assert len(j["objects"]) == 7 and not j["not_found"] and not j["extra"]
    for o in j["objects"]:
        dx, dy = truth[o["name"]]
        assert abs(o["dx_cm"] * 10 - dx) <= 2 and abs(o["dy_cm"] * 10 - dy) <= 2
    assert (out / "figure6.png").is_file()
    assert "average shift" in r.output
    # two sets (the paper's table 1 has three): one photo per plan, in order
    img2, _, _ = photo(shifted(plan, {}), fps, seed=5)
    ph2, _, _ = write_photo_inputs(tmp_path / "in2", img2, intr, calib)
    write_plan(plan, tmp_path / "set2.json")
    out2 = tmp_path / "act2"
    r = run("report", folder / "plan.json", tmp_path / "set2.json", "--db", db, "--actual", ph, "--actual", ph2,
            "--camera", cam, "--tray", tr, "--out", out2)
    assert r.exit_code == 0, r.output
    t1 = json.loads((out2 / "report.json").read_text())["table1"]
    assert [row["set"] for row in t1] == ["plan", "set2"]
    assert t1[1]["average_distance_cm"] < 0.1 < t1[0]["average_distance_cm"]
    assert (out2 / "figure6_plan.png").is_file() and (out2 / "figure6_set2.png").is_file()
    r = run("report", folder / "plan.json", "--db", db, "--actual", ph, "--actual", ph2, "--camera", cam, "--tray", tr,
            "--out", tmp_path / "act3")
    assert r.exit_code == 2 and "one --actual photo per plan" in r.output


@pytest.mark.parametrize("case", ["no-plan", "missing-plan", "actual-no-camera", "compare-no-names", "unknown-object",
                                  "sigma-no-db", "bad-trials", "out-parent-missing", "bad-plan-json"])
def test_bad_input_writes_nothing(env, tmp_path: Path, case: str) -> None:  # type: ignore[no-untyped-def]
    folder, db, plan, fps = env
    out = tmp_path / "rep"
    (tmp_path / "bad.json").write_text("{not json")
    args = {
        "no-plan": ["report", "--out", out],
        "missing-plan": ["report", tmp_path / "nope.json", "--out", out],
        "actual-no-camera": ["report", folder / "plan.json", "--actual", folder / "plan.json", "--out", out],
        "compare-no-names": ["report", "--compare", "--db", db, "--out", out],
        "unknown-object": ["report", "--compare", "--db", db, "no_such_object", "--out", out],
        "sigma-no-db": ["report", folder / "plan.json", "--db", tmp_path / "none.sqlite", "--shift-sigma-mm", "3", "--out", out],
        "bad-trials": ["report", folder / "plan.json", "--trials", "0", "--out", out],
        "out-parent-missing": ["report", folder / "plan.json", "--out", tmp_path / "a" / "b"],
        "bad-plan-json": ["report", tmp_path / "bad.json", "--out", out],
    }[case]
    r = run(*args)
    assert r.exit_code == 2, (case, r.output)
    assert r.output.startswith("error: ") and r.output.strip().count("\n") == 0, r.output
    assert not out.exists() and not (tmp_path / "a").exists()
    assert not (tmp_path / "none.sqlite").exists()
