"""True scale: intrinsics files, pinhole scale at the object's top, ArUco floor markers, resampling."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from traypack.collect.camera import read_camera_file
from traypack.collect.capture import Job, SourceImage
from traypack.collect.classical import ClassicalSegmenter
from traypack.collect.pipeline import CollectConfig, collect
from traypack.collect.register import footprint_mask
from traypack.collect.scale import Scale, check_heights, scale_from_camera
from traypack.collect.synth import (
    DEFAULT_K,
    load_ycb_footprints,
    make_topview,
    write_camera_file,
)
from traypack.errors import BadInput

SHARED = Path(__file__).parents[1].parent / "shared"
MASKS = SHARED / "ycb" / "masks"
TUTORIAL_CAM = SHARED / "aruco" / "tutorial_camera_params.yml"


def _numbers_after(text: str, key: str) -> list[float]:
    block = text.split(key, 1)[1]
    data = re.search(r"data:\s*\[([^\]]*)\]", block, re.DOTALL)
    assert data is not None
    return [float(v) for v in data.group(1).replace("\n", " ").split(",")]


@pytest.mark.skipif(not TUTORIAL_CAM.is_file(), reason="../shared/aruco not present")
def test_reads_the_tutorial_camera_file() -> None:
    cam = read_camera_file(TUTORIAL_CAM)
    text = TUTORIAL_CAM.read_text()
    assert np.allclose(cam.camera_matrix.ravel(), _numbers_after(text, "camera_matrix"))
    assert np.allclose(cam.dist_coeffs, _numbers_after(text, "distortion_coefficients"))
    assert cam.has_distortion and cam.image_size is None


def test_camera_file_round_trip_and_size_check(tmp_path: Path) -> None:
    K = np.array([[800.0, 0, 400], [0, 810.0, 300], [0, 0, 1]])
    write_camera_file(tmp_path / "c.yml", K, image_size=(800, 600))
    cam = read_camera_file(tmp_path / "c.yml")
    assert np.allclose(cam.camera_matrix, K) and not cam.has_distortion and cam.image_size == (800, 600)
    cam.check_image_size(800, 600, "image")
    with pytest.raises(BadInput, match="800x600"):
        cam.check_image_size(640, 480, "image")
    (tmp_path / "bad.yml").write_text("%YAML:1.0\nfoo: 1\n")
    with pytest.raises(BadInput, match="camera_matrix"):
        read_camera_file(tmp_path / "bad.yml")


def test_pinhole_scale_is_taken_at_the_top_and_heights_are_checked() -> None:
    cam_k = np.array([[600.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    from traypack.collect.camera import CameraIntrinsics

    cam = CameraIntrinsics(cam_k, np.zeros(5), None, "mem", "0")
    for H, h in [(500.0, 20.0), (500.0, 250.0), (1200.0, 30.0)]:
        s = scale_from_camera(cam, H, h)
        # a length L mm at height h spans L * f / (H - h) pixels
        assert s.mm_per_px_x * (600.0 / (H - h)) == pytest.approx(1.0)
        assert s.mm_per_px_y * (500.0 / (H - h)) == pytest.approx(1.0)
    for H, h in [(0.0, 10.0), (-1.0, 10.0), (500.0, 500.0), (500.0, 700.0), (500.0, 0.0), (float("nan"), 10.0)]:
        with pytest.raises(BadInput):
            check_heights(H, h, "x")


def test_resampling_preserves_size_in_mm() -> None:
    m = np.zeros((300, 400), bool)
    m[100:200, 50:250] = True  # 200 x 100 px
    fp = footprint_mask(m, Scale(0.5, 0.25, "mm-per-px"), mm_per_px=1.0)
    ys, xs = np.nonzero(fp)
    assert xs.max() - xs.min() + 1 == pytest.approx(100, abs=1)  # 200 px * 0.5 mm
    assert ys.max() - ys.min() + 1 == pytest.approx(25, abs=1)  # 100 px * 0.25 mm
    assert fp[:2].sum() == 0 and fp[-2:].sum() == 0  # 2 px empty border
    up = footprint_mask(m, Scale(2.0, 2.0, "mm-per-px"), mm_per_px=1.0)
    assert np.count_nonzero(up) == pytest.approx(200 * 100 * 4, rel=0.02)


def test_distortion_is_removed_before_scaling() -> None:
    K = DEFAULT_K
    dist = np.array([0.25, -0.1, 0.0, 0.0, 0.0])
    ideal = np.zeros((480, 640), np.uint8)
    cv2.rectangle(ideal, (430, 300), (600, 440), 1, -1)  # off-centre, where distortion bites
    # render what the distorting lens sees: distorted pixel p shows the ideal point undistortPoints(p)
    grid = np.stack(np.meshgrid(np.arange(640), np.arange(480)), axis=-1).reshape(-1, 1, 2).astype(np.float32)
    und = cv2.undistortPoints(grid, K, dist, P=K).reshape(480, 640, 2)
    seen = cv2.remap(ideal.astype(np.float32), und[..., 0], und[..., 1], cv2.INTER_LINEAR) >= 0.5
    from traypack.collect.camera import CameraIntrinsics

    with_dist = CameraIntrinsics(K, dist, None, "mem", "0")
    no_dist = CameraIntrinsics(K, np.zeros(5), None, "mem", "0")
    s = Scale(0.5, 0.5, "camera")
    truth = footprint_mask(ideal > 0, s)
    fixed = footprint_mask(seen, s, camera=with_dist)
    raw = footprint_mask(seen, s, camera=no_dist)
    err_fixed = abs(int(fixed.sum()) - int(truth.sum())) / truth.sum()
    err_raw = abs(int(raw.sum()) - int(truth.sum())) / truth.sum()
    assert err_fixed < 0.01 < err_raw


@pytest.fixture(scope="module")
def brick() -> np.ndarray:
    if not (MASKS / "index.csv").is_file():
        pytest.skip("../shared/ycb/masks not present")
    return {n: m for n, m, _ in load_ycb_footprints(MASKS)}["061_foam_brick"]


def _run(img: np.ndarray, height: float, cfg: CollectConfig, background: np.ndarray | None = None):
    _ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    src = SourceImage(rgb=img, data=buf.tobytes(), ext=".png", path=None, metadata={})
    job = Job(image="mem:img", name="brick", prompt="foam brick", height_mm=height)
    return collect([job], ClassicalSegmenter(background), cfg, None, preloaded={"mem:img": src})[0]


@pytest.mark.parametrize("height", [20.0, 120.0, 250.0])
def test_tall_and_flat_objects_come_out_at_true_size(brick, tmp_path, height) -> None:
    """The same footprint as a 20, 120 or 250 mm tall prism from 500 mm: its area comes back within 3%."""
    v = make_topview(brick, height, np.random.default_rng(int(height)), offset_mm=(0.0, 0.0))
    write_camera_file(tmp_path / "cam.yml")
    cfg = CollectConfig(camera=read_camera_file(tmp_path / "cam.yml"), camera_height_mm=500.0, dry_run=True)
    out = _run(v.image, height, cfg, v.background)
    assert out.ok, out.reason
    assert out.area_mm2 == pytest.approx(float(brick.sum()), rel=0.03)
    # measuring at the floor instead would have scaled the area by (H / (H - h))²
    assert out.mm_per_px_image == pytest.approx((500.0 - height) / DEFAULT_K[0, 0])


def _with_marker(img: np.ndarray, marker_mm: float, camera_height_mm: float) -> np.ndarray:
    """Paste a DICT_4X4_50 marker (id 7) of side ``marker_mm`` lying on the floor, with a white quiet zone."""
    side = round(marker_mm * DEFAULT_K[0, 0] / camera_height_mm)
    mk = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), 7, side)
    q = side // 6
    tile = np.full((side + 2 * q, side + 2 * q), 255, np.uint8)
    tile[q : q + side, q : q + side] = mk
    out = img.copy()
    out[20 : 20 + tile.shape[0], 20 : 20 + tile.shape[1]] = tile[..., None]
    return out


def test_aruco_marker_on_the_floor_gives_the_scale(brick) -> None:
    h = 51.4
    v = make_topview(brick, h, np.random.default_rng(3), offset_mm=(30.0, -10.0))
    img = _with_marker(v.image, 50.0, 500.0)
    cfg = CollectConfig(aruco_mm=50.0, camera_height_mm=500.0, dry_run=True)
    out = _run(img, h, cfg)  # no background shot: the marker is cut out of the detections
    assert out.ok, out.reason
    assert out.area_mm2 == pytest.approx(float(brick.sum()), rel=0.04)
    missing = _run(v.image, h, cfg)
    assert not missing.ok and "marker" in (missing.reason or "")


def test_outline_height_sets_where_the_silhouette_is_measured(brick, tmp_path) -> None:
    """An object whose widest part sits low (here a 50 mm prism under a thin 150 mm mast) is measured there."""
    v = make_topview(brick, 50.0, np.random.default_rng(9), offset_mm=(0.0, 0.0))
    write_camera_file(tmp_path / "cam.yml")
    cfg = CollectConfig(camera=read_camera_file(tmp_path / "cam.yml"), camera_height_mm=500.0, dry_run=True)
    _ok, buf = cv2.imencode(".png", v.image)
    src = SourceImage(rgb=v.image, data=buf.tobytes(), ext=".png", path=None, metadata={})
    seg = ClassicalSegmenter(v.background)
    at_top = collect([Job("m", "b", "brick", 150.0)], seg, cfg, None, preloaded={"m": src})[0]
    at_outline = collect([Job("m", "b", "brick", 150.0, outline_height_mm=50.0)], seg, cfg, None, preloaded={"m": src})[0]
    truth = float(brick.sum())
    assert at_outline.area_mm2 == pytest.approx(truth, rel=0.03)
    assert at_top.area_mm2 == pytest.approx(truth * ((500 - 150) / (500 - 50)) ** 2, rel=0.04)
