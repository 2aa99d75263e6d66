"""The validation layer and its promises, case by case: the name rule, text encodings, the export marker,
import confinement, the size limits and their way out, damaged DBs, all-or-none outputs. Real files, real
SQLite DBs, the CLI through Typer's runner."""

from __future__ import annotations

import codecs
import json
import os
import re
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.conftest import db_fingerprint, rect_mask, write_mask_png
from traypack.db import MaskDB, export_folder
from traypack.db.folder import EXPORT_MARKER
from traypack.errors import BadInput
from traypack.footprint import Footprint, decode_mask_png
from traypack.inputs.documents import MAX_DEPTH, parse_json, parse_yaml
from traypack.inputs.names import check_name, name_problem
from traypack.inputs.sizing import MAX_GRID_CELLS, check_grid, check_plan_request
from traypack.outputs import Outputs

runner = CliRunner()


def run(*args: object, cwd: Path | None = None):  # type: ignore[no-untyped-def]
    old = os.getcwd()
    if cwd is not None:
        os.chdir(cwd)
    try:
        return runner.invoke(app, [str(a) for a in args])
    finally:
        os.chdir(old)


def refused(r, *words: str) -> str:  # type: ignore[no-untyped-def]
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 2, (r.exit_code, r.output)
    assert len(lines) == 1 and lines[0].startswith("error: ") and "internal error" not in lines[0], r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def db(tmp_path: Path) -> Path:
    p = tmp_path / "m.sqlite"
    with MaskDB.create(p) as d:
        d.add_many([Footprint("box_a", rect_mask(60, 40), 1.0, 30.0), Footprint("box_b", rect_mask(30, 30), 1.0, 20.0)])
    return p


# -- names -------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["025_mug", "foam_brick", "mug-2", "a", "tasse.bleue", "über_mug", "杯子", "x+1",
                                  "A" * 100])
def test_names_that_follow_the_rule(name: str) -> None:
    assert check_name(name) == name


@pytest.mark.parametrize("name", ["", " mug", "mug ", "my mug", "mug#2", "-mug", ".mug", "_mug", "a/b", "a\\b",
                                  "tab\there", "bell\x07", "A" * 101, "e\u0301te", "mug*2", "mug\n"])
def test_names_that_break_the_rule(name: str) -> None:
    assert name_problem(name) is not None
    with pytest.raises(BadInput):
        check_name(name)


def test_one_name_rule_in_add_import_objects_file_and_export(tmp_path: Path, db: Path) -> None:
    """A name the rule refuses is refused by db add, db import and objects files alike; one it accepts
    survives db add -> export -> import -> objects file -> pack unchanged."""
    mask = write_mask_png(tmp_path / "m.png", rect_mask(20, 10))
    for bad in (" mug", "my mug", "mug#1"):
        refused(run("db", "add", bad, "--mask", mask, "--mm-per-px", "1", "--height-mm", "10", "--db", db), "name")
        d = tmp_path / f"imp{abs(hash(bad))}"
        d.mkdir()
        write_mask_png(d / "m.png", rect_mask(20, 10))
        (d / "index.csv").write_text(f'name,mask_file,height_mm,mm_per_px\n"{bad}",m.png,10,1\n', encoding="utf-8")
        refused(run("db", "import", d, "--db", db), "name")
        f = tmp_path / "objects.txt"
        f.write_text(f"{bad} x2\n", encoding="utf-8")
        r = run("pack", "--db", db, "--objects-file", f, "--time-budget", "0", "--out", tmp_path / "p.json")
        refused(r)
    good = "tasse.bleue-2"
    assert run("db", "add", good, "--mask", mask, "--mm-per-px", "1", "--height-mm", "10", "--db", db).exit_code == 0
    assert run("db", "export", tmp_path / "ex", "--db", db).exit_code == 0
    db2 = tmp_path / "again.sqlite"
    assert run("db", "import", tmp_path / "ex", "--db", db2).exit_code == 0
    with MaskDB.open(db) as a, MaskDB.open(db2) as b:
        assert a.names() == b.names() and good in b.names()
    (tmp_path / "objects.txt").write_text(f"{good} x2\n", encoding="utf-8")
    r = run("pack", "--db", db2, "--objects-file", tmp_path / "objects.txt", "--time-budget", "0",
            "--out", tmp_path / "p.json")
    assert r.exit_code == 0, r.output
    assert [p["name"] for p in json.loads((tmp_path / "p.json").read_text())["placements"]] == [good, good]


