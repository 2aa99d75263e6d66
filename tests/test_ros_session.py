"""The ROS node's parameters and requests without ROS (traypack.ros.params, traypack.ros.session): real DB,
rendered camera frames, the library's refusals."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.report_scenes import catalog_db, footprints
from traypack.db import MaskDB
from traypack.errors import BadInput
from traypack.frames.calibration import TrayCalibration
from traypack.frames.intrinsics import pinhole
from traypack.frames.render import camera_view, render_scene
from traypack.frames.scenes import synth_camera, target
from traypack.frames.transforms import inv_T, make_T
from traypack.plan import Plan, write_plan
from traypack.ros.params import NodeParams
from traypack.ros.session import Frame, TraySession, check_static_camera

OBJECTS = ["007_tuna_fish_can", "061_foam_brick", "010_potted_meat_can", "025_mug"]
T_BASE_TRAY = make_T(Rotation.from_euler("z", -90, degrees=True), (0.40, 0.185, 0.72))
T_CAMERA_TRAY = camera_view((0.185, 0.145, 0.0), 0.75, 20.0, 0.0, 3.0)


def _params(folder: Path, **over: Any) -> NodeParams:
    values = {"db": str(folder / "catalog.sqlite"), "tray_calibration": str(folder / "tray.yml"), "objects": OBJECTS,
              "time_budget": 0.0, **over}
    return NodeParams.read(lambda name, default: values.get(name, default))


def _frame(image: np.ndarray, name: str = "cam@1.0", T_base_camera: np.ndarray | None = None) -> Frame:
    T = T_BASE_TRAY @ inv_T(T_CAMERA_TRAY) if T_base_camera is None else T_base_camera
    return Frame(name, image, synth_camera(), T, "base_footprint", "head_rgbd_sensor_rgb_frame", 1.0)


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray, np.ndarray]:
    folder = tmp_path_factory.mktemp("rosless")
    catalog_db(folder)
    calib = target(4)
    (folder / "tray.yml").write_text(calib.to_yaml(), encoding="utf-8")
    good = render_scene(calib, synth_camera(), T_CAMERA_TRAY, blur_sigma_px=0.7, noise_sigma=2.0, seed=1).image
    blank_calib = TrayCalibration(calib.length_mm, calib.width_mm, calib.dictionary_spec, [])
    blank = render_scene(blank_calib, synth_camera(), T_CAMERA_TRAY, blur_sigma_px=0.7, noise_sigma=2.0, seed=1).image
    return folder, good, blank


# -- parameters -----------------------------------------------------------------------------------------------
def test_params_defaults_are_the_cli_defaults() -> None:
    p = NodeParams.read(lambda name, default: default)
    s = p.pack_settings()
    assert (s.strategy, s.order, s.gap_mm, s.rotations, s.hand.name if s.hand else None) == ("compact", "height", 2.0, 24, "hsr")
    assert (p.base_frame, p.tray_frame, p.images, p.rectified) == ("base_footprint", "tray", 1, True)
    assert p.wall_cap_s() is None and p.localize_settings().clearance_mm == 20.0


@pytest.mark.parametrize(("name", "value", "words"), [
    ("workers", "two", "~workers"), ("workers", 0, "~workers must be 1.."), ("images", 99, "~images"),
    ("rectified", "maybe", "~rectified"), ("gap_mm", [1], "~gap_mm"), ("objects", ["025_mug", 7], "~objects"),
    ("resolution", 0.0, "~resolution"), ("clearance_mm", -1.0, "~clearance_mm"), ("base_frame", "", "~base_frame"),
    ("wall_cap", -1.0, "~wall_cap"), ("hand", "claw", "unknown hand"), ("strategy", "best", "unknown strategy"),
])
def test_bad_parameters_are_refused_by_name(tmp_path: Path, name: str, value: Any, words: str) -> None:
    with pytest.raises(BadInput, match=words.replace(".", r"\.")):
        p = _params(tmp_path, **{name: value})
        p.pack_settings()


def test_params_accept_ros_spellings(tmp_path: Path) -> None:
    p = _params(tmp_path, objects="025_mug, 007_tuna_fish_can  061_foam_brick", rectified="false", wall_cap=float("inf"),
                time_budget=2, seed=3.0)
    assert p.object_names() == ["025_mug", "007_tuna_fish_can", "061_foam_brick"]
    assert p.rectified is False and p.wall_cap_s() == float("inf") and p.time_budget == 2.0 and p.seed == 3
    f = tmp_path / "objects.txt"
    f.write_text("# two mugs\n025_mug x2\n", encoding="utf-8")
    assert _params(tmp_path, objects=[], objects_file=str(f)).object_names() == ["025_mug", "025_mug"]
    with pytest.raises(BadInput, match="no objects to plan"):
        _params(tmp_path, objects=[]).object_names()
    with pytest.raises(BadInput, match="~db is not set"):
        _params(tmp_path, db="").db_path()


def test_params_robot_profile_and_markers_on_the_floor(tmp_path: Path) -> None:
    """~robot gives the hand and the placement error (overridden one by one, as on the CLI); the tray of a
    calibration with a marker on the floor keeps it free."""
    p = _params(tmp_path, robot="hsr")
    hand, err, prof = p.robot_model()
    assert hand is not None and hand.finger_width_mm == 40.0 and (err.sigma_mm, err.yaw_sigma_deg) == (2.4, 0.5)
    req = p.plan_request()
    assert req.risk.max_risk == 0.05 and req.risk_aware and prof is not None and prof.name == "hsr"
    hand, err, _ = _params(tmp_path, robot="hsr", hand="none", placement_sigma_mm=1.0).robot_model()
    assert hand is None and (err.sigma_mm, err.yaw_sigma_deg) == (1.0, 0.5)
    assert not _params(tmp_path).plan_request().risk_aware  # no robot, no error: today's planner
    with pytest.raises(BadInput, match="one grid"):  # as the CLI: the risk-aware planner searches on one grid
        _params(tmp_path, robot="hsr", search_resolution=2.0).plan_request()
    doc = {"tray": {"length_mm": 370, "width_mm": 290}, "dictionary": "DICT_6X6_250", "marker_size_mm": 100,
           "markers": [{"id": 0, "position_mm": [70, 70, 0]}]}
    from traypack.frames.calibration import parse_tray_calibration

    tray = _params(tmp_path).tray(parse_tray_calibration(doc))
    assert [k.label for k in tray.keepouts] == ["marker 0"] and not tray.usable()[200, 70]
    with pytest.raises(BadInput, match="robot profile"):
        _params(tmp_path, robot="nosuch").robot_model()


# -- requests -------------------------------------------------------------------------------------------------
def test_plan_localises_in_the_base_frame(setup: tuple[Path, np.ndarray, np.ndarray]) -> None:
    folder, good, _ = setup
    s = TraySession()
    out = s.make_plan(_params(folder), [_frame(good)])
    assert s.plan is out.plan and out.plan.metrics["placed"] == len(OBJECTS)
    loc = out.localization
    assert loc.frame_id == "base_footprint" and loc.verdict == "good"
    assert np.linalg.norm(loc.T_frame_tray[:3, 3] - T_BASE_TRAY[:3, 3]) < 2e-3
    assert [op.placement.name for op in out.to_place] == [p.name for p in out.plan.placed]
    # each object sits on the tray floor at its planned place, in the base frame
    for op in out.to_place:
        p = op.placement
        want = T_BASE_TRAY @ np.array([p.x_mm / 1000, p.y_mm / 1000, 0.0, 1.0])
        assert np.linalg.norm(op.T_frame_object[:3, 3] - want[:3]) < 3e-3
    doc = out.poses_json()
    assert doc["schema"] == "traypack.poses/1" and doc["to_place"] == [o["name"] for o in doc["objects"]]


def test_a_refused_request_leaves_the_session_as_it_was(setup: tuple[Path, np.ndarray, np.ndarray]) -> None:
    folder, good, blank = setup
    s = TraySession()
    with pytest.raises(BadInput, match="no plan yet"):
        s.relocate(_params(folder), [_frame(good)])
    with pytest.raises(BadInput, match="no marker of the tray found"):
        s.make_plan(_params(folder), [_frame(blank)])
    assert s.plan is None
    first = s.make_plan(_params(folder), [_frame(good)]).plan
    for run in (s.relocate, s.replan):
        with pytest.raises(BadInput, match="no marker of the tray found"):
            run(_params(folder), [_frame(blank)])
        assert s.plan is first
    with pytest.raises(BadInput, match="not in the DB|no object|unknown"):
        s.make_plan(_params(folder, objects=["no_such_object"]), [_frame(good)])
    assert s.plan is first


def test_several_frames_of_a_still_camera(setup: tuple[Path, np.ndarray, np.ndarray]) -> None:
    folder, good, _ = setup
    calib = target(4)
    second = render_scene(calib, synth_camera(), T_CAMERA_TRAY, blur_sigma_px=0.7, noise_sigma=2.0, seed=2).image
    s = TraySession()
    out = s.make_plan(_params(folder), [_frame(good, "cam@1.0"), _frame(second, "cam@1.5")])
    assert len(out.localization.estimates) == 2 and out.localization.combined.inliers == [0, 1]
    moved = T_BASE_TRAY @ inv_T(T_CAMERA_TRAY) @ make_T(None, (0.004, 0.0, 0.0))
    with pytest.raises(BadInput, match="the camera moved between the 2 frames"):
        s.relocate(_params(folder), [_frame(good), _frame(second, "cam@1.5", moved)])
    other = replace(_frame(second, "cam@1.5"), intrinsics=pinhole(1280, 960, 700.0))
    with pytest.raises(BadInput, match="camera_info of cam@1.5 differs"):
        check_static_camera([_frame(good), other])


def test_plan_file_of_another_db_or_tray_is_refused(setup: tuple[Path, np.ndarray, np.ndarray], tmp_path: Path) -> None:
    folder, good, _ = setup
    s = TraySession()
    plan = s.make_plan(_params(folder), [_frame(good)]).plan
    write_plan(plan, tmp_path / "plan.json")
    s2 = TraySession()
    assert s2.load_plan(_params(folder), str(tmp_path / "plan.json")).placements == plan.placements
    assert len(s2.relocate(_params(folder), [_frame(good)]).to_place) == len(OBJECTS)
    # a DB whose mask of one object differs
    other = tmp_path / "other.sqlite"
    fps = footprints(folder / "catalog.sqlite", OBJECTS)
    mask = fps[1].mask.copy()
    mask[:, mask.shape[1] // 2] = False
    with MaskDB.create(other) as db:
        db.add_many([fps[0], replace(fps[1], mask=mask), *fps[2:]])
    with pytest.raises(BadInput, match="not the one the plan was made with.*set ~db"):
        TraySession().load_plan(_params(folder, db=str(other)), str(tmp_path / "plan.json"))
    with pytest.raises(BadInput, match="not the one the plan was made with"):
        s2.relocate(_params(folder, db=str(other)), [_frame(good)])
    # a plan for a 400 mm tray
    big = Plan.from_json({**plan.to_json(), "tray": {**plan.tray, "length_mm": 400.0}})
    write_plan(big, tmp_path / "big.json")
    with pytest.raises(BadInput, match="400 x 290"):
        TraySession().load_plan(_params(folder), str(tmp_path / "big.json"))


def test_replan_keeps_what_is_on_the_tray(setup: tuple[Path, np.ndarray, np.ndarray]) -> None:
    folder, good, _ = setup
    s = TraySession()
    plan = s.make_plan(_params(folder), [_frame(good)]).plan
    lay = Plan.from_json(plan.to_json())
    lay.placements = lay.placed[:2]
    fps = footprints(folder / "catalog.sqlite", OBJECTS)
    photo = render_scene(target(4), synth_camera(), T_CAMERA_TRAY, lay, fps, blur_sigma_px=0.7, noise_sigma=2.0,
                         seed=4).image
    out = s.replan(_params(folder), [_frame(photo)])
    assert out.replan is not None and set(out.replan.on_tray) == {p.name for p in lay.placements}
    assert [op.placement.name for op in out.to_place] == [p.name for p in plan.placed[2:]]
    assert s.plan is out.plan and out.request == "replan"


def test_one_list_of_debian_packages() -> None:
    """The apt line of the Makefile, of the node's own error message, of docs/ros.md and of the README name the
    same packages."""
    import re

    from tests.conftest import REPO
    from traypack.ros import APT_PACKAGES

    make = (REPO / "Makefile").read_text(encoding="utf-8")
    listed = re.search(r"^ROS_APT := (.*?)\n(?!\t)", make, re.S | re.M)
    assert listed is not None
    make_pkgs = listed.group(1).replace("\\\n", " ").split()
    assert make_pkgs == APT_PACKAGES.split()
    for doc in (REPO / "docs" / "ros.md", REPO / "README.md"):
        line = re.search(r"sudo apt-get install (.*?)#", doc.read_text(encoding="utf-8"), re.S)
        assert line is not None, doc
        assert line.group(1).replace("\\\n", " ").split() == make_pkgs, doc
