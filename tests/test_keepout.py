"""Markers are floor that is taken: keep-outs from the tray calibration, on the grid, in plans, and the refusals
of plans made for another calibration."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from cli.main import app
from tests.conftest import GOLDEN, REPO
from tests.report_scenes import catalog_db, footprints
from traypack.errors import BadInput
from traypack.frames.calibration import parse_tray_calibration, read_tray_calibration
from traypack.keepout import KEEPOUT_GROW_CELLS, KeepOut, keepout_cells
from traypack.pack import PackSettings, Tray, plan_objects
from traypack.pack.validate import check_plan, footprint_cells
from traypack.plan import Plan, read_plan, write_plan

runner = CliRunner()


def run(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def tray_doc(markers: list[dict], quiet: float | None = None, size: float = 100.0) -> dict:
    d = {"schema": "traypack.tray/1", "tray": {"length_mm": 370, "width_mm": 290}, "dictionary": "DICT_6X6_250",
         "marker_size_mm": size, "markers": markers}
    if quiet is not None:
        d["quiet_zone_mm"] = quiet
    return d


def write_tray(path: Path, doc: dict) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def inside_convex(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (n, 2) strictly inside the convex polygon (k, 2) (either winding)."""
    sgn = None
    ok = np.ones(len(pts), bool)
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        c = (b[0] - a[0]) * (pts[:, 1] - a[1]) - (b[1] - a[1]) * (pts[:, 0] - a[0])
        if sgn is None:
            sgn = np.sign(np.sum(np.sign(c))) or 1.0
        ok &= c * sgn > 0
    return ok


def cell_centres(cells: np.ndarray, tray: Tray) -> np.ndarray:
    rr, cc = np.nonzero(cells)
    return np.stack([(cc + 0.5) * tray.mm_per_px, tray.width_mm - (rr + 0.5) * tray.mm_per_px], axis=1)


def test_keepout_cells_take_every_cell_near_the_polygon() -> None:
    """A cell is taken exactly when the square of half-side KEEPOUT_GROW_CELLS cells around its centre meets the
    polygon (brute force: a fine sample of every square in the polygon, or of the polygon's outline in the square)."""
    poly = np.array([[40.3, 20.7], [80.1, 35.2], [65.4, 72.9], [30.0, 55.5]])
    shape, res, width = (60, 70), 1.5, 90.0
    got = keepout_cells([KeepOut("k", poly)], shape, res, width)
    rows, cols = shape
    half = KEEPOUT_GROW_CELLS * res
    s = np.linspace(-half, half, 61)
    t = np.linspace(0, 1, 4001)[:, None]
    outline = np.concatenate([poly[i] + t * (poly[(i + 1) % 4] - poly[i]) for i in range(4)])
    want = np.zeros(shape, bool)
    for r in range(rows):
        for c in range(cols):
            cx, cy = (c + 0.5) * res, width - (r + 0.5) * res
            X, Y = np.meshgrid(cx + s, cy + s)
            want[r, c] = inside_convex(poly, np.stack([X.ravel(), Y.ravel()], axis=1)).any() or bool(
                ((np.abs(outline[:, 0] - cx) < half) & (np.abs(outline[:, 1] - cy) < half)).any())
    assert got.any()
    assert (want != got).sum() <= 0.005 * got.sum()  # tangent touches only


def test_markers_on_the_floor_become_keepouts() -> None:
    doc = tray_doc([{"id": 0, "position_mm": [70, 70, 0]},  # on the floor
                    {"id": 1, "position_mm": [185, -70, 0]},  # in front of the tray: its quiet zone ends at -10
                    {"id": 2, "position_mm": [300, -55, 0], "quiet_zone_mm": 20},  # its quiet zone reaches in
                    {"id": 3, "position_mm": [200, 150, 150]}])  # above the tray: not on the floor
    calib = parse_tray_calibration(doc)
    ks = {k.label: k for k in calib.keepouts()}
    assert set(ks) == {"marker 0", "marker 2"}
    assert np.allclose(np.sort(ks["marker 0"].polygon_mm[:, 0]), [10, 10, 130, 130])
    assert np.allclose(np.sort(ks["marker 2"].polygon_mm[:, 1])[-1], 15.0)
    with pytest.raises(BadInput):
        parse_tray_calibration(tray_doc([{"id": 0, "quiet_zone_mm": -1}]))


