"""Experiment II on synthetic tray photos with known placement shifts (traypack.report.actual)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.conftest import GOLDEN
from tests.report_scenes import (
    assert_image_close,
    catalog_db,
    footprints,
    photo,
    shifted,
)
from traypack.pack import PackSettings, Tray, plan_objects
from traypack.plan import Placement, read_plan, write_plan
from traypack.report.actual import (
    figure6,
    measure_photo,
    rectify,
    segment_tray,
    tray_pose_from_photo,
)

GOLD = GOLDEN / "report"


@pytest.fixture(scope="module")
def scene_plan(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest):  # type: ignore[no-untyped-def]
    """The 7 demo objects laid out with room around them (planned once with a 20 mm gap and a 12 mm wall margin,
    so that shifts of a few mm keep them apart and on the tray), stored as a fixed input under
    tests/golden/report/ so these tests do not move when the planner changes (rewritten with --regen-golden)."""
    db = catalog_db(tmp_path_factory.mktemp("cat"))
    fps = footprints(db)
    path = GOLD / "scene_plan.json"
    if request.config.getoption("--regen-golden") or not path.exists():
        write_plan(plan_objects(fps, Tray(margin_mm=12.0), PackSettings(gap_mm=20.0, hand=None)), path)
    plan = read_plan(path)
    assert plan.metrics["placed"] == 7
    return plan, fps


def known_shifts(plan, seed: int = 1, r: float = 8.0) -> dict[str, tuple[float, float]]:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    return {p.name: (float(rng.uniform(-r, r)), float(rng.uniform(-r, r))) for p in plan.placed}


def test_shifts_recovered_within_2mm(scene_plan) -> None:  # type: ignore[no-untyped-def]
    plan, fps = scene_plan
    truth = known_shifts(plan)
    img, intr, calib = photo(shifted(plan, truth), fps)
    res = measure_photo(plan, img, intr, calib, {f.name: f for f in fps})
    assert not res.missing and not res.extra
    assert len(res.matched) == 7
    errs = []
    for m in res.matched:
        dx, dy = truth[m.name]
        errs.append(np.hypot(m.dx_mm - dx, m.dy_mm - dy))
        assert abs(m.dx_mm - dx) <= 2.0 and abs(m.dy_mm - dy) <= 2.0, (m.name, m.dx_mm, dx, m.dy_mm, dy)
    true_avg = np.mean([np.hypot(*v) for v in truth.values()]) / 10
    assert res.average_distance_cm == pytest.approx(true_avg, abs=0.2)
    j = res.to_json()
    assert j["average"]["distance_cm"] == pytest.approx(res.average_distance_cm, abs=1e-3)
    print(f"experiment II recovery error: mean {np.mean(errs):.2f} mm, max {np.max(errs):.2f} mm")


def test_unmatched_and_extra_are_listed(scene_plan) -> None:  # type: ignore[no-untyped-def]
    plan, fps = scene_plan
    names = [p.name for p in plan.placed]
    gone = min(plan.placed, key=lambda p: p.x_mm).name  # far from the stray object below
    layout = shifted(plan, {}, keep=[n for n in names if n != gone])
    # an object the plan does not know, far from every planned one: a 60 mm disc near the free end
    cube = next(f for f in fps if f.name == "007_tuna_fish_can")
    free_x = plan.metrics["used_length_mm"] + 45.0
    layout.placements.append(Placement(cube.name + "_stray", 99, True, None, free_x, 145.0, 0.0, 33.0, cube.mask_sha256()))
    stray = type(cube)(name=cube.name + "_stray", mask=cube.mask, mm_per_px=cube.mm_per_px, height_mm=33.0)
    img, intr, calib = photo(layout, fps + [stray], seed=4)
    res = measure_photo(plan, img, intr, calib, {f.name: f for f in fps})
    assert [m["name"] for m in res.missing] == [gone]
    assert len(res.extra) == 1
    assert res.extra[0]["centroid_mm"][0] == pytest.approx(free_x, abs=3.0)
    assert len(res.matched) == 6
    j = res.to_json()
    assert j["not_found"][0]["name"] == gone and j["extra"][0]["reason"]


def test_touching_objects_are_split(scene_plan) -> None:  # type: ignore[no-untyped-def]
    """Two objects pushed into contact still give two matched objects with their own shifts."""
    plan, fps = scene_plan
    placed = plan.placed
    a, b = placed[0], min(placed[1:], key=lambda p: np.hypot(p.x_mm - placed[0].x_mm, p.y_mm - placed[0].y_mm))
    img0, intr, calib = photo(shifted(plan, {}), fps)
    T, _ = tray_pose_from_photo(img0, intr, calib)
    seg0 = segment_tray(rectify(img0, intr, T, 370, 290))
    assert len(seg0.blobs) == 7
    # move b towards a until they touch (gap 20 mm on the plan): 19 mm along the line between them
    d = np.array([a.x_mm - b.x_mm, a.y_mm - b.y_mm])
    d = d / np.linalg.norm(d)
    move = {b.name: (float(d[0] * 19.0), float(d[1] * 19.0))}
    img, intr, calib = photo(shifted(plan, move), fps)
    res = measure_photo(plan, img, intr, calib, {f.name: f for f in fps})
    assert len(res.matched) == 7 and not res.missing
    mb = next(m for m in res.matched if m.name == b.name)
    assert np.hypot(mb.dx_mm - move[b.name][0], mb.dy_mm - move[b.name][1]) <= 6.0


def test_golden_fixed_scene(scene_plan, regen_golden: bool) -> None:  # type: ignore[no-untyped-def]
    plan, fps = scene_plan
    truth = known_shifts(plan, seed=5, r=6.0)
    img, intr, calib = photo(shifted(plan, truth), fps, seed=9)
    byn = {f.name: f for f in fps}
    res = measure_photo(plan, img, intr, calib, byn)
    got = {m.name: [round(m.dx_mm, 1), round(m.dy_mm, 1)] for m in res.matched}
    path = GOLD / "actual_shifts.json"
    if regen_golden:
        path.write_text(json.dumps({"shifts_mm": got, "truth_mm": {k: [round(v[0], 2), round(v[1], 2)] for k, v in truth.items()}},
                                   indent=2) + "\n")
    want = json.loads(path.read_text())
    assert set(got) == set(want["shifts_mm"])
    for k, v in got.items():
        assert v == pytest.approx(want["shifts_mm"][k], abs=0.5), k
    assert_image_close(figure6(plan, res, byn), GOLD / "figure6.png", regen_golden)


def test_object_plane_moves_along_the_camera_ray() -> None:
    """A camera 600 mm straight above tray point (100, 100): a floor point 50 mm off the nadir seen as the top of
    a 120 mm object lies 50 * (1 - 120/600) = 40 mm off it."""
    from traypack.frames.transforms import inv_T, look_at
    from traypack.report.actual import _to_plane

    T_tray_camera = look_at((0.1, 0.1, 0.6), (0.1, 0.1, 0.0), up=(0, 1, 0))
    x, y = _to_plane(inv_T(T_tray_camera), (150.0, 100.0), 120.0)
    assert x == pytest.approx(140.0, abs=1e-6) and y == pytest.approx(100.0, abs=1e-6)
