"""Shared helpers of the report tests: the shipped catalog's footprints, synthetic tray photos with known
placements (traypack.frames.render), and a tolerant image comparison for golden PNGs."""

from __future__ import annotations

import copy
from pathlib import Path

import cv2
import numpy as np

from tests.conftest import REPO
from traypack.db import MaskDB, import_folder
from traypack.footprint import Footprint
from traypack.objects_file import read_objects_file
from traypack.plan import Plan

DEMO7 = read_objects_file(REPO / "data" / "demo_objects.txt")


def catalog_db(folder: Path) -> Path:
    """A mask DB of the shipped catalog (data/catalog) in ``folder``."""
    p = folder / "catalog.sqlite"
    with MaskDB.create(p) as db:
        import_folder(db, REPO / "data" / "catalog")
    return p


def footprints(db: Path, names: list[str] | None = None) -> list[Footprint]:
    with MaskDB.open(db) as d:
        return d.footprints(names or DEMO7)


def shifted(plan: Plan, shifts: dict[str, tuple[float, float]], keep: list[str] | None = None) -> Plan:
    """A copy of ``plan`` with each named placed object moved by (dx, dy) mm; only ``keep`` objects (default all
    placed) stay placed: the layout a robot left on the tray."""
    lay = copy.deepcopy(plan)
    names = keep if keep is not None else [p.name for p in lay.placed]
    lay.placements = [p for p in lay.placed if p.name in names]
    for p in lay.placements:
        dx, dy = shifts.get(p.name, (0.0, 0.0))
        p.x_mm = float(p.x_mm) + dx  # type: ignore[arg-type]
        p.y_mm = float(p.y_mm) + dy  # type: ignore[arg-type]
    return lay


def photo(layout: Plan, fps: list[Footprint], seed: int = 3, distance_m: float = 0.6, tilt_deg: float = 10.0):
    """(image (H, W) uint8, intrinsics, tray calibration) of ``layout`` seen with one 100 mm marker."""
    from traypack.frames.render import camera_view, render_scene
    from traypack.frames.scenes import synth_camera, target

    calib, intr = target(1), synth_camera()
    T = camera_view((0.185, 0.11, 0.0), distance_m, tilt_deg, 20.0)
    sc = render_scene(calib, intr, T, layout, fps, blur_sigma_px=0.7, noise_sigma=2.0, seed=seed)
    return sc.image, intr, calib


def write_photo_inputs(folder: Path, image: np.ndarray, intr, calib) -> tuple[Path, Path, Path]:  # type: ignore[no-untyped-def]
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / "photo.png"), image)
    (folder / "camera.yml").write_text(intr.to_opencv_yaml(), encoding="utf-8")
    (folder / "tray.yml").write_text(calib.to_yaml(), encoding="utf-8")
    return folder / "photo.png", folder / "camera.yml", folder / "tray.yml"


def assert_image_close(got: np.ndarray, path: Path, regen: bool, mean_tol: float = 3.0, frac_tol: float = 0.02) -> None:
    """Compare an RGB uint8 image with the golden PNG at ``path`` (mean absolute difference <= ``mean_tol``
    grey levels and at most ``frac_tol`` of the pixels off by more than 64); rewrite it with --regen-golden."""
    if regen or not path.exists():
        assert regen, f"golden {path} is missing: run pytest --regen-golden"
        cv2.imwrite(str(path), cv2.cvtColor(got, cv2.COLOR_RGB2BGR))
        return
    want = cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert got.shape == want.shape, f"{path.name}: size {got.shape} != golden {want.shape}"
    d = np.abs(got.astype(np.int16) - want.astype(np.int16))
    assert d.mean() <= mean_tol, f"{path.name}: mean difference {d.mean():.2f} > {mean_tol}"
    assert (d.max(axis=2) > 64).mean() <= frac_tol, f"{path.name}: {(d.max(axis=2) > 64).mean():.3%} pixels differ"
