"""Frames file formats and frame math: intrinsics, extrinsics, tray calibration, transforms, plan -> poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from traypack.errors import BadInput
from traypack.frames.calibration import parse_tray_calibration, read_tray_calibration
from traypack.frames.extrinsics import read_extrinsics
from traypack.frames.intrinsics import CameraIntrinsics, read_intrinsics
from traypack.frames.pose import combine_estimates
from traypack.frames.poses import T_object_hand, plan_poses
from traypack.frames.scenes import sample_plan, target
from traypack.frames.transforms import (
    T_from_position_quaternion,
    T_from_rvec_tvec,
    apply_T,
    inv_T,
    make_T,
    position_quaternion,
    rvec_tvec_from_T,
)

ARUCO = Path(__file__).parents[1].parent / "shared" / "aruco"
needs_aruco = pytest.mark.skipif(not ARUCO.is_dir(), reason=f"../shared/aruco is absent ({ARUCO})")


@needs_aruco
def test_reads_opencv_tutorial_intrinsics() -> None:
    a = read_intrinsics(ARUCO / "tutorial_camera_params.yml")
    assert np.allclose(a.K, [[628.158, 0, 324.099], [0, 628.156, 260.908], [0, 0, 1]])
    assert a.dist.shape == (5,) and a.width is None
    b = read_intrinsics(ARUCO / "tutorial_camera_charuco.yml")
    assert (b.width, b.height) == (640, 480) and abs(b.K[0, 0] - 452.51072219637672) < 1e-9
    a.check_image((480, 640, 3))
    with pytest.raises(BadInput, match="640x480"):
        b.check_image((960, 1280))


def test_opencv_yaml_round_trip_and_ros_camera_info(tmp_path: Path) -> None:
    K = np.array([[537.1, 0, 319.2], [0, 536.9, 241.7], [0, 0, 1]])
    d = np.array([0.1, -0.2, 0.001, 0.002, 0.05])
    p = tmp_path / "cam.yml"
    p.write_text(CameraIntrinsics(K, d, 640, 480).to_opencv_yaml())
    back = read_intrinsics(p)
    assert np.allclose(back.K, K) and np.allclose(back.dist, d) and (back.width, back.height) == (640, 480)
    ros = tmp_path / "ros.yaml"  # camera_calibration_parsers layout
    ros.write_text(yaml.safe_dump({"image_width": 640, "image_height": 480, "camera_name": "head_rgbd_sensor",
                                   "camera_matrix": {"rows": 3, "cols": 3, "data": K.ravel().tolist()},
                                   "distortion_model": "plumb_bob",
                                   "distortion_coefficients": {"rows": 1, "cols": 5, "data": d.tolist()}}))
    r = read_intrinsics(ros)
    assert np.allclose(r.K, K) and np.allclose(r.dist, d) and r.width == 640
    echo = tmp_path / "info.yaml"  # `rostopic echo -n1 camera_info`
    echo.write_text(yaml.safe_dump({"height": 480, "width": 640, "distortion_model": "plumb_bob", "D": d.tolist(),
                                    "K": K.ravel().tolist(), "R": np.eye(3).ravel().tolist()}))
    e = read_intrinsics(echo)
    assert np.allclose(e.K, K) and e.height == 480
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"K": [1, 2, 3]}))
    with pytest.raises(BadInput, match="9"):
        read_intrinsics(bad)


def test_extrinsics_forms_agree(tmp_path: Path) -> None:
    R = Rotation.from_euler("xyz", [-100, 3, -88], degrees=True)
    t = [0.08, -0.01, 1.05]
    q = R.as_quat()
    T = make_T(R, t)
    (tmp_path / "a.yml").write_text(yaml.safe_dump({"translation": t, "rotation": q.tolist()}))
    (tmp_path / "b.yml").write_text(yaml.safe_dump({
        "header": {"frame_id": "base_link"}, "child_frame_id": "head_rgbd_sensor_rgb_frame",
        "transform": {"translation": dict(zip("xyz", t, strict=True)), "rotation": dict(zip("xyzw", q.tolist(), strict=True))}}))
    (tmp_path / "c.json").write_text(json.dumps({"matrix": T.tolist()}))
    (tmp_path / "d.txt").write_text("At time 12.5\n- Translation: [0.080, -0.010, 1.050]\n"
                                    f"- Rotation: in Quaternion [{q[0]:.6f}, {q[1]:.6f}, {q[2]:.6f}, {q[3]:.6f}]\n")
    (tmp_path / "e.txt").write_text(  # ROS 2 tf2_echo prints several blocks; the last one counts
        "At time 0.0\n- Translation: [9.0, 9.0, 9.0]\n- Rotation: in Quaternion (xyzw) [0.0, 0.0, 0.0, 1.0]\n"
        "At time 0.5\n- Translation: [0.080, -0.010, 1.050]\n"
        f"- Rotation: in Quaternion (xyzw) [{q[0]:.6f}, {q[1]:.6f}, {q[2]:.6f}, {q[3]:.6f}]\n"
        "- Rotation: in RPY (radian) [0.1, 0.2, 0.3]\n- Matrix:\n  1.0 0.0 0.0 0.0\n")
    got = {n: read_extrinsics(tmp_path / n) for n in ("a.yml", "b.yml", "c.json", "d.txt", "e.txt")}
    for e in got.values():
        assert np.allclose(e.T_base_camera, T, atol=1e-5)
    assert got["b.yml"].frame_id == "base_link" and got["a.yml"].frame_id == "base_footprint"
    (tmp_path / "e.yml").write_text(yaml.safe_dump({"translation": t, "rotation": [0, 0, 0, 2]}))
    with pytest.raises(BadInput, match="unit quaternion"):
        read_extrinsics(tmp_path / "e.yml")


def test_tray_calibration_rotation_forms_and_errors(tmp_path: Path) -> None:
    base = {"tray": {"length_mm": 370, "width_mm": 290}, "dictionary": "DICT_6X6_250", "marker_size_mm": 80}
    doc = {**base, "markers": [
        {"id": 1, "position_mm": [10, 20, 0], "yaw_deg": 90},
        {"id": 2, "position_mm": [10, 20, 30], "rpy_deg": [90, 0, 0], "size_mm": 40},
        {"id": 3, "quaternion_xyzw": Rotation.from_euler("z", 90, degrees=True).as_quat().tolist()}]}
    c = parse_tray_calibration(doc)
    m1, m2, m3 = c.markers
    assert np.allclose(m1.T_tray_marker[:3, 3], [0.01, 0.02, 0]) and np.allclose(m1.T_tray_marker[:3, :3], m3.T_tray_marker[:3, :3])
    assert m2.size_mm == 40 and m1.size_mm == 80 and not c.coplanar()
    # corners of marker 1 (yaw 90): its top-left corner lies towards tray -x, +y... rotated: (-h, h) -> (-h, -h)
    assert np.allclose(m1.corners_tray()[0], [0.01 - 0.04, 0.02 - 0.04, 0])
    # the YAML written back reads the same
    p = tmp_path / "t.yml"
    p.write_text(c.to_yaml())
    again = read_tray_calibration(p)
    for a, b in zip(c.markers, again.markers, strict=True):
        assert a.id == b.id and np.allclose(a.T_tray_marker, b.T_tray_marker, atol=1e-9)
    for bad, words in [({**base, "markers": [{"id": 1}, {"id": 1}]}, "twice"),
                       ({**base, "markers": [{"id": 300}]}, "not in the dictionary"),
                       ({**base, "markers": [{"id": 1}], "corner_refinement": "magic"}, "corner_refinement"),
                       ({**base, "dictionary": "DICT_9X9_1", "markers": [{"id": 1}]}, "unknown ArUco dictionary"),
                       ({**base, "markers": [{"id": 1, "yaw_deg": 0, "rpy_deg": [0, 0, 0]}]}, "both")]:
        with pytest.raises(BadInput, match=words):
            parse_tray_calibration(bad)


@needs_aruco
def test_tray_calibration_with_custom_dictionary_file(tmp_path: Path) -> None:
    (tmp_path / "dict.yml").write_text((ARUCO / "tutorial_dict.yml").read_text())
    p = tmp_path / "tray.yml"
    p.write_text(yaml.safe_dump({"tray": {"length_mm": 370, "width_mm": 290}, "dictionary": "dict.yml",
                                 "marker_size_mm": 40, "markers": [{"id": 34}]}))
    assert read_tray_calibration(p).dictionary().bytesList.shape[0] == 35


def test_transform_conventions() -> None:
    rng = np.random.default_rng(0)
    T_a_b = make_T(Rotation.random(random_state=1), rng.normal(size=3))
    T_b_c = make_T(Rotation.random(random_state=2), rng.normal(size=3))
    p_c = rng.normal(size=(5, 3))
    assert np.allclose(apply_T(T_a_b @ T_b_c, p_c), apply_T(T_a_b, apply_T(T_b_c, p_c)))
    assert np.allclose(inv_T(T_a_b) @ T_a_b, np.eye(4))
    pos, q = position_quaternion(T_a_b)
    assert q[3] >= 0 and np.allclose(T_from_position_quaternion(pos, q), T_a_b)
    # quaternion order is x, y, z, w: a quarter turn about z
    assert np.allclose(position_quaternion(make_T(Rotation.from_euler("z", 90, degrees=True)))[1],
                       [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    rvec, tvec = rvec_tvec_from_T(T_a_b)
    assert np.allclose(T_from_rvec_tvec(rvec, tvec), T_a_b)


def test_plan_poses_follow_the_tray_convention() -> None:
    plan = sample_plan()
    poses = plan_poses(plan, np.eye(4), "tray", clearance_mm=10)
    assert [p.placement.name for p in poses] == [p.name for p in plan.placed]
    mug = next(p for p in poses if p.placement.name == "025_mug")
    assert np.allclose(mug.T_frame_object[:3, 3], [0.095, 0.225, 0])
    assert np.isclose(np.degrees(np.arctan2(mug.T_frame_object[1, 0], mug.T_frame_object[0, 0])), -30)
    assert np.allclose(mug.T_frame_hand[:3, 3], [0.095, 0.225, 0.09]) and np.allclose(mug.T_frame_hand[:3, 2], [0, 0, -1])
    assert np.allclose(T_object_hand(80, 10)[:3, 0], [1, 0, 0])


def test_combine_estimates_drops_an_outlier() -> None:
    calib = target(4)
    base = make_T(Rotation.from_euler("x", 170, degrees=True), (0.1, 0.0, 0.7))
    rng = np.random.default_rng(3)
    Ts = [base @ make_T(Rotation.from_rotvec(rng.normal(0, 2e-4, 3)), rng.normal(0, 2e-4, 3)) for _ in range(4)]
    Ts.append(base @ make_T(None, (0.01, 0, 0)))
    c = combine_estimates(Ts, calib.tray_corners_m())
    assert c.inliers == [0, 1, 2, 3]
    assert np.abs(apply_T(c.T_camera_tray, calib.tray_corners_m()) - apply_T(base, calib.tray_corners_m())).max() < 5e-4
    assert 0 < c.spread_corner_max_mm < 2
