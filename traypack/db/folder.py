"""The mask-folder format that ``db import`` reads and ``db export`` writes.

A folder holds one PNG per object (0 background, 255 object, top view) and ``index.csv`` with one row per
mask. Columns read (others are ignored):

- ``name`` (or ``ycb_id`` when there is no name column, as in ../shared/ycb/masks/index.csv),
- ``mask_file`` (default ``<name>.png``), ``height_mm``, ``mm_per_px`` (both required, > 0),
- optional ``ycb_id``, ``prompt``, ``source_sha256``, ``source_path``, ``segmenter``, ``segmenter_settings``
  (JSON), ``created_at``.

``export_folder`` writes every column, so export -> import is lossless (same masks, same metadata).
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

from traypack.db.store import MaskDB
from traypack.errors import BadInput
from traypack.footprint import Footprint, decode_mask_png

EXPORT_COLUMNS = [
    "name", "ycb_id", "prompt", "height_mm", "mm_per_px", "mask_file", "width_px", "height_px", "area_mm2",
    "mask_sha256", "source_sha256", "source_path", "segmenter", "segmenter_settings", "created_at",
]

_YCB_ID = re.compile(r"^\d{3}_[a-z0-9_]+$")


def prompt_from_name(name: str) -> str:
    """A text prompt from an object name: ``"025_mug"`` -> ``"mug"``, ``"foam_brick"`` -> ``"foam brick"``."""
    base = re.sub(r"^\d+_", "", name)
    base = re.sub(r"_standing$", "", base)
    return base.replace("_", " ").strip() or name


def _positive(value: str | None, column: str, where: str) -> float:
    try:
        v = float(value) if value not in (None, "") else float("nan")
    except ValueError:
        v = float("nan")
    if not (v > 0 and v != float("inf")):
        raise BadInput(f"{where}: column {column} must be a positive number, got {value!r}",
                       f"fill in {column} for every row of index.csv")
    return v


def read_folder(folder: str | os.PathLike[str]) -> list[tuple[Footprint, bytes, str | None]]:
    """Read a mask folder: a list of (footprint, canonical PNG blob, created_at or None), index order.

    Raises BadInput (nothing read) for a missing folder or index, a missing/corrupt/empty PNG, duplicate
    names or missing heights/scales.
    """
    d = Path(folder)
    index = d / "index.csv"
    if not d.is_dir():
        raise BadInput(f"no folder {d}", "pass a folder of PNG masks with an index.csv")
    if not index.is_file():
        raise BadInput(f"no index.csv in {d}", "add index.csv with columns name, mask_file, height_mm, mm_per_px")
    with index.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise BadInput(f"{index} has no rows", "list one mask per row")
    cols = set(rows[0].keys())
    if "name" not in cols and "ycb_id" not in cols:
        raise BadInput(f"{index} has neither a name nor a ycb_id column", "add a name column")
    out: list[tuple[Footprint, bytes, str | None]] = []
    seen: set[str] = set()
    for i, r in enumerate(rows, start=2):
        where = f"{index} line {i}"
        name = (r.get("name") or r.get("ycb_id") or "").strip()
        if not name:
            raise BadInput(f"{where}: empty name", "give every row a name")
        if name in seen:
            raise BadInput(f"{where}: object '{name}' appears twice", "give each row a unique name")
        seen.add(name)
        mask_file = (r.get("mask_file") or f"{name}.png").strip()
        png_path = d / mask_file
        if not png_path.is_file():
            raise BadInput(f"{where}: mask file {png_path} does not exist", "fix mask_file or add the PNG")
        mask = decode_mask_png(png_path.read_bytes(), what=f"mask {png_path}")
        ycb_id = (r.get("ycb_id") or "").strip() or (name if _YCB_ID.match(name) and "name" not in cols else None)
        settings_raw = (r.get("segmenter_settings") or "").strip()
        try:
            settings = json.loads(settings_raw) if settings_raw else {}
        except json.JSONDecodeError as exc:
            raise BadInput(f"{where}: segmenter_settings is not JSON ({exc.msg})", "write it as a JSON object") from exc
        prov = {
            "source_sha256": (r.get("source_sha256") or "").strip() or None,
            "source_path": (r.get("source_path") or "").strip() or (r.get("mesh_source") or "").strip() or None,
            "segmenter": (r.get("segmenter") or "").strip() or None,
            "segmenter_settings": settings,
        }
        fp = Footprint(
            name=name, mask=mask,
            mm_per_px=_positive(r.get("mm_per_px"), "mm_per_px", where),
            height_mm=_positive(r.get("height_mm"), "height_mm", where),
            ycb_id=ycb_id, prompt=(r.get("prompt") or "").strip() or prompt_from_name(name), provenance=prov,
        )
        out.append((fp, fp.mask_png(), (r.get("created_at") or "").strip() or None))
    return out


def import_folder(db: MaskDB, folder: str | os.PathLike[str], replace: bool = False) -> list[str]:
    """Import every mask of ``folder`` into ``db`` in one transaction; returns the names added."""
    items = read_folder(folder)
    with db.transaction():
        for fp, png, created in items:
            db._insert(fp, replace=replace, created_at=created, mask_png=png)
    return [fp.name for fp, _, _ in items]


def export_folder(db: MaskDB, folder: str | os.PathLike[str], overwrite: bool = False) -> list[str]:
    """Write every object of ``db`` to ``folder`` (PNG per object + index.csv); returns the names.

    Written to a temporary folder first and moved into place, so a failure leaves no half-written folder.
    An existing non-empty folder is bad input unless ``overwrite``.
    """
    dest = Path(folder)
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())) and not overwrite:
        raise BadInput(f"{dest} exists and is not empty", "pass an empty or new folder, or --overwrite")
    parent = dest.resolve().parent
    if not parent.exists():
        raise BadInput(f"folder {parent} does not exist", "create it first")
    rows = db.rows()
    tmp = Path(tempfile.mkdtemp(prefix=".traypack-export-", dir=parent))
    try:
        with (tmp / "index.csv").open("w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=EXPORT_COLUMNS, lineterminator="\n")
            w.writeheader()
            used: set[str] = set()
            for r in rows:
                stem = re.sub(r"[^A-Za-z0-9_.-]", "_", r.name)
                fname, n = stem + ".png", 1
                while fname.lower() in used:  # names that differ only in odd characters or case
                    n += 1
                    fname = f"{stem}_{n}.png"
                used.add(fname.lower())
                (tmp / fname).write_bytes(r.mask_png)
                w.writerow({
                    "name": r.name, "ycb_id": r.ycb_id or "", "prompt": r.prompt or "",
                    "height_mm": repr(r.height_mm), "mm_per_px": repr(r.mm_per_px), "mask_file": fname,
                    "width_px": r.mask_width, "height_px": r.mask_height, "area_mm2": repr(r.area_mm2),
                    "mask_sha256": r.mask_sha256, "source_sha256": r.source_sha256 or "",
                    "source_path": r.source_path or "", "segmenter": r.segmenter or "",
                    "segmenter_settings": json.dumps(r.segmenter_settings, sort_keys=True) if r.segmenter_settings else "",
                    "created_at": r.created_at,
                })
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [r.name for r in rows]