def test_rename_is_the_way_out_for_an_old_name(tmp_path: Path, db: Path) -> None:
    conn = sqlite3.connect(db)  # a name an older traypack accepted
    conn.execute("UPDATE objects SET name = ' old mug' WHERE name = 'box_b'")
    conn.commit()
    conn.close()
    refused(run("db", "export", tmp_path / "ex", "--db", db), "name rule", "db rename")
    assert not (tmp_path / "ex").exists()
    r = run("db", "rename", " old mug", "old_mug", "--db", db)
    assert r.exit_code == 0, r.output
    assert run("db", "export", tmp_path / "ex", "--db", db).exit_code == 0
    refused(run("db", "rename", "old_mug", "box_a", "--db", db), "already")
    refused(run("db", "rename", "old_mug", "bad name", "--db", db), "name")


# -- text files --------------------------------------------------------------------------------------------------
def test_utf8_with_bom_is_read_everywhere(tmp_path: Path, db: Path) -> None:
    d = tmp_path / "ex"
    assert run("db", "export", d, "--db", db).exit_code == 0
    idx = d / "index.csv"
    idx.write_bytes(codecs.BOM_UTF8 + idx.read_bytes())
    db2 = tmp_path / "b.sqlite"
    r = run("db", "import", d, "--db", db2)
    assert r.exit_code == 0, r.output
    f = tmp_path / "o.txt"
    f.write_bytes(codecs.BOM_UTF8 + b"box_a\nbox_b x2\n")
    r = run("pack", "--db", db, "--objects-file", f, "--time-budget", "0", "--out", tmp_path / "p.json")
    assert r.exit_code == 0, r.output


@pytest.mark.parametrize("raw,words", [(b"caf\xe9\n", ["not UTF-8", "line 1, column 4", "UTF-8"]),
                                       ("box_a\n".encode("utf-16"), ["UTF-16"]),
                                       (b"box_a\x00\n", ["NUL"])])
def test_text_that_is_not_utf8_is_refused_with_where(tmp_path: Path, db: Path, raw: bytes, words: list[str]) -> None:
    f = tmp_path / "o.txt"
    f.write_bytes(raw)
    refused(run("pack", "--db", db, "--objects-file", f, "--out", tmp_path / "p.json"), *words)


# -- documents -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("text", ['{"a": NaN}', '{"a": Infinity}', '[1e400]', '[-1e999]', "[" * 200 + "]" * 200,
                                  "[" * 100000 + "]" * 100000, '{"a": 1', "1" * 5000])
def test_json_that_is_not_plain_json_is_refused(text: str) -> None:
    with pytest.raises(BadInput):
        parse_json(text, "doc", "fix it")


def test_json_depth_counts_brackets_outside_strings() -> None:
    assert parse_json(json.dumps({"s": "[" * 500}), "doc", "fix") == {"s": "[" * 500}
    nested = "[" * MAX_DEPTH + "]" * MAX_DEPTH
    assert parse_json(nested, "doc", "fix") is not None


@pytest.mark.parametrize("text", ["a: .nan\n", "a: [1, .inf]\n", "a: &x [1]\nb: *x\n", "a: [" * 100 + "]" * 100])
def test_yaml_with_nan_aliases_or_depth_is_refused(text: str) -> None:
    with pytest.raises(BadInput):
        parse_yaml(text, "doc", "fix it")


# -- export and import ---------------------------------------------------------------------------------------------
def test_export_overwrite_replaces_only_its_own_unchanged_files(tmp_path: Path, db: Path) -> None:
    ex = tmp_path / "ex"
    assert run("db", "export", ex, "--db", db).exit_code == 0
    listed = (ex / EXPORT_MARKER).read_text().splitlines()[1:]
    assert sorted(ln.split("  ", 1)[1] for ln in listed) == sorted(p.name for p in ex.iterdir() if p.name != EXPORT_MARKER)
    assert run("db", "export", ex, "--overwrite", "--db", db).exit_code == 0  # an unchanged export: replaced
    (ex / "mine.txt").write_text("the user's")
    before = tree(tmp_path)
    refused(run("db", "export", ex, "--overwrite", "--db", db), "mine.txt")
    assert tree(tmp_path) == before
    (ex / "mine.txt").unlink()
    (ex / "box_a.png").write_bytes(b"edited by the user")
    before = tree(tmp_path)
    refused(run("db", "export", ex, "--overwrite", "--db", db), "changed")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("target", [".", "..", "./", "sub/.."])
def test_export_never_into_the_working_folder_or_its_ancestors(tmp_path: Path, db: Path, target: str) -> None:
    work = tmp_path / "w"
    (work / "sub").mkdir(parents=True)
    (work / "keep.txt").write_text("mine")
    (tmp_path / "keep2.txt").write_text("mine too")
    before = tree(tmp_path)
    refused(run("db", "export", target, "--overwrite", "--db", db, cwd=work))
    assert tree(tmp_path) == before


