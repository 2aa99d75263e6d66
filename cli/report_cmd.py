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
from traypack.plan import Plan, read_json_file, read_plan


def register(app: typer.Typer) -> None:
    """Add `report` and `replan` to ``app``."""
    app.command("report")(handles_bad_input(report))
    app.command("replan")(handles_bad_input(replan))


def read_photo(path: Path, what: str = "photo") -> np.ndarray:
    """A photo as (H, W, 3) BGR uint8 (grey photos as (H, W)); unreadable -> BadInput."""
    if not path.is_file():
        raise BadInput(f"no {what} {path}", f"pass an existing image for the {what}")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise BadInput(f"{what} {path} is not a readable image", "pass a PNG or JPEG")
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
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out} is a file", "pass a folder for the report")
    if not out.parent.exists():
        raise BadInput(f"folder {out.parent} for --out does not exist", "create it or pass another --out")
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
    if trials < 1:
        raise BadInput(f"--trials must be at least 1, got {trials}", "pass e.g. --trials 500")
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

    rep = Report("traypack report", fps, subtitle=", ".join(lbl for lbl, _ in plans) or f"comparison of {len(names)} objects")
    if compare:
        length, width = parse_tray_size(tray_size)
        settings = PackSettings(gap_mm=DEFAULT_GAP_MM if gap_mm is None else gap_mm, rotations=rotations, hand=parse_hand(hand))
        comp = run_compare([fps[n] for n in names], Tray(length, width), settings)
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
    paths = rep.write(out)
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
    from traypack.plan import dumps_plan, write_atomic
    from traypack.render import render_plan, write_png
    from traypack.report.actual import segmentation_from_mask
    from traypack.report.build import Report
    from traypack.report.feedback import observe_photo
    from traypack.report.feedback import replan as run_replan
    from traypack.report.robustness import tray_from_plan

    if (observed is None) == (observed_mask is None):
        raise BadInput("give exactly one of --observed PHOTO and --observed-mask PNG", "e.g. --observed tray.png --camera cam.yml --tray tray.yml")
    if observed_margin_mm < 0:
        raise BadInput("--observed-margin-mm is negative", "pass 0 or more")
    for path, what in ((out, "--out"), (png, "--png")):
        if path is not None and not path.parent.exists():
            raise BadInput(f"folder {path.parent} for {what} does not exist", "create it or pass another path")
    if report_dir is not None and not report_dir.parent.exists():
        raise BadInput(f"folder {report_dir.parent} for --report does not exist", "create it or pass another path")
    the_plan = read_plan(plan)
    t = tray_from_plan(the_plan)
    fps = _footprints(db, [p.name for p in the_plan.placements], True, "replan")
    _check_sha(the_plan, fps, str(plan))
    if observed is not None:
        intr, calib = _photo_inputs(camera, tray, "--observed")
        seg = observe_photo(the_plan, read_photo(observed), intr, calib, res_mm, str(observed))
    else:
        assert observed_mask is not None
        if camera is not None or tray is not None:
            raise BadInput("--camera/--tray go with --observed PHOTO, not --observed-mask", "drop them")
        mask = read_photo(observed_mask, "observed mask")
        seg = segmentation_from_mask(mask.max(axis=2) if mask.ndim == 3 else mask, t.length_mm, t.width_mm)
    rp = run_replan(the_plan, fps, seg, t, observed_margin_mm)
    text = dumps_plan(rp.plan)
    image = render_plan(rp.plan, fps) if png is not None else None
    rep = None
    if report_dir is not None:
        rep = Report("traypack re-plan", fps, subtitle=f"{plan} observed in {observed or observed_mask}")
        rep.add_replan(rp)
        rep.add_plan("original", the_plan, "The plan being executed")
    write_atomic(out, text)
    if image is not None and png is not None:
        write_png(str(png), image)
    if rep is not None and report_dir is not None:
        rep.write(report_dir)
    typer.echo(f"on the tray: {', '.join(rp.on_tray) or 'nothing of the plan'}"
               + (f"; {len(rp.extra)} unknown object(s)" if rp.extra else ""))
    for i in rp.infeasible:
        typer.echo(f"no longer feasible: {i.name} at ({i.planned[0]:.1f}, {i.planned[1]:.1f}) mm: {'; '.join(i.reasons)}")
    m = rp.plan.metrics
    typer.echo(f"kept {len(rp.kept)}, re-planned {m.get('replanned', 0)}, placed {m['placed']}/{m['requested']}; wrote {out}"
               + (f", {png}" if png else "") + (f", {report_dir / 'report.html'}" if report_dir else ""))
    raise typer.Exit(0 if m["placed"] == m["requested"] else 1)
