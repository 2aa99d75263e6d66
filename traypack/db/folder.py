"""The mask-folder format that ``db import`` reads and ``db export`` writes.

A folder holds one PNG per object (0 background, 255 object, top view) and ``index.csv`` with one row per
mask. Columns read (others are ignored):

- ``name`` (or ``ycb_id`` when there is no name column, as in ../shared/ycb/masks/index.csv),
- ``mask_file`` (default ``<name>.png``), ``height_mm``, ``mm_per_px`` (both required, > 0),
- optional ``ycb_id``, ``prompt``, ``source_sha256``, ``source_path``, ``segmenter``, ``segmenter_settings``
  (JSON), ``created_at``.

``export_folder`` writes every column, so export -> import is lossless (same masks, same metadata). Names
follow :mod:`traypack.inputs.names` both ways. A mask file must lie inside the folder (no ``..``, absolute path
or link out of it).

An export folder is marked with :data:`EXPORT_MARKER`, which lists every file the export wrote with its
sha256. ``export_folder(..., overwrite=True)`` replaces a folder only when it holds exactly those files,
unchanged (anything else is the user's and is never deleted), and never the working folder, one of its ancestors
or a folder holding the DB.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

from traypack.db.store import MaskDB, check_footprint
from traypack.errors import BadInput
from traypack.footprint import Footprint, decode_mask_png
from traypack.inputs.documents import parse_json
from traypack.inputs.images import read_mask_bytes
from traypack.inputs.names import RULE, check_name, name_problem
from traypack.inputs.paths import file_inside, is_same_or_ancestor
from traypack.inputs.text import read_text

EXPORT_COLUMNS = [
    "name", "ycb_id", "prompt", "height_mm", "mm_per_px", "mask_file", "width_px", "height_px", "area_mm2",
    "mask_sha256", "source_sha256", "source_path", "segmenter", "segmenter_settings", "created_at",
]

_YCB_ID = re.compile(r"^\d{3}_[a-z0-9_]+$")
EXPORT_MARKER = ".traypack-export"  # the file that marks a folder written by `db export` (and lists its files)
_MARKER_HEAD = "traypack export folder: `traypack db export --overwrite` may replace the files listed below"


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
    text = read_text(index, f"index {index}")
    try:
        rows = list(csv.DictReader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise BadInput(f"{index} is not a readable CSV file ({exc})", "write it as comma-separated UTF-8 text") from exc
    if not rows:
        raise BadInput(f"{index} has no rows", "list one mask per row")
    cols = set(rows[0].keys())
    if "name" not in cols and "ycb_id" not in cols:
        raise BadInput(f"{index} has neither a name nor a ycb_id column", "add a name column")
    out: list[tuple[Footprint, bytes, str | None]] = []
    seen: set[str] = set()
    for i, r in enumerate(rows, start=2):
        where = f"{index} line {i}"
        if None in r:
            raise BadInput(f"{where}: more fields than columns", "quote fields that hold commas")
        raw_name = r.get("name") if "name" in cols else r.get("ycb_id")
        if not (raw_name or "").strip():
            raise BadInput(f"{where}: empty name", "give every row a name")
        name = check_name(raw_name, f"{where}: name")
        if name in seen:
            raise BadInput(f"{where}: object '{name}' appears twice", "give each row a unique name")
        seen.add(name)
        mask_file = (r.get("mask_file") or f"{name}.png").strip()
        png_path = file_inside(d, mask_file, f"{where}: mask_file")
        if not png_path.is_file():
            raise BadInput(f"{where}: mask file {png_path} does not exist", "fix mask_file or add the PNG")
        mask = decode_mask_png(read_mask_bytes(png_path, "mask"), what=f"mask {png_path}")
        ycb_id = (r.get("ycb_id") or "").strip() or (name if _YCB_ID.match(name) and "name" not in cols else None)
        settings_raw = (r.get("segmenter_settings") or "").strip()
        settings = parse_json(settings_raw, f"{where}: segmenter_settings", "write it as a JSON object") if settings_raw else {}
        if not isinstance(settings, dict):
            raise BadInput(f"{where}: segmenter_settings is not a JSON object", "write it as a JSON object")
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
        check_footprint(fp)
        out.append((fp, fp.mask_png(), (r.get("created_at") or "").strip() or None))
    return out


def import_folder(db: MaskDB, folder: str | os.PathLike[str] | list[tuple[Footprint, bytes, str | None]],
                  replace: bool = False) -> list[str]:
    """Import every mask of ``folder`` (or the items :func:`read_folder` read from it) into ``db`` in one
    transaction; returns the names added."""
    items = folder if isinstance(folder, list) else read_folder(folder)
    with db.transaction():
        for fp, png, created in items:
            db._insert(fp, replace=replace, created_at=created, mask_png=png)
    return [fp.name for fp, _, _ in items]


def _sha256_file(p: Path) -> str:
    h = hashlib.sha256()
    with p.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def export_listing(folder: Path) -> dict[str, str] | None:
    """The files (name -> sha256) an earlier export wrote into ``folder``, from its marker; None when unmarked."""
    marker = folder / EXPORT_MARKER
    if not marker.is_file() or marker.is_symlink():
        return None
    try:
        lines = marker.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    if not lines or lines[0] != _MARKER_HEAD:
        return None
    listing: dict[str, str] = {}
    for ln in lines[1:]:
        sha, _, name = ln.partition("  ")
        if len(sha) != 64 or not name or "/" in name or name in (".", "..", EXPORT_MARKER):
            return None
        listing[name] = sha
    return listing


def _check_replaceable(dest: Path) -> dict[str, str]:
    """The files of the earlier export in ``dest`` that ``--overwrite`` may delete; BadInput when ``dest`` holds
    anything else, or one of them was changed since (then it is the user's, and nothing is deleted)."""
    listing = export_listing(dest)
    if listing is None:
        raise BadInput(f"{dest} is not empty and was not made by `traypack db export` (no {EXPORT_MARKER})",
                       "pass a new or empty folder; --overwrite only replaces an earlier export")
    for entry in sorted(dest.iterdir()):
        n = entry.name
        if n == EXPORT_MARKER:
            continue
        if n not in listing or entry.is_symlink() or not entry.is_file():
            raise BadInput(f"{dest} holds {n}, which the earlier export did not write",
                           "move it away or pass another folder: --overwrite deletes only the export's own files")
        if _sha256_file(entry) != listing[n]:
            raise BadInput(f"{entry} was changed since it was exported",
                           "move it away or pass another folder: --overwrite deletes only unchanged export files")
    return listing


def _check_destination(db: MaskDB, dest: Path, overwrite: bool) -> None:
    """Refuse an export folder that is (or holds) the working folder or the DB, a link, or a file."""
    cwd = Path.cwd()
    if is_same_or_ancestor(dest, cwd):
        raise BadInput(f"{dest} is the working folder or one of its ancestors",
                       "export into a new folder, e.g. `traypack db export masks_export`")
    if is_same_or_ancestor(dest, db.path.resolve().parent):
        raise BadInput(f"{dest} holds the mask DB {db.path}", "export into a folder of its own")
    if dest.is_symlink():
        raise BadInput(f"{dest} is a link", "pass the folder itself, or a new folder")
    if dest.exists() and not dest.is_dir():
        raise BadInput(f"{dest} exists and is not a folder", "pass a new or empty folder")
    if dest.exists() and any(dest.iterdir()) and not overwrite:
        raise BadInput(f"{dest} exists and is not empty", "pass an empty or new folder, or --overwrite")


def export_folder(db: MaskDB, folder: str | os.PathLike[str], overwrite: bool = False) -> list[str]:
    """Write every object of ``db`` to ``folder`` (PNG per object + index.csv + the marker); returns the names.

    Written to a temporary folder beside it first and moved into place, so a failure leaves no half-written
    folder. An existing non-empty folder is bad input unless ``overwrite`` and it is an earlier, unchanged export
    (see the module docstring); its files are then deleted one by one, never anything else.
    """
    dest = Path(folder)
    _check_destination(db, dest, overwrite)
    parent = dest.resolve().parent
    if not parent.is_dir():
        raise BadInput(f"folder {parent} does not exist", "create it first")
    replace = dest.exists() and any(dest.iterdir())
    old_files = _check_replaceable(dest) if replace else {}
    rows = db.rows()
    for r in rows:
        problem = name_problem(r.name)
        if problem is not None:
            raise BadInput(f"object {r.name!r} in the DB breaks the name rule ({problem}), so it would not import "
                           f"back", f"rename it with `traypack db rename OLD NEW` ({RULE})")
        r.check()
    tmp = Path(tempfile.mkdtemp(prefix=".traypack-export-", dir=parent))
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o777 & ~mask)  # a plain folder's mode, not mkdtemp's 0700
    old: Path | None = None
    try:
        written: dict[str, bytes] = {}
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, fieldnames=EXPORT_COLUMNS, lineterminator="\n")
        w.writeheader()
        used: set[str] = {"index.csv", EXPORT_MARKER.lower()}
        for r in rows:
            stem = re.sub(r"[^A-Za-z0-9_.-]", "_", r.name)
            fname, n = stem + ".png", 1
            while fname.lower() in used:  # names that differ only in odd characters or case
                n += 1
                fname = f"{stem}_{n}.png"
            used.add(fname.lower())
            written[fname] = r.mask_png
            w.writerow({
                "name": r.name, "ycb_id": r.ycb_id or "", "prompt": r.prompt or "",
                "height_mm": repr(r.height_mm), "mm_per_px": repr(r.mm_per_px), "mask_file": fname,
                "width_px": r.mask_width, "height_px": r.mask_height, "area_mm2": repr(r.area_mm2),
                "mask_sha256": r.mask_sha256, "source_sha256": r.source_sha256 or "",
                "source_path": r.source_path or "", "segmenter": r.segmenter or "",
                "segmenter_settings": json.dumps(r.segmenter_settings, sort_keys=True) if r.segmenter_settings else "",
                "created_at": r.created_at,
            })
        written["index.csv"] = buf.getvalue().encode("utf-8")
        for fname, data in written.items():
            (tmp / fname).write_bytes(data)
        listing = "".join(f"{hashlib.sha256(data).hexdigest()}  {fname}\n" for fname, data in sorted(written.items()))
        (tmp / EXPORT_MARKER).write_text(_MARKER_HEAD + "\n" + listing, encoding="utf-8")
        if replace:
            old = Path(tempfile.mkdtemp(prefix=".traypack-export-old-", dir=parent))
            os.replace(dest, old / "x")
            old = old / "x"
        try:
            os.replace(tmp, dest)
        except BaseException:
            if old is not None:
                os.replace(old, dest)
                old = None
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # only the files this call wrote
        raise
    if old is not None:  # the earlier export: delete exactly the files it listed, then the empty folders
        for fname in [*old_files, EXPORT_MARKER]:
            with contextlib.suppress(OSError):
                (old / fname).unlink()
        with contextlib.suppress(OSError):
            old.rmdir()
            old.parent.rmdir()
    return [r.name for r in rows]
