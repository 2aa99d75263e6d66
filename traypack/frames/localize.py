"""`traypack localize` as a library call: images + intrinsics + tray calibration + plan -> poses.

``localize`` detects the tray's markers in each image, estimates ``T_camera_tray`` per image
(:mod:`traypack.frames.pose`), combines the images (robust average), chains the extrinsics
(``T_base_tray = T_base_camera @ T_camera_tray``) and turns the plan into object and hand poses
(:mod:`traypack.frames.poses`). Every refusal is a :class:`BadInput` raised before anything is written.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from traypack.errors import BadInput
from traypack.frames.calibration import TrayCalibration
from traypack.frames.detect import MarkerDetector
from traypack.frames.extrinsics import Extrinsics
from traypack.frames.intrinsics import CameraIntrinsics
from traypack.frames.pose import (
    AMBIGUITY_RATIO,
    CombinedPose,
    TrayPoseEstimate,
    combine_estimates,
    estimate_tray_pose,
)
from traypack.frames.poses import ObjectPose, plan_poses, pose_stamped, transform_json
from traypack.plan import Plan

SCHEMA = "traypack.poses/1"
CAMERA_FRAME = "camera"
SIZE_TOLERANCE_MM = 0.5


@dataclass
class LocalizeSettings:
    """Knobs of localize. None means "take it from the tray calibration"."""

    corner_refinement: str | None = None
    max_reprojection_px: float | None = None
    ambiguity_ratio: float = AMBIGUITY_RATIO
    clearance_mm: float = 20.0
    good_reprojection_px: float = 1.0
    good_corner_mm: float = 2.0


@dataclass
class Localization:
    """Everything localize found; ``to_json`` / ``to_yaml_doc`` give the output files' contents."""

    image_names: list[str]
    image_sizes: list[tuple[int, int]]
    estimates: list[TrayPoseEstimate]
    combined: CombinedPose
    T_camera_tray: np.ndarray
    extrinsics: Extrinsics | None
    frame_id: str
    T_frame_tray: np.ndarray
    poses: list[ObjectPose]
    plan: Plan
    verdict: str
    reasons: list[str]
    settings: dict[str, Any]
    timing_ms: dict[str, float] = field(default_factory=dict)

    @property
    def reprojection_rms_px(self) -> float:
        """Worst per-image RMS reprojection error, pixels."""
        return max(e.reprojection_rms_px for e in self.estimates)

    def to_json(self) -> dict[str, Any]:
        """poses.json content (schema traypack.poses/1, see docs/frames.md)."""
        loc_images = []
        for i, (name, size, e) in enumerate(zip(self.image_names, self.image_sizes, self.estimates, strict=True)):
            loc_images.append({
                "image": name, "size_px": list(size), "markers_used": e.used_ids, "markers_ignored": e.ignored_ids,
                "reprojection_error_px": round(e.reprojection_rms_px, 4),
                "per_marker_reprojection_px": {str(k): round(v, 4) for k, v in e.per_marker_rms_px.items()},
                "mirror_solution_error_px": None if e.second_rms_px is None else round(e.second_rms_px, 4),
                "expected_corner_error_mm": round(e.corner_sigma_mm, 3),
                "inlier": i in self.combined.inliers,
            })
        out: dict[str, Any] = {
            "schema": SCHEMA, "frame_id": self.frame_id,
        }
        if self.extrinsics is None:
            out["frame_note"] = "no extrinsics given: poses are in the camera's optical frame (x right, y down, z forward)"
        out["localization"] = {
            "verdict": self.verdict, "reasons": self.reasons,
            "reprojection_error_px": round(self.reprojection_rms_px, 4),
            "expected_corner_error_mm": round(min(e.corner_sigma_mm for e in self.estimates)
                                              / np.sqrt(len(self.combined.inliers)), 3),
            "images": loc_images,
            "spread": {"images": len(self.estimates), "inliers": len(self.combined.inliers),
                       "tray_corner_max_mm": round(self.combined.spread_corner_max_mm, 3),
                       "tray_corner_rms_mm": round(self.combined.spread_corner_rms_mm, 3),
                       "rotation_max_deg": round(self.combined.spread_rotation_max_deg, 4),
                       "translation_max_mm": round(self.combined.spread_translation_max_mm, 3)},
        }
        out["T_camera_tray"] = transform_json(self.T_camera_tray)
        if self.extrinsics is not None:
            out["T_base_camera"] = transform_json(self.extrinsics.T_base_camera)
            out["T_base_tray"] = transform_json(self.T_frame_tray)
        out["tray"] = {"length_mm": self.plan.tray.get("length_mm"), "width_mm": self.plan.tray.get("width_mm")}
        out["objects"] = [{
            "name": op.placement.name, "step": op.placement.step, "height_mm": op.placement.height_mm,
            "tray_pose": {"x_mm": op.placement.x_mm, "y_mm": op.placement.y_mm, "yaw_deg": op.placement.yaw_deg},
            "mask_sha256": op.placement.mask_sha256,
            "object_pose": pose_stamped(op.T_frame_object, self.frame_id),
            "hand_pose": pose_stamped(op.T_frame_hand, self.frame_id),
        } for op in self.poses]
        out["unplaced"] = [p.name for p in self.plan.unplaced]
        out["settings"] = self.settings
        out["timing_ms"] = {k: round(v, 2) for k, v in self.timing_ms.items()}
        return out

    def to_yaml_doc(self) -> dict[str, Any]:
        """poses.yaml content: frame, verdict, reprojection error and a list of PoseStamped-shaped entries."""
        entries = []
        for op in self.poses:
            for kind, T in (("object", op.T_frame_object), ("hand", op.T_frame_hand)):
                entries.append({"name": op.placement.name, "kind": kind, "step": op.placement.step,
                                **pose_stamped(T, self.frame_id)})
        return {"frame_id": self.frame_id, "verdict": self.verdict,
                "reprojection_error_px": round(self.reprojection_rms_px, 4), "poses": entries}

    def to_yaml(self) -> str:
        """poses.yaml text."""
        return yaml.safe_dump(self.to_yaml_doc(), sort_keys=False)


