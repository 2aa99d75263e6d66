"""The main job end to end on shipped data, with no camera and no model weights (docs/report.md, "demo").

1. *Photos*: synthetic top-view photos (camera 500 mm above the floor, as in the paper) of the demo objects'
   shipped catalog footprints (``data/catalog``, ``data/demo_objects.txt``), with an empty-floor shot and the
   camera's intrinsics (:func:`traypack.collect.synth.write_scene_folder`).
2. *Collect*: the classical segmenter registers each photo's footprint, at true scale, into a fresh DB.
3. *Pack*: the default strategy and the paper's first-fit and fixed-slots plan the list (experiment I).
4. *Tray photo*: the default plan as a robot would leave it (each object shifted by a simulated placement
   error), photographed with the tray's four ArUco markers (:func:`traypack.frames.render.render_scene`).
5. *Localize*: the marker gives the tray pose; every planned object gets its robot pose (camera frame here).
6. *Report*: experiment I, the plans, the poses with the overlay, experiment II (shifts measured from the
   photo against the simulated truth), robustness at the measured error with the safe gap, and the feedback
   re-plan from a photo taken midway (three objects placed, one knocked aside) - one HTML page.

Everything is written inside the output folder; nothing outside it is touched. When a stage's module is not
available the demo says so and carries on with what it has (e.g. the catalog footprints instead of collected
ones).
"""

from __future__ import annotations

import copy
import csv
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from traypack.db import MaskDB, import_folder
from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.objects_file import read_objects_file
from traypack.pack import PackSettings, Tray
from traypack.pack.validate import footprint_cells
from traypack.plan import Plan, write_atomic, write_plan
from traypack.render import render_plan, write_png

REPO_DATA = Path(__file__).resolve().parents[1] / "data"
MARKER = ".traypack-demo"
CAMERA_HEIGHT_MM = 500.0
SHIFT_SIGMA_MM = 4.0  # simulated placement error of the demo's "robot", per axis
SEPARATION_MM = 2  # the simulated robot leaves objects at least this far apart (mm, at 1 mm/px)


@dataclass
class DemoResult:
    """What the demo made: the output folder, the DB, the plans by method, files, stage notes and timings."""

    out: Path
    db: Path
    plans: dict[str, Plan] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    timing_s: dict[str, float] = field(default_factory=dict)
    report: Path | None = None
    figures: dict[str, object] = field(default_factory=dict)


def prepare_out(out: Path) -> None:
    """Create ``out`` (and its parents: ``make demo`` writes out/demo on a fresh clone); an existing folder is
    reused only if an earlier demo made it (marker file)."""
    if out.exists():
        if not out.is_dir():
            raise BadInput(f"{out} exists and is not a folder", "pass a new folder with --out")
        if any(out.iterdir()) and not (out / MARKER).exists():
            raise BadInput(f"{out} is not empty and was not made by `traypack demo`", "pass a new or empty folder with --out")
        for p in out.iterdir():
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("made by traypack demo; the next demo run may empty this folder\n")