def test_calibration_sha_ignores_formatting_not_geometry(tmp_path: Path) -> None:
    doc = tray_doc([{"id": 0, "position_mm": [70, 70, 0]}])
    a = read_tray_calibration(write_tray(tmp_path / "a.yml", doc))
    b_doc = dict(doc, corner_refinement="subpix")
    b = read_tray_calibration(write_tray(tmp_path / "b.yml", b_doc))
    assert a.sha256() == b.sha256()
    for change in ({"markers": [{"id": 0, "position_mm": [71, 70, 0]}]}, {"quiet_zone_mm": 12},
                   {"marker_size_mm": 90}):
        c = read_tray_calibration(write_tray(tmp_path / "c.yml", {**doc, **change}))
        assert c.sha256() != a.sha256(), change


@pytest.fixture(scope="module")
def cat_fps(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    db = catalog_db(tmp_path_factory.mktemp("cat"))
    return db, footprints(db)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x=st.floats(20, 350), y=st.floats(20, 270), yaw=st.floats(0, 90), size=st.floats(20, 110),
       quiet=st.floats(0, 15))
def test_plans_never_cover_a_keepout(cat_fps, x: float, y: float, yaw: float, size: float, quiet: float) -> None:  # type: ignore[no-untyped-def]
    _, fps = cat_fps
    calib = parse_tray_calibration(tray_doc([{"id": 0, "position_mm": [x, y, 0], "yaw_deg": yaw, "size_mm": size}],
                                            quiet=quiet))
    tray = Tray.from_calibration(calib)
    plan = plan_objects(fps[:5], tray, PackSettings(hand=None))
    assert check_plan(plan, fps, tray).ok
    poly = calib.keepouts()[0].polygon_mm
    for p in plan.placed:
        fp = next(f for f in fps if f.name == p.name)
        cells = footprint_cells(fp, p.x_mm, p.y_mm, p.yaw_deg, Tray())
        assert not inside_convex(poly, cell_centres(cells, Tray())).any(), p.name
        # nor does the footprint's outline: its pixel corners stay out of the marker square grown by the quiet zone
        ys, xs = np.nonzero(fp.mask)
        cu, cv = fp.centroid_px
        corners = np.concatenate([np.stack([(xs + dx - cu), -(ys + dy - cv)], 1) for dx in (0, 1) for dy in (0, 1)])
        a = np.deg2rad(p.yaw_deg)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        world = corners * fp.mm_per_px @ R.T + np.array([p.x_mm, p.y_mm])
        assert not inside_convex(poly, world).any(), p.name


def strip(d: dict) -> dict:
    d = dict(d)
    d.pop("timing_ms", None)
    return d


def test_golden_marker_tray_plan(cat_fps, tmp_path: Path, regen_golden: bool) -> None:  # type: ignore[no-untyped-def]
    """The seven demo objects on a tray whose 100 mm marker lies on the floor at (70, 70) mm: all placed, none on
    the marker or its quiet zone, the plan records the calibration (sha256 and keep-outs)."""
    db, fps = cat_fps
    tray = write_tray(tmp_path / "tray.yml", tray_doc([{"id": 0, "position_mm": [70, 70, 0]}]))
    out = tmp_path / "plan.json"
    r = run("pack", "--db", db, "--objects-file", REPO / "data" / "demo_objects.txt", "--tray", tray,
            "--out", out, "--png", tmp_path / "plan.png", "--wall-cap", "inf")
    assert r.exit_code == 0, r.output
    assert "kept free: marker 0" in r.output
    got = json.loads(out.read_text())
    calib = read_tray_calibration(tray)
    assert got["tray"]["calibration_sha256"] == calib.sha256()
    assert [k["label"] for k in got["tray"]["keepouts"]] == ["marker 0"]
    plan = read_plan(out)
    assert plan.metrics["placed"] == 7
    assert check_plan(plan, fps, Tray.from_json(plan.tray), hand=None).ok
    g = GOLDEN / "pack" / "plan_marker_tray.json"
    if regen_golden:
        g.write_text(json.dumps(strip(got), indent=2) + "\n")
        pytest.skip("golden file regenerated")
    assert g.exists(), f"missing golden {g}: run pytest --regen-golden once"
    assert strip(got) == json.loads(g.read_text())