def check_plan_matches(plan: Plan, calib: TrayCalibration) -> None:
    """Refuse a plan that was not made for this tray calibration: another tray size (more than 0.5 mm), another
    calibration (the plan's ``tray.calibration_sha256``), or, for a plan made without a calibration, a tray whose
    markers lie on the floor (the plan never kept them free)."""
    try:
        L, W = float(plan.tray["length_mm"]), float(plan.tray["width_mm"])
    except (KeyError, TypeError, ValueError) as exc:
        raise BadInput("the plan's tray has no length_mm/width_mm", "pass a plan.json written by `traypack pack`") from exc
    if abs(L - calib.length_mm) > SIZE_TOLERANCE_MM or abs(W - calib.width_mm) > SIZE_TOLERANCE_MM:
        raise BadInput(f"the plan is for a {L:g} x {W:g} mm tray but the tray calibration {calib.source} is for "
                       f"{calib.length_mm:g} x {calib.width_mm:g} mm", "plan for this tray or pass its calibration")
    made_for = plan.tray.get("calibration_sha256")
    src = calib.source or "the tray calibration"
    if made_for is not None:
        sha = calib.sha256()
        if str(made_for) != sha:
            raise BadInput(f"the plan was made for tray calibration {str(made_for)[:12]} but {src} is {sha[:12]} "
                           "(other markers, sizes, poses or quiet zones)",
                           f"re-plan with `traypack pack --tray {src}`, or pass the calibration the plan was made for")
        return
    on_floor = calib.keepouts()
    if on_floor:
        labels = ", ".join(k.label for k in on_floor)
        raise BadInput(f"the plan was made without a tray calibration but {src} has {labels} on the floor, which "
                       "the plan may cover", f"re-plan with `traypack pack --tray {src}` so the markers stay free")


