"""The mask DB through the CLI and the library: real SQLite files, real PNGs."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.conftest import db_fingerprint, disc_mask, rect_mask, write_mask_png
from traypack.db import MaskDB, export_folder, import_folder, read_folder
from traypack.db.schema import MIGRATIONS, SCHEMA_VERSION
from traypack.footprint import Footprint, decode_mask_png

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def test_init_add_list_show_rm(tmp_path: Path) -> None:
    db = tmp_path / "m.sqlite"
    r = run("db", "init", "--db", db)
    assert r.exit_code == 0, r.output
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()
    png = write_mask_png(tmp_path / "box.png", rect_mask(60, 40))
    r = run("db", "add", "box", "--mask", png, "--mm-per-px", "0.5", "--height-mm", "30", "--db", db)
    assert r.exit_code == 0, r.output
    r = run("db", "list", "--json", "--db", db)
    rows = json.loads(r.output)
    assert [x["name"] for x in rows] == ["box"]
    assert rows[0]["area_mm2"] == pytest.approx(60 * 40 * 0.25)
    assert rows[0]["mask_width"] == 64 and rows[0]["mask_height"] == 44
    assert rows[0]["prompt"] == "box"
    out = tmp_path / "shown.png"
    r = run("db", "show", "box", "--out", out, "--db", db)
    assert r.exit_code == 0, r.output
    assert np.array_equal(decode_mask_png(out.read_bytes()), rect_mask(60, 40))
    r = run("db", "list", "--db", db)
    assert "box" in r.output and "1 objects" in r.output
    assert run("db", "rm", "box", "--db", db).exit_code == 0
    assert json.loads(run("db", "list", "--json", "--db", db).output) == []


def test_env_var_default(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    db = tmp_path / "env.sqlite"
    monkeypatch.setenv("TRAYPACK_DB", str(db))
    assert run("db", "init").exit_code == 0
    assert db.is_file()
    monkeypatch.delenv("TRAYPACK_DB")
    monkeypatch.chdir(tmp_path)
    assert run("db", "init").exit_code == 0
    assert (tmp_path / "traypack.sqlite").is_file()


def test_import_real_ycb_and_lossless_round_trip(tmp_path: Path, ycb_masks: Path) -> None:
    db = tmp_path / "ycb.sqlite"
    r = run("db", "import", ycb_masks, "--db", db)
    assert r.exit_code == 0, r.output
    with MaskDB.open(db) as m:
        assert len(m) == 29
        mug = m.footprint("025_mug")
        assert mug.ycb_id == "025_mug" and mug.prompt == "mug" and mug.height_mm == pytest.approx(81.3)
        real = decode_mask_png((ycb_masks / "025_mug.png").read_bytes())
        assert np.array_equal(mug.mask, real)
        rows1 = [r.summary() | {"png": r.mask_png} for r in m.rows()]
    ex1, ex2 = tmp_path / "ex1", tmp_path / "ex2"
    assert run("db", "export", ex1, "--db", db).exit_code == 0
    db2 = tmp_path / "again.sqlite"
    assert run("db", "import", ex1, "--db", db2).exit_code == 0
    with MaskDB.open(db2) as m2:
        rows2 = [r.summary() | {"png": r.mask_png} for r in m2.rows()]
    assert rows1 == rows2  # every column, including created_at and the PNG bytes
    assert run("db", "export", ex2, "--db", db2).exit_code == 0
    files1 = {p.name: p.read_bytes() for p in ex1.iterdir()}
    files2 = {p.name: p.read_bytes() for p in ex2.iterdir()}
    assert files1 == files2


def test_migration_from_v1_keeps_rows(tmp_path: Path) -> None:
    p = tmp_path / "old.sqlite"
    conn = sqlite3.connect(p)
    conn.executescript(MIGRATIONS[0])
    conn.execute("PRAGMA user_version = 1")
    conn.commit()
    conn.close()
    with MaskDB.open(p) as db:  # v1 -> current
        assert db.schema_version == SCHEMA_VERSION
        db.add(Footprint("disc", disc_mask(50), 1.0, 20.0))
    with MaskDB.open(p) as db:
        assert db.names() == ["disc"]


def test_newer_schema_refused(tmp_path: Path) -> None:
    p = tmp_path / "future.sqlite"
    MaskDB.create(p).close()
    conn = sqlite3.connect(p)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.commit()
    conn.close()
    r = run("db", "list", "--db", p)
    assert r.exit_code == 2 and "newer" in r.output


def _bad(args: list[str], db: Path, needle: str) -> None:
    before = db_fingerprint(db) if db.exists() else None
    r = run(*args)
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.strip().splitlines() if ln]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    assert needle in lines[0], lines[0]
    if before is not None:
        assert db_fingerprint(db) == before


def test_bad_input_one_line_exit_2_db_unchanged(tmp_path: Path) -> None:
    db = tmp_path / "m.sqlite"
    good = write_mask_png(tmp_path / "good.png", rect_mask(20, 20))
    assert run("db", "add", "a", "--mask", good, "--mm-per-px", "1", "--height-mm", "10", "--db", db).exit_code == 0
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(b"\x89PNG\r\n\x1a\nthis is not a png")
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    black = write_mask_png(tmp_path / "black.png", np.zeros((10, 10), bool))
    # an all-black mask cannot go through encode_mask_png's object check; write raw zeros
    import cv2
    cv2.imwrite(str(black), np.zeros((10, 10), np.uint8))
    _bad(["db", "add", "b", "--mask", corrupt, "--mm-per-px", "1", "--height-mm", "10", "--db", db], db, "not a readable PNG")
    _bad(["db", "add", "b", "--mask", empty, "--mm-per-px", "1", "--height-mm", "10", "--db", db], db, "empty")
    _bad(["db", "add", "b", "--mask", black, "--mm-per-px", "1", "--height-mm", "10", "--db", db], db, "no object pixels")
    _bad(["db", "add", "b", "--mask", good, "--mm-per-px", "0", "--height-mm", "10", "--db", db], db, "mm per pixel")
    _bad(["db", "add", "b", "--mask", good, "--mm-per-px", "1", "--height-mm", "-5", "--db", db], db, "height")
    _bad(["db", "add", "a", "--mask", good, "--mm-per-px", "1", "--height-mm", "10", "--db", db], db, "already in")
    _bad(["db", "show", "zzz", "--db", db], db, "unknown object 'zzz'")
    _bad(["db", "rm", "zzz", "--db", db], db, "unknown object")
    _bad(["db", "list", "--db", tmp_path / "missing.sqlite"], tmp_path / "missing.sqlite", "no mask DB")
    assert not (tmp_path / "missing.sqlite").exists()
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"definitely not sqlite" * 100)
    _bad(["db", "list", "--db", junk], tmp_path / "nothing", "not a readable mask DB")


def test_import_is_all_or_nothing(tmp_path: Path) -> None:
    folder = tmp_path / "masks"
    folder.mkdir()
    write_mask_png(folder / "a.png", rect_mask(10, 10))
    (folder / "b.png").write_bytes(b"garbage")
    (folder / "index.csv").write_text("name,mask_file,height_mm,mm_per_px\na,a.png,10,1\nb,b.png,10,1\n")
    db = tmp_path / "m.sqlite"
    MaskDB.create(db).close()
    _bad(["db", "import", folder, "--db", db], db, "b.png")
    (folder / "index.csv").write_text("name,mask_file,height_mm\na,a.png,10\n")
    _bad(["db", "import", folder, "--db", db], db, "mm_per_px")
    with MaskDB.open(db) as m:
        assert len(m) == 0


def test_library_roundtrip_without_cli(tmp_path: Path) -> None:
    with MaskDB.create(tmp_path / "lib.sqlite") as db:
        fps = [Footprint(f"o{i}", disc_mask(20 + 5 * i), 1.0, 10.0 + i) for i in range(3)]
        db.add_many(fps)
        with pytest.raises(Exception):
            db.add_many([Footprint("new", disc_mask(10), 1.0, 1.0), fps[0]])  # o0 exists: whole batch refused
        assert db.names() == ["o0", "o1", "o2"]
        export_folder(db, tmp_path / "out")
    items = read_folder(tmp_path / "out")
    assert [fp.name for fp, _, _ in items] == ["o0", "o1", "o2"]
    with MaskDB.create(tmp_path / "lib2.sqlite") as db2:
        import_folder(db2, tmp_path / "out")
        assert np.array_equal(db2.footprint("o2").mask, fps[2].mask)
