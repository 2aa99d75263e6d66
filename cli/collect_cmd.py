"""`traypack collect`: photograph or read top views, segment each object, scale to mm, register in the DB."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from cli.common import DbOption, handles_bad_input
from traypack.collect.backends import SEGMENTERS, make_segmenter
from traypack.collect.camera import read_camera_file
from traypack.collect.capture import (
    Job,
    SourceImage,
    capture_camera,
    check_unique,
    jobs_from_dir,
    load_image,
    parse_box,
)
from traypack.collect.pipeline import CollectConfig, Outcome, validate
from traypack.collect.pipeline import collect as run_collect
from traypack.db import resolve_db_path
from traypack.db.folder import prompt_from_name
from traypack.errors import BadInput
from traypack.inputs.names import RULE, name_problem, suggest_name
from traypack.inputs.numbers import integer, number
from traypack.inputs.sizing import MAX_OBJECT_MM, MM_PER_PX_MAX, MM_PER_PX_MIN


def register(app: typer.Typer) -> None:
    """Add the collect command to ``app``."""
    app.command("collect")(collect)


@handles_bad_input
def collect(
    image: Annotated[list[Path] | None, typer.Option("--image", help="Top-view photo (repeatable).", show_default=False)] = None,
    dir_: Annotated[Path | None, typer.Option("--dir", help="Folder of photos; manifest.csv (file,name,prompt,height_mm[,box,ycb_id]) or names from file names.", show_default=False)] = None,
    manifest: Annotated[Path | None, typer.Option("--manifest", help="Manifest CSV (default: DIR/manifest.csv when present).", show_default=False)] = None,
    device: Annotated[str | None, typer.Option("--device", help="Camera index (0) or video source for cv2.VideoCapture.", show_default=False)] = None,
    frames: Annotated[int, typer.Option("--frames", help="Camera frames to average.")] = 1,
    name: Annotated[str | None, typer.Option("--name", help="Object name (one image or camera). Default: file name.", show_default=False)] = None,
    prompt: Annotated[str | None, typer.Option("--prompt", help="Text prompt. Default: from the name.", show_default=False)] = None,
    height_mm: Annotated[float | None, typer.Option("--height-mm", help="Object standing height, mm (default for manifest rows without one).", show_default=False)] = None,
    outline_height_mm: Annotated[float | None, typer.Option("--outline-height-mm", help="Height of the object's widest part, mm, where its outline is measured (default: its top).", show_default=False)] = None,
    box: Annotated[str | None, typer.Option("--box", help="'x0 y0 x1 y1' pixel box around the object (one image).", show_default=False)] = None,
    ycb_id: Annotated[str | None, typer.Option("--ycb-id", help="YCB id (one image).", show_default=False)] = None,
    segmenter: Annotated[str, typer.Option("--segmenter", help=f"One of {', '.join(SEGMENTERS)}.")] = "classical",
    background: Annotated[Path | None, typer.Option("--background", help="Photo of the empty floor (classical).", show_default=False)] = None,
    grabcut: Annotated[bool, typer.Option("--grabcut", help="Refine edges with GrabCut (classical, slower).")] = False,
    detector: Annotated[str | None, typer.Option("--detector", help="Grounding DINO folder or hub id.", show_default=False)] = None,
    sam: Annotated[str | None, typer.Option("--sam", help="SAM folder or hub id (langsam).", show_default=False)] = None,
    sam_checkpoint: Annotated[Path | None, typer.Option("--sam-checkpoint", help="segment-anything .pth (sam-checkpoint).", show_default=False)] = None,
    sam_model: Annotated[str | None, typer.Option("--sam-model", help="vit_b, vit_l or vit_h (sam-checkpoint; default vit_b).", show_default=False)] = None,
    box_threshold: Annotated[float | None, typer.Option("--box-threshold", help="Detector box threshold (default 0.3).", show_default=False)] = None,
    text_threshold: Annotated[float | None, typer.Option("--text-threshold", help="Detector text threshold (default 0.25).", show_default=False)] = None,
    model_device: Annotated[str | None, typer.Option("--model-device", help="torch device for model backends (default cpu).", show_default=False)] = None,
    mm_per_px: Annotated[float | None, typer.Option("--mm-per-px", help="Image scale at the object's top, mm per pixel.", show_default=False)] = None,
    camera: Annotated[Path | None, typer.Option("--camera", help="OpenCV intrinsics YAML (camera_matrix); with --camera-height-mm.", show_default=False)] = None,
    camera_height_mm: Annotated[float | None, typer.Option("--camera-height-mm", help="Camera centre above the floor, mm.", show_default=False)] = None,
    aruco_mm: Annotated[float | None, typer.Option("--aruco-mm", help="Side of an ArUco marker on the floor, mm; with --camera-height-mm.", show_default=False)] = None,
    aruco_dict: Annotated[str, typer.Option("--aruco-dict", help="ArUco dictionary of that marker.")] = "DICT_4X4_50",
    resolution_mm: Annotated[float, typer.Option("--resolution-mm", help="The DB's canonical resolution, mm per pixel.")] = 1.0,
    db: DbOption = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Segment and check, register nothing.")] = False,
    preview: Annotated[Path | None, typer.Option("--preview", help="Write an overlay PNG per object into this folder.", show_default=False)] = None,
    force: Annotated[bool, typer.Option("--force", help="Register despite refusals (border, several components, area change).")] = False,
    replace: Annotated[bool, typer.Option("--replace", help="Replace objects of the same name.")] = False,
    each_detection: Annotated[bool, typer.Option("--each-detection", help="Register every detection as NAME_1, NAME_2, ...")] = False,
) -> None:
    """Segment top-view photos of objects and register their footprints (true scale, 1 mm/px) in the DB.

    Exit code 0 when every object was registered, 1 when some image failed (listed), 2 for bad input.
    """
    sources = [n for n, v in (("--image", image), ("--dir", dir_), ("--device", device)) if v]
    if len(sources) != 1:
        raise BadInput("give exactly one of --image, --dir, --device" + (f" (got {', '.join(sources)})" if sources else ""),
                       "e.g. traypack collect --dir photos/ --camera cam.yml --camera-height-mm 500")
    single = bool(device) or (image is not None and len(image) == 1)
    if not single and any(v is not None for v in (name, prompt, box, ycb_id, outline_height_mm)):
        raise BadInput("--name, --prompt, --box, --ycb-id and --outline-height-mm apply to one image or the camera",
                       "use a manifest for several images")
    if manifest is not None and dir_ is None:
        raise BadInput("--manifest goes with --dir", "pass --dir DIR")
    _check_numbers(frames, height_mm, outline_height_mm, mm_per_px, camera_height_mm, aruco_mm, resolution_mm,
                   box_threshold, text_threshold)

    preloaded: dict[str, SourceImage] = {}
    bg_img = load_image(background, "background image") if background is not None else None
    jobs: list[Job]
    if dir_ is not None:
        jobs = jobs_from_dir(dir_, height_mm, exclude=[background] if background else None, manifest=manifest)
    else:
        if height_mm is None:
            raise BadInput("no object height", "pass --height-mm (the object's standing height in mm)")
        if device:
            src = capture_camera(device, frames)
            key = f"camera:{device}"
            preloaded[key] = src
            keys = [(key, name or "object")]
        else:
            assert image is not None
            keys = [(str(p), name or p.stem) for p in image]
        if outline_height_mm is not None and not (0 <= outline_height_mm <= height_mm):
            raise BadInput(f"--outline-height-mm must be between 0 and --height-mm {height_mm}, got {outline_height_mm}",
                           "give the height of the object's widest part in mm")
        jobs = [Job(image=k, name=n, prompt=prompt or prompt_from_name(n), height_mm=height_mm,
                    box=parse_box(box or "", "--box"), ycb_id=ycb_id, outline_height_mm=outline_height_mm)
                for k, n in keys]
        check_unique(jobs)

    for j in jobs:  # the name rule, before any model is loaded
        problem = name_problem(j.name)
        if problem is not None:
            better = suggest_name(j.name)
            raise BadInput(f"object name from {j.image}: {problem}",
                           RULE + (f"; pass --name {better} or name it in the manifest" if better else ""))
    cam = read_camera_file(camera) if camera is not None else None
    cfg = CollectConfig(
        mm_per_px=mm_per_px, camera=cam, camera_height_mm=camera_height_mm, aruco_mm=aruco_mm,
        aruco_dict=aruco_dict, resolution_mm=resolution_mm,
        background_size=bg_img.size if bg_img is not None else None, background=bg_img, force=force, replace=replace,
        dry_run=dry_run, preview_dir=preview, each_detection=each_detection,
    )
    validate(jobs, cfg, preloaded)  # every cheap check before loading any model
    if segmenter == "classical" and any(v is not None for v in (detector, sam, sam_checkpoint, sam_model, box_threshold, text_threshold, model_device)):
        raise BadInput("model options (--detector, --sam, ...) do not apply to the classical segmenter",
                       "drop them or pass --segmenter langsam / sam-checkpoint")
    if segmenter != "classical" and (background is not None or grabcut):
        raise BadInput(f"--background and --grabcut apply to the classical segmenter, not {segmenter}", "drop them")
    if segmenter == "classical":
        seg = make_segmenter("classical", background=bg_img.rgb if bg_img is not None else None, grabcut=grabcut)
    else:
        seg = make_segmenter(segmenter, detector=detector, sam=sam, checkpoint=sam_checkpoint, model_type=sam_model,
                             box_threshold=box_threshold, text_threshold=text_threshold, device=model_device)

    db_path = resolve_db_path(db)
    n_images = len({j.image for j in jobs})
    if sys.stderr.isatty():
        with typer.progressbar(length=n_images, label="collect", file=sys.stderr) as bar:
            outcomes = run_collect(jobs, seg, cfg, db_path, preloaded=preloaded, progress=lambda _k: bar.update(1),
                                   validated=True)
    else:
        done = [0]

        def step(key: str) -> None:
            done[0] += 1
            typer.echo(f"[{done[0]}/{n_images}] {key}", err=True)

        outcomes = run_collect(jobs, seg, cfg, db_path, preloaded=preloaded, progress=step, validated=True)
    _print_table(outcomes, dry_run)
    failed = [o for o in outcomes if not o.ok]
    verb = "would register" if dry_run else "registered"
    typer.echo(f"{verb} {len(outcomes) - len(failed)} of {len(outcomes)} objects" + ("" if dry_run else f" in {db_path}"))
    if failed:
        typer.echo(f"{len(failed)} failed:", err=True)
        for o in failed:
            typer.echo(f"  {o.name} ({o.image}): {o.reason}", err=True)
        raise typer.Exit(1)


def _check_numbers(frames: int, height_mm: float | None, outline_height_mm: float | None, mm_per_px: float | None,
                   camera_height_mm: float | None, aruco_mm: float | None, resolution_mm: float,
                   box_threshold: float | None, text_threshold: float | None) -> None:
    """Every number option in its documented range (before any image is read)."""
    integer(frames, "--frames", ge=1, le=1000)
    if height_mm is not None:
        number(height_mm, "--height-mm", gt=0, le=MAX_OBJECT_MM, fix="pass the object's standing height in mm")
    if outline_height_mm is not None:
        number(outline_height_mm, "--outline-height-mm", ge=0, le=MAX_OBJECT_MM)
    if mm_per_px is not None:
        number(mm_per_px, "--mm-per-px", ge=MM_PER_PX_MIN, le=MM_PER_PX_MAX, fix="pass the image scale, e.g. --mm-per-px 0.5")
    if camera_height_mm is not None:
        number(camera_height_mm, "--camera-height-mm", gt=0, le=100_000, fix="pass the camera's height in mm, e.g. 500")
    if aruco_mm is not None:
        number(aruco_mm, "--aruco-mm", gt=0, le=MAX_OBJECT_MM, fix="pass the marker's side in mm, e.g. 50")
    number(resolution_mm, "--resolution-mm", ge=MM_PER_PX_MIN, le=MM_PER_PX_MAX, fix="pass e.g. --resolution-mm 1")
    for v, opt in ((box_threshold, "--box-threshold"), (text_threshold, "--text-threshold")):
        if v is not None:
            number(v, opt, ge=0, le=1, fix=f"pass a score between 0 and 1, e.g. {opt} 0.3")


def _print_table(outcomes: list[Outcome], dry_run: bool) -> None:
    head = f"{'name':<26} {'status':<8} {'area_mm2':>9} {'size_px':>9} {'img_mm/px':>9} {'score':>6}  notes"
    typer.echo(head)
    typer.echo("-" * len(head))
    for o in outcomes:
        status = ("dry-ok" if dry_run else "ok") if o.ok else "FAILED"
        size = f"{o.width_px}x{o.height_px}" if o.width_px else "-"
        area = f"{o.area_mm2:.0f}" if o.area_mm2 is not None else "-"
        mpp = f"{o.mm_per_px_image:.4f}" if o.mm_per_px_image is not None else "-"
        score = f"{o.score:.2f}" if o.score is not None else "-"
        notes = "; ".join(o.notes) if o.ok else (o.reason or "")
        typer.echo(f"{o.name:<26} {status:<8} {area:>9} {size:>9} {mpp:>9} {score:>6}  {notes}")