def localize(images: list[tuple[str, np.ndarray]], intr: CameraIntrinsics, calib: TrayCalibration, plan: Plan,
             extrinsics: Extrinsics | None = None, settings: LocalizeSettings | None = None) -> Localization:
    """Localise the tray in one or more images of a static camera and compute every placed object's poses.

    Args:
        images: (name, image) pairs; images (H, W) or (H, W, 3) BGR uint8.
        intr: camera intrinsics; calib: tray calibration; plan: the packing plan (tray frame, mm).
        extrinsics: ``T_base_camera``; without it poses are in the camera frame (frame_id "camera").
    """
    s = settings or LocalizeSettings()
    if not images:
        raise BadInput("no image given", "pass --image IMG")
    check_plan_matches(plan, calib)
    refinement = (s.corner_refinement or calib.corner_refinement).lower()
    max_px = s.max_reprojection_px if s.max_reprojection_px is not None else calib.max_reprojection_px
    t0 = time.perf_counter()
    detector = MarkerDetector(calib.dictionary(), refinement)
    estimates: list[TrayPoseEstimate] = []
    t_detect = t_pose = 0.0
    for name, img in images:
        intr.check_image(img.shape, name)
        ta = time.perf_counter()
        dets = detector.detect(img)
        tb = time.perf_counter()
        est = estimate_tray_pose(dets, calib, intr, s.ambiguity_ratio, image_name=name)
        t_pose += time.perf_counter() - tb
        t_detect += tb - ta
        if est.reprojection_rms_px > max_px:
            raise BadInput(f"{name}: reprojection error {est.reprojection_rms_px:.2f} px is above {max_px:g} px",
                           "check the intrinsics, the marker sizes and poses in the tray calibration, or raise --max-reproj-px")
        if est.ambiguous:
            how = "the other markers cannot settle it" if len(est.used_ids) > 1 else "only one marker is seen"
            raise BadInput(f"{name}: the marker pose is ambiguous (mirror solution fits with {est.second_rms_px:.2f} px vs "
                           f"{est.reprojection_rms_px:.2f} px) and {how}",
                           "view the tray more obliquely or from closer, or add markers to the tray calibration")
        estimates.append(est)
    combined = combine_estimates([e.T_camera_tray for e in estimates], calib.tray_corners_m())
    T_ct = combined.T_camera_tray
    if extrinsics is not None:
        frame_id, T_ft = extrinsics.frame_id, extrinsics.T_base_camera @ T_ct
    else:
        frame_id, T_ft = CAMERA_FRAME, T_ct
    poses = plan_poses(plan, T_ft, frame_id, s.clearance_mm)
    reasons = []
    worst = max(e.reprojection_rms_px for e in estimates)
    if worst > s.good_reprojection_px:
        reasons.append(f"reprojection error {worst:.2f} px > {s.good_reprojection_px:g} px")
    exp_mm = min(e.corner_sigma_mm for e in estimates) / np.sqrt(len(combined.inliers))
    if 3 * exp_mm > s.good_corner_mm:
        reasons.append(f"expected tray-corner error 3 x {exp_mm:.2f} mm > {s.good_corner_mm:g} mm (add markers, move closer)")
    if len(estimates) > 1 and combined.spread_corner_max_mm > s.good_corner_mm:
        reasons.append(f"images disagree by up to {combined.spread_corner_max_mm:.2f} mm at the tray corners")
    if len(combined.inliers) < len(estimates):
        reasons.append(f"{len(estimates) - len(combined.inliers)} image(s) dropped as outliers")
    verdict = "good" if not reasons else "check"
    timing = {"detect": t_detect * 1000, "pose": t_pose * 1000, "total": (time.perf_counter() - t0) * 1000}
    settings_out = {"corner_refinement": refinement, "max_reprojection_px": max_px,
                    "ambiguity_ratio": s.ambiguity_ratio, "clearance_mm": s.clearance_mm,
                    "dictionary": calib.dictionary_spec}
    return Localization([n for n, _ in images], [(int(i.shape[1]), int(i.shape[0])) for _, i in images], estimates,
                        combined, T_ct, extrinsics, frame_id, T_ft, poses, plan, verdict, reasons, settings_out, timing)
