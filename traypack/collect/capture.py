"""Capture: source images from files or a camera, and the jobs (image + object name, prompt, height) to run.

A :class:`SourceImage` holds the decoded RGB pixels and the exact bytes that are kept (content-addressed by
their sha256) beside the DB; a :class:`Job` says which object to look for in which image.
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import io
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from traypack.db.folder import prompt_from_name
from traypack.errors import BadInput
from traypack.inputs.images import decode_image, read_image_bytes
from traypack.inputs.text import read_text

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


@dataclass
class SourceImage:
    """One source photo.

    Attributes:
        rgb: uint8 (H, W, 3) RGB pixels.
        data: the encoded bytes that are stored (the file as read, or a PNG of a camera capture).
        ext: file extension of ``data`` (".png", ".jpg", ...).
        path: where it was read from (None for a camera capture).
        metadata: JSON-ready capture metadata (capture_time, source, device, frames, exposure_locked, ...).
    """

    rgb: np.ndarray
    data: bytes
    ext: str
    path: str | None
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return int(self.rgb.shape[1]), int(self.rgb.shape[0])


def _iso(ts: float) -> str:
    return _dt.datetime.fromtimestamp(ts, _dt.UTC).replace(microsecond=0).isoformat()


def _exif_time(data: bytes) -> str | None:
    """EXIF DateTimeOriginal (or DateTime) as written by the camera, or None."""
    try:
        import io

        from PIL import Image

        with Image.open(io.BytesIO(data)) as im:
            exif = im.getexif()
            value = exif.get_ifd(0x8769).get(0x9003) or exif.get(0x0132)
        return str(value) if value else None
    except Exception:  # noqa: BLE001 - no EXIF is the usual case
        return None


def load_image(path: str | os.PathLike[str], what: str = "image") -> SourceImage:
    """Read an image file as RGB; an unreadable or missing file is bad input."""
    p = Path(path)
    if not p.is_file():
        raise BadInput(f"no {what} file {p}", "check the path")
    data = read_image_bytes(p, what)
    bgr = decode_image(data, f"{what} {p}", cv2.IMREAD_COLOR)
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    meta: dict[str, Any] = {"source": "file", "file_mtime": _iso(p.stat().st_mtime)}
    meta["capture_time"] = _exif_time(data) or meta["file_mtime"]
    return SourceImage(rgb=rgb, data=data, ext=p.suffix.lower() or ".png", path=str(p), metadata=meta)


def capture_camera(device: str, frames: int = 1, warmup: int = 5, lock_exposure: bool = True) -> SourceImage:
    """Grab ``frames`` frames from an OpenCV VideoCapture and average them (float, then rounded to uint8).

    ``device`` is a camera index ("0") or anything else VideoCapture opens (a video file, a URL). After
    ``warmup`` frames (auto exposure settles), exposure is switched to manual where the driver allows, so
    the averaged frames share one exposure; ``metadata["exposure_locked"]`` says whether that worked.
    """
    if frames < 1:
        raise BadInput(f"--frames must be at least 1, got {frames}", "pass --frames 1 or more")
    src: int | str = int(device) if re.fullmatch(r"\d+", device) else device
    log = cv2.utils.logging
    level = log.getLogLevel()
    log.setLogLevel(log.LOG_LEVEL_ERROR)  # a missing camera is our one-line error, not OpenCV's warnings
    try:
        cap = cv2.VideoCapture(src)
    finally:
        log.setLogLevel(level)
    try:
        if not cap.isOpened():
            raise BadInput(f"could not open camera {device!r}", "check --device (a camera index such as 0, or a video file)")
        for _ in range(max(0, warmup)):
            cap.read()
        locked = False
        if lock_exposure:
            exposure = cap.get(cv2.CAP_PROP_EXPOSURE)
            # switch auto exposure off (V4L2: 1 = manual; 0.25 in OpenCV's legacy DirectShow-style mapping),
            # then pin the exposure the automatic mode had settled on (best effort: not every driver takes it)
            for manual in (1.0, 0.25):
                if cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, manual):
                    locked = True
                    cap.set(cv2.CAP_PROP_EXPOSURE, exposure)
                    break
        acc: np.ndarray | None = None
        got = 0
        for _ in range(frames):
            ok, f = cap.read()
            if not ok or f is None:
                break
            acc = f.astype(np.float64) if acc is None else acc + f
            got += 1
        if acc is None:
            raise BadInput(f"camera {device!r} delivered no frames", "check the camera, or lower --frames")
        if got < frames:
            raise BadInput(f"camera {device!r} delivered {got} of {frames} frames", "lower --frames")
    finally:
        cap.release()
    bgr = np.clip(np.rint(acc / got), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".png", bgr)
    if not ok:  # pragma: no cover
        raise BadInput("could not encode the captured frame", "check the camera")
    now = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()
    meta = {"source": "camera", "device": device, "frames": got, "exposure_locked": locked, "capture_time": now}
    return SourceImage(rgb=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), data=buf.tobytes(), ext=".png", path=None, metadata=meta)


@dataclass
class Job:
    """One object to find in one image.

    Attributes:
        image: path of the image file, or ``camera:<device>`` for a capture.
        name: the object's DB name.
        prompt: text prompt for the segmenter.
        height_mm: the object's standing height (mm, > 0).
        box: optional XYXY pixel box around the object (picks it among several), or None.
        ycb_id: YCB id, when known.
        outline_height_mm: height (mm) of the object's widest part, where its outline seen from above is
            measured; None: the top (``height_mm``), right for objects with vertical sides or widest on top.
    """

    image: str
    name: str
    prompt: str
    height_mm: float
    box: tuple[float, float, float, float] | None = None
    ycb_id: str | None = None
    outline_height_mm: float | None = None

    @property
    def scale_height_mm(self) -> float:
        """The height (mm) the silhouette's scale is taken at."""
        return self.height_mm if self.outline_height_mm is None else self.outline_height_mm