def test_plans_for_another_calibration_are_refused(cat_fps, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """localize, replan and report refuse a plan made for another tray calibration, with one line, exit 2."""
    db, fps = cat_fps
    t_a = write_tray(tmp_path / "a.yml", tray_doc([{"id": 0, "position_mm": [70, 70, 0]}]))
    t_b = write_tray(tmp_path / "b.yml", tray_doc([{"id": 0, "position_mm": [300, 220, 0]}]))
    plan = plan_objects(fps[:3], Tray.from_calibration(read_tray_calibration(t_a)), PackSettings())
    write_plan(plan, tmp_path / "plan.json")
    # a plan made without a calibration, for a tray whose marker lies on the floor
    write_plan(plan_objects(fps[:3], Tray(), PackSettings()), tmp_path / "plain.json")
    img = tmp_path / "img.png"
    import cv2

    cv2.imwrite(str(img), np.full((480, 640, 3), 200, np.uint8))
    cam = REPO.parent / "shared" / "aruco" / "tutorial_camera_params.yml"
    if not cam.is_file():
        pytest.skip(f"{cam} is absent (../shared)")
    for plan_file, tray_file, what in ((tmp_path / "plan.json", t_b, "was made for tray calibration"),
                                       (tmp_path / "plain.json", t_a, "without a tray calibration")):
        for args in (["localize", "--image", img, "--camera", cam, "--tray", tray_file, "--plan", plan_file,
                      "--out", tmp_path / "poses.json"],
                     ["replan", "--plan", plan_file, "--observed", img, "--camera", cam, "--tray", tray_file,
                      "--db", db, "--out", tmp_path / "new.json"],
                     ["report", plan_file, "--tray", tray_file, "--db", db, "--out", tmp_path / "rep"]):
            r = run(*args)
            assert r.exit_code == 2, (args[0], r.output)
            assert what in r.output and r.output.count("error:") == 1, r.output
            assert not (tmp_path / "poses.json").exists() and not (tmp_path / "new.json").exists()
            assert not (tmp_path / "rep").exists()
    # the plan's own calibration is accepted by report
    r = run("report", tmp_path / "plan.json", "--tray", t_a, "--db", db, "--out", tmp_path / "rep")
    assert r.exit_code == 0, r.output


def test_replan_keeps_markers_free(cat_fps, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A re-plan around an observed tray never puts an object on the marker, even when the observation is empty."""
    from traypack.report.actual import segmentation_from_mask
    from traypack.report.feedback import replan

    db, fps = cat_fps
    calib = parse_tray_calibration(tray_doc([{"id": 0, "position_mm": [185, 145, 0]}], quiet=10))
    tray = Tray.from_calibration(calib)
    plan = plan_objects(fps, tray, PackSettings(hand=None))
    # the observed mask shows the marker (a dark square) and an unknown object where the first object should go
    mask = np.zeros((290, 370), np.uint8)
    mask[290 - 195 : 290 - 95, 135:235] = 255  # the marker, as a segmenter would see it
    first = plan.placed[0]
    mask[int(290 - first.y_mm) - 10 : int(290 - first.y_mm) + 10, int(first.x_mm) - 10 : int(first.x_mm) + 10] = 255
    rp = replan(plan, fps, segmentation_from_mask(mask, 370, 290), tray)
    assert not rp.extra or all(abs(e["centroid_mm"][0] - 185) > 30 for e in rp.extra)  # the marker is no object
    poly = calib.keepouts()[0].polygon_mm
    for p in rp.plan.placed:
        fp = next(f for f in fps if f.name == p.name)
        cells = footprint_cells(fp, p.x_mm, p.y_mm, p.yaw_deg, Tray())
        assert not inside_convex(poly, cell_centres(cells, Tray())).any(), p.name
    assert rp.plan.tray["calibration_sha256"] == calib.sha256()


def test_plan_tray_round_trip() -> None:
    calib = parse_tray_calibration(tray_doc([{"id": 0, "position_mm": [70, 70, 0]}]))
    t = Tray.from_calibration(calib, 0.5, 2.0)
    back = Tray.from_json(json.loads(json.dumps(t.to_json())))
    assert back.calibration_sha256 == t.calibration_sha256
    assert np.array_equal(back.usable(), t.usable())
    p = Plan(tray=t.to_json(), strategy="compact", order="height", placements=[], metrics={})
    assert Plan.from_json(p.to_json()).tray["keepouts"] == t.to_json()["keepouts"]
