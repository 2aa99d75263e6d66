"""Frames on OpenCV's real ArUco tutorial photos (../shared/aruco): detection counts, pose, AprilTag offset."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from traypack.frames.calibration import MarkerSpec, TrayCalibration
from traypack.frames.charuco import CharucoBoardSpec, detect_charuco
from traypack.frames.detect import MarkerDetector
from traypack.frames.intrinsics import read_intrinsics
from traypack.frames.markers import load_dictionary
from traypack.frames.pose import estimate_tray_pose, marker_candidates
from traypack.frames.transforms import T_from_rvec_tvec, make_T

ARUCO = Path(__file__).parents[1].parent / "shared" / "aruco"
pytestmark = pytest.mark.skipif(not ARUCO.is_dir(), reason=f"../shared/aruco is absent ({ARUCO}): real ArUco photos "
                                "live beside the repository only")
METHODS = ["none", "subpix", "contour", "apriltag"]


def _img(name: str) -> np.ndarray:
    im = cv2.imread(str(ARUCO / name))
    assert im is not None, name
    return im


@pytest.mark.parametrize("method", METHODS)
def test_single_markers_ids(method: str) -> None:
    det = MarkerDetector(load_dictionary("DICT_6X6_250"), method)
    assert {d.id for d in det.detect(_img("singlemarkersoriginal.jpg"))} == {23, 40, 62, 98, 124, 203}


@pytest.mark.parametrize("method", ["none", "apriltag"])
def test_grid_board_with_custom_dictionary(method: str) -> None:
    det = MarkerDetector(load_dictionary(str(ARUCO / "tutorial_dict.yml")), method)
    ids = [d.id for d in det.detect(_img("gboriginal.jpg"))]
    assert sorted(ids) == list(range(35))


def test_charuco_board_markers_and_corners() -> None:
    det = MarkerDetector(load_dictionary("DICT_6X6_250"), "apriltag")
    assert sorted(d.id for d in det.detect(_img("choriginal.jpg"))) == list(range(17))
    img_pts, obj_pts = detect_charuco(_img("choriginal.jpg"), CharucoBoardSpec(5, 7, 40, 20, "DICT_6X6_250"))
    assert len(img_pts) == 24 and obj_pts.shape == (24, 3)


def test_apriltag_corners_agree_with_subpixel_after_offset() -> None:
    """The half-pixel shift of OpenCV's AprilTag refinement is removed: corners agree with cornerSubPix's."""
    d = load_dictionary("DICT_6X6_250")
    img = _img("singlemarkersoriginal.jpg")
    a = {m.id: m.corners for m in MarkerDetector(d, "apriltag").detect(img)}
    s = {m.id: m.corners for m in MarkerDetector(d, "subpix").detect(img)}
    diff = np.concatenate([a[i] - s[i] for i in a])
    assert np.all(np.abs(diff.mean(axis=0)) < 0.15), diff.mean(axis=0)
    # OpenCV's raw AprilTag corners sit about half a pixel down-right of the sub-pixel ones
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    corners, ids, _ = cv2.aruco.ArucoDetector(d, p).detectMarkers(img)
    raw = np.concatenate([c.reshape(4, 2) - s[int(i)] for c, i in zip(corners, ids.ravel(), strict=True)])
    assert np.all(np.abs(raw.mean(axis=0) - 0.5) < 0.15), raw.mean(axis=0)


def test_cropped_apriltag_refinement_equals_full_image() -> None:
    d = load_dictionary(str(ARUCO / "tutorial_dict.yml"))
    img = _img("gboriginal.jpg")
    full = {m.id: m.corners for m in MarkerDetector(d, "apriltag", crop=False).detect(img)}
    crop = {m.id: m.corners for m in MarkerDetector(d, "apriltag").detect(img)}
    assert full.keys() == crop.keys()
    dev = np.array([np.abs(full[i] - crop[i]).max() for i in full])
    # the crop sees a little less of the neighbouring markers, so AprilTag's segmentation may differ slightly
    assert np.median(dev) < 0.08 and dev.max() < 0.3, dev


def test_marker_40_pose_matches_opencv_solvepnp() -> None:
    intr = read_intrinsics(ARUCO / "tutorial_camera_params.yml")
    dets = {m.id: m for m in MarkerDetector(load_dictionary("DICT_6X6_250"), "apriltag").detect(_img("singlemarkersoriginal.jpg"))}
    m40 = dets[40]
    h = 0.025
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, m40.corners, intr.K, intr.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    assert ok
    T_cv = T_from_rvec_tvec(rvec, tvec)
    T_ours, _ = marker_candidates(m40, 50.0, intr)[0]
    assert np.allclose(T_ours, T_cv, atol=1e-9)
    # as a one-marker tray target with the marker at the tray origin, T_camera_tray is the marker's pose
    calib = TrayCalibration(370, 290, "DICT_6X6_250", [MarkerSpec(40, 50.0, make_T())])
    est = estimate_tray_pose([m40], calib, intr)
    assert np.allclose(est.T_camera_tray, T_cv, atol=1e-9)
    assert est.reprojection_rms_px < 1.0 and 0.2 < est.T_camera_tray[2, 3] < 2.0
    assert est.used_ids == [40]


def test_several_real_markers_pose_ignores_unknown_ids() -> None:
    """A target made of two markers of the photo: placing them where marker 40's pose says they are gives a pose
    whose reprojection is small, and the other markers are reported as ignored."""
    intr = read_intrinsics(ARUCO / "tutorial_camera_params.yml")
    dets = MarkerDetector(load_dictionary("DICT_6X6_250"), "apriltag").detect(_img("singlemarkersoriginal.jpg"))
    by = {m.id: m for m in dets}
    T40, _ = marker_candidates(by[40], 50.0, intr)[0]
    T62, _ = marker_candidates(by[62], 50.0, intr)[0]
    calib = TrayCalibration(370, 290, "DICT_6X6_250",
                            [MarkerSpec(40, 50.0, make_T()), MarkerSpec(62, 50.0, np.linalg.inv(T40) @ T62)])
    est = estimate_tray_pose(dets, calib, intr)
    assert est.used_ids == [40, 62]
    assert est.ignored_ids == [23, 98, 124, 203]
    assert est.reprojection_rms_px < 1.0


def test_localize_cli_on_the_real_photo(tmp_path: Path) -> None:
    """`traypack localize` with marker 40 of the photo as a one-marker tray target (origin at its centre)."""
    import json

    import yaml
    from typer.testing import CliRunner

    from cli.main import app
    from traypack.frames.scenes import sample_plan
    from traypack.plan import write_plan

    tray = tmp_path / "tray.yml"
    tray.write_text(yaml.safe_dump({"tray": {"length_mm": 370, "width_mm": 290}, "dictionary": "DICT_6X6_250",
                                    "marker_size_mm": 50, "markers": [{"id": 40, "position_mm": [0, 0, 0]}]}))
    from traypack.frames.calibration import read_tray_calibration

    plan = sample_plan()  # the marker lies on the floor corner: the plan must be one made for this calibration
    plan.tray["calibration_sha256"] = read_tray_calibration(tray).sha256()
    write_plan(plan, tmp_path / "plan.json")
    out, overlay = tmp_path / "poses.json", tmp_path / "overlay.png"
    r = CliRunner().invoke(app, ["localize", "--image", str(ARUCO / "singlemarkersoriginal.jpg"),
                                 "--camera", str(ARUCO / "tutorial_camera_params.yml"), "--tray", str(tray),
                                 "--plan", str(tmp_path / "plan.json"), "--out", str(out), "--overlay", str(overlay)])
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    img = doc["localization"]["images"][0]
    assert img["markers_used"] == [40] and img["markers_ignored"] == [23, 62, 98, 124, 203]
    intr = read_intrinsics(ARUCO / "tutorial_camera_params.yml")
    m40 = next(m for m in MarkerDetector(load_dictionary("DICT_6X6_250")).detect(_img("singlemarkersoriginal.jpg")) if m.id == 40)
    h = 0.025
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)
    _, rvec, tvec = cv2.solvePnP(obj, m40.corners, intr.K, intr.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    assert np.allclose(np.array(doc["T_camera_tray"]["matrix"]), T_from_rvec_tvec(rvec, tvec), atol=1e-6)
    # one 5 cm marker extrapolated over a 37 cm tray: usable, but flagged for a look
    assert doc["localization"]["verdict"] == "check" and doc["frame_id"] == "camera"
    assert cv2.imread(str(overlay)).shape == (480, 640, 3)