def test_export_never_into_the_folder_holding_the_db(tmp_path: Path) -> None:
    d = tmp_path / "ex"
    d.mkdir()
    p = d / "m.sqlite"
    with MaskDB.create(p) as m:
        m.add(Footprint("box_a", rect_mask(10, 10), 1.0, 10.0))
        with pytest.raises(BadInput, match="holds the mask DB"):
            export_folder(m, d, overwrite=True)
    assert p.is_file()


@pytest.mark.parametrize("ref", ["../secret.png", "ABS", "link.png", "sub/../../secret.png"])
def test_import_reads_only_inside_its_folder(tmp_path: Path, db: Path, ref: str) -> None:
    secret = write_mask_png(tmp_path / "secret.png", rect_mask(20, 20))
    d = tmp_path / "imp"
    (d / "sub").mkdir(parents=True)
    (d / "link.png").symlink_to(secret)
    ref = str(secret) if ref == "ABS" else ref
    (d / "index.csv").write_text(f"name,mask_file,height_mm,mm_per_px\nstolen,{ref},30,1\n", encoding="utf-8")
    before = db_fingerprint(db)
    refused(run("db", "import", d, "--db", db), "mask_file")
    assert db_fingerprint(db) == before


def test_import_follows_links_that_stay_inside(tmp_path: Path, db: Path) -> None:
    d = tmp_path / "imp"
    (d / "masks").mkdir(parents=True)
    write_mask_png(d / "masks" / "a.png", rect_mask(20, 20))
    (d / "alias.png").symlink_to(d / "masks" / "a.png")
    (d / "index.csv").write_text("name,mask_file,height_mm,mm_per_px\nin_sub,masks/a.png,30,1\nvia_link,alias.png,30,1\n",
                                 encoding="utf-8")
    r = run("db", "import", d, "--db", db)
    assert r.exit_code == 0, r.output


# -- masks ---------------------------------------------------------------------------------------------------------
def test_a_mask_is_black_and_white(tmp_path: Path) -> None:
    import cv2

    m = np.zeros((50, 80), np.uint8)
    m[10:40, 10:70] = 255
    m[10, 10:70] = 128  # an anti-aliased edge: 60 of 4000 pixels grey
    ok, buf = cv2.imencode(".png", m)
    assert decode_mask_png(buf.tobytes()).sum() == 30 * 60
    photo = np.random.default_rng(0).integers(0, 256, (50, 80), dtype=np.uint8)
    ok, buf = cv2.imencode(".png", photo)
    with pytest.raises(BadInput, match="grey levels"):
        decode_mask_png(buf.tobytes())
    colour = np.zeros((50, 80, 3), np.uint8)
    colour[..., 2] = np.arange(80, dtype=np.uint8)[None, :] * 3
    ok, buf = cv2.imencode(".png", colour)
    with pytest.raises(BadInput, match="colour"):
        decode_mask_png(buf.tobytes())
    ok, buf = cv2.imencode(".jpg", m)
    with pytest.raises(BadInput, match="not a PNG"):
        decode_mask_png(buf.tobytes())


# -- sizes ---------------------------------------------------------------------------------------------------------
def test_a_refused_grid_names_a_resolution_that_fits() -> None:
    with pytest.raises(BadInput) as e:
        check_grid(370, 290, 0.05, "the tray grid", "--resolution")
    res = float(re.search(r"--resolution ([0-9.]+) or coarser", str(e.value)).group(1))  # type: ignore[union-attr]
    check_grid(370, 290, res, "the tray grid", "--resolution")
    assert (370 / res) * (290 / res) <= MAX_GRID_CELLS < (370 / (res * 0.97)) * (290 / (res * 0.97))


def test_a_refused_plan_names_settings_that_fit(monkeypatch: pytest.MonkeyPatch) -> None:
    from traypack.pack import HSR

    fps = [Footprint(f"o{i}", rect_mask(40 + i, 30), 1.0, 20.0) for i in range(10)]
    monkeypatch.setenv("TRAYPACK_MAX_MEMORY_GB", "0.5")
    with pytest.raises(BadInput) as e:
        check_plan_request(370, 290, 0.5, fps, 96, 2.0, HSR)
    msg = str(e.value)
    res = float(re.search(r"--resolution ([0-9.]+)", msg).group(1))  # type: ignore[union-attr]
    rot = int(re.search(r"--rotations (\d+)", msg).group(1))  # type: ignore[union-attr]
    check_plan_request(370, 290, res, fps, 96, 2.0, HSR)
    check_plan_request(370, 290, 0.5, fps, rot, 2.0, HSR)
    monkeypatch.setenv("TRAYPACK_MAX_MEMORY_GB", "64")
    check_plan_request(370, 290, 0.5, fps, 96, 2.0, HSR)  # the limit is the user's to raise


