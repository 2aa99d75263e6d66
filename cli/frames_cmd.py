"""`traypack` commands of the frames stage: marker, calibrate-camera, localize (docs/frames.md)."""

from __future__ import annotations

import json
from datetime import UTC
from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
import typer

from cli.common import DbOption, handles_bad_input
from traypack.errors import BadInput
from traypack.inputs.images import read_image
from traypack.inputs.numbers import integer, number
from traypack.inputs.paths import check_distinct, check_output_file
from traypack.inputs.sizing import MAX_IMAGE_PIXELS
from traypack.outputs import Outputs, write_atomic
from traypack.plan import read_plan


def _read_image(path: Path) -> np.ndarray:
    return read_image(path, "image", cv2.IMREAD_COLOR)


def _encode_png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover
        raise BadInput("could not encode the PNG", "pass another output path")
    return buf.tobytes()


def _check_outputs(*outputs: tuple[str, Path | None]) -> None:
    """Every output a file path in an existing folder, no two the same."""
    for option, p in outputs:
        if p is not None:
            check_output_file(p, option)
    check_distinct(outputs)


def marker(
    out: Annotated[Path, typer.Option("--out", help="PNG to write (carries the DPI so it prints at true size).")],
    marker_id: Annotated[int | None, typer.Option("--id", help="Marker id (one marker). Leave out with --tray.")] = None,
    dictionary: Annotated[str, typer.Option("--dict", help="DICT_... name or a dictionary YAML.")] = "DICT_6X6_250",
    size_mm: Annotated[float, typer.Option("--size-mm", help="Side of the black square, mm.")] = 50.0,
    dpi: Annotated[float, typer.Option("--dpi", help="Printer resolution, dots per inch.")] = 300.0,
    margin_mm: Annotated[float, typer.Option("--margin-mm", help="White quiet zone around it, mm.")] = 10.0,
    tray: Annotated[Path | None, typer.Option("--tray", help="Tray calibration YAML: print all its markers on one sheet, laid out as it says.")] = None,
) -> None:
    """Write a printable ArUco marker (or a whole tray sheet) at true size."""
    from traypack.frames.calibration import read_tray_calibration
    from traypack.frames.markers import (
        load_dictionary,
        png_with_dpi,
        printable_marker,
        tray_sheet,
    )

    _check_outputs(("--out", out))
    number(size_mm, "--size-mm", gt=0, le=1000, fix="pass the black square's side, e.g. --size-mm 50")
    number(dpi, "--dpi", gt=0, le=10_000, fix="pass the printer's resolution, e.g. --dpi 300")
    number(margin_mm, "--margin-mm", ge=0, le=1000, fix="pass e.g. --margin-mm 10")
    if tray is None:
        side_px = (size_mm + 2 * margin_mm) / 25.4 * dpi
        if side_px * side_px > MAX_IMAGE_PIXELS:
            raise BadInput(f"the page would be {side_px:.0f} x {side_px:.0f} px, more than {MAX_IMAGE_PIXELS / 1e6:g} Mpx",
                           "lower --dpi or --size-mm")
    if tray is not None:
        if marker_id is not None:
            raise BadInput("--id and --tray both given", "pass --id N for one marker or --tray tray.yml for the sheet")
        calib = read_tray_calibration(tray)
        img, (x0, y1) = tray_sheet(calib, dpi, margin_mm)
        data = png_with_dpi(img, dpi)
        write_atomic(out, data)
        typer.echo(f"wrote {out}: {len(calib.markers)} markers, {img.shape[1]}x{img.shape[0]} px at {dpi:g} dpi "
                   f"({img.shape[1] / dpi * 25.4:.0f} x {img.shape[0] / dpi * 25.4:.0f} mm); top-left is tray "
                   f"({x0:.1f}, {y1:.1f}) mm")
        return
    if marker_id is None:
        raise BadInput("no marker chosen", "pass --id N (or --tray tray.yml for a tray sheet)")
    d = load_dictionary(dictionary)
    img = printable_marker(d, marker_id, size_mm, dpi, margin_mm, label=f"{dictionary} id {marker_id} {size_mm:g} mm")
    write_atomic(out, png_with_dpi(img, dpi))
    typer.echo(f"wrote {out}: {dictionary} id {marker_id}, {size_mm:g} mm square at {dpi:g} dpi "
               f"({img.shape[1]} px page); print at 100 % scale")