def parse_box(text: str, where: str) -> tuple[float, float, float, float] | None:
    """A box "x0 y0 x1 y1" (spaces, commas or semicolons), XYXY pixels; empty text -> None."""
    text = (text or "").strip()
    if not text:
        return None
    parts = [p for p in re.split(r"[\s,;]+", text) if p]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 4 or not (vals[2] > vals[0] and vals[3] > vals[1]):
        raise BadInput(f"{where}: box {text!r} is not 'x0 y0 x1 y1' with x1 > x0 and y1 > y0", "give the box in pixels")
    return (vals[0], vals[1], vals[2], vals[3])


def _height(value: str | float | None, default: float | None, where: str, name: str) -> float:
    raw = value if value not in (None, "") else default
    try:
        h = float(raw) if raw is not None else float("nan")
    except ValueError:
        h = float("nan")
    if not (np.isfinite(h) and h > 0):
        got = "nothing" if raw is None else repr(raw)
        raise BadInput(f"{where}: height of '{name}' must be a positive number of mm, got {got}",
                       "give height_mm in the manifest or pass --height-mm")
    return h


def _outline(value: str | float, height_mm: float, where: str, name: str) -> float:
    try:
        v = float(value)
    except ValueError:
        v = float("nan")
    if not (np.isfinite(v) and 0 <= v <= height_mm):
        raise BadInput(f"{where}: outline height of '{name}' must be between 0 and its height {height_mm} mm, got {value!r}",
                       "give the height of the object's widest part in mm")
    return v


def read_manifest(path: str | os.PathLike[str], default_height_mm: float | None = None) -> list[Job]:
    """Jobs from a manifest CSV with columns ``file`` (relative to the CSV's folder), ``name``, ``prompt``,
    ``height_mm``, and optional ``box`` ("x0 y0 x1 y1" pixels), ``ycb_id`` and ``outline_height_mm`` (height
    of the widest part, where the silhouette is measured; default the top).

    Several rows may name the same file (several objects in one photo; give each a box). Missing name:
    the file name's stem; missing prompt: from the name. Raises BadInput for a missing CSV, no ``file``
    column, a missing image file, duplicate names or a missing height.
    """
    p = Path(path)
    if not p.is_file():
        raise BadInput(f"no manifest {p}", "write manifest.csv with columns file,name,prompt,height_mm")
    try:
        rows = list(csv.DictReader(io.StringIO(read_text(p, f"manifest {p}"), newline="")))
    except csv.Error as exc:
        raise BadInput(f"manifest {p} is not a readable CSV file ({exc})", "write it as comma-separated UTF-8 text") from exc
    if not rows:
        raise BadInput(f"manifest {p} has no rows", "list one object per row: file,name,prompt,height_mm")
    if "file" not in rows[0]:
        raise BadInput(f"manifest {p} has no 'file' column", "use the columns file,name,prompt,height_mm")
    jobs = []
    for i, r in enumerate(rows, start=2):
        where = f"{p} line {i}"
        fname = (r.get("file") or "").strip()
        if not fname:
            raise BadInput(f"{where}: empty file", "name the image file of every row")
        img = (p.parent / fname)
        if not img.is_file():
            raise BadInput(f"{where}: image {img} does not exist", "fix the file column or add the image")
        name = (r.get("name") or "").strip() or img.stem
        prompt = (r.get("prompt") or "").strip() or prompt_from_name(name)
        height = _height(r.get("height_mm"), default_height_mm, where, name)
        outline = (r.get("outline_height_mm") or "").strip()
        jobs.append(Job(image=str(img), name=name, prompt=prompt, height_mm=height,
                        box=parse_box(r.get("box") or "", where), ycb_id=(r.get("ycb_id") or "").strip() or None,
                        outline_height_mm=_outline(outline, height, where, name) if outline else None))
    check_unique(jobs)
    return jobs


def jobs_from_dir(folder: str | os.PathLike[str], height_mm: float | None, exclude: list[Path] | None = None,
                  manifest: str | os.PathLike[str] | None = None) -> list[Job]:
    """Jobs for every image in ``folder``: from ``manifest`` (default ``folder/manifest.csv`` when present),
    else one per image file, the name from the file name (``025_mug.jpg`` -> ``025_mug``, prompt "mug")
    and the height from ``height_mm``. Files in ``exclude`` (the background shot) are skipped.
    """
    d = Path(folder)
    if not d.is_dir():
        raise BadInput(f"no folder {d}", "pass a folder of top-view photos with --dir")
    m = Path(manifest) if manifest is not None else d / "manifest.csv"
    if manifest is not None or m.is_file():
        return read_manifest(m, height_mm)
    skip = {x.resolve() for x in (exclude or [])}
    files = sorted(f for f in d.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_EXTENSIONS and f.resolve() not in skip)
    if not files:
        raise BadInput(f"no images in {d}", "add PNG/JPEG photos or a manifest.csv")
    jobs = [Job(image=str(f), name=f.stem, prompt=prompt_from_name(f.stem),
                height_mm=_height(None, height_mm, str(f), f.stem)) for f in files]
    check_unique(jobs)
    return jobs


def check_unique(jobs: list[Job]) -> None:
    """Refuse two jobs with the same object name."""
    seen: dict[str, str] = {}
    for j in jobs:
        if j.name in seen:
            raise BadInput(f"object '{j.name}' appears twice ({seen[j.name]} and {j.image})",
                           "give every object its own name")
        seen[j.name] = j.image
