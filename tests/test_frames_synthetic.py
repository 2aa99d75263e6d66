"""Frames on rendered scenes with known ground truth: accuracy, round trip through `traypack localize`,
several images, extrinsics, golden poses."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from cli.main import app
from traypack.frames.detect import MarkerDetector
from traypack.frames.pose import estimate_tray_pose
from traypack.frames.render import camera_view, project, random_view, render_scene
from traypack.frames.scenes import (
    sample_plan,
    synth_camera,
    target,
    tray_corner_errors_mm,
    write_inputs,
)
from traypack.frames.transforms import T_from_position_quaternion, make_T

runner = CliRunner()
GOLDEN = Path(__file__).parent / "golden" / "frames"


def corner_errors(n_markers: int, distance_m: float, n_views: int, seed: int) -> tuple[np.ndarray, int]:
    """Tray-corner errors (mm) over random views (tilt 0-40 deg, blur, noise) and how many were refused as ambiguous."""
    calib, cam = target(n_markers), synth_camera()
    det = MarkerDetector(calib.dictionary())
    rng = np.random.default_rng(seed)
    errs, refused = [], 0
    for k in range(n_views):
        T = random_view(rng, calib, cam, distance_m)
        sc = render_scene(calib, cam, T, supersample=3, blur_sigma_px=rng.uniform(0.3, 1.0),
                          noise_sigma=rng.uniform(1.0, 4.0), seed=seed * 1000 + k)
        est = estimate_tray_pose(det.detect(sc.image), calib, cam)
        assert sorted(est.used_ids) == calib.ids
        if est.ambiguous:
            refused += 1
            continue
        errs.append(tray_corner_errors_mm(calib, est.T_camera_tray, T))
    return np.concatenate(errs), refused


def test_tray_corner_error_one_vs_four_markers_at_half_a_metre() -> None:
    one, refused1 = corner_errors(1, 0.5, 10, seed=1)
    four, refused4 = corner_errors(4, 0.5, 6, seed=2)
    assert refused4 == 0 and refused1 <= 3
    assert np.median(one) <= 2.0, np.median(one)
    assert np.median(four) < np.median(one) and np.max(four) < np.max(one)
    assert np.median(four) <= 0.5


def test_head_on_single_marker_is_flagged_ambiguous() -> None:
    calib, cam = target(1), synth_camera()
    T = camera_view(calib.markers[0].T_tray_marker[:3, 3], 1.0, 0.0, 20.0, 5.0)
    sc = render_scene(calib, cam, T, blur_sigma_px=0.8, noise_sigma=2.0, seed=1)
    est = estimate_tray_pose(MarkerDetector(calib.dictionary()).detect(sc.image), calib, cam)
    assert est.ambiguous and est.second_rms_px is not None
    # the same view with the four-marker target is not ambiguous
    calib4 = target(4)
    T4 = camera_view((0.185, 0.145, 0.0), 1.0, 0.0, 20.0, 5.0)
    sc4 = render_scene(calib4, cam, T4, blur_sigma_px=0.8, noise_sigma=2.0, seed=1)
    est4 = estimate_tray_pose(MarkerDetector(calib4.dictionary()).detect(sc4.image), calib4, cam)
    assert not est4.ambiguous and tray_corner_errors_mm(calib4, est4.T_camera_tray, T4).max() < 2.0


def _localize(files: Any, out: Path, *extra: str) -> Any:
    args = ["localize"]
    for p in files.images:
        args += ["--image", str(p)]
    args += ["--camera", str(files.camera), "--tray", str(files.tray), "--plan", str(files.plan), "--out", str(out), *extra]
    return runner.invoke(app, args)


def _xyz(d: dict[str, float]) -> np.ndarray:
    return np.array([d["x"], d["y"], d["z"]])


def _quat(d: dict[str, float]) -> np.ndarray:
    return np.array([d["x"], d["y"], d["z"], d["w"]])


@pytest.mark.parametrize("n_markers,distance", [(4, 0.6), (1, 0.5)])
def test_round_trip_plan_image_poses_back_to_pixels(tmp_path: Path, n_markers: int, distance: float) -> None:
    calib, cam, plan = target(n_markers), synth_camera(), sample_plan()
    T = random_view(np.random.default_rng(7), calib, cam, distance, max_tilt_deg=35) if n_markers == 4 else \
        camera_view((0.185, 0.02, 0.0), distance, 30.0, 10.0, 5.0)
    sc = render_scene(calib, cam, T, plan=plan, blur_sigma_px=0.7, noise_sigma=2.0, seed=3)
    files = write_inputs(tmp_path, calib, cam, plan, [sc.image])
    out = tmp_path / "poses.json"
    r = _localize(files, out, "--yaml", str(tmp_path / "poses.yaml"), "--overlay", str(tmp_path / "overlay.png"))
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    assert doc["frame_id"] == "camera" and "frame_note" in doc
    assert [o["name"] for o in doc["objects"]] == [p.name for p in plan.placed]
    assert doc["unplaced"] == ["019_pitcher_base"]
    for o in doc["objects"]:
        pos = _xyz(o["object_pose"]["pose"]["position"])
        uv = project(cam.K, make_T(), pos[None, :])[0]
        assert np.linalg.norm(uv - sc.centroids_px[o["name"]]) < 1.0, (o["name"], uv, sc.centroids_px[o["name"]])
    ys = yaml.safe_load((tmp_path / "poses.yaml").read_text())
    assert ys["verdict"] == doc["localization"]["verdict"] and len(ys["poses"]) == 2 * len(doc["objects"])
    assert {e["kind"] for e in ys["poses"]} == {"object", "hand"}
    assert (tmp_path / "overlay.png").stat().st_size > 1000


def test_hand_target_points_down_at_height_plus_clearance_in_base_frame(tmp_path: Path) -> None:
    calib, cam, plan = target(4), synth_camera(), sample_plan()
    T = random_view(np.random.default_rng(11), calib, cam, 0.7)
    sc = render_scene(calib, cam, T, plan=plan, blur_sigma_px=0.6, noise_sigma=1.5, seed=4)
    files = write_inputs(tmp_path, calib, cam, plan, [sc.image])
    T_base_camera = make_T(Rotation.from_euler("xyz", [-120, 5, -90], degrees=True), (0.05, 0.02, 1.10))
    q = Rotation.from_matrix(T_base_camera[:3, :3]).as_quat()
    (tmp_path / "tf.txt").write_text(  # saved `tf2_echo base_footprint head_rgbd_sensor_rgb_frame` output
        "At time 0.0\n- Translation: [0.050, 0.020, 1.100]\n"
        f"- Rotation: in Quaternion [{q[0]:.9f}, {q[1]:.9f}, {q[2]:.9f}, {q[3]:.9f}]\n"
        "            in RPY (radian) [0, 0, 0]\n")
    out = tmp_path / "poses.json"
    r = _localize(files, out, "--extrinsics", str(tmp_path / "tf.txt"), "--clearance-mm", "15")
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    assert doc["frame_id"] == "base_footprint" and "frame_note" not in doc
    T_base_tray_true = T_base_camera @ T
    T_bt = np.array(doc["T_base_tray"]["matrix"])
    assert np.allclose(T_bt, T_base_camera @ np.array(doc["T_camera_tray"]["matrix"]), atol=1e-6)
    tray_z = T_base_tray_true[:3, 2]
    for o, p in zip(doc["objects"], plan.placed, strict=True):
        assert o["object_pose"]["header"]["frame_id"] == "base_footprint"
        T_bo = T_from_position_quaternion(_xyz(o["object_pose"]["pose"]["position"]), _quat(o["object_pose"]["pose"]["orientation"]))
        T_bh = T_from_position_quaternion(_xyz(o["hand_pose"]["pose"]["position"]), _quat(o["hand_pose"]["pose"]["orientation"]))
        true_obj = T_base_tray_true @ np.array([p.x_mm / 1000, p.y_mm / 1000, 0, 1])
        assert np.linalg.norm(T_bo[:3, 3] - true_obj[:3]) < 0.002
        assert np.dot(T_bh[:3, 2], tray_z) < -0.999  # hand z points down onto the tray
        assert np.isclose(np.dot(T_bh[:3, 3] - T_bo[:3, 3], tray_z), (p.height_mm + 15) / 1000, atol=1e-4)
        # the object's x lies at yaw_deg from the tray's x, about the tray's z
        x_tray = np.linalg.inv(T_base_tray_true[:3, :3]) @ T_bo[:3, 0]
        assert np.isclose(np.degrees(np.arctan2(x_tray[1], x_tray[0])), p.yaw_deg, atol=0.5) or \
            np.isclose(abs(np.degrees(np.arctan2(x_tray[1], x_tray[0])) - p.yaw_deg), 360, atol=0.5)


def test_several_images_are_averaged_and_an_outlier_dropped(tmp_path: Path) -> None:
    calib, cam, plan = target(4), synth_camera(), sample_plan()
    T = random_view(np.random.default_rng(5), calib, cam, 0.8)
    shots = [render_scene(calib, cam, T, blur_sigma_px=0.8, noise_sigma=4.0, seed=s).image for s in range(3)]
    files = write_inputs(tmp_path, calib, cam, plan, shots)
    out = tmp_path / "poses.json"
    r = _localize(files, out)
    assert r.exit_code == 0, r.output
    sp = json.loads(out.read_text())["localization"]["spread"]
    assert sp["images"] == 3 and sp["inliers"] == 3 and 0 < sp["tray_corner_max_mm"] < 1.0
    # a fourth image taken after the tray was pushed 2 cm is dropped as an outlier
    moved = render_scene(calib, cam, T @ make_T(None, (0.02, 0, 0)), blur_sigma_px=0.8, noise_sigma=4.0, seed=9).image
    files = write_inputs(tmp_path / "b", calib, cam, plan, [*shots, moved])
    r = _localize(files, out)
    assert r.exit_code == 0, r.output
    loc = json.loads(out.read_text())["localization"]
    assert loc["spread"]["inliers"] == 3 and loc["images"][3]["inlier"] is False and loc["verdict"] == "check"
    T_est = np.array(json.loads(out.read_text())["T_camera_tray"]["matrix"])
    assert tray_corner_errors_mm(calib, T_est, T).max() < 1.0


def _strip(d: Any) -> Any:
    """Drop run-dependent values (timings, image paths) before comparing with the golden files."""
    if isinstance(d, dict):
        return {k: ("<image>" if k == "image" else _strip(v)) for k, v in d.items() if k != "timing_ms"}
    if isinstance(d, list):
        return [_strip(v) for v in d]
    return d


def _assert_close(a: Any, b: Any, path: str = "") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), (path, sorted(a), sorted(b) if isinstance(b, dict) else b)
        for k in a:
            _assert_close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and not isinstance(a, bool) or isinstance(b, float):
        assert b is not None and abs(float(a) - float(b)) <= 2e-4, (path, a, b)
    else:
        assert a == b, (path, a, b)


def test_golden_poses(tmp_path: Path, request: pytest.FixtureRequest) -> None:
    """A fixed scene (four markers, 0.6 m, 25 deg tilt, blur and noise) gives the poses stored in tests/golden/frames.

    Numbers agree to 2e-4 (metres, quaternion components, pixels); regenerate with ``pytest --regen-golden``."""
    calib, cam, plan = target(4), synth_camera(), sample_plan()
    T = camera_view((0.19, 0.15, 0.0), 0.6, 25.0, 30.0, 10.0)
    sc = render_scene(calib, cam, T, plan=plan, blur_sigma_px=0.8, noise_sigma=2.0, seed=42)
    files = write_inputs(tmp_path, calib, cam, plan, [sc.image])
    ext = tmp_path / "T_base_camera.yml"
    ext.write_text(yaml.safe_dump({"header": {"frame_id": "base_footprint"}, "child_frame_id": "head_rgbd_sensor_rgb_frame",
                                   "transform": {"translation": {"x": 0.1, "y": 0.0, "z": 1.0},
                                                 "rotation": {"x": 1.0, "y": 0.0, "z": 0.0, "w": 0.0}}}))
    out, out_yaml = tmp_path / "poses.json", tmp_path / "poses.yaml"
    r = _localize(files, out, "--extrinsics", str(ext), "--yaml", str(out_yaml))
    assert r.exit_code == 0, r.output
    got_json, got_yaml = _strip(json.loads(out.read_text())), yaml.safe_load(out_yaml.read_text())
    regen = bool(request.config.getoption("--regen-golden", default=False))
    gj, gy = GOLDEN / "poses.json", GOLDEN / "poses.yaml"
    if regen:
        GOLDEN.mkdir(parents=True, exist_ok=True)
        gj.write_text(json.dumps(got_json, indent=2) + "\n")
        gy.write_text(yaml.safe_dump(got_yaml, sort_keys=False))
    if not gj.is_file() or not gy.is_file():
        pytest.fail(f"golden files missing under {GOLDEN}; run pytest with --regen-golden once")
    _assert_close(json.loads(gj.read_text()), got_json)
    _assert_close(yaml.safe_load(gy.read_text()), got_yaml)
    # and the golden poses are right, not only stable: the tray corners within 1 mm of the truth
    assert tray_corner_errors_mm(calib, np.array(got_json["T_camera_tray"]["matrix"]), T).max() < 1.0


def test_round_trip_with_lens_distortion(tmp_path: Path) -> None:
    """A wide-angle camera with strong radial distortion: poses projected back (with the distortion) land within
    1 px of the rendered centroids; dropping the distortion coefficients makes localize refuse or miss."""
    import cv2

    from traypack.frames.intrinsics import CameraIntrinsics
    from traypack.frames.transforms import rvec_tvec_from_T

    base = synth_camera()
    cam = CameraIntrinsics(base.K, np.array([-0.28, 0.09, 0.0008, -0.0005, -0.012]), base.width, base.height, "wide")
    calib, plan = target(4), sample_plan()
    T = random_view(np.random.default_rng(21), calib, cam, 0.6, max_tilt_deg=30)
    sc = render_scene(calib, cam, T, plan=plan, supersample=3, blur_sigma_px=0.7, noise_sigma=2.0, seed=5)
    files = write_inputs(tmp_path, calib, cam, plan, [sc.image])
    out = tmp_path / "poses.json"
    r = _localize(files, out)
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    zero = rvec_tvec_from_T(make_T())
    for o in doc["objects"]:
        pos = _xyz(o["object_pose"]["pose"]["position"])
        uv, _ = cv2.projectPoints(pos[None, :], zero[0], zero[1], cam.K, cam.dist)
        assert np.linalg.norm(uv.ravel() - sc.centroids_px[o["name"]]) < 1.0
    assert tray_corner_errors_mm(calib, np.array(doc["T_camera_tray"]["matrix"]), T).max() < 1.0
    files.camera.write_text(CameraIntrinsics(cam.K, np.zeros(5), cam.width, cam.height).to_opencv_yaml())
    r = _localize(files, tmp_path / "nodist.json")
    assert r.exit_code == 2 and "reprojection error" in r.output


def test_overlay_draws_real_footprint_outlines_where_the_objects_are(tmp_path: Path) -> None:
    """With --db (the real YCB masks of ../shared), the overlay outlines each footprint; the outlines, projected with
    the true pose, run along the edges of the objects the renderer painted from the same masks."""
    ycb = Path(__file__).parents[1].parent / "shared" / "ycb" / "masks"
    if not (ycb / "index.csv").is_file():
        pytest.skip(f"../shared/ycb/masks is absent ({ycb})")
    import cv2

    from traypack.db import MaskDB, import_folder
    from traypack.frames.overlay import footprint_outline_tray_mm

    db_path = tmp_path / "ycb.sqlite"
    with MaskDB.create(db_path) as db:
        import_folder(db, ycb)
        plan = sample_plan()
        fps = db.footprints([p.name for p in plan.placed])
    calib, cam = target(4), synth_camera()
    T = camera_view((0.185, 0.145, 0.0), 0.6, 20.0, 15.0, 5.0)
    sc = render_scene(calib, cam, T, plan=plan, footprints=fps, supersample=3, blur_sigma_px=0.6, noise_sigma=1.0, seed=2)
    files = write_inputs(tmp_path / "in", calib, cam, plan, [sc.image])
    with_db, without = tmp_path / "with.png", tmp_path / "without.png"
    assert _localize(files, tmp_path / "a.json", "--overlay", str(with_db), "--db", str(db_path)).exit_code == 0
    assert _localize(files, tmp_path / "b.json", "--overlay", str(without)).exit_code == 0

    def magenta(p: Path) -> int:
        im = cv2.imread(str(p))
        return int(np.count_nonzero((im[:, :, 0] > 200) & (im[:, :, 1] < 60) & (im[:, :, 2] > 200)))

    assert magenta(with_db) > 2 * magenta(without)
    gray = sc.image.astype(int)
    on_edge = []
    for fp, p in zip(fps, plan.placed, strict=True):
        for c in footprint_outline_tray_mm(fp, p):
            uv = project(cam.K, T, np.column_stack([c / 1000, np.zeros(len(c))]))
            for u, v in np.round(uv).astype(int):
                win = gray[v - 2 : v + 3, u - 2 : u + 3]
                on_edge.append(win.min() < 120 and win.max() > 150)  # object (95) and tray floor (175) both near
    assert np.mean(on_edge) > 0.9, np.mean(on_edge)


def test_markers_on_two_planes_act_as_one_rigid_target() -> None:
    """One marker flat in front of the tray and one standing on the far wall (facing the robot): all eight
    corners are solved together and the tray corners come out within a millimetre."""
    from traypack.frames.calibration import parse_tray_calibration

    calib = parse_tray_calibration({
        "tray": {"length_mm": 370, "width_mm": 290}, "dictionary": "DICT_6X6_250", "marker_size_mm": 80,
        "markers": [{"id": 5, "position_mm": [185, -60, 0], "yaw_deg": 0},
                    {"id": 9, "position_mm": [185, 300, 60], "rpy_deg": [90, 0, 0]}]})
    assert not calib.coplanar()
    cam = synth_camera()
    T = camera_view((0.185, 0.12, 0.02), 0.6, 40.0, 10.0, 5.0)
    sc = render_scene(calib, cam, T, supersample=3, blur_sigma_px=0.7, noise_sigma=2.0, seed=8)
    est = estimate_tray_pose(MarkerDetector(calib.dictionary()).detect(sc.image), calib, cam)
    assert est.used_ids == [5, 9] and not est.ambiguous
    assert est.reprojection_rms_px < 0.5
    assert tray_corner_errors_mm(calib, est.T_camera_tray, T).max() < 1.0
