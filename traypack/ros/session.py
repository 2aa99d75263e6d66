"""The node's requests on the library alone (no ROS here): plan, localize, replan.

A :class:`Frame` is one camera image with what the node looked up for it (the intrinsics from camera_info,
``T_base_camera`` from tf2). :class:`TraySession` holds the current plan and answers the three requests with
the same library calls the CLI makes (``optimise_portfolio`` as `traypack pack`,
:func:`traypack.frames.localize.localize` as `traypack localize`, :func:`traypack.report.feedback.observe_photo`
and :func:`~traypack.report.feedback.replan` as `traypack replan --observed`), so every refusal of those
commands is a refusal here, raised as :class:`BadInput`. A request either succeeds as a whole or leaves the
session as it was.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from traypack.db import MaskDB
from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.frames.extrinsics import Extrinsics
from traypack.frames.intrinsics import CameraIntrinsics
from traypack.frames.localize import Localization, localize
from traypack.frames.poses import ObjectPose
from traypack.frames.transforms import rotation_angle_deg
from traypack.pack.request import make_plan, risk_warnings
from traypack.plan import Plan, check_plan_masks, read_plan
from traypack.report.feedback import Replan, observe_photo, replan
from traypack.report.robustness import tray_from_plan
from traypack.ros.params import NodeParams

#: frames of one request may differ by this much in T_base_camera (a static camera), mm
STATIC_CAMERA_MM = 1.0
#: ... and by this much in rotation, degrees
STATIC_CAMERA_DEG = 0.1


@dataclass(frozen=True)
class Frame:
    """One camera frame of a request.

    Attributes:
        name: how messages name it (``topic@stamp``).
        image: (H, W) grey or (H, W, 3) BGR uint8.
        intrinsics: the camera's intrinsics for this image.
        T_base_camera: (4, 4) float64 metres, maps camera-frame points into ``base_frame`` at the image's stamp.
        base_frame, camera_frame: the two tf frames of ``T_base_camera``.
        stamp_s: the image's header stamp, seconds.
    """

    name: str
    image: np.ndarray
    intrinsics: CameraIntrinsics
    T_base_camera: np.ndarray
    base_frame: str
    camera_frame: str
    stamp_s: float = 0.0


@dataclass
class Outcome:
    """A request's result, everything the node publishes.

    Attributes:
        request: "plan", "localize" or "replan".
        plan: the current plan (tray frame); localization: its poses in the base frame (all placed objects).
        footprints: name -> footprint of every object of the plan (for the RViz markers).
        to_place: the poses the robot still has to execute, in execution order (placed objects not observed
            on the tray already).
        replan: the feedback result of a replan, else None.
        summary: one line for the service response; warnings: lines to log as warnings.
    """

    request: str
    plan: Plan
    localization: Localization
    footprints: dict[str, Footprint]
    to_place: list[ObjectPose]
    replan: Replan | None = None
    summary: str = ""
    warnings: list[str] = field(default_factory=list)

    def poses_json(self) -> dict[str, Any]:
        """poses.json (`traypack localize`'s schema) with ``to_place``: the names of the published poses."""
        doc = self.localization.to_json()
        doc["to_place"] = [op.placement.name for op in self.to_place]
        doc["request"] = self.request
        return doc


def _footprints(params: NodeParams, names: Sequence[str]) -> dict[str, Footprint]:
    with MaskDB.open(params.db_path()) as db:
        return {fp.name: fp for fp in db.footprints(sorted(set(names)))}


def check_static_camera(frames: Sequence[Frame]) -> None:
    """Refuse frames that cannot be combined as one static camera: other camera frames, other intrinsics, or
    ``T_base_camera`` differing by more than :data:`STATIC_CAMERA_MM` / :data:`STATIC_CAMERA_DEG`."""
    first = frames[0]
    for f in frames[1:]:
        if (f.base_frame, f.camera_frame) != (first.base_frame, first.camera_frame):
            raise BadInput(f"{f.name} is in frame {f.camera_frame}, {first.name} in {first.camera_frame}",
                           "combine frames of one camera only (set ~images 1)")
        a, b = f.intrinsics, first.intrinsics
        if (a.width, a.height) != (b.width, b.height) or not np.allclose(a.K, b.K) or a.dist.shape != b.dist.shape \
                or not np.allclose(a.dist, b.dist):
            raise BadInput(f"the camera_info of {f.name} differs from that of {first.name}",
                           "combine frames of one camera setting only (set ~images 1)")
        d_mm = float(np.linalg.norm(f.T_base_camera[:3, 3] - first.T_base_camera[:3, 3])) * 1000
        d_deg = rotation_angle_deg(f.T_base_camera, first.T_base_camera)
        if d_mm > STATIC_CAMERA_MM or d_deg > STATIC_CAMERA_DEG:
            raise BadInput(f"the camera moved between the {len(frames)} frames ({d_mm:.1f} mm, {d_deg:.2f} deg between "
                           f"{first.name} and {f.name})", "hold the head still while the frames are taken, or set ~images 1")


class TraySession:
    """The node's state (the current plan and its footprints) and its three requests."""

    def __init__(self) -> None:
        self.plan: Plan | None = None
        self.footprints: dict[str, Footprint] = {}

    # -- the current plan -------------------------------------------------------------------------------------
    def load_plan(self, params: NodeParams, path: str) -> Plan:
        """Make the plan.json at ``path`` the current plan; it must be for the calibrated tray and for the DB's masks."""
        plan = read_plan(path)
        fps = _footprints(params, [p.name for p in plan.placements])
        self._check_plan(params, plan, fps, path)
        self.plan, self.footprints = plan, fps
        return plan

    @staticmethod
    def _check_plan(params: NodeParams, plan: Plan, fps: dict[str, Footprint], what: str) -> None:
        from traypack.frames.localize import check_plan_matches

        check_plan_masks(plan, fps, what, "set ~db to the mask DB the plan was made from")
        check_plan_matches(plan, params.calibration())

    def _current(self) -> Plan:
        if self.plan is None:
            raise BadInput("there is no plan yet", "call ~plan first (or start the node with ~plan_file)")
        return self.plan

    # -- requests -----------------------------------------------------------------------------------------------
    def locate(self, params: NodeParams, frames: Sequence[Frame], plan: Plan) -> Localization:
        """``plan``'s poses in the base frame from ``frames`` (`traypack localize` with T_base_camera from tf)."""
        _need_frames(frames)
        check_static_camera(frames)
        last = frames[-1]
        ext = Extrinsics(last.T_base_camera, last.base_frame, last.camera_frame,
                         f"tf2 {last.base_frame} <- {last.camera_frame}")
        return localize([(f.name, f.image) for f in frames], last.intrinsics, params.calibration(), plan, ext,
                        params.localize_settings())

    def make_plan(self, params: NodeParams, frames: Sequence[Frame]) -> Outcome:
        """~plan: plan the objects (`traypack pack` with the tray of the calibration) and localise the new plan."""
        _need_frames(frames)
        calib = params.calibration()
        names = params.object_names()
        with MaskDB.open(params.db_path()) as db:
            fps_list = db.footprints(names)
        req = params.plan_request()
        plan = make_plan(fps_list, params.tray(calib), req)  # as `traypack pack`
        fps = {fp.name: fp for fp in fps_list}
        loc = self.locate(params, frames, plan)
        self.plan, self.footprints = plan, fps
        m = plan.metrics
        warnings = [f"not placed: {p.name} ({p.reason})" for p in plan.unplaced] + risk_warnings(plan, req)
        r = m.get("risk")
        risk_part = (f", P(either) {100 * r['p_either']:.1f}% at placement error {r['sigma_mm']:g} mm / "
                     f"{r['yaw_sigma_deg']:g} deg" if r else "")
        summary = (f"planned {m['placed']}/{m['requested']} objects, used length {m['used_length_mm']:.0f} mm"
                   + risk_part + "; " + _loc_line(loc, len(loc.poses)))
        return Outcome("plan", plan, loc, fps, list(loc.poses), None, summary, warnings + _loc_warnings(loc))

    def relocate(self, params: NodeParams, frames: Sequence[Frame]) -> Outcome:
        """~localize: the current plan's poses from the latest frames (after the head or the base moved)."""
        plan = self._current()
        self._check_plan(params, plan, _footprints(params, [p.name for p in plan.placements]), "the current plan")
        loc = self.locate(params, frames, plan)
        todo = _to_place(loc)
        return Outcome("localize", plan, loc, dict(self.footprints), todo, None,
                       _loc_line(loc, len(todo)), _loc_warnings(loc))

    def replan(self, params: NodeParams, frames: Sequence[Frame]) -> Outcome:
        """~replan: observe the tray in the latest frame, keep what stands there and every still-feasible planned
        position, re-plan the rest (`traypack replan --observed`), and localise the new plan."""
        plan = self._current()
        _need_frames(frames)
        fps = _footprints(params, [p.name for p in plan.placements])
        self._check_plan(params, plan, fps, "the current plan")
        last = frames[-1]
        seg = observe_photo(plan, last.image, last.intrinsics, params.calibration(), params.observed_res_mm, last.name)
        rp = replan(plan, fps, seg, tray_from_plan(plan), params.observed_margin_mm)
        loc = self.locate(params, frames, rp.plan)
        self.plan, self.footprints = rp.plan, fps
        m = rp.plan.metrics
        todo = _to_place(loc)
        warnings = [f"no longer feasible: {i.name}: {'; '.join(i.reasons)}" for i in rp.infeasible]
        warnings += [f"not placed: {p.name} ({p.reason})" for p in rp.plan.unplaced] + list(rp.notes)
        summary = (f"on the tray {len(rp.on_tray)}, kept {len(rp.kept)}, re-planned {m.get('replanned', 0)}, placed "
                   f"{m['placed']}/{m['requested']}; " + _loc_line(loc, len(todo)))
        return Outcome("replan", rp.plan, loc, fps, todo, rp, summary, warnings + _loc_warnings(loc))


def _need_frames(frames: Sequence[Frame]) -> None:
    if not frames:
        raise BadInput("no camera frame", "wait for the camera's images")


def _to_place(loc: Localization) -> list[ObjectPose]:
    return [op for op in loc.poses if op.placement.extra.get("status") != "on-tray"]


def _loc_line(loc: Localization, n_targets: int) -> str:
    ids = ", ".join(str(i) for i in loc.estimates[-1].used_ids)
    return (f"tray found by markers {ids} in {len(loc.estimates)} frame(s), reprojection {loc.reprojection_rms_px:.2f} px, "
            f"verdict {loc.verdict}; {n_targets} poses to execute")


def _loc_warnings(loc: Localization) -> list[str]:
    return [f"localisation verdict check: {r}" for r in loc.reasons]
