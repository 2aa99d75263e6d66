"""The mask DB: a SQLite file (WAL, schema-versioned) with one row per object footprint.

Robot code uses it directly::

    from traypack.db import MaskDB
    with MaskDB.open("traypack.sqlite") as db:
        fps = db.footprints(["025_mug", "061_foam_brick"])

Every write runs in one transaction; a failed write leaves the DB as it was.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import os
import sqlite3
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from traypack.db.schema import SCHEMA_VERSION, migrate
from traypack.errors import BadInput
from traypack.footprint import Footprint, decode_mask_png
from traypack.inputs.names import check_name
from traypack.inputs.numbers import number
from traypack.inputs.sizing import MAX_MASK_PIXELS, MAX_OBJECT_MM, MM_PER_PX_MAX, MM_PER_PX_MIN

DEFAULT_DB = "traypack.sqlite"
ENV_DB = "TRAYPACK_DB"
SQLITE_MAGIC = b"SQLite format 3\x00"
DAMAGED_FIX = "restore it from a backup (traypack will not write to it); `traypack db export` of a good copy keeps one"


def resolve_db_path(path: str | os.PathLike[str] | None) -> Path:
    """The DB path to use: ``path`` if given, else $TRAYPACK_DB, else ./traypack.sqlite."""
    if path:
        return Path(path)
    return Path(os.environ.get(ENV_DB) or DEFAULT_DB)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


@dataclass(frozen=True)
class ObjectRow:
    """One row of the ``objects`` table, without decoding the mask."""

    name: str
    ycb_id: str | None
    prompt: str | None
    height_mm: float
    mm_per_px: float
    mask_png: bytes
    mask_width: int
    mask_height: int
    area_mm2: float
    mask_sha256: str
    source_sha256: str | None
    source_path: str | None
    segmenter: str | None
    segmenter_settings: dict[str, Any]
    created_at: str

    def check(self) -> None:
        """Refuse a row whose mask bytes no longer match their stored sha256 (a damaged DB file)."""
        if hashlib.sha256(self.mask_png).hexdigest() != self.mask_sha256:
            raise BadInput(f"the mask of '{self.name}' in the DB is damaged (its sha256 is not the one stored)",
                           DAMAGED_FIX)

    def footprint(self) -> Footprint:
        """Decode the mask into a :class:`Footprint` (its bytes checked against the stored sha256 first)."""
        self.check()
        mask = decode_mask_png(self.mask_png, what=f"mask of '{self.name}' in the DB")
        prov: dict[str, Any] = {
            "source_sha256": self.source_sha256,
            "source_path": self.source_path,
            "segmenter": self.segmenter,
            "segmenter_settings": self.segmenter_settings,
            "created_at": self.created_at,
            "mask_sha256": self.mask_sha256,
        }
        return Footprint(
            name=self.name, mask=mask, mm_per_px=self.mm_per_px, height_mm=self.height_mm,
            ycb_id=self.ycb_id, prompt=self.prompt, provenance=prov,
        )

    def summary(self) -> dict[str, Any]:
        """JSON-ready dict of every column except the mask bytes."""
        return {
            "name": self.name, "ycb_id": self.ycb_id, "prompt": self.prompt, "height_mm": self.height_mm,
            "mm_per_px": self.mm_per_px, "mask_width": self.mask_width, "mask_height": self.mask_height,
            "area_mm2": self.area_mm2, "mask_sha256": self.mask_sha256, "source_sha256": self.source_sha256,
            "source_path": self.source_path, "segmenter": self.segmenter,
            "segmenter_settings": self.segmenter_settings, "created_at": self.created_at,
        }


_COLUMNS = (
    "name, ycb_id, prompt, height_mm, mm_per_px, mask_png, mask_width, mask_height, area_mm2, mask_sha256, "
    "source_sha256, source_path, segmenter, segmenter_settings, created_at"
)


_TYPES = (str, (str, type(None)), (str, type(None)), float, float, bytes, int, int, float, str, (str, type(None)),
          (str, type(None)), (str, type(None)), dict, str)


def _row(r: sqlite3.Row | tuple[Any, ...]) -> ObjectRow:
    """An :class:`ObjectRow` from a SELECT of :data:`_COLUMNS`; BadInput when a value has the wrong type (a
    damaged file SQLite itself did not notice)."""
    vals = list(r)
    try:
        vals[5] = bytes(vals[5])
        vals[13] = json.loads(vals[13] or "{}")
        for i in (3, 4, 8):
            if isinstance(vals[i], int):
                vals[i] = float(vals[i])
        ok = all(isinstance(v, t) for v, t in zip(vals, _TYPES, strict=True))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise BadInput(f"a row of the mask DB ({str(vals[0])[:60]!r}) holds values of the wrong type: the file is damaged",
                       DAMAGED_FIX)
    return ObjectRow(*vals)


def _text_factory(path: Path):  # type: ignore[no-untyped-def]
    """SQLite TEXT -> str; text that is not UTF-8 (a damaged file) is BadInput naming the DB."""

    def decode(raw: bytes) -> str:
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise BadInput(f"the mask DB {path} is damaged (a text value is not UTF-8)", DAMAGED_FIX) from exc

    return decode


def _header_problem(p: Path) -> str | None:
    """What is wrong with the first 100 bytes of the SQLite file ``p`` (None when they look like SQLite's)."""
    size = p.stat().st_size
    with p.open("rb") as f:
        head = f.read(100)
    if len(head) < 100 or not head.startswith(SQLITE_MAGIC):
        return "it is not a SQLite file"
    page = int.from_bytes(head[16:18], "big")
    page = 65536 if page == 1 else page
    if page < 512 or page & (page - 1):
        return f"its header gives a page size of {page}"
    if size % page:
        return f"it is {size} bytes, not a whole number of {page}-byte pages"
    return None


class MaskDB:
    """A mask DB file. Open with :meth:`open` (existing file) or :meth:`create` (new or existing)."""

    def __init__(self, conn: sqlite3.Connection, path: Path, created: bool = False) -> None:
        self._conn = conn
        self.path = path
        #: True when this call created the file: a ``with`` block that fails removes it again
        self.created = created

    # -- opening --------------------------------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | os.PathLike[str] | None = None, create: bool = False) -> MaskDB:
        """Open the DB at ``path`` (see :func:`resolve_db_path`), migrating it to the current schema.

        With ``create=False`` a missing file is bad input (nothing is created). A file that is not a traypack DB,
        or a damaged one (its header, then SQLite's ``PRAGMA quick_check``), is bad input and is not written to;
        an empty (0-byte) file is an empty DB only with ``create=True``.
        """
        p = resolve_db_path(path)
        created = not p.exists()
        if not p.exists():
            if p.is_symlink():
                raise BadInput(f"{p} is a link to a missing file", "pass the path of a mask DB file with --db")
            if not create:
                raise BadInput(f"no mask DB at {p}", f"create it with `traypack db init --db {p}` or pass --db")
            if not p.parent.is_dir():
                raise BadInput(f"folder {p.parent} does not exist", "create the folder or pass another --db path")
        elif p.is_dir():
            raise BadInput(f"{p} is a folder, not a mask DB file", "pass the path of a .sqlite file with --db")
        elif not p.is_file():
            raise BadInput(f"{p} is not a regular file", "pass the path of a .sqlite file with --db")
        elif p.stat().st_size == 0:
            if not create:
                raise BadInput(f"{p} is an empty file, not a mask DB",
                               f"make it one with `traypack db init --db {p}`, or pass another --db")
        else:
            problem = _header_problem(p)
            if problem is not None:
                raise BadInput(f"{p} is not a readable mask DB: {problem}", "pass a traypack DB with --db")
        conn: sqlite3.Connection | None = None
        try:
            conn = sqlite3.connect(str(p), isolation_level=None, timeout=10.0)
            if p.stat().st_size > 0:
                conn.text_factory = bytes  # SQLite's messages may quote damaged bytes
                check = [bytes(r[0]).decode("utf-8", "replace") for r in conn.execute("PRAGMA quick_check(3)")]
                if check != ["ok"]:
                    raise BadInput(f"the mask DB {p} is damaged (SQLite: {'; '.join(check)[:160]})", DAMAGED_FIX)
                for (sql,) in conn.execute("SELECT sql FROM sqlite_master WHERE sql IS NOT NULL"):
                    bytes(sql).decode("utf-8")  # the schema's own text (quick_check does not read it)
            conn.text_factory = _text_factory(p)
            conn.execute("PRAGMA foreign_keys = ON")
            version = conn.execute("PRAGMA user_version").fetchone()[0]
            if version < 0:
                raise BadInput(f"the mask DB {p} is damaged (its schema version reads {version})", DAMAGED_FIX)
            if version == 0 and p.stat().st_size > 0:
                tables = conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
                if tables:
                    raise BadInput(f"{p} is a SQLite file but not a traypack mask DB", "pass a traypack DB with --db")
            conn.execute("PRAGMA journal_mode = WAL")
            migrate(conn)
        except (sqlite3.DatabaseError, UnicodeDecodeError) as exc:  # SQLite's message may quote damaged bytes
            if conn is not None:
                conn.close()
            raise BadInput(f"the mask DB {p} is damaged or not a mask DB (SQLite: {str(exc)[:160]})", DAMAGED_FIX) from exc
        except BaseException:
            if conn is not None:
                conn.close()
            raise
        return cls(conn, p, created)

    @classmethod
    def create(cls, path: str | os.PathLike[str] | None = None) -> MaskDB:
        """Open the DB at ``path``, creating an empty one if it does not exist."""
        return cls.open(path, create=True)

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> MaskDB:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        """Close; a SQLite error raised inside the ``with`` block becomes BadInput naming this DB, and a DB file
        this call created is removed again when the block fails (a failed command writes nothing)."""
        self.close()
        if exc is not None and self.created:
            for suffix in ("", "-wal", "-shm", "-journal"):
                with contextlib.suppress(OSError):
                    Path(str(self.path) + suffix).unlink()
        if isinstance(exc, sqlite3.IntegrityError):
            raise BadInput(f"the mask DB {self.path} refused the change ({exc})", "check the values given") from exc
        if isinstance(exc, sqlite3.DatabaseError | UnicodeDecodeError):
            raise BadInput(f"the mask DB {self.path} is damaged (SQLite: {str(exc)[:160]})", DAMAGED_FIX) from exc

    @property
    def schema_version(self) -> int:
        return int(self._conn.execute("PRAGMA user_version").fetchone()[0])

    @contextlib.contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction: commits on success, rolls back everything on any exception.

        Nested use joins the outer transaction (so a caller can group several writes into one).
        """
        if self._conn.in_transaction:
            yield self._conn
            return
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            yield self._conn
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        else:
            self._conn.execute("COMMIT")

    # -- reading --------------------------------------------------------------------------------------------
    def names(self) -> list[str]:
        return [r[0] for r in self._conn.execute("SELECT name FROM objects ORDER BY name")]

    def __contains__(self, name: object) -> bool:
        return self._conn.execute("SELECT 1 FROM objects WHERE name = ?", (name,)).fetchone() is not None

    def __len__(self) -> int:
        return int(self._conn.execute("SELECT count(*) FROM objects").fetchone()[0])

    def rows(self) -> list[ObjectRow]:
        """Every object, by name (each mask checked against its stored sha256: a damaged DB is reported)."""
        out = [_row(r) for r in self._conn.execute(f"SELECT {_COLUMNS} FROM objects ORDER BY name")]
        for r in out:
            r.check()
        return out

    def row(self, name: str) -> ObjectRow:
        """The row of ``name``; an unknown name is bad input that lists close matches."""
        r = self._conn.execute(f"SELECT {_COLUMNS} FROM objects WHERE name = ?", (name,)).fetchone()
        if r is None:
            raise BadInput(f"unknown object '{name}' in {self.path}", self._suggest(name))
        return _row(r)

    def footprint(self, name: str) -> Footprint:
        return self.row(name).footprint()

    def footprints(self, names: Sequence[str]) -> list[Footprint]:
        """Footprints of ``names`` in the given order (a name may repeat: the same object twice)."""
        cache: dict[str, Footprint] = {}
        out = []
        for n in names:
            if n not in cache:
                cache[n] = self.footprint(n)
            out.append(cache[n])
        return out

    def _suggest(self, name: str) -> str:
        import difflib

        names = self.names()
        close = difflib.get_close_matches(name, names, n=3, cutoff=0.4)
        close += [n for n in names if name.lower() in n.lower() and n not in close][:3]
        if close:
            return "did you mean " + ", ".join(close[:3]) + "? (`traypack db list` shows all)"
        return "`traypack db list` shows the objects in the DB" if names else "the DB is empty: add objects with `traypack db import` or `traypack db add`"

    # -- writing --------------------------------------------------------------------------------------------
    def add(self, fp: Footprint, replace: bool = False, created_at: str | None = None,
            mask_png: bytes | None = None) -> ObjectRow:
        """Insert ``fp`` (one transaction). An existing name is bad input unless ``replace``."""
        with self.transaction():
            return self._insert(fp, replace=replace, created_at=created_at, mask_png=mask_png)

    def add_many(self, fps: Sequence[Footprint], replace: bool = False,
                 created_at: Sequence[str | None] | None = None) -> list[ObjectRow]:
        """Insert several footprints in one transaction: all or nothing."""
        stamps = list(created_at) if created_at is not None else [None] * len(fps)
        with self.transaction():
            seen: set[str] = set()
            out = []
            for fp, ts in zip(fps, stamps, strict=True):
                if fp.name in seen:
                    raise BadInput(f"object '{fp.name}' appears twice in the input", "give each object a unique name")
                seen.add(fp.name)
                out.append(self._insert(fp, replace=replace, created_at=ts))
            return out

    def _insert(self, fp: Footprint, replace: bool, created_at: str | None, mask_png: bytes | None = None) -> ObjectRow:
        check_footprint(fp)
        if fp.name in self:
            if not replace:
                raise BadInput(f"object '{fp.name}' is already in {self.path}", "pick another name, or pass --replace")
            self._conn.execute("DELETE FROM objects WHERE name = ?", (fp.name,))
        png = mask_png if mask_png is not None else fp.mask_png()
        h, w = fp.shape_px
        prov = fp.provenance or {}
        row = ObjectRow(
            name=fp.name, ycb_id=fp.ycb_id, prompt=fp.prompt, height_mm=float(fp.height_mm),
            mm_per_px=float(fp.mm_per_px), mask_png=png, mask_width=w, mask_height=h,
            area_mm2=round(fp.area_mm2, 6), mask_sha256=hashlib.sha256(png).hexdigest(),
            source_sha256=prov.get("source_sha256"), source_path=prov.get("source_path"),
            segmenter=prov.get("segmenter"), segmenter_settings=dict(prov.get("segmenter_settings") or {}),
            created_at=created_at or prov.get("created_at") or _now(),
        )
        self._conn.execute(
            f"INSERT INTO objects ({_COLUMNS}) VALUES ({', '.join('?' * 15)})",
            (row.name, row.ycb_id, row.prompt, row.height_mm, row.mm_per_px, row.mask_png, row.mask_width,
             row.mask_height, row.area_mm2, row.mask_sha256, row.source_sha256, row.source_path, row.segmenter,
             json.dumps(row.segmenter_settings, sort_keys=True), row.created_at),
        )
        return row

    def rename(self, old: str, new: str) -> ObjectRow:
        """Give object ``old`` the name ``new`` (which must follow the name rule and be free); one transaction."""
        check_name(new, "new name")
        with self.transaction():
            row = self.row(old)
            if new != old and new in self:
                raise BadInput(f"object '{new}' is already in {self.path}", "pick another name, or remove it first")
            self._conn.execute("UPDATE objects SET name = ? WHERE name = ?", (new, old))
        return self.row(new)

    def remove(self, name: str) -> None:
        """Delete ``name``; an unknown name is bad input."""
        with self.transaction():
            cur = self._conn.execute("DELETE FROM objects WHERE name = ?", (name,))
            if cur.rowcount == 0:
                raise BadInput(f"unknown object '{name}' in {self.path}", self._suggest(name))

    # -- source images (collect) ----------------------------------------------------------------------------
    def add_image(self, sha256: str, path: str | None, stored_path: str | None, width: int, height: int,
                  metadata: dict[str, Any]) -> None:
        """Record a source image (idempotent per sha256). Call inside :meth:`transaction` to group writes."""
        self._conn.execute(
            "INSERT OR IGNORE INTO images (sha256, path, stored_path, width, height, metadata, created_at) "
            "VALUES (?, ?, ?, ?, ?, ?, ?)",
            (sha256, path, stored_path, width, height, json.dumps(metadata, sort_keys=True), _now()),
        )

    def image(self, sha256: str) -> dict[str, Any] | None:
        r = self._conn.execute(
            "SELECT sha256, path, stored_path, width, height, metadata, created_at FROM images WHERE sha256 = ?",
            (sha256,),
        ).fetchone()
        if r is None:
            return None
        keys = ("sha256", "path", "stored_path", "width", "height", "metadata", "created_at")
        d = dict(zip(keys, r, strict=True))
        d["metadata"] = json.loads(d["metadata"])
        return d


def check_footprint(fp: Footprint) -> None:
    """Refuse a footprint the DB must not hold: a name outside the rule (:mod:`traypack.inputs.names`), a scale,
    height, mask size or extent outside the documented ranges (:mod:`traypack.inputs.sizing`), or text fields
    that are not short single lines."""
    check_name(fp.name, "object name")
    number(fp.mm_per_px, f"mm per pixel of '{fp.name}'", ge=MM_PER_PX_MIN, le=MM_PER_PX_MAX,
           fix=f"pass --mm-per-px between {MM_PER_PX_MIN:g} and {MM_PER_PX_MAX:g} (the mask's scale)")
    number(fp.height_mm, f"height of '{fp.name}'", gt=0, le=MAX_OBJECT_MM,
           fix=f"pass --height-mm with the object's standing height in mm (at most {MAX_OBJECT_MM:g})")
    h, w = fp.shape_px
    if h * w > MAX_MASK_PIXELS:
        raise BadInput(f"the mask of '{fp.name}' is {w}x{h} px, more than {MAX_MASK_PIXELS / 1e6:g} Mpx",
                       "pass a smaller mask (at a coarser mm per pixel)")
    ext = max(h, w) * fp.mm_per_px
    if ext > MAX_OBJECT_MM:
        raise BadInput(f"the mask of '{fp.name}' spans {ext:.0f} mm at {fp.mm_per_px:g} mm per pixel, more than "
                       f"{MAX_OBJECT_MM:g} mm", "check --mm-per-px (mm per pixel of the mask)")
    if round(fp.area_mm2, 6) <= 0:
        raise BadInput(f"the footprint of '{fp.name}' has no area at {fp.mm_per_px:g} mm per pixel",
                       "check --mm-per-px (mm per pixel of the mask)")
    for field_, v in (("ycb_id", fp.ycb_id), ("prompt", fp.prompt)):
        if v is not None and (not isinstance(v, str) or len(v) > 1000 or any(ord(c) < 32 for c in v)):
            raise BadInput(f"the {field_} of '{fp.name}' is not a single line of at most 1000 characters",
                           f"give a shorter {field_}")


assert SCHEMA_VERSION >= 1