def test_pack_refuses_a_huge_tray_at_once(tmp_path: Path, db: Path) -> None:
    import time

    t0 = time.perf_counter()
    line = refused(run("pack", "--db", db, "box_a", "--tray", "9000x9000", "--out", tmp_path / "p.json"), "--resolution")
    assert time.perf_counter() - t0 < 10, line
    assert not (tmp_path / "p.json").exists()


# -- damaged DBs ---------------------------------------------------------------------------------------------------
def test_a_damaged_db_is_reported_and_never_written(tmp_path: Path, db: Path) -> None:
    conn = sqlite3.connect(db)
    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    conn.close()
    raw = bytearray(db.read_bytes())
    page = int.from_bytes(raw[16:18], "big")
    raw[page * 1 + 8: page * 2] = bytes(np.random.default_rng(1).integers(0, 256, page - 8, dtype=np.uint8))
    db.write_bytes(bytes(raw))
    mask = write_mask_png(tmp_path / "m.png", rect_mask(20, 10))
    for args in (["db", "list"], ["db", "init"], ["db", "add", "new_one", "--mask", mask, "--mm-per-px", "1",
                                                   "--height-mm", "10"], ["db", "rm", "box_a"], ["pack", "box_a"]):
        refused(run(*args, "--db", db), "damaged")
        assert db.read_bytes() == bytes(raw), args


def test_a_damaged_mask_names_its_object(tmp_path: Path, db: Path) -> None:
    conn = sqlite3.connect(db)
    png = conn.execute("SELECT mask_png FROM objects WHERE name = 'box_b'").fetchone()[0]
    conn.execute("UPDATE objects SET mask_png = ? WHERE name = 'box_b'", (bytes(png[:-1]) + b"\x00",))
    conn.commit()
    conn.close()
    refused(run("db", "list", "--db", db), "box_b", "damaged")
    refused(run("pack", "box_b", "--db", db, "--out", tmp_path / "p.json"), "box_b", "damaged")
    assert run("pack", "box_a", "--db", db, "--time-budget", "0", "--out", tmp_path / "p.json").exit_code == 0


def test_an_empty_file_is_a_db_only_for_commands_that_make_one(tmp_path: Path) -> None:
    p = tmp_path / "empty.sqlite"
    p.write_bytes(b"")
    refused(run("db", "list", "--db", p), "empty file", "db init")
    refused(run("pack", "x", "--db", p, "--out", tmp_path / "p.json"), "empty file")
    assert p.read_bytes() == b""
    assert run("db", "init", "--db", p).exit_code == 0
    with MaskDB.open(p) as m:
        assert len(m) == 0


def test_a_db_created_by_a_failing_block_is_removed(tmp_path: Path) -> None:
    p = tmp_path / "new.sqlite"
    with pytest.raises(BadInput):
        with MaskDB.create(p) as m:
            m.add(Footprint("bad name", rect_mask(10, 10), 1.0, 10.0))
    assert not p.exists() and not list(tmp_path.iterdir())


# -- outputs -------------------------------------------------------------------------------------------------------
def test_outputs_are_all_or_none(tmp_path: Path) -> None:
    a = tmp_path / "a.json"
    a.write_text("old")
    out = Outputs()
    out.add(a, "new")
    out.add(tmp_path / "gone" / "b.png", b"png")
    with pytest.raises(BadInput):
        out.commit()
    assert a.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]
    out = Outputs()
    out.add(a, "new")
    out.add_folder(tmp_path / "rep", {"report.html": "<html>", "x.png": b"1"})
    assert out.commit() == [a, tmp_path / "rep" / "report.html", tmp_path / "rep" / "x.png"]
    assert a.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "rep"]


def test_a_bad_second_output_writes_nothing(tmp_path: Path, db: Path) -> None:
    (tmp_path / "dir.png").mkdir()
    before = tree(tmp_path)
    refused(run("pack", "box_a", "--db", db, "--out", tmp_path / "p.json", "--png", tmp_path / "dir.png"), "--png")
    refused(run("pack", "box_a", "--db", db, "--out", tmp_path / "p.json", "--png", tmp_path / "p.json"), "same file")
    assert tree(tmp_path) == before


# -- the command line ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args,words", [(["pack", "--rotations", "abc"], ["--rotations"]),
                                        (["pack", "--gap-mm", "nan"], ["--gap-mm", "finite"]),
                                        (["db", "add"], ["Missing"]), (["nope"], ["No such command"]),
                                        (["db", "list", "--bogus"], ["--bogus"]),
                                        (["pack", "--margin-mm", "inf"], ["--margin-mm", "finite"])])
def test_usage_errors_are_one_line(args: list[str], words: list[str]) -> None:
    refused(run(*args), *words)
