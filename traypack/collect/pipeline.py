"""The collect run: validate every input, then per image segment, scale, check, preview and register.

Bad input (an unreadable image, a background of another size, missing intrinsics, a non-positive camera
height, an object taller than the camera, ...) is found by :func:`validate` before anything is written, so
it leaves the DB as it was. After that, a failing image (no detection, a refusal, a duplicate name) does not
stop the batch: it is reported in its :class:`Outcome` and the next image runs. Each image is registered in
one DB transaction together with its source-image record, so an image is registered entirely or not at all.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from traypack.collect.camera import CameraIntrinsics
from traypack.collect.capture import Job, SourceImage, load_image
from traypack.collect.register import ImageStore, footprint_mask, refusals
from traypack.collect.scale import (
    Scale,
    check_heights,
    detect_floor_marker,
    scale_from_camera,
    scale_from_marker,
    scale_from_mm_per_px,
)
from traypack.collect.segment import Segmentation, Segmenter
from traypack.db import MaskDB
from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.plan import write_atomic


@dataclass
class CollectConfig:
    """How to turn pixels into footprints, and what to write.

    Attributes:
        mm_per_px: scale given directly (mm per pixel at the object's top), or None.
        camera: intrinsics for the pinhole scale (with ``camera_height_mm``), or None.
        camera_height_mm: camera centre above the floor (mm), for ``camera`` and ``aruco_mm``.
        aruco_mm: side (mm) of an ArUco marker lying on the floor in every image, or None.
        aruco_dict: its OpenCV dictionary name.
        resolution_mm: the DB's canonical resolution, mm per footprint pixel.
        background_size: (width, height) of the background shot, when one is used.
        background: the background shot itself, kept beside the DB with the images that used it.
        force: register despite refusals (not despite "no detection").
        replace: replace objects of the same name already in the DB.
        dry_run: register nothing, store no image.
        preview_dir: write an overlay PNG per object here (also in dry runs), or None.
        each_detection: register every detection of a prompt, as name_1, name_2, ...
        keep_images: store the source images beside the DB.
    """

    mm_per_px: float | None = None
    camera: CameraIntrinsics | None = None
    camera_height_mm: float | None = None
    aruco_mm: float | None = None
    aruco_dict: str = "DICT_4X4_50"
    resolution_mm: float = 1.0
    background_size: tuple[int, int] | None = None
    background: SourceImage | None = None
    force: bool = False
    replace: bool = False
    dry_run: bool = False
    preview_dir: Path | None = None
    each_detection: bool = False
    keep_images: bool = True

    def check(self) -> None:
        """Refuse contradictory or missing scale options (bad input)."""
        given = [n for n, v in (("--mm-per-px", self.mm_per_px), ("--camera", self.camera),
                                ("--aruco-mm", self.aruco_mm)) if v is not None]
        if not given:
            raise BadInput("no scale given", "pass --mm-per-px, or --camera cam.yml with --camera-height-mm, "
                           "or --aruco-mm with --camera-height-mm")
        if len(given) > 1:
            raise BadInput(f"several scales given ({', '.join(given)})", "pass only one of them")
        if self.mm_per_px is not None:
            scale_from_mm_per_px(self.mm_per_px)
        if (self.camera is not None or self.aruco_mm is not None) and self.camera_height_mm is None:
            raise BadInput(f"{given[0]} needs --camera-height-mm", "pass the camera centre's height above the floor in mm")
        if self.camera_height_mm is not None and not (np.isfinite(self.camera_height_mm) and self.camera_height_mm > 0):
            raise BadInput(f"camera height must be a positive number of mm, got {self.camera_height_mm}",
                           "pass --camera-height-mm with the camera centre's height above the floor (e.g. 500)")
        if not (np.isfinite(self.resolution_mm) and self.resolution_mm > 0):
            raise BadInput(f"--resolution-mm must be positive, got {self.resolution_mm}", "use the DB's 1.0 mm/px")


@dataclass
class Outcome:
    """What happened to one object of one image.

    Attributes:
        name: object name.
        image: image path (or ``camera:<device>``).
        ok: registered (or, in a dry run, would be).
        reason: why not (or the refusals overridden with --force), else None.
        area_mm2, width_px, height_px: the footprint at the canonical resolution (None without one).
        mm_per_px_image: scale of the photo at the object's top (x), mm per pixel.
        score: the segmenter's confidence.
        notes: remarks (forced refusals, side walls seen, ...).
    """

    name: str
    image: str
    ok: bool
    reason: str | None = None
    area_mm2: float | None = None
    width_px: int | None = None
    height_px: int | None = None
    mm_per_px_image: float | None = None
    score: float | None = None
    notes: list[str] = field(default_factory=list)


def group_jobs(jobs: list[Job]) -> list[tuple[str, list[Job]]]:
    """Jobs grouped by image, in first-seen order."""
    groups: dict[str, list[Job]] = {}
    for j in jobs:
        groups.setdefault(j.image, []).append(j)
    return list(groups.items())


def _get(key: str, preloaded: dict[str, SourceImage]) -> SourceImage:
    return preloaded[key] if key in preloaded else load_image(key)


def validate(jobs: list[Job], cfg: CollectConfig, preloaded: dict[str, SourceImage] | None = None) -> None:
    """Every check that needs no segmentation; raises BadInput before anything is written."""
    cfg.check()
    pre = preloaded or {}
    if not jobs:
        raise BadInput("nothing to collect", "pass --image, --dir or --device")
    for key, group in group_jobs(jobs):
        img = _get(key, pre)
        w, h = img.size
        if cfg.background_size is not None and cfg.background_size != (w, h):
            bw, bh = cfg.background_size
            raise BadInput(f"image {key} is {w}x{h} px but the background shot is {bw}x{bh} px",
                           "take the background with the same camera and resolution as the photos")
        if cfg.camera is not None:
            cfg.camera.check_image_size(w, h, f"image {key}")
        for j in group:
            if cfg.camera_height_mm is not None:
                check_heights(cfg.camera_height_mm, j.height_mm, j.name)
            if j.box is not None:
                x0, y0, x1, y1 = j.box
                if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
                    raise BadInput(f"box {j.box} of '{j.name}' lies outside the {w}x{h} image {key}",
                                   "give the box in the image's pixels")


def _scale(job: Job, img: SourceImage, cfg: CollectConfig) -> tuple[Scale, np.ndarray | None]:
    """(scale at the job's object top, marker corners float32 (4, 2) or None)."""
    if cfg.mm_per_px is not None:
        return scale_from_mm_per_px(cfg.mm_per_px), None
    assert cfg.camera_height_mm is not None
    if cfg.camera is not None:
        return scale_from_camera(cfg.camera, cfg.camera_height_mm, job.scale_height_mm, job.name), None
    assert cfg.aruco_mm is not None
    marker = detect_floor_marker(img.rgb, cfg.aruco_dict)
    if marker is None:
        raise _Failed(f"no {cfg.aruco_dict} ArUco marker found")
    return scale_from_marker(marker, cfg.aruco_mm, cfg.camera_height_mm, job.scale_height_mm, job.name), marker.corners


class _Failed(Exception):
    """One image's failure (reported, the batch goes on)."""


def _without_marker(results: list[Segmentation], corners: np.ndarray | None) -> list[Segmentation]:
    """Drop detections that are mostly the floor marker, and cut the marker out of the others."""
    if corners is None or not results:
        return results
    h, w = results[0].mask.shape
    poly = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(poly, np.round(corners).astype(np.int32), 1)
    quad = cv2.dilate(poly, np.ones((7, 7), np.uint8)) > 0
    out = []
    for r in results:
        a = np.count_nonzero(r.mask)
        inside = np.count_nonzero(r.mask & quad)
        if a == 0 or inside > 0.5 * a:
            continue
        if inside:
            r = Segmentation(mask=r.mask & ~quad, score=r.score, box=r.box, label=r.label, extra=dict(r.extra))
        out.append(r)
    return out


def _wall_note(seg: Segmentation, scale: Scale, cfg: CollectConfig, height_mm: float) -> float | None:
    """Area (mm²) by which the side walls of an upright prism may widen this silhouette (needs intrinsics).

    The base of an object of height h lies at the top's image position shrunk by (H - h) / H about the
    principal point; the part of the shrunk silhouette outside the silhouette is base (and wall) that the
    top face does not cover: a silhouette-based footprint includes it. 0 for an object under the camera.
    """
    if cfg.camera is None or cfg.camera_height_mm is None:
        return None
    k = (cfg.camera_height_mm - height_mm) / cfg.camera_height_mm
    cx, cy = cfg.camera.principal_point
    M = np.array([[k, 0, (1 - k) * cx], [0, k, (1 - k) * cy]], dtype=np.float32)
    m8 = seg.mask.astype(np.uint8)
    base = cv2.warpAffine(m8, M, (m8.shape[1], m8.shape[0]), flags=cv2.INTER_NEAREST) > 0
    return float(np.count_nonzero(base & ~seg.mask)) * scale.mm_per_px_x * scale.mm_per_px_y


@dataclass
class _Planned:
    job: Job
    name: str
    seg: Segmentation | None
    fp: Footprint | None
    outcome: Outcome


def write_preview(path: Path, img: SourceImage, seg: Segmentation | None, title: str, ok: bool) -> None:
    """Overlay PNG: the photo with the mask tinted (green: registered, red: refused), its outline and box."""
    bgr = cv2.cvtColor(img.rgb, cv2.COLOR_RGB2BGR)
    colour = (60, 200, 60) if ok else (40, 40, 230)
    if seg is not None:
        m = seg.mask
        tint = bgr.copy()
        tint[m] = colour
        bgr = cv2.addWeighted(tint, 0.45, bgr, 0.55, 0)
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(bgr, contours, -1, colour, 2)
        x0, y0, x1, y1 = (round(v) for v in seg.box)
        cv2.rectangle(bgr, (x0, y0), (x1, y1), (230, 180, 40), 1)
    cv2.putText(bgr, title, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(bgr, title, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    ok_, buf = cv2.imencode(".png", bgr)
    if ok_:
        write_atomic(path, buf.tobytes())


def _plan_image(key: str, group: list[Job], img: SourceImage, segmenter: Segmenter, cfg: CollectConfig,
                db: MaskDB | None) -> list[_Planned]:
    """Segment, scale and check every job of one image (nothing written)."""
    planned: list[_Planned] = []
    settings = segmenter.settings()
    for job in group:
        try:
            scale, corners = _scale(job, img, cfg)
            try:
                results = segmenter.segment(img.rgb, job.prompt, job.box)
            except BadInput as exc:
                raise _Failed(exc.line()) from exc
            except Exception as exc:
                raise _Failed(f"segmenter {getattr(segmenter, 'name', '?')} failed: {type(exc).__name__}: {exc}") from exc
            results = _without_marker(results, corners)
        except _Failed as exc:
            planned.append(_Planned(job, job.name, None, None, Outcome(job.name, key, False, str(exc))))
            continue
        picks = list(range(len(results))) if (cfg.each_detection and results) else [0]
        for k in picks:
            name = f"{job.name}_{k + 1}" if cfg.each_detection and len(results) > 1 else job.name
            if not results:
                planned.append(_Planned(job, name, None, None, Outcome(name, key, False, "no detection above threshold")))
                continue
            seg = results[k]
            try:
                fmask = footprint_mask(seg.mask, scale, cfg.resolution_mm, cfg.camera)
            except BadInput as exc:
                planned.append(_Planned(job, name, seg, None, Outcome(name, key, False, exc.line())))
                continue
            area = float(np.count_nonzero(fmask)) * cfg.resolution_mm**2
            db_area = db.row(name).area_mm2 if db is not None and name in db else None
            reasons = refusals(results, k, area, db_area, each_detection=cfg.each_detection)
            notes: list[str] = []
            smear = _wall_note(seg, scale, cfg, job.scale_height_mm)
            if smear is not None and smear > 0.02 * area:
                notes.append(f"off-axis: the base pokes {smear:.0f} mm² out of the top face; centre the object under the camera")
            out = Outcome(name, key, True, None, area, int(fmask.shape[1]), int(fmask.shape[0]),
                          scale.mm_per_px_x, round(float(seg.score), 4), notes)
            if reasons and not cfg.force:
                out.ok, out.reason = False, "; ".join(reasons)
            elif reasons:
                notes.append("forced: " + "; ".join(reasons))
            fp = None
            if out.ok:
                prov: dict[str, Any] = {
                    "source_sha256": img.sha256,
                    "source_path": img.path or key,
                    "segmenter": getattr(segmenter, "name", type(segmenter).__name__),
                    "segmenter_settings": {
                        "settings": settings,
                        "prompt": job.prompt, "label": seg.label, "score": float(seg.score),
                        "box": [float(v) for v in seg.box], "input_box": list(job.box) if job.box else None,
                        "detection": k, "extra": seg.extra, "forced": reasons,
                        "scale": scale.to_json(), "resolution_mm": cfg.resolution_mm,
                        "outline_height_mm": job.scale_height_mm,
                        "background_sha256": cfg.background.sha256 if cfg.background is not None else None,
                        **({"wall_excess_mm2": round(smear, 1)} if smear is not None else {}),
                    },
                }
                fp = Footprint(name=name, mask=fmask, mm_per_px=cfg.resolution_mm, height_mm=job.height_mm,
                               ycb_id=job.ycb_id, prompt=job.prompt, provenance=prov)
            planned.append(_Planned(job, name, seg, fp, out))
    return planned


def collect(jobs: list[Job], segmenter: Segmenter, cfg: CollectConfig, db_path: Path | None,
            preloaded: dict[str, SourceImage] | None = None,
            progress: Callable[[str], None] | None = None, validated: bool = False) -> list[Outcome]:
    """Run ``jobs``: validate all (BadInput, nothing written), then one image at a time.

    ``db_path`` is the DB to register into (created when missing, unless ``cfg.dry_run``; in a dry run an
    existing DB is only read). ``validated``: the caller already ran :func:`validate` on these jobs.
    Returns one :class:`Outcome` per object, in job order.
    """
    if not validated:
        validate(jobs, cfg, preloaded)
    pre = preloaded or {}
    if cfg.preview_dir is not None and cfg.preview_dir.exists() and not cfg.preview_dir.is_dir():
        raise BadInput(f"--preview {cfg.preview_dir} is a file", "pass a folder")
    db: MaskDB | None = None
    if db_path is not None and (not cfg.dry_run or db_path.exists()):
        db = MaskDB.open(db_path) if cfg.dry_run else MaskDB.create(db_path)
    if cfg.preview_dir is not None:
        cfg.preview_dir.mkdir(parents=True, exist_ok=True)
    store = ImageStore(db.path) if db is not None and cfg.keep_images and not cfg.dry_run else None
    outcomes: list[Outcome] = []
    try:
        for key, group in group_jobs(jobs):
            img = _get(key, pre)
            planned = _plan_image(key, group, img, segmenter, cfg, db)
            bad = [p for p in planned if not p.outcome.ok]
            if bad and len(planned) > 1:
                for p in planned:
                    if p.outcome.ok:
                        p.outcome.ok = False
                        p.outcome.reason = f"not registered: {bad[0].name} in the same image failed"
            if not bad and not cfg.dry_run and db is not None:
                _register(db, store, key, img, planned, cfg)
            if cfg.preview_dir is not None:
                for p in planned:
                    label = f"{p.name}: " + ("ok" if p.outcome.ok else (p.outcome.reason or "failed"))
                    write_preview(cfg.preview_dir / f"{_safe(p.name)}.png", img, p.seg, label[:90], p.outcome.ok)
            outcomes.extend(p.outcome for p in planned)
            if progress is not None:
                progress(key)
    finally:
        if db is not None:
            db.close()
    return outcomes


def _register(db: MaskDB, store: ImageStore | None, key: str, img: SourceImage, planned: list[_Planned],
              cfg: CollectConfig) -> None:
    """Store the image and register its footprints in one transaction; a failure marks every object failed."""
    rel, created = (None, False)
    bg_rel, bg_created = (None, False)
    bg = cfg.background
    try:
        if store is not None:
            rel, created = store.put(img.sha256, img.ext, img.data)
            if bg is not None:
                bg_rel, bg_created = store.put(bg.sha256, bg.ext, bg.data)
        meta = dict(img.metadata)
        meta.update({
            "background_sha256": bg.sha256 if bg is not None else None,
            "camera_height_mm": cfg.camera_height_mm,
            "intrinsics": cfg.camera.path if cfg.camera else None,
            "intrinsics_sha256": cfg.camera.sha256 if cfg.camera else None,
            "objects": [p.name for p in planned],
            "registered_at": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
        })
        w, h = img.size
        with db.transaction():
            db.add_image(img.sha256, img.path or key, rel, w, h, meta)
            if bg is not None:
                db.add_image(bg.sha256, bg.path, bg_rel, bg.size[0], bg.size[1],
                             {**bg.metadata, "role": "background", "camera_height_mm": cfg.camera_height_mm})
            for p in planned:
                assert p.fp is not None
                db.add(p.fp, replace=cfg.replace)
    except BadInput as exc:
        if store is not None and created and rel is not None:
            store.remove(rel)
        if store is not None and bg_created and bg_rel is not None:
            store.remove(bg_rel)
        for p in planned:
            p.outcome.ok = False
            p.outcome.reason = exc.line()


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
