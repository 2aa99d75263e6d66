"""`traypack report` (plans, experiment I and II, robustness) and `traypack replan` (feedback), docs/report.md.

`replan` is the issue's `traypack pack --observed ...`, as its own command until `pack` gets the option.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
import typer

from cli.common import DbOption, handles_bad_input
from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.inputs.images import read_image
from traypack.inputs.numbers import integer, number
from traypack.inputs.paths import check_distinct, check_output_file, check_output_folder
from traypack.inputs.plan_schema import check_poses_document
from traypack.inputs.sizing import MAX_TRAY_MM, MAX_TRIALS, MM_PER_PX_MIN, check_grid, check_plan_request
from traypack.outputs import Outputs
from traypack.plan import Plan, read_json_file, read_plan


def register(app: typer.Typer) -> None:
    """Add `report` and `replan` to ``app``."""
    app.command("report")(handles_bad_input(report))
    app.command("replan")(handles_bad_input(replan))


def read_photo(path: Path, what: str = "photo") -> np.ndarray:
    """A photo as (H, W, 3) BGR uint8 (grey photos as (H, W)); unreadable or oversized -> BadInput."""
    img = read_image(path, what, cv2.IMREAD_UNCHANGED)
    if img.dtype != np.uint8:
        img = cv2.convertScaleAbs(img, alpha=255.0 / max(float(img.max()), 1.0))
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    return np.ascontiguousarray(img)


def _footprints(db: Path | None, names: list[str], required: bool, why: str) -> dict[str, Footprint]:
    """Footprints of ``names`` from the DB (given, $TRAYPACK_DB or ./traypack.sqlite); {} when not required and
    there is no DB."""
    from traypack.db import MaskDB
    from traypack.db.store import resolve_db_path

    path = resolve_db_path(db)
    if db is None and not path.exists():
        if required:
            raise BadInput(f"{why} needs the objects' footprints but there is no DB at {path}", "pass --db DB")
        return {}
    with MaskDB.open(path) as d:
        fps = d.footprints(sorted(set(names)))
    return {fp.name: fp for fp in fps}


def _check_sha(plan: Plan, fps: dict[str, Footprint], what: str) -> None:
    from traypack.plan import check_plan_masks

    check_plan_masks(plan, fps, what)


def _photo_inputs(camera: Path | None, tray: Path | None, opt: str):  # type: ignore[no-untyped-def]
    from traypack.frames.calibration import read_tray_calibration
    from traypack.frames.intrinsics import read_intrinsics

    if camera is None or tray is None:
        raise BadInput(f"{opt} needs --camera CAM.yml and --tray TRAY.yml", "pass the intrinsics and the tray calibration")
    return read_intrinsics(camera), read_tray_calibration(tray)


def report(
    items: Annotated[list[str] | None, typer.Argument(help="plan.json files; with --compare: object names.", show_default=False)] = None,
    out: Annotated[Path, typer.Option("--out", help="Report folder (created): report.html, PNGs, JSON.")] = Path("report"),
    db: DbOption = None,
    compare: Annotated[bool, typer.Option("--compare", help="Plan the named objects with the default strategy, first-fit and fixed-slots (experiment I).")] = False,
    objects_file: Annotated[Path | None, typer.Option("--objects-file", help="With --compare: one object name per line.")] = None,
    tray_size: Annotated[str, typer.Option("--tray-size", help="With --compare: inner tray size LENGTHxWIDTH mm.")] = "370x290",
    gap_mm: Annotated[float | None, typer.Option("--gap-mm", help="With --compare: clearance between objects, mm (default the planner's).", show_default=False)] = None,
    hand: Annotated[str, typer.Option("--hand", help="With --compare: hsr, none, or WIDTH,THICKNESS,OPENING mm.")] = "hsr",
    rotations: Annotated[int, typer.Option("--rotations", help="With --compare: yaws to try.")] = 24,
    actual: Annotated[list[Path] | None, typer.Option("--actual", help="Photo of the tray after placing, marker visible (experiment II); repeat once per plan for several sets.", show_default=False)] = None,
    camera: Annotated[Path | None, typer.Option("--camera", help="Intrinsics of the photo's camera (OpenCV or ROS YAML).", show_default=False)] = None,
    tray: Annotated[Path | None, typer.Option("--tray", help="Tray calibration YAML (markers), as for localize; every plan must have been made for it.", show_default=False)] = None,
    object_plane: Annotated[str, typer.Option("--object-plane", help="Measure centroids on the floor, or move them to each object's top / mid height (tall objects, oblique camera).")] = "floor",
    res_mm: Annotated[float, typer.Option("--res-mm", help="Rectification resolution, mm per pixel.")] = 0.5,
    shift_sigma_mm: Annotated[float | None, typer.Option("--shift-sigma-mm", help="Monte-Carlo placement error: std dev along x and y, mm.", show_default=False)] = None,
    trials: Annotated[int, typer.Option("--trials", help="Monte-Carlo trials.")] = 500,
    yaw_sigma_deg: Annotated[float | None, typer.Option("--yaw-sigma-deg", help="Yaw error std dev, degrees (default 0.2 deg per mm of sigma).", show_default=False)] = None,
    gap_search: Annotated[bool, typer.Option("--gap-search/--no-gap-search", help="With --shift-sigma-mm: find the smallest --gap-mm with P(collision) <= target.")] = True,
    target: Annotated[float, typer.Option("--target", help="Collision probability bound for the gap search.")] = 0.05,
    max_gap_mm: Annotated[float, typer.Option("--max-gap-mm", help="Largest gap the search tries, mm.")] = 40.0,
    poses: Annotated[Path | None, typer.Option("--poses", help="poses.json from `traypack localize`, shown in the report.", show_default=False)] = None,
    seed: Annotated[int, typer.Option("--seed", help="Monte-Carlo seed.")] = 0,
) -> None:
    """Write an HTML report of plans: pictures, placed/unplaced and why, fill, remaining usable space, timing;
    experiment I (--compare), experiment II (--actual), robustness (--shift-sigma-mm)."""
    from traypack.objects_file import read_objects_file
    from traypack.pack import PackSettings, Tray, parse_hand, parse_tray_size
    from traypack.pack.settings import DEFAULT_GAP_MM
    from traypack.report.build import Report
    from traypack.report.compare import compare as run_compare
    from traypack.report.compare import table_text

    args = list(items or [])
    check_output_folder(out, "--out")
    number(res_mm, "--res-mm", ge=MM_PER_PX_MIN, le=100, fix="pass e.g. --res-mm 0.5 (mm per pixel)")
    if shift_sigma_mm is not None:
        number(shift_sigma_mm, "--shift-sigma-mm", gt=0, le=100, fix="pass the placement error in mm, e.g. 2")
    if yaw_sigma_deg is not None:
        number(yaw_sigma_deg, "--yaw-sigma-deg", ge=0, le=180, fix="pass the yaw error in degrees, e.g. 1")
    number(target, "--target", ge=0, le=1, fix="pass a probability, e.g. --target 0.05")
    number(max_gap_mm, "--max-gap-mm", ge=0, le=MAX_TRAY_MM, fix="pass e.g. --max-gap-mm 40")
    integer(trials, "--trials", ge=1, le=MAX_TRIALS, fix=f"pass 1 to {MAX_TRIALS} trials, e.g. --trials 500")
    integer(seed, "--seed", ge=0, le=2**32 - 1)
    integer(rotations, "--rotations", ge=1, le=3600, fix="pass e.g. --rotations 24")
    if gap_mm is not None:
        number(gap_mm, "--gap-mm", ge=0, le=MAX_TRAY_MM, fix="pass a clearance like --gap-mm 2")
    parse_hand(hand)
    plans: list[tuple[str, Plan]] = []
    names: list[str] = []
    if compare:
        names = args + (read_objects_file(objects_file) if objects_file else [])
        if not names:
            raise BadInput("--compare needs object names", "name objects as arguments or pass --objects-file")
    else:
        if objects_file is not None:
            raise BadInput("--objects-file goes with --compare", "pass --compare, or give plan.json files")
        if not args:
            raise BadInput("no plan given", "pass plan.json files, or --compare with object names")
        for a in args:
            p = read_plan(Path(a))
            label = Path(a).stem
            if any(lbl == label for lbl, _ in plans):
                label = f"{label}_{len(plans)}"
            plans.append((label, p))
            names += [pl.name for pl in p.placements]
    photos_in = list(actual or [])
    if photos_in and compare:
        raise BadInput("--actual measures plan.json files, not --compare", "run the comparison and experiment II separately")
    if photos_in and len(photos_in) != len(plans):
        raise BadInput(f"{len(photos_in)} --actual photo(s) for {len(plans)} plan(s)",
                       "pass one --actual photo per plan.json, in the same order")
    need_fps = compare or shift_sigma_mm is not None
    fps = _footprints(db, names, need_fps, "--compare" if compare else "--shift-sigma-mm")
    for label, p in plans:
        _check_sha(p, fps, label)
    photos: list[np.ndarray] = []
    intr = calib = None
    if photos_in:
        intr, calib = _photo_inputs(camera, tray, "--actual")
        photos = [read_photo(p) for p in photos_in]
    elif tray is not None:
        from traypack.frames.calibration import read_tray_calibration

        calib = read_tray_calibration(tray)
    if calib is not None:
        from traypack.frames.localize import check_plan_matches

        for label, p in plans:
            check_plan_matches(p, calib)
    poses_doc = None
    if poses is not None:
        fix = "pass a poses.json written by `traypack localize`"
        poses_doc = read_json_file(poses, "poses", fix, fix)
        check_poses_document(poses_doc, str(poses))
    if photos_in:
        assert calib is not None
        check_grid(calib.length_mm, calib.width_mm, res_mm, "the rectified photo", "--res-mm")
    comp_args = None
    if compare:
        length, width = parse_tray_size(tray_size)
        gap = DEFAULT_GAP_MM if gap_mm is None else number(gap_mm, "--gap-mm", ge=0, le=max(length, width))
        settings = PackSettings(gap_mm=gap, rotations=rotations, hand=parse_hand(hand))
        check_plan_request(length, width, 1.0, [fps[n] for n in names], rotations, gap, settings.hand,
                           "the comparison", fix="pass a smaller --tray-size, fewer --rotations or fewer objects")
        comp_args = (Tray(length, width), settings)
    if shift_sigma_mm is not None:
        from traypack.report.robustness import settings_from_plan, tray_from_plan

        for label, p in plans:
            t, st = tray_from_plan(p), settings_from_plan(p)
            check_plan_request(t.length_mm, t.width_mm, t.mm_per_px, [fps[x.name] for x in p.placements if x.name in fps],
                               st.rotations, max(st.gap_mm, max_gap_mm if gap_search else 0.0), st.hand,
                               f"the robustness report of {label}")

    rep = Report("traypack report", fps, subtitle=", ".join(lbl for lbl, _ in plans) or f"comparison of {len(names)} objects")
    if comp_args is not None:
        comp = run_compare([fps[n] for n in names], *comp_args)
        rep.add_comparison(comp)
        for label, p in comp.plans.items():
            plans.append((label, p))
        typer.echo(table_text(comp.table()))
    for label, p in plans:
        rep.add_plan(label, p)
    sets = []
    for (label, the_plan), photo, path in zip(plans[: len(photos)], photos, photos_in, strict=True):
        from traypack.report.actual import measure_photo

        res = measure_photo(the_plan, photo, intr, calib, fps, res_mm=res_mm, object_plane=object_plane, name=str(path))
        multi = len(photos) > 1
        rep.add_actual(the_plan, res, f"Experiment II: {label} against {path.name}" if multi else
                       "Experiment II: planned against actual placement", label if multi else None)
        sets.append((label, res))
        avg = res.average_distance_cm
        typer.echo(f"experiment II{' ' + label if multi else ''}: {len(res.matched)} matched, average shift "
                   f"{'n/a' if avg is None else f'{avg:.2f} cm'}, {len(res.missing)} not found, {len(res.extra)} extra")
        for m in res.matched:
            typer.echo(f"  {m.name:<28} dx {m.dx_mm / 10:+.2f} cm  dy {m.dy_mm / 10:+.2f} cm  |d| {m.dist_mm / 10:.2f} cm")
        for miss in res.missing:
            typer.echo(f"  NOT FOUND {miss['name']}: {miss['reason']}")
        for e in res.extra:
            typer.echo(f"  EXTRA blob at ({e['centroid_mm'][0]:.0f}, {e['centroid_mm'][1]:.0f}) mm: {e['reason']}")
    if len(sets) > 1:
        rep.add_table1(sets)
    if shift_sigma_mm is not None:
        from traypack.report.robustness import perturb, safe_gap

        for label, p in plans:
            rob = perturb(p, fps, shift_sigma_mm, trials, yaw_sigma_deg, seed)
            if gap_search and p.strategy != "fixed-slots":
                rob.gap = safe_gap(p, fps, shift_sigma_mm, min(trials, 300), yaw_sigma_deg, seed, target,
                                   max_gap_mm=max_gap_mm)
            rep.add_robustness(label, rob)
            line = (f"robustness {label}: sigma {shift_sigma_mm:g} mm: P(collision) {100 * rob.p_collision:.1f}%, "
                    f"P(overhang) {100 * rob.p_overhang:.1f}%")
            if rob.gap is not None:
                g = rob.gap
                line += (f"; safe gap {g.gap_mm:g} mm (+{g.cost_mm:g} mm used length)" if g.gap_mm is not None else f"; {g.note}")
            typer.echo(line)
    if poses_doc is not None:
        rep.add_poses(poses_doc)
    paths = rep.write(out)  # every file or none
    typer.echo(f"wrote {len(paths)} files; report: {out / 'report.html'}")


def replan(
    plan: Annotated[Path, typer.Option("--plan", help="plan.json being executed.")],
    out: Annotated[Path, typer.Option("--out", help="The new plan.json.")],
    observed: Annotated[Path | None, typer.Option("--observed", help="Photo of the tray as it is now, marker visible.", show_default=False)] = None,
    observed_mask: Annotated[Path | None, typer.Option("--observed-mask", help="Top-view mask of the tray floor: white = occupied, far edge at the top.", show_default=False)] = None,
    camera: Annotated[Path | None, typer.Option("--camera", help="Intrinsics of the photo's camera (with --observed).", show_default=False)] = None,
    tray: Annotated[Path | None, typer.Option("--tray", help="Tray calibration YAML (with --observed).", show_default=False)] = None,
    db: DbOption = None,
    png: Annotated[Path | None, typer.Option("--png", help="Also draw the new plan.", show_default=False)] = None,
    report_dir: Annotated[Path | None, typer.Option("--report", help="Also write an HTML report folder.", show_default=False)] = None,
    observed_margin_mm: Annotated[float, typer.Option("--observed-margin-mm", help="Grow what is observed by this much, mm.")] = 1.0,
    res_mm: Annotated[float, typer.Option("--res-mm", help="Rectification resolution of the photo, mm per pixel.")] = 0.5,
) -> None:
    """Observe the tray, keep what is on it and every still-feasible planned position, re-plan the rest.

    Exit 0: all placed; 1: some unplaced; 2: bad input."""
    from traypack.plan import dumps_plan
    from traypack.render import encode_png, render_plan
    from traypack.report.actual import segmentation_from_mask
    from traypack.report.build import Report
    from traypack.report.feedback import observe_photo
    from traypack.report.feedback import replan as run_replan
    from traypack.report.robustness import settings_from_plan, tray_from_plan

    if (observed is None) == (observed_mask is None):
        raise BadInput("give exactly one of --observed PHOTO and --observed-mask PNG", "e.g. --observed tray.png --camera cam.yml --tray tray.yml")
    number(observed_margin_mm, "--observed-margin-mm", ge=0, le=1000, fix="pass 0 or more mm, e.g. 1")
    number(res_mm, "--res-mm", ge=MM_PER_PX_MIN, le=100, fix="pass e.g. --res-mm 0.5 (mm per pixel)")
    for path, what in ((out, "--out"), (png, "--png")):
        if path is not None:
            check_output_file(path, what)
    if report_dir is not None:
        check_output_folder(report_dir, "--report")
    check_distinct([("--out", out), ("--png", png)], [("--observed", observed), ("--observed-mask", observed_mask)])
    the_plan = read_plan(plan)
    t = tray_from_plan(the_plan)
    fps = _footprints(db, [p.name for p in the_plan.placements], True, "replan")
    _check_sha(the_plan, fps, str(plan))
    st = settings_from_plan(the_plan)
    check_plan_request(t.length_mm, t.width_mm, t.mm_per_px, [fps[p.name] for p in the_plan.placements if p.name in fps],
                       st.rotations, st.gap_mm, st.hand, "the re-plan")
    if observed is not None:
        check_grid(t.length_mm, t.width_mm, res_mm, "the rectified photo", "--res-mm")
        intr, calib = _photo_inputs(camera, tray, "--observed")
        seg = observe_photo(the_plan, read_photo(observed), intr, calib, res_mm, str(observed))
    else:
        assert observed_mask is not None
        if camera is not None or tray is not None:
            raise BadInput("--camera/--tray go with --observed PHOTO, not --observed-mask", "drop them")
        mask = read_photo(observed_mask, "observed mask")
        seg = segmentation_from_mask(mask.max(axis=2) if mask.ndim == 3 else mask, t.length_mm, t.width_mm)
    rp = run_replan(the_plan, fps, seg, t, observed_margin_mm)
    outputs = Outputs()
    outputs.add(out, dumps_plan(rp.plan), "--out")
    if png is not None:
        outputs.add(png, encode_png(render_plan(rp.plan, fps)), "--png")
    if report_dir is not None:
        rep = Report("traypack re-plan", fps, subtitle=f"{plan} observed in {observed or observed_mask}")
        rep.add_replan(rp)
        rep.add_plan("original", the_plan, "The plan being executed")
        rep.add_to(outputs, report_dir, "--report")
    outputs.commit()  # every output or none
    typer.echo(f"on the tray: {', '.join(rp.on_tray) or 'nothing of the plan'}"
               + (f"; {len(rp.extra)} unknown object(s)" if rp.extra else ""))
    for i in rp.infeasible:
        typer.echo(f"no longer feasible: {i.name} at ({i.planned[0]:.1f}, {i.planned[1]:.1f}) mm: {'; '.join(i.reasons)}")
    m = rp.plan.metrics
    typer.echo(f"kept {len(rp.kept)}, re-planned {m.get('replanned', 0)}, placed {m['placed']}/{m['requested']}; wrote {out}"
               + (f", {png}" if png else "") + (f", {report_dir / 'report.html'}" if report_dir else ""))
    raise typer.Exit(0 if m["placed"] == m["requested"] else 1)
