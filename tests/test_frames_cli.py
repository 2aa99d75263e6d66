"""The frames commands through the CLI: refusals (exit 2, one line, nothing written), marker, calibrate-camera."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from PIL import Image
from typer.testing import CliRunner

from cli.main import app
from traypack.frames.calibration import read_tray_calibration
from traypack.frames.charuco import CharucoBoardSpec
from traypack.frames.detect import MarkerDetector
from traypack.frames.intrinsics import pinhole, read_intrinsics
from traypack.frames.markers import load_dictionary
from traypack.frames.render import (
    camera_view,
    random_view,
    render_scene,
    render_texture,
)
from traypack.frames.scenes import (
    SceneFiles,
    sample_plan,
    synth_camera,
    target,
    write_inputs,
)

runner = CliRunner()
ARUCO = Path(__file__).parents[1].parent / "shared" / "aruco"


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> SceneFiles:
    """A four-marker scene at 0.7 m written to disk once for the refusal tests."""
    calib, cam, plan = target(4), synth_camera(), sample_plan()
    T = random_view(np.random.default_rng(3), calib, cam, 0.7)
    img = render_scene(calib, cam, T, plan=plan, blur_sigma_px=0.7, noise_sigma=2.0, seed=1).image
    return write_inputs(tmp_path_factory.mktemp("scene"), calib, cam, plan, [img])


def _run(files: SceneFiles, out_dir: Path, **over: str) -> tuple[int, str, list[Path]]:
    args = {"--image": str(files.images[0]), "--camera": str(files.camera), "--tray": str(files.tray),
            "--plan": str(files.plan), "--out": str(out_dir / "poses.json"), "--yaml": str(out_dir / "poses.yaml"),
            "--overlay": str(out_dir / "overlay.png")}
    args.update(over)
    argv = ["localize"] + [x for kv in args.items() for x in kv]
    r = runner.invoke(app, argv)
    written = [p for p in (out_dir / "poses.json", out_dir / "poses.yaml", out_dir / "overlay.png") if p.exists()]
    return r.exit_code, r.output, written


def _assert_refused(code: int, output: str, written: list[Path], *words: str) -> None:
    assert code == 2, output
    lines = [ln for ln in output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and ";" in lines[0], output
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert written == [], written


def test_localize_writes_all_outputs(scene: SceneFiles, tmp_path: Path) -> None:
    code, out, written = _run(scene, tmp_path)
    assert code == 0, out
    assert len(written) == 3 and "verdict good" in out


def test_refuses_image_without_markers(scene: SceneFiles, tmp_path: Path) -> None:
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((960, 1280), 128, np.uint8))
    _assert_refused(*_run(scene, tmp_path, **{"--image": str(blank)}), "no marker of the tray found")


def test_refuses_markers_not_in_calibration(scene: SceneFiles, tmp_path: Path) -> None:
    doc = yaml.safe_load(scene.tray.read_text())
    for m in doc["markers"]:
        m["id"] += 10
    tray = tmp_path / "other.yml"
    tray.write_text(yaml.safe_dump(doc))
    _assert_refused(*_run(scene, tmp_path, **{"--tray": str(tray)}), "0, 1, 2, 3", "lists only 10, 11, 12, 13")


def test_refuses_high_reprojection_error(scene: SceneFiles, tmp_path: Path) -> None:
    doc = yaml.safe_load(scene.tray.read_text())
    doc["markers"][2]["position_mm"][0] += 30.0  # the calibration puts one marker 3 cm off
    tray = tmp_path / "off.yml"
    tray.write_text(yaml.safe_dump(doc))
    _assert_refused(*_run(scene, tmp_path, **{"--tray": str(tray)}), "reprojection error", "above 2 px")


def test_refuses_ambiguous_single_marker(tmp_path: Path) -> None:
    calib, cam, plan = target(1), synth_camera(), sample_plan()
    T = camera_view(calib.markers[0].T_tray_marker[:3, 3], 1.0, 0.0, 20.0, 5.0)
    img = render_scene(calib, cam, T, blur_sigma_px=0.8, noise_sigma=2.0, seed=1).image
    files = write_inputs(tmp_path / "in", calib, cam, plan, [img])
    _assert_refused(*_run(files, tmp_path), "ambiguous", "only one marker")


def test_refuses_intrinsics_for_another_image_size(scene: SceneFiles, tmp_path: Path) -> None:
    cam = tmp_path / "cam640.yml"
    cam.write_text(pinhole(640, 480, 320).to_opencv_yaml())
    _assert_refused(*_run(scene, tmp_path, **{"--camera": str(cam)}), "1280x960", "640x480")
    # without a stored size, a principal point far from the image centre gives it away
    if ARUCO.is_dir():
        _assert_refused(*_run(scene, tmp_path, **{"--camera": str(ARUCO / "tutorial_camera_params.yml")}),
                        "principal point")


def test_refuses_plan_for_another_tray(scene: SceneFiles, tmp_path: Path) -> None:
    doc = json.loads(scene.plan.read_text())
    doc["tray"]["length_mm"] = 400
    plan = tmp_path / "plan400.json"
    plan.write_text(json.dumps(doc))
    _assert_refused(*_run(scene, tmp_path, **{"--plan": str(plan)}), "400 x 290", "370 x 290")


@pytest.mark.parametrize("bad", ["not: [valid", "tray: {length_mm: 370}\n", "{}\n"])
def test_refuses_broken_tray_calibration(scene: SceneFiles, tmp_path: Path, bad: str) -> None:
    tray = tmp_path / "bad.yml"
    tray.write_text(bad)
    _assert_refused(*_run(scene, tmp_path, **{"--tray": str(tray)}))


def test_refuses_non_rigid_extrinsics(scene: SceneFiles, tmp_path: Path) -> None:
    ext = tmp_path / "ext.json"
    ext.write_text(json.dumps({"matrix": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}))
    _assert_refused(*_run(scene, tmp_path, **{"--extrinsics": str(ext)}), "not a rigid transform")


def test_marker_png_prints_at_true_size_and_detects(tmp_path: Path) -> None:
    out = tmp_path / "m.png"
    r = runner.invoke(app, ["marker", "--id", "23", "--size-mm", "50", "--dpi", "300", "--out", str(out)])
    assert r.exit_code == 0, r.output
    with Image.open(out) as im:
        assert round(im.info["dpi"][0]) == 300
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    dets = MarkerDetector(load_dictionary("DICT_6X6_250"), "apriltag").detect(img)
    assert [d.id for d in dets] == [23]
    side_px = np.linalg.norm(dets[0].corners[1] - dets[0].corners[0])
    assert abs(side_px / 300 * 25.4 - 50.0) < 0.3  # black square 50 mm wide on paper
    # a white quiet zone of at least one cell (50 mm / 8) surrounds the black square; the label lies outside it
    x0, y0 = np.floor(dets[0].corners.min(axis=0)).astype(int)
    x1, y1 = np.ceil(dets[0].corners.max(axis=0)).astype(int)
    q = int(np.ceil(side_px / 8))
    ring = img[y0 - q : y1 + q + 1, x0 - q : x1 + q + 1].copy()
    ring[q:-q, q:-q] = 255
    assert ring.min() == 255
    assert runner.invoke(app, ["marker", "--id", "999", "--out", str(tmp_path / "x.png")]).exit_code == 2
    assert not (tmp_path / "x.png").exists()


def test_tray_sheet_lays_markers_out_as_calibrated(scene: SceneFiles, tmp_path: Path) -> None:
    out = tmp_path / "sheet.png"
    r = runner.invoke(app, ["marker", "--tray", str(scene.tray), "--dpi", "100", "--out", str(out)])
    assert r.exit_code == 0, r.output
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    calib = read_tray_calibration(scene.tray)
    dets = {d.id: d for d in MarkerDetector(calib.dictionary(), "apriltag").detect(img)}
    assert sorted(dets) == calib.ids
    # sheet pixel -> tray mm is an axis-aligned scale: check marker centres against the calibration
    ppm = 100 / 25.4
    c = np.array([dets[i].corners.mean(axis=0) for i in calib.ids])
    t = np.array([m.T_tray_marker[:2, 3] * 1000 for m in calib.markers])
    assert np.allclose(np.diff(c[:, 0]) / ppm, np.diff(t[:, 0]), atol=0.6)
    assert np.allclose(-np.diff(c[:, 1]) / ppm, np.diff(t[:, 1]), atol=0.6)


def test_calibrate_camera_from_rendered_charuco_photos(tmp_path: Path) -> None:
    spec = CharucoBoardSpec(5, 7, 40, 20, "DICT_6X6_250")
    tex = cv2.copyMakeBorder(spec.board().generateImage((500, 700)), 50, 50, 50, 50, cv2.BORDER_CONSTANT, value=255)
    cam, ppm = pinhole(1280, 960, 900), 100 / 0.04
    photos = tmp_path / "photos"
    photos.mkdir()
    for k in range(6):
        T = camera_view((0.12, -0.16, 0.0), 0.55 + 0.04 * k, 15 + 5 * k, 60 * k, 10 * k)
        cv2.imwrite(str(photos / f"v{k}.png"), render_texture(tex, ppm, cam, T, blur_sigma_px=0.6, noise_sigma=2, seed=k))
    out = tmp_path / "camera.yml"
    r = runner.invoke(app, ["calibrate-camera", "--charuco", str(photos), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "reprojection error" in r.output and "from 6 of 6 photos" in r.output
    intr = read_intrinsics(out)
    assert (intr.width, intr.height) == (1280, 960)
    assert abs(intr.K[0, 0] / 900 - 1) < 0.015 and abs(intr.K[1, 1] / 900 - 1) < 0.015
    assert abs(intr.K[0, 2] - 639.5) < 8 and abs(intr.K[1, 2] - 479.5) < 8
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert 0 < fs.getNode("avg_reprojection_error").real() < 0.3
    fs.release()


def test_calibrate_camera_refuses_too_few_photos(tmp_path: Path) -> None:
    if not ARUCO.is_dir():
        pytest.skip(f"../shared/aruco is absent ({ARUCO})")
    photos = tmp_path / "one"
    photos.mkdir()
    (photos / "choriginal.jpg").write_bytes((ARUCO / "choriginal.jpg").read_bytes())
    out = tmp_path / "camera.yml"
    r = runner.invoke(app, ["calibrate-camera", "--charuco", str(photos), "--out", str(out)])
    assert r.exit_code == 2 and "only 1 photo(s)" in r.output and not out.exists()