def catalog_objects(catalog: Path, names: list[str]) -> list[tuple[str, np.ndarray, float]]:
    """(name, bool mask at the catalog's mm/px (1.0), height_mm) of ``names`` from a catalog folder."""
    rows = {}
    with (catalog / "index.csv").open(newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            rows[r["name"]] = r
    out = []
    for n in names:
        if n not in rows:
            raise BadInput(f"{n} is not in the shipped catalog {catalog}", "fix data/demo_objects.txt")
        m = cv2.imread(str(catalog / rows[n]["mask_file"]), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise BadInput(f"catalog mask of {n} is unreadable", "restore data/catalog from the repository")
        out.append((n, m > 0, float(rows[n]["height_mm"])))
    return out


def collect_stage(photos: Path, db_path: Path, objects: list[tuple[str, np.ndarray, float]]) -> list[str]:
    """Photos -> classical segmentation -> footprints in ``db_path``. Returns the names registered."""
    from traypack.collect.backends import make_segmenter
    from traypack.collect.camera import read_camera_file
    from traypack.collect.capture import jobs_from_dir, load_image
    from traypack.collect.pipeline import CollectConfig, collect
    from traypack.collect.synth import write_scene_folder

    # objects photographed square to the camera (yaw 0), as the catalog draws them: the paper's fixed-point
    # deposition lays its slots out for the objects' yaw-0 boxes
    write_scene_folder(photos, objects, seed=7, camera_height_mm=CAMERA_HEIGHT_MM, yaw_deg=0.0)
    bg_path = photos / "background.png"
    bg = load_image(bg_path, "background image")
    jobs = jobs_from_dir(photos, None, exclude=[bg_path])
    cfg = CollectConfig(camera=read_camera_file(photos / "camera.yml"), camera_height_mm=CAMERA_HEIGHT_MM,
                        background_size=bg.size)
    cfg.check()
    outcomes = collect(jobs, make_segmenter("classical", background=bg.rgb), cfg, db_path)
    return [o.name for o in outcomes if o.ok]


def shifted_layout(plan: Plan, fps: dict[str, Footprint], tray: Tray, sigma_mm: float, seed: int,
                   count: int | None = None) -> tuple[Plan, dict[str, tuple[float, float]]]:
    """The plan's first ``count`` placed objects, each shifted by N(0, sigma²) per axis, redrawn until no two
    come closer than ``SEPARATION_MM`` and none leaves the tray (a robot's plausible result).
    Returns (layout plan, true shifts mm)."""
    rng = np.random.default_rng(seed)
    lay = copy.deepcopy(plan)
    placed = lay.placed[: count if count is not None else None]
    taken = np.zeros(tray.shape, bool)
    truth: dict[str, tuple[float, float]] = {}
    for p in placed:
        fp = fps[p.name]
        x0, y0 = float(p.x_mm), float(p.y_mm)  # type: ignore[arg-type]
        for k in range(200):
            s = sigma_mm * (0.97 ** k)
            dx, dy = rng.normal(0, s, 2) if k < 199 else (0.0, 0.0)
            cells = footprint_cells(fp, x0 + dx, y0 + dy, float(p.yaw_deg), tray)  # type: ignore[arg-type]
            area = fp.area_mm2 / tray.mm_per_px**2
            grown = cv2.dilate(taken.astype(np.uint8), cv2.getStructuringElement(
                cv2.MORPH_ELLIPSE, (2 * SEPARATION_MM + 1, 2 * SEPARATION_MM + 1))).astype(bool)
            if not (cells & grown).any() and cells.sum() >= 0.97 * area and _inside(fp, x0 + dx, y0 + dy, float(p.yaw_deg), tray):  # type: ignore[arg-type]
                break
        p.x_mm, p.y_mm = round(x0 + dx, 3), round(y0 + dy, 3)
        truth[p.name] = (float(dx), float(dy))
        taken |= cells
    lay.placements = placed
    return lay, truth


def _inside(fp: Footprint, x: float, y: float, yaw: float, tray: Tray, tol: float = 1.0) -> bool:
    ys, xs = np.nonzero(fp.mask)
    cu, cv = fp.centroid_px
    pts = np.stack([(xs + 0.5 - cu) * fp.mm_per_px, -(ys + 0.5 - cv) * fp.mm_per_px], 1)
    a = np.deg2rad(yaw)
    q = pts @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]]) + np.array([x, y])
    return bool((q[:, 0] >= tol).all() and (q[:, 0] <= tray.length_mm - tol).all()
                and (q[:, 1] >= tol).all() and (q[:, 1] <= tray.width_mm - tol).all())


