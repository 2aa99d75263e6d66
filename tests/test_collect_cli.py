"""`traypack collect` through the CLI: real images on disk, a real SQLite DB, the Typer app."""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
import sqlite3
from pathlib import Path

import cv2
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from cli.main import app
from traypack.collect.synth import (
    aligned_iou,
    load_ycb_footprints,
    make_topview,
    write_scene_folder,
)
from traypack.db import MaskDB

SHARED = Path(__file__).parents[1].parent / "shared"
MASKS = SHARED / "ycb" / "masks"
pytestmark = pytest.mark.skipif(not (MASKS / "index.csv").is_file(), reason="../shared/ycb/masks not present")
OBJECTS = ["013_apple", "025_mug", "061_foam_brick", "003_cracker_box"]
runner = CliRunner()


def invoke(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def ycb() -> dict[str, tuple[np.ndarray, float]]:
    return {n: (m, h) for n, m, h in load_ycb_footprints(MASKS)}


@pytest.fixture(scope="module")
def scene(tmp_path_factory, ycb) -> Path:
    """A folder of 4 synthetic photos on one floor + background.png + manifest.csv + camera.yml."""
    d = tmp_path_factory.mktemp("scene")
    write_scene_folder(d, [(n, *ycb[n]) for n in OBJECTS], seed=7, yaw_deg=0.0)
    return d


def scale_args(d: Path) -> list[str | Path]:
    return ["--camera", d / "camera.yml", "--camera-height-mm", "500"]


def db_state(db: Path) -> tuple[list[dict], list[tuple]]:
    """Logical content of a DB (rows without blobs, image records), to compare before / after."""
    with MaskDB.open(db) as m:
        rows = [r.summary() for r in m.rows()]
    con = sqlite3.connect(db)
    try:
        images = con.execute("SELECT sha256, path, stored_path, metadata FROM images ORDER BY sha256").fetchall()
    finally:
        con.close()
    return rows, images


@pytest.fixture(scope="module")
def collected(tmp_path_factory, scene) -> tuple[Path, object]:
    db = tmp_path_factory.mktemp("db") / "masks.sqlite"
    res = invoke("collect", "--dir", scene, "--background", scene / "background.png", *scale_args(scene), "--db", db)
    return db, res


def test_collect_dir_registers_true_scale_footprints(collected, ycb) -> None:
    db, res = collected
    assert res.exit_code == 0, res.output
    with MaskDB.open(db) as m:
        assert sorted(m.names()) == sorted(OBJECTS)
        for name in OBJECTS:
            fp = m.footprint(name)
            truth, height = ycb[name]
            assert fp.mm_per_px == 1.0 and fp.height_mm == height
            # true scale: the area matches the real footprint's (1 mm/px) within 4 %, tall or flat
            assert fp.area_mm2 == pytest.approx(float(truth.sum()), rel=0.04), name
            assert aligned_iou(fp.mask, truth) >= 0.9, name
            assert fp.mask[:2].sum() == 0 and fp.mask[:, :2].sum() == 0  # cropped with a 2 px border
            row = m.row(name)
            assert row.segmenter == "classical"
            s = row.segmenter_settings
            assert s["settings"]["background"] is True and s["scale"]["method"] == "camera"
            assert s["scale"]["camera_height_mm"] == 500 and s["prompt"]
            # the source image is kept beside the DB, named by the sha256 of its bytes
            img = m.image(row.source_sha256)
            assert img is not None and img["metadata"]["camera_height_mm"] == 500
            assert img["metadata"]["intrinsics"].endswith("camera.yml") and img["metadata"]["capture_time"]
            stored = db.parent / img["stored_path"]
            assert hashlib.sha256(stored.read_bytes()).hexdigest() == row.source_sha256
            # so is the background shot the mask was made against
            bg = m.image(s["background_sha256"])
            assert bg is not None and bg["metadata"]["role"] == "background"
            assert hashlib.sha256((db.parent / bg["stored_path"]).read_bytes()).hexdigest() == s["background_sha256"]
            assert row.source_path.endswith(f"{name}.png")
    assert "registered 4 of 4" in res.stdout


def test_pack_from_the_collected_db(collected, tmp_path) -> None:
    commands = typer.main.get_command(app).commands  # type: ignore[attr-defined]
    if "pack" not in commands:
        pytest.skip("the pack command is not registered yet")
    db, res = collected
    assert res.exit_code == 0
    out = tmp_path / "plan.json"
    r = invoke("pack", "--db", db, *OBJECTS, "--out", out)
    assert r.exit_code == 0, r.output
    plan = json.loads(out.read_text())
    assert sorted(p["name"] for p in plan["placements"]) == sorted(OBJECTS)
    with MaskDB.open(db) as m:
        shas = {n: m.row(n).mask_sha256 for n in OBJECTS}
    assert all(p["mask_sha256"] == shas[p["name"]] for p in plan["placements"])


def test_dry_run_registers_nothing_and_writes_previews(scene, tmp_path) -> None:
    db = tmp_path / "none.sqlite"
    prev = tmp_path / "preview"
    res = invoke("collect", "--dir", scene, "--background", scene / "background.png", *scale_args(scene),
                 "--db", db, "--dry-run", "--preview", prev)
    assert res.exit_code == 0, res.output
    assert not db.exists() and not (tmp_path / "none.images").exists()
    for name in OBJECTS:
        over = cv2.imread(str(prev / f"{name}.png"))
        photo = cv2.imread(str(scene / f"{name}.png"))
        assert over is not None and over.shape == photo.shape
        assert np.abs(over.astype(int) - photo.astype(int)).sum() > 0  # the mask is drawn on it
    assert "would register 4 of 4" in res.stdout


def test_one_failing_image_does_not_stop_the_batch(scene, tmp_path) -> None:
    d = tmp_path / "batch"
    d.mkdir()
    for n in OBJECTS[:3]:
        shutil.copy(scene / f"{n}.png", d / f"{n}.png")
    # the third photo shifted so the object runs off the right edge: refused, the others go in
    img = cv2.imread(str(d / f"{OBJECTS[2]}.png"))
    cv2.imwrite(str(d / f"{OBJECTS[2]}.png"), np.roll(img, img.shape[1] // 2 - 20, axis=1))
    with (d / "manifest.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["file", "name", "prompt", "height_mm"])
        for n in OBJECTS[:3]:
            w.writerow([f"{n}.png", n, "", 50])
    db = tmp_path / "b.sqlite"
    res = invoke("collect", "--dir", d, *scale_args(scene), "--db", db)
    assert res.exit_code == 1, res.output
    assert f"{OBJECTS[2]} (" in res.stderr and "border" in res.stderr
    with MaskDB.open(db) as m:
        assert sorted(m.names()) == sorted(OBJECTS[:2])
    forced = invoke("collect", "--image", d / f"{OBJECTS[2]}.png", "--height-mm", 50, *scale_args(scene),
                    "--db", db, "--force")
    assert forced.exit_code == 0, forced.output
    with MaskDB.open(db) as m:
        assert OBJECTS[2] in m and "border" in " ".join(m.row(OBJECTS[2]).segmenter_settings["forced"])


@pytest.fixture(scope="module")
def two_fruits(tmp_path_factory, ycb) -> tuple[Path, Path, list[tuple[int, int, int, int]]]:
    """A photo of an apple and a lemon side by side, its background, and their pixel boxes."""
    d = tmp_path_factory.mktemp("fruits")
    a, b = ycb["013_apple"][0], ycb["014_lemon"][0]
    canvas = np.zeros((max(a.shape[0], b.shape[0]) + 4, a.shape[1] + b.shape[1] + 80), bool)
    canvas[2 : 2 + a.shape[0], : a.shape[1]] = a
    canvas[2 : 2 + b.shape[0], a.shape[1] + 80 :] = b
    v = make_topview(canvas, 60.0, np.random.default_rng(11), yaw_deg=0.0, offset_mm=(0.0, 0.0))
    cv2.imwrite(str(d / "fruits.png"), cv2.cvtColor(v.image, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(d / "bg.png"), cv2.cvtColor(v.background, cv2.COLOR_RGB2BGR))
    n, _, stats, cents = cv2.connectedComponentsWithStats(v.gt_mask.astype(np.uint8))
    order = sorted(range(1, n), key=lambda i: cents[i][0])
    boxes = [(int(stats[i, 0]) - 6, int(stats[i, 1]) - 6, int(stats[i, 0] + stats[i, 2]) + 6,
              int(stats[i, 1] + stats[i, 3]) + 6) for i in order]
    return d / "fruits.png", d / "bg.png", boxes


def test_several_objects_refused_without_box_and_split_with_boxes(two_fruits, tmp_path) -> None:
    photo, bg, boxes = two_fruits
    db = tmp_path / "f.sqlite"
    res = invoke("collect", "--image", photo, "--name", "fruit", "--height-mm", 60, "--mm-per-px", 0.7,
                 "--background", bg, "--db", db)
    assert res.exit_code == 1 and "several large components" in res.stderr
    # a manifest with one row per object and its box: both go in, in one transaction with one image record
    with (tmp_path / "manifest.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["file", "name", "prompt", "height_mm", "box"])
        w.writerow([str(photo), "apple", "apple", 70, " ".join(map(str, boxes[0]))])
        w.writerow([str(photo), "lemon", "lemon", 53, " ".join(map(str, boxes[1]))])
    res = invoke("collect", "--dir", tmp_path, "--manifest", tmp_path / "manifest.csv", "--mm-per-px", 0.7,
                 "--background", bg, "--db", db)
    assert res.exit_code == 0, res.output
    _, images = db_state(db)
    photos = [json.loads(i[3]) for i in images if json.loads(i[3]).get("role") != "background"]
    assert len(images) == 2 and len(photos) == 1 and photos[0]["objects"] == ["apple", "lemon"]
    with MaskDB.open(db) as m:
        assert m.footprint("apple").area_mm2 > 1.2 * m.footprint("lemon").area_mm2
    # --each-detection registers both detections of one prompt under numbered names
    res = invoke("collect", "--image", photo, "--name", "fruit", "--height-mm", 60, "--mm-per-px", 0.7,
                 "--background", bg, "--db", db, "--each-detection")
    assert res.exit_code == 0, res.output
    with MaskDB.open(db) as m:
        assert {"fruit_1", "fruit_2"} <= set(m.names())


def test_area_far_off_the_db_is_refused_unless_forced(two_fruits, scene, tmp_path) -> None:
    photo, bg, boxes = two_fruits
    db = tmp_path / "a.sqlite"
    common = ["--height-mm", 60, "--mm-per-px", 0.7, "--background", bg, "--db", db]
    assert invoke("collect", "--image", photo, "--name", "fruit", "--box", " ".join(map(str, boxes[0])), *common).exit_code == 0
    with MaskDB.open(db) as m:
        before = m.row("fruit").area_mm2
    args = ["collect", "--image", photo, "--name", "fruit", "--box", ",".join(map(str, boxes[1])), *common, "--replace"]
    res = invoke(*args)
    assert res.exit_code == 1 and "off the" in res.stderr
    with MaskDB.open(db) as m:
        assert m.row("fruit").area_mm2 == before
    assert invoke(*args, "--force").exit_code == 0
    with MaskDB.open(db) as m:
        assert m.row("fruit").area_mm2 < 0.8 * before


def test_empty_floor_is_no_detection_even_forced(scene, tmp_path) -> None:
    db = tmp_path / "e.sqlite"
    for extra in ([], ["--force"]):
        res = invoke("collect", "--image", scene / "background.png", "--background", scene / "background.png",
                     "--height-mm", 50, *scale_args(scene), "--db", db, *extra)
        assert res.exit_code == 1 and "no detection" in res.stderr
    with MaskDB.open(db) as m:
        assert len(m) == 0


def test_camera_capture_averages_frames(scene, tmp_path) -> None:
    photo = cv2.imread(str(scene / "013_apple.png"))
    video = tmp_path / "cam.avi"
    wr = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (photo.shape[1], photo.shape[0]))
    if not wr.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    rng = np.random.default_rng(0)
    for _ in range(12):
        wr.write(np.clip(photo + rng.normal(0, 2, photo.shape), 0, 255).astype(np.uint8))
    wr.release()
    db = tmp_path / "c.sqlite"
    res = invoke("collect", "--device", video, "--frames", 4, "--name", "013_apple", "--height-mm", 71.9,
                 "--background", scene / "background.png", *scale_args(scene), "--db", db)
    assert res.exit_code == 0, res.output
    with MaskDB.open(db) as m:
        row = m.row("013_apple")
        meta = m.image(row.source_sha256)["metadata"]
    assert meta["source"] == "camera" and meta["frames"] == 4 and "exposure_locked" in meta
    assert row.source_path == f"camera:{video}"


@pytest.fixture
def filled_db(tmp_path, scene) -> Path:
    db = tmp_path / "full.sqlite"
    res = invoke("collect", "--image", scene / "025_mug.png", "--height-mm", 81.3,
                 "--background", scene / "background.png", *scale_args(scene), "--db", db)
    assert res.exit_code == 0, res.output
    return db


def _bad_inputs(scene: Path, tmp: Path) -> dict[str, list[str | Path]]:
    (tmp / "broken.png").write_text("not an image")
    bg = cv2.imread(str(scene / "background.png"))
    cv2.imwrite(str(tmp / "small_bg.png"), cv2.resize(bg, (320, 240)))
    (tmp / "empty_model").mkdir()
    img = ["--image", scene / "013_apple.png"]
    cam = scale_args(scene)
    with (tmp / "noheight.csv").open("w") as f:
        f.write(f"file,name\n{scene / '013_apple.png'},apple\n")
    return {
        "unreadable image": ["--image", tmp / "broken.png", "--height-mm", 50, *cam],
        "missing image": ["--image", tmp / "nope.png", "--height-mm", 50, *cam],
        "background of another size": [*img, "--height-mm", 50, "--background", tmp / "small_bg.png", *cam],
        "missing intrinsics": [*img, "--height-mm", 50, "--camera", tmp / "nope.yml", "--camera-height-mm", 500],
        "intrinsics not a camera file": [*img, "--height-mm", 50, "--camera", tmp / "noheight.csv", "--camera-height-mm", 500],
        "zero camera height": [*img, "--height-mm", 50, "--camera", scene / "camera.yml", "--camera-height-mm", 0],
        "negative camera height": [*img, "--height-mm", 50, "--camera", scene / "camera.yml", "--camera-height-mm", -5],
        "object taller than the camera": [*img, "--height-mm", 600, *cam],
        "camera without height": [*img, "--height-mm", 50, "--camera", scene / "camera.yml"],
        "no scale": [*img, "--height-mm", 50],
        "two scales": [*img, "--height-mm", 50, *cam, "--mm-per-px", 0.5],
        "no object height": [*img, *cam],
        "manifest without height": ["--dir", scene, "--manifest", tmp / "noheight.csv", *cam],
        "unknown segmenter": [*img, "--height-mm", 50, *cam, "--segmenter", "watershed"],
        "model option on classical": [*img, "--height-mm", 50, *cam, "--detector", tmp / "empty_model"],
        "box outside the image": [*img, "--height-mm", 50, *cam, "--box", "600 400 900 700"],
        "two sources": [*img, "--dir", scene, "--height-mm", 50, *cam],
        "bad camera device": ["--device", tmp / "no_such_camera.avi", "--height-mm", 50, *cam],
    }


def test_bad_input_exits_2_with_one_line_and_db_unchanged(filled_db, scene, tmp_path) -> None:
    before = db_state(filled_db)
    images_before = sorted(p.name for p in (filled_db.parent / "full.images").iterdir())
    for what, args in _bad_inputs(scene, tmp_path).items():
        res = invoke("collect", *args, "--db", filled_db)
        assert res.exit_code == 2, (what, res.output)
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and "; " in lines[0], (what, res.stderr)
        assert db_state(filled_db) == before, what
    assert sorted(p.name for p in (filled_db.parent / "full.images").iterdir()) == images_before
