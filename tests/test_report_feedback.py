"""Feedback: re-plan around the observed tray (traypack.report.feedback, `traypack replan`)."""

from __future__ import annotations

import copy
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.report_scenes import (
    catalog_db,
    footprints,
    photo,
    shifted,
    write_photo_inputs,
)
from traypack.pack import PackSettings, Tray, plan_objects
from traypack.pack.validate import check_plan, footprint_cells
from traypack.plan import Plan, read_plan, write_plan
from traypack.report.actual import (
    rectify,
    segment_tray,
    segmentation_from_mask,
    tray_pose_from_photo,
)
from traypack.report.feedback import replan

runner = CliRunner()


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    folder = tmp_path_factory.mktemp("fb")
    db = catalog_db(folder)
    fps = footprints(db)
    plan = plan_objects(fps, Tray(), PackSettings())  # default strategy with the HSR hand
    assert plan.metrics["placed"] == 7
    write_plan(plan, folder / "plan.json")
    return folder, db, plan, {f.name: f for f in fps}, fps


def midway(plan: Plan) -> tuple[Plan, dict[str, tuple[float, float]]]:
    """Three objects on the tray; the second knocked 20 mm towards the nearest object still to come."""
    placed = plan.placed
    q = placed[1]
    near = min(placed[3:], key=lambda p: np.hypot(p.x_mm - q.x_mm, p.y_mm - q.y_mm))
    d = np.array([near.x_mm - q.x_mm, near.y_mm - q.y_mm])
    d = d / np.linalg.norm(d) * 20.0
    shifts = {q.name: (float(d[0]), float(d[1])), placed[0].name: (1.0, -1.0)}
    return shifted(plan, shifts, keep=[p.name for p in placed[:3]]), shifts


def truth_grid(layout: Plan, fps, tray: Tray) -> np.ndarray:  # type: ignore[no-untyped-def]
    g = np.zeros(tray.shape, bool)
    for p in layout.placed:
        g |= footprint_cells(fps[p.name], p.x_mm, p.y_mm, p.yaw_deg, tray)
    return g


def check_new_plan(rp, layout: Plan, plan: Plan, fps) -> None:  # type: ignore[no-untyped-def]
    tray = Tray()
    truth = truth_grid(layout, fps, tray)
    new = rp.plan
    assert new.metrics["requested"] == 7
    names = sorted(p.name for p in new.placements)
    assert names == sorted(p.name for p in plan.placements)  # every object once
    assert set(rp.on_tray) == {p.name for p in layout.placed}
    # never overlaps the observed objects (rasterised independently, from the true layout) and valid itself
    rest = copy.deepcopy(new)
    rest.placements = [p for p in new.placements if p.extra.get("status") != "on-tray"]
    for p in rest.placed:
        cells = footprint_cells(fps[p.name], p.x_mm, p.y_mm, p.yaw_deg, tray)
        assert not (cells & truth).any(), f"{p.name} overlaps an observed object"
    v = check_plan(rest, fps, Tray(occupied=truth))
    assert v.ok, v.problems
    # every still-feasible placement is kept: judged independently with check_plan against the true layout
    # grown by 4 mm (a clear margin over segmentation noise), the hand included
    grown = cv2.dilate(truth.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))).astype(bool)
    kept_poses = {p.name: (p.x_mm, p.y_mm, p.yaw_deg) for p in new.placements if p.extra.get("status") == "kept"}
    settings = plan.settings
    from traypack.report.robustness import settings_from_plan

    hand = settings_from_plan(plan).hand
    for p in plan.placed:
        if p.name in rp.on_tray:
            continue
        one = copy.deepcopy(plan)
        one.placements = [copy.deepcopy(p)]
        one.placements[0].step = 0
        clearly_ok = check_plan(one, fps, Tray(occupied=grown), hand=hand).ok
        if clearly_ok:
            assert p.name in kept_poses, f"{p.name} was still feasible but not kept"
        if p.name in kept_poses:
            assert kept_poses[p.name] == (p.x_mm, p.y_mm, p.yaw_deg)  # unchanged
    assert settings["gap_mm"] == new.settings["gap_mm"]


def test_replan_from_photo(setup) -> None:  # type: ignore[no-untyped-def]
    folder, db, plan, fps, fps_list = setup
    layout, _ = midway(plan)
    img, intr, calib = photo(layout, fps_list)
    T, _ = tray_pose_from_photo(img, intr, calib)
    seg = segment_tray(rectify(img, intr, T, 370, 290))
    rp = replan(plan, fps, seg)
    check_new_plan(rp, layout, plan, fps)
    # the knocked object took a later object's place: that one is no longer feasible, with the reason
    knocked = plan.placed[1].name
    assert rp.infeasible, "the knocked object should block a planned position"
    assert any(knocked in r for i in rp.infeasible for r in i.reasons)
    assert rp.kept, "positions away from the knocked object stay"
    replanned = [p for p in rp.plan.placements if p.extra.get("status") == "replanned"]
    assert {p.name for p in replanned} == {i.name for i in rp.infeasible}
    assert all(p.extra["why"] and p.extra["was"] for p in replanned)