def run_demo(out: Path, data: Path = REPO_DATA, robustness_trials: int = 200) -> DemoResult:
    """Run the whole demo into ``out`` (see the module docstring)."""
    from traypack.frames.localize import localize
    from traypack.frames.overlay import draw_overlay
    from traypack.frames.render import camera_view, render_scene
    from traypack.frames.scenes import synth_camera, target
    from traypack.report.actual import (
        measure_photo,
        rectify,
        segment_tray,
        tray_pose_from_photo,
    )
    from traypack.report.build import Report
    from traypack.report.compare import compare
    from traypack.report.feedback import replan
    from traypack.report.robustness import perturb, safe_gap

    catalog = data / "catalog"
    if not (catalog / "index.csv").is_file():
        raise BadInput(f"no shipped catalog at {catalog}", "run from a traypack clone (data/catalog is in the repository)")
    names = read_objects_file(data / "demo_objects.txt")
    objects = catalog_objects(catalog, names)
    prepare_out(out)
    res = DemoResult(out=out, db=out / "demo.sqlite")
    t0 = time.perf_counter()

    # 1-2. photos -> collect
    collected: list[str] = []
    try:
        collected = collect_stage(out / "photos", res.db, objects)
    except Exception as exc:  # noqa: BLE001 - the demo goes on with the catalog, and says why
        res.notes.append(f"collect stage unavailable ({type(exc).__name__}: {exc}); using the shipped catalog footprints")
    missing = [n for n in dict.fromkeys(names) if n not in collected]
    with MaskDB.create(res.db) as db:
        if missing:
            if collected:
                res.notes.append(f"collect did not register {', '.join(missing)}; taken from the shipped catalog")
            with MaskDB.create(out / "catalog.sqlite") as cat:
                import_folder(cat, catalog)
                for fp in cat.footprints(missing):
                    db.add(fp, replace=True)
        fps_list = db.footprints(names)
    res.files.append(res.db)
    fps = {fp.name: fp for fp in fps_list}
    res.figures["collected"] = len(set(collected) & set(names))
    res.timing_s["collect"] = time.perf_counter() - t0

    # 3. pack: default + the paper's baselines
    t1 = time.perf_counter()
    tray = Tray()
    comp = compare(fps_list, tray, PackSettings())
    keys = {"default (compact)": "default", "paper: first-fit": "first-fit", "paper: fixed-slots": "fixed-slots"}
    for label, p in comp.plans.items():
        res.plans[keys.get(label, label)] = p
    plan = res.plans["default"]
    for key, p in res.plans.items():
        stem = "plan" if key == "default" else f"plan_{key}"
        write_plan(p, out / f"{stem}.json")
        write_png(str(out / f"{stem}.png"), render_plan(p, fps))
        res.files += [out / f"{stem}.json", out / f"{stem}.png"]
    write_atomic(out / "summary.json", json.dumps({k: v.metrics for k, v in res.plans.items()}, indent=2) + "\n")
    res.files.append(out / "summary.json")
    res.timing_s["pack"] = time.perf_counter() - t1

    # 4. the tray after the robot: shifted placements, photographed with the marker
    t2 = time.perf_counter()
    calib, intr = target(4), synth_camera()  # a 100 mm marker outside each corner of the tray
    view = camera_view((tray.length_mm / 2000, tray.width_mm / 2000, 0.0), 0.7, 12.0, 15.0)
    actual_layout, truth = shifted_layout(plan, fps, tray, SHIFT_SIGMA_MM, seed=11)
    scene = render_scene(calib, intr, view, actual_layout, fps_list, blur_sigma_px=0.6, noise_sigma=2.0, seed=5)
    tray_dir = out / "tray"
    tray_dir.mkdir()
    cv2.imwrite(str(tray_dir / "photo.png"), scene.image)
    write_atomic(tray_dir / "camera.yml", intr.to_opencv_yaml())
    write_atomic(tray_dir / "tray.yml", calib.to_yaml())
    res.files += [tray_dir / "photo.png", tray_dir / "camera.yml", tray_dir / "tray.yml"]
    res.timing_s["tray photo"] = time.perf_counter() - t2

    # 5. localize
    t3 = time.perf_counter()
    loc = localize([("tray/photo.png", scene.image)], intr, calib, plan)
    poses = loc.to_json()
    write_atomic(out / "poses.json", json.dumps(poses, indent=2) + "\n")
    write_atomic(out / "poses.yaml", loc.to_yaml())
    e0 = loc.estimates[0]
    overlay = draw_overlay(scene.image, intr, calib, e0.T_camera_tray, e0.detections, plan, fps_list,
                           f"{loc.verdict}: reprojection {loc.reprojection_rms_px:.2f} px")
    res.files += [out / "poses.json", out / "poses.yaml"]
    res.timing_s["localize"] = time.perf_counter() - t3

    # 6. report: experiment II, robustness, feedback
    t4 = time.perf_counter()
    actual = measure_photo(plan, scene.image, intr, calib, fps)
    errs = [float(np.hypot(m.dx_mm - truth[m.name][0], m.dy_mm - truth[m.name][1])) for m in actual.matched]
    res.figures["exp2_recovery_error_mm"] = {"mean": float(np.mean(errs)) if errs else None,
                                             "max": float(np.max(errs)) if errs else None,
                                             "matched": len(actual.matched), "placed": len(plan.placed)}
    res.figures["exp2_average_shift_cm"] = actual.average_distance_cm
    res.figures["simulated_average_shift_cm"] = float(np.mean([np.hypot(*v) for v in truth.values()]) / 10)
    sigma = max(1.0, (actual.average_distance_cm or 0.0) * 10 / np.sqrt(np.pi / 2))
    rob = perturb(plan, fps, sigma, robustness_trials)
    rob.gap = safe_gap(plan, fps, sigma, robustness_trials, max_gap_mm=20.0)
    res.timing_s["robustness"] = time.perf_counter() - t4
    # feedback: a photo midway: three objects placed, the second knocked 20 mm towards the nearest object
    # still to come (so that object's planned position is taken)
    t5 = time.perf_counter()
    mid, _ = shifted_layout(plan, fps, tray, 1.0, seed=3, count=3)
    later = plan.placed[3:]
    if len(mid.placed) >= 2 and later:
        q = mid.placed[1]
        near = min(later, key=lambda p: np.hypot(p.x_mm - q.x_mm, p.y_mm - q.y_mm))  # type: ignore[operator]
        d = np.array([near.x_mm - q.x_mm, near.y_mm - q.y_mm], float)  # type: ignore[operator]
        d = d / max(float(np.linalg.norm(d)), 1e-9) * 20.0
        q.x_mm, q.y_mm = float(q.x_mm) + d[0], float(q.y_mm) + d[1]  # type: ignore[arg-type]
    mid_scene = render_scene(calib, intr, view, mid, fps_list, blur_sigma_px=0.6, noise_sigma=2.0, seed=6)
    cv2.imwrite(str(tray_dir / "midway.png"), mid_scene.image)
    res.files.append(tray_dir / "midway.png")
    T_mid, _ = tray_pose_from_photo(mid_scene.image, intr, calib, "tray/midway.png")
    rp = replan(plan, fps, segment_tray(rectify(mid_scene.image, intr, T_mid, tray.length_mm, tray.width_mm)), tray)
    write_plan(rp.plan, out / "plan_replanned.json")
    res.files.append(out / "plan_replanned.json")
    res.timing_s["replan"] = time.perf_counter() - t5

    t6 = time.perf_counter()
    rep = Report("traypack demo: photos -> collect -> pack -> localize -> report", fps,
                 subtitle=(f"{len(names)} objects of data/demo_objects.txt; {res.figures['collected']} collected from "
                           f"synthetic top-view photos by the classical segmenter; tray 370 x 290 mm; simulated "
                           f"placement error N(0, {SHIFT_SIGMA_MM:g} mm) per axis"))
    if res.notes:
        rep.add_html("Notes", "".join(f"<p class=\"warn\">{n}</p>" for n in res.notes))
    rep.add_comparison(comp)
    for label, p in comp.plans.items():
        rep.add_plan(label, p)
    rep.add_poses(poses, cv2.cvtColor(overlay, cv2.COLOR_BGR2RGB))
    rep.add_actual(plan, actual, "Experiment II: planned against actual placement (tray/photo.png)")
    e2 = res.figures["exp2_recovery_error_mm"]
    if isinstance(e2, dict) and e2.get("mean") is not None:
        rep.add_html("Experiment II against the simulated truth",
                     f"<p>The demo's simulated robot shifted the objects by {res.figures['simulated_average_shift_cm']:.2f} cm "
                     f"on average (N(0, {SHIFT_SIGMA_MM:g} mm) per axis, redrawn smaller where objects would touch); "
                     f"the photo measured {res.figures['exp2_average_shift_cm']:.2f} cm. Measured minus simulated "
                     f"shift: mean {e2['mean']:.2f} mm, max {e2['max']:.2f} mm over {e2['matched']} objects.</p>")
    rep.add_robustness(f"default plan at the measured error (sigma {sigma:.1f} mm)", rob)
    rep.add_replan(rp)
    res.report = out / "report" / "report.html"
    res.files += rep.write(out / "report")
    res.timing_s["report"] = time.perf_counter() - t6
    res.timing_s["total"] = time.perf_counter() - t0
    return res