def calibrate_camera(
    charuco: Annotated[Path, typer.Option("--charuco", help="Folder of ChArUco board photos (.png/.jpg).")],
    out: Annotated[Path, typer.Option("--out", help="OpenCV YAML to write (camera_matrix, distortion_coefficients).")],
    squares_x: Annotated[int, typer.Option(help="Squares along the board's x.")] = 5,
    squares_y: Annotated[int, typer.Option(help="Squares along the board's y.")] = 7,
    square_mm: Annotated[float, typer.Option(help="Square side, mm.")] = 40.0,
    marker_mm: Annotated[float, typer.Option(help="Marker side, mm.")] = 20.0,
    dictionary: Annotated[str, typer.Option("--dict", help="DICT_... name or a dictionary YAML.")] = "DICT_6X6_250",
    legacy_pattern: Annotated[bool, typer.Option(help="Boards made by OpenCV < 4.6 with an even number of rows.")] = False,
    min_corners: Annotated[int, typer.Option(help="Photos with fewer ChArUco corners are skipped.")] = 8,
) -> None:
    """Camera intrinsics from ChArUco photos; writes the OpenCV YAML and prints the reprojection error."""
    from datetime import datetime

    from traypack.frames.charuco import CharucoBoardSpec, calibrate_charuco, read_images

    _check_outputs(("--out", out))
    integer(squares_x, "--squares-x", ge=2, le=100)
    integer(squares_y, "--squares-y", ge=2, le=100)
    number(square_mm, "--square-mm", gt=0, le=1000)
    number(marker_mm, "--marker-mm", gt=0, lt=square_mm, fix="pass a marker side smaller than --square-mm")
    integer(min_corners, "--min-corners", ge=4, le=10_000)
    spec = CharucoBoardSpec(squares_x, squares_y, square_mm, marker_mm, dictionary, legacy_pattern)
    res = calibrate_charuco(read_images(charuco), spec, min_corners)
    used = sum(1 for n in res.corners_per_image.values() if n)
    text = res.intrinsics.to_opencv_yaml({
        "avg_reprojection_error": res.rms_px, "images_used": used,
        "board": f"charuco {squares_x}x{squares_y} squares {square_mm:g} mm, markers {marker_mm:g} mm, {dictionary}",
        "calibration_time": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    })
    write_atomic(out, text)
    K = res.intrinsics.K
    typer.echo(f"wrote {out}: reprojection error {res.rms_px:.3f} px from {used} of {len(res.corners_per_image)} photos; "
               f"fx {K[0, 0]:.1f} fy {K[1, 1]:.1f} cx {K[0, 2]:.1f} cy {K[1, 2]:.1f}")