def test_replan_from_mask_cli(setup, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    folder, db, plan, fps, fps_list = setup
    layout, _ = midway(plan)
    truth = truth_grid(layout, fps, Tray())
    mask = tmp_path / "observed.png"
    big = cv2.resize(truth.astype(np.uint8) * 255, (740, 580), interpolation=cv2.INTER_NEAREST)  # 0.5 mm/px
    cv2.imwrite(str(mask), big)
    out = tmp_path / "new.json"
    r = runner.invoke(app, ["replan", "--plan", str(folder / "plan.json"), "--observed-mask", str(mask),
                            "--db", str(db), "--out", str(out), "--png", str(tmp_path / "new.png"),
                            "--report", str(tmp_path / "rep")])
    assert r.exit_code in (0, 1), r.output
    assert "no longer feasible" in r.output
    new = read_plan(out)
    rp_like = type("R", (), {"plan": new, "on_tray": {p.name: None for p in new.placements
                                                        if p.extra.get("status") == "on-tray"}})
    check_new_plan(rp_like, layout, plan, fps)
    assert (tmp_path / "new.png").is_file() and (tmp_path / "rep" / "report.html").is_file()
    assert r.exit_code == (0 if new.metrics["placed"] == 7 else 1)


def test_mask_library_path_equals_truth(setup) -> None:  # type: ignore[no-untyped-def]
    folder, db, plan, fps, fps_list = setup
    layout, _ = midway(plan)
    truth = truth_grid(layout, fps, Tray())
    seg = segmentation_from_mask(truth, 370, 290)
    assert len(seg.blobs) == 3
    rp = replan(plan, fps, seg)
    check_new_plan(rp, layout, plan, fps)


@pytest.mark.parametrize("args, msg", [
    (["--observed-mask", "M", "--observed", "P"], "exactly one of"),
    ([], "exactly one of"),
    (["--observed", "P"], "needs --camera"),
    (["--observed-mask", "missing.png"], "no observed mask"),
])
def test_replan_bad_input(setup, tmp_path: Path, args: list[str], msg: str) -> None:  # type: ignore[no-untyped-def]
    folder, db, plan, fps, fps_list = setup
    (tmp_path / "M").write_bytes(b"")
    (tmp_path / "P").write_bytes(b"")
    args = [str(tmp_path / a) if a in ("M", "P", "missing.png") else a for a in args]
    out = tmp_path / "new.json"
    r = runner.invoke(app, ["replan", "--plan", str(folder / "plan.json"), "--db", str(db), "--out", str(out), *args])
    assert r.exit_code == 2, r.output
    assert msg in r.output and r.output.strip().count("\n") == 0
    assert not out.exists()


def test_replan_photo_cli(setup, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    folder, db, plan, fps, fps_list = setup
    layout, _ = midway(plan)
    img, intr, calib = photo(layout, fps_list, seed=8)
    ph, cam, tr = write_photo_inputs(tmp_path / "in", img, intr, calib)
    out = tmp_path / "new.json"
    r = runner.invoke(app, ["replan", "--plan", str(folder / "plan.json"), "--observed", str(ph), "--camera", str(cam),
                            "--tray", str(tr), "--db", str(db), "--out", str(out)])
    assert r.exit_code in (0, 1), r.output
    assert read_plan(out).metrics["on_tray"] == 3


def test_pack_observed_is_the_replan(setup, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The issue's spelling, `traypack pack --observed PHOTO --camera --tray --plan`, gives the same plan."""
    folder, db, plan, fps, fps_list = setup
    layout, _ = midway(plan)
    img, intr, calib = photo(layout, fps_list, seed=8)
    ph, cam, tr = write_photo_inputs(tmp_path / "in", img, intr, calib)
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    common = ["--plan", str(folder / "plan.json"), "--observed", str(ph), "--camera", str(cam), "--tray", str(tr),
              "--db", str(db)]
    r1 = runner.invoke(app, ["replan", *common, "--out", str(a)])
    r2 = runner.invoke(app, ["pack", *common, "--out", str(b)])
    assert r1.exit_code in (0, 1) and r2.exit_code == r1.exit_code, (r1.output, r2.output)
    pa, pb = read_plan(a), read_plan(b)
    assert [(p.name, p.x_mm, p.y_mm, p.extra.get("status")) for p in pa.placements] == \
           [(p.name, p.x_mm, p.y_mm, p.extra.get("status")) for p in pb.placements]
    r3 = runner.invoke(app, ["pack", "--observed", str(ph), "--db", str(db), "--out", str(tmp_path / "c.json")])
    assert r3.exit_code == 2 and "--plan" in r3.output and not (tmp_path / "c.json").exists()
