"""Ready-made synthetic scenes (camera, tray targets, a small plan) shared by the tests and bench/frames_bench.py."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from traypack.frames.calibration import (
    TrayCalibration,
    four_marker_tray,
    single_marker_tray,
)
from traypack.frames.intrinsics import CameraIntrinsics, pinhole
from traypack.frames.transforms import apply_T
from traypack.plan import Placement, Plan, write_plan

SYNTH_WIDTH, SYNTH_HEIGHT, SYNTH_F_PX = 1280, 960, 640.0


def synth_camera() -> CameraIntrinsics:
    """The benchmark camera: 1280x960 px, f = 640 px (90 deg horizontal field of view), no distortion."""
    return pinhole(SYNTH_WIDTH, SYNTH_HEIGHT, SYNTH_F_PX)


def target(n_markers: int, size_mm: float = 100.0) -> TrayCalibration:
    """The 370 x 290 mm tray with one marker (in front of the near long edge) or four (outside each corner)."""
    if n_markers == 1:
        return single_marker_tray(0, size_mm, gap_mm=10.0)
    if n_markers == 4:
        return four_marker_tray((0, 1, 2, 3), size_mm, gap_mm=10.0)
    raise ValueError("1 or 4 markers")


def sample_plan(length_mm: float = 370.0, width_mm: float = 290.0) -> Plan:
    """A hand-made plan with four placed objects spread over the tray and one unplaced."""
    pl = [
        Placement("007_tuna_fish_can", 0, True, None, 60.0, 55.0, 0.0, 33.0, "0" * 64),
        Placement("008_pudding_box", 1, True, None, 300.0, 60.0, 90.0, 35.0, "1" * 64),
        Placement("025_mug", 2, True, None, 95.0, 225.0, -30.0, 80.0, "2" * 64),
        Placement("006_mustard_bottle", 3, True, None, 285.0, 220.0, 135.0, 190.0, "3" * 64),
        Placement("019_pitcher_base", None, False, "does not fit", None, None, None, 242.0, "4" * 64),
    ]
    return Plan(tray={"length_mm": length_mm, "width_mm": width_mm, "mm_per_px": 1.0, "margin_mm": 5.0},
                strategy="hand-made", order="height", placements=pl, metrics={"placed": 4, "requested": 5})


def tray_corner_errors_mm(calib: TrayCalibration, T_est: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    """Distances (4,) in mm between the tray's inner corners mapped by the estimated and the true T_camera_tray."""
    c = calib.tray_corners_m()
    return np.linalg.norm(apply_T(T_est, c) - apply_T(T_true, c), axis=1) * 1000.0


@dataclass
class SceneFiles:
    """Paths of the files written by :func:`write_inputs`."""

    images: list[Path]
    camera: Path
    tray: Path
    plan: Path


def write_inputs(folder: Path, calib: TrayCalibration, intr: CameraIntrinsics, plan: Plan,
                 images: list[np.ndarray]) -> SceneFiles:
    """Write images (PNG), the camera YAML, the tray YAML and plan.json into ``folder`` for a localize run."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, im in enumerate(images):
        p = folder / f"view{i}.png"
        cv2.imwrite(str(p), im)
        paths.append(p)
    (folder / "camera.yml").write_text(intr.to_opencv_yaml(), encoding="utf-8")
    (folder / "tray.yml").write_text(calib.to_yaml(), encoding="utf-8")
    write_plan(plan, folder / "plan.json")
    return SceneFiles(paths, folder / "camera.yml", folder / "tray.yml", folder / "plan.json")
