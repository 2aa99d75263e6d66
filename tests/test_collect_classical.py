"""The classical segmenter against ground truth: synthetic top views of the real YCB footprints, a real photo."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from traypack.collect.backends import make_segmenter
from traypack.collect.classical import ClassicalSegmenter
from traypack.collect.synth import iou, load_ycb_footprints, make_topview
from traypack.errors import BadInput

SHARED = Path(__file__).parents[1].parent / "shared"
MASKS = SHARED / "ycb" / "masks"
needs_shared = pytest.mark.skipif(not (MASKS / "index.csv").is_file(), reason="../shared/ycb/masks not present")


@pytest.fixture(scope="module")
def ycb() -> list[tuple[str, np.ndarray, float]]:
    return load_ycb_footprints(MASKS)


@pytest.fixture(scope="module")
def views(ycb):
    """One synthetic photo per YCB footprint (seeded), with its ground truth."""
    rng = np.random.default_rng(0)
    return [(name, make_topview(m, h, rng)) for name, m, h in ycb]


@needs_shared
def test_iou_with_background_shot_meets_target(views) -> None:
    ious = []
    for name, v in views:
        res = ClassicalSegmenter(v.background).segment(v.image, name)
        assert res, f"nothing found for {name}"
        ious.append(iou(res[0].mask, v.gt_mask))
    assert len(ious) == len(views) >= 20
    assert np.mean(ious) >= 0.95, f"mean IoU {np.mean(ious):.3f}"
    assert np.min(ious) >= 0.90, f"worst IoU {np.min(ious):.3f} ({views[int(np.argmin(ious))][0]})"


@needs_shared
def test_iou_without_background_otsu(views) -> None:
    ious = []
    for name, v in views:
        res = ClassicalSegmenter().segment(v.image, name)
        ious.append(iou(res[0].mask, v.gt_mask) if res else 0.0)
    assert np.mean(ious) >= 0.95, f"mean IoU {np.mean(ious):.3f}"
    assert np.min(ious) >= 0.85, f"worst IoU {np.min(ious):.3f}"


@needs_shared
def test_shadow_stays_out(views) -> None:
    """Pixels of the cast shadow (floor darkened, outside the object) are not in the mask."""
    for name, v in views[:10]:
        shadowed = (v.background.astype(int).sum(axis=2) - v.image.astype(int).sum(axis=2)) > 45
        shadow_only = shadowed & ~v.gt_mask
        res = ClassicalSegmenter(v.background).segment(v.image, name)
        if shadow_only.sum() < 200:
            continue
        leaked = np.count_nonzero(res[0].mask & shadow_only) / np.count_nonzero(shadow_only)
        assert leaked < 0.05, f"{name}: {leaked:.1%} of the shadow is in the mask"


@needs_shared
def test_box_picks_one_of_two_objects(ycb) -> None:
    by = {n: (m, h) for n, m, h in ycb}
    a, b = by["013_apple"][0], by["014_lemon"][0]
    canvas = np.zeros((max(a.shape[0], b.shape[0]) + 4, a.shape[1] + b.shape[1] + 80), bool)
    canvas[2 : 2 + a.shape[0], : a.shape[1]] = a
    canvas[2 : 2 + b.shape[0], a.shape[1] + 80 :] = b
    v = make_topview(canvas, 60.0, np.random.default_rng(5), yaw_deg=0.0, offset_mm=(0.0, 0.0))
    seg = ClassicalSegmenter(v.background)
    both = seg.segment(v.image, "fruit")
    assert len(both) == 2  # two large components: the registration refuses that without a box
    # the lemon is the right-hand component of the ground truth
    import cv2

    _n, labels, stats, cents = cv2.connectedComponentsWithStats(v.gt_mask.astype(np.uint8))
    right = 1 + int(np.argmax(cents[1:, 0]))
    x, y, w, h = stats[right, :4]
    one = seg.segment(v.image, "lemon", box=(x - 5, y - 5, x + w + 5, y + h + 5))
    assert len(one) == 1
    assert iou(one[0].mask, labels == right) >= 0.93
    assert one[0].label == "lemon"
    x0, _y0, x1, _y1 = one[0].box
    assert abs(x0 - x) <= 3 and abs(x1 - (x + w)) <= 3


@needs_shared
def test_grabcut_refinement_keeps_the_object(views) -> None:
    name, v = views[24]  # a mid-sized object
    plain = ClassicalSegmenter(v.background).segment(v.image, name)[0]
    gc = ClassicalSegmenter(v.background, grabcut=True).segment(v.image, name)[0]
    assert iou(gc.mask, v.gt_mask) >= 0.9
    assert iou(gc.mask, plain.mask) >= 0.9
    assert ClassicalSegmenter(grabcut=True).settings()["grabcut"] is True


def test_empty_floor_gives_no_detection() -> None:
    from traypack.collect.synth import background_photo, make_floor

    rng = np.random.default_rng(1)
    floor = make_floor(rng)
    bg, img = background_photo(floor, rng), background_photo(floor, rng)
    assert ClassicalSegmenter(bg).segment(img, "nothing") == []


def test_background_of_another_size_is_bad_input() -> None:
    img = np.full((120, 160, 3), 128, np.uint8)
    with pytest.raises(BadInput, match="background"):
        ClassicalSegmenter(np.zeros((100, 160, 3), np.uint8)).segment(img, "x")
    with pytest.raises(BadInput, match="setting"):
        ClassicalSegmenter(not_a_setting=1)


def test_coins_real_photo_finds_coins() -> None:
    """A real photo (skimage's coins, greyscale, no background shot): the classical path finds coin-sized objects."""
    data = pytest.importorskip("skimage.data", reason="scikit-image not installed (add it to the test extra)")
    grey = data.coins()
    rgb = np.repeat(grey[:, :, None], 3, axis=2)
    res = ClassicalSegmenter().segment(rgb, "coin")
    assert res, "no coin found"
    # every result is coin-sized: coins in this photo are roughly 35-70 px across
    assert len(res) >= 6, "expected several of the 24 coins"
    for r in res:
        x0, y0, x1, y1 = r.box
        assert 20 <= x1 - x0 <= 120 and 20 <= y1 - y0 <= 120, r.box
        assert r.mask.shape == grey.shape and r.mask.dtype == bool
        # whole, round coins: a disc fills pi/4 of its box, and the box is about square
        fill = r.mask.sum() / ((x1 - x0) * (y1 - y0))
        assert 0.65 <= fill <= 0.9 and 0.75 <= (x1 - x0) / (y1 - y0) <= 1.33, (r.box, fill)
    # the first result is the central one
    cx, cy = (res[0].box[0] + res[0].box[2]) / 2, (res[0].box[1] + res[0].box[3]) / 2
    assert abs(cx - grey.shape[1] / 2) < grey.shape[1] * 0.3 and abs(cy - grey.shape[0] / 2) < grey.shape[0] * 0.3


def test_factory_and_torch_free_classical_path(tmp_path: Path) -> None:
    assert make_segmenter("classical").name == "classical"
    with pytest.raises(BadInput, match="unknown segmenter"):
        make_segmenter("watershed")
    with pytest.raises(BadInput, match="checkpoint"):
        make_segmenter("sam-checkpoint")
    with pytest.raises(BadInput, match="classical segmenter takes no"):
        make_segmenter("classical", detector="some/dir")
    code = (
        "import sys, numpy as np\n"
        "import cli.main\n"
        "from traypack.collect.backends import make_segmenter\n"
        "s = make_segmenter('classical', background=np.zeros((64, 64, 3), np.uint8))\n"
        "img = np.zeros((64, 64, 3), np.uint8); img[20:40, 20:40] = (200, 30, 30)\n"
        "assert s.segment(img, 'red square')\n"
        "bad = [m for m in ('torch', 'transformers', 'torchvision') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[1])


def test_model_backend_without_ml_extra_names_the_extra() -> None:
    import importlib.util

    if importlib.util.find_spec("torch") is None or importlib.util.find_spec("transformers") is None:
        with pytest.raises(BadInput, match=r"pip install 'traypack\[ml\]'"):
            make_segmenter("langsam")
        with pytest.raises(BadInput, match=r"pip install 'traypack\[ml\]'"):
            make_segmenter("sam-checkpoint", checkpoint="x.pth")
    else:  # do not import torch here: it would slow every later test and hide torch-free regressions
        pytest.skip("the ml extra is installed; the model backends' own tests cover them")