def localize(
    image: Annotated[list[Path], typer.Option("--image", help="Camera image; repeat for several shots of a static camera.")],
    camera: Annotated[Path, typer.Option("--camera", help="Intrinsics: OpenCV YAML or ROS camera_info YAML.")],
    tray: Annotated[Path, typer.Option("--tray", help="Tray calibration YAML (docs/frames.md).")],
    plan: Annotated[Path, typer.Option("--plan", help="plan.json from `traypack pack`.")],
    out: Annotated[Path, typer.Option("--out", help="poses.json to write.")],
    extrinsics: Annotated[Path | None, typer.Option("--extrinsics", help="T_base_camera (YAML/JSON or saved tf2_echo output). Without it poses are in the camera frame.")] = None,
    yaml_out: Annotated[Path | None, typer.Option("--yaml", help="Also write the poses as a YAML list of PoseStamped entries.")] = None,
    overlay: Annotated[Path | None, typer.Option("--overlay", help="Also write an overlay PNG: the first image, drawn with the combined pose.")] = None,
    db: DbOption = None,
    clearance_mm: Annotated[float, typer.Option(help="Hand release height above the object's top, mm.")] = 20.0,
    corner_refinement: Annotated[str | None, typer.Option(help="none | subpix | contour | apriltag (default: the tray calibration's, else apriltag).")] = None,
    max_reproj_px: Annotated[float | None, typer.Option(help="Refuse above this RMS reprojection error, px (default: the tray calibration's, else 2).")] = None,
) -> None:
    """Find the tray in camera image(s) and write each planned object's pose and hand target in the robot frame."""
    from traypack.frames.calibration import read_tray_calibration
    from traypack.frames.extrinsics import read_extrinsics
    from traypack.frames.intrinsics import read_intrinsics
    from traypack.frames.localize import LocalizeSettings
    from traypack.frames.localize import localize as run_localize
    from traypack.frames.overlay import draw_overlay

    _check_outputs(("--out", out), ("--yaml", yaml_out), ("--overlay", overlay))
    number(clearance_mm, "--clearance-mm", ge=0, le=2000, fix="pass a clearance of 0 mm or more, e.g. 20")
    if max_reproj_px is not None:
        number(max_reproj_px, "--max-reproj-px", gt=0, le=1000, fix="pass a refusal threshold in pixels, e.g. 2")
    intr = read_intrinsics(camera)
    calib = read_tray_calibration(tray)
    the_plan = read_plan(plan)
    ext = read_extrinsics(extrinsics) if extrinsics is not None else None
    images = [(str(p), _read_image(p)) for p in image]
    settings = LocalizeSettings(corner_refinement=corner_refinement, max_reprojection_px=max_reproj_px, clearance_mm=clearance_mm)
    loc = run_localize(images, intr, calib, the_plan, ext, settings)
    outputs = Outputs()
    outputs.add(out, json.dumps(loc.to_json(), indent=2, allow_nan=False) + "\n", "--out")
    if yaml_out is not None:
        outputs.add(yaml_out, loc.to_yaml(), "--yaml")
    if overlay is not None:
        fps = []
        if db is not None:
            from traypack.db import MaskDB

            with MaskDB.open(db) as mdb:
                names = [p.name for p in the_plan.placed if p.name in mdb]
                fps = mdb.footprints(names)
        caption = (f"{loc.verdict}: {len(loc.estimates[0].used_ids)} marker(s), reproj {loc.reprojection_rms_px:.2f} px, "
                   f"{len(loc.poses)} objects")
        img = draw_overlay(images[0][1], intr, calib, loc.T_camera_tray, loc.estimates[0].detections,
                           the_plan, fps, caption)
        outputs.add(overlay, _encode_png(img), "--overlay")
    outputs.commit()  # every output or none
    e0 = loc.estimates[0]
    typer.echo(f"tray found: markers {', '.join(map(str, e0.used_ids))} in {len(images)} image(s), reprojection "
               f"{loc.reprojection_rms_px:.3f} px, verdict {loc.verdict}{' (' + '; '.join(loc.reasons) + ')' if loc.reasons else ''}")
    typer.echo(f"wrote {out}: {len(loc.poses)} object poses in frame {loc.frame_id}"
               + ("" if ext is not None else " (no --extrinsics: camera frame)"))


def register(app: typer.Typer) -> None:
    """Add this module's commands to app."""
    app.command("marker")(handles_bad_input(marker))
    app.command("calibrate-camera")(handles_bad_input(calibrate_camera))
    app.command("localize")(handles_bad_input(localize))
