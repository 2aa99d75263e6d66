"""The shipped catalog (data/catalog): drawn from data/ycb_dimensions.csv, deterministic, importable, and close
enough to the real YCB scans (../shared/ycb/masks, when present) to stand in for them."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from traypack.catalog import (
    BORDER_PX, DEFAULT_CATALOG_DIR, DEFAULT_DIMS_CSV, SEGMENTER, SOURCE_PATH, build_catalog, draw_mask,
    read_dimensions,
)
from traypack.catalog import main as catalog_main
from traypack.db import MaskDB
from traypack.errors import BadInput
from traypack.footprint import crop_mask, decode_mask_png

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
REAL_MASKS = SHARED / "ycb" / "masks"
needs_shared = pytest.mark.skipif(
    not (REAL_MASKS / "index.csv").is_file(),
    reason=f"real YCB masks not available ({REAL_MASKS} missing): the drawn-vs-real checks need ../shared",
)

# Measured with bench/catalog_vs_real.py on the 28 objects in both (drawn/real area): worst -37%
# (019_pitcher_base: the published 108 mm body diameter is smaller than the scanned body, about 131 mm),
# then -27% (025_mug, 80 mm published vs about 92 mm scanned), -25% (006_mustard_bottle), -24% (004_sugar_box);
# mean |diff| 11.0%, median ratio 0.93. The published dimensions mostly understate the bulging scans.
AREA_TOLERANCE = 0.40  # per object: |drawn - real| / real
MEAN_AREA_TOLERANCE = 0.15  # over all objects: mean |drawn - real| / real

# Objects whose drawn bbox exceeds the table's size_x (the table leaves these appendages out).
EXTRA_X = {"mug", "pitcher"}


@pytest.fixture(scope="module")
def dims():
    return read_dimensions(DEFAULT_DIMS_CSV)


@pytest.fixture(scope="module")
def drawn(dims):
    """ycb_id -> drawn mask, drawn once for the module (drawing all 28 takes a few seconds)."""
    return {d.ycb_id: draw_mask(d) for d in dims}


def _generated(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.suffix in (".png", ".csv")}


def test_regenerating_gives_the_shipped_catalog_byte_for_byte(tmp_path: Path, capsys, dims) -> None:
    # through the module entry point, ``python -m traypack.catalog DIR``
    assert catalog_main([str(tmp_path / "cat")]) == 0
    assert f"wrote {len(dims)} footprints" in capsys.readouterr().out
    fresh, shipped = _generated(tmp_path / "cat"), _generated(DEFAULT_CATALOG_DIR)
    assert sorted(fresh) == sorted(shipped), "data/catalog has stale or missing files: run python -m traypack.catalog"
    assert sorted(fresh) == sorted([f"{d.ycb_id}.png" for d in dims] + ["index.csv"])
    for fname, data in shipped.items():
        if fname.endswith(".png"):  # pixels first, so a zlib difference would read as such
            assert np.array_equal(decode_mask_png(fresh[fname]), decode_mask_png(data)), f"{fname}: pixels differ"
        assert fresh[fname] == data, f"{fname} differs from data/catalog: run python -m traypack.catalog data/catalog"


def test_build_catalog_returns_the_names_it_wrote(tmp_path: Path, dims) -> None:
    small = tmp_path / "dims.csv"
    small.write_text(
        "# two rows\nycb_id,name,shape_model,size_x_mm,size_y_mm,height_mm,note\n"
        "a_can,A can,disc,20,20,30,\nb_box,B box,rounded_box,30,10,5,\n", encoding="utf-8")
    assert build_catalog(tmp_path / "c", small) == ["a_can", "b_box"]
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["a_can.png", "b_box.png", "index.csv"]
    again = tmp_path / "c2"
    build_catalog(again, small)
    assert _generated(tmp_path / "c") == _generated(again)


def test_db_import_reads_every_object(tmp_path: Path, dims) -> None:
    db_path = tmp_path / "tmp.sqlite"
    res = CliRunner().invoke(app, ["db", "import", str(DEFAULT_CATALOG_DIR), "--db", str(db_path)])
    assert res.exit_code == 0, res.output
    with MaskDB.open(db_path) as db:
        assert sorted(db.names()) == sorted(d.ycb_id for d in dims)
        for d in dims:
            r = db.row(d.ycb_id)
            assert r.ycb_id == d.ycb_id
            assert r.height_mm == d.height_mm
            assert r.mm_per_px == 1.0
            assert r.source_path == SOURCE_PATH and r.segmenter == SEGMENTER
            assert r.segmenter_settings["shape_model"] == d.shape_model


def test_index_and_masks_follow_the_folder_format(dims, drawn) -> None:
    with (DEFAULT_CATALOG_DIR / "index.csv").open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert [r["name"] for r in rows] == [d.ycb_id for d in dims]
    for r in rows:
        data = (DEFAULT_CATALOG_DIR / r["mask_file"]).read_bytes()
        assert set(np.unique(decode_mask_png(data).astype(np.uint8) * 255)) <= {0, 255}
        mask = decode_mask_png(data)
        assert np.array_equal(crop_mask(mask, BORDER_PX), mask), f"{r['name']}: not tight bbox + 2 px border"
        assert np.array_equal(mask, drawn[r["name"]]), f"{r['name']}: shipped PNG is not today's drawing"


def test_drawn_bbox_matches_the_table(dims, drawn) -> None:
    for d in dims:
        m = drawn[d.ycb_id]
        h, w = m.shape[0] - 2 * BORDER_PX, m.shape[1] - 2 * BORDER_PX
        assert abs(h - d.size_y_mm) <= 1.0, (d.ycb_id, h, d.size_y_mm)
        if d.shape_model in EXTRA_X:
            assert w > d.size_x_mm + 5, (d.ycb_id, w)  # handle (and spout) drawn beyond the body
        else:
            assert abs(w - d.size_x_mm) <= 1.0, (d.ycb_id, w, d.size_x_mm)


def test_discs_and_boxes_have_the_expected_area(drawn) -> None:
    assert drawn["036_wood_block"].sum() == 85 * 85
    can = drawn["002_master_chef_can"].sum()
    assert abs(can - np.pi * 51**2) / (np.pi * 51**2) < 0.005


def test_bad_tables_are_refused(tmp_path: Path) -> None:
    bad = tmp_path / "dims.csv"
    bad.write_text("ycb_id,name,shape_model,size_x_mm,size_y_mm,height_mm,note\nx,X,blob,1,1,1,\n")
    with pytest.raises(BadInput, match="shape_model"):
        read_dimensions(bad)
    bad.write_text("ycb_id,name,shape_model,size_x_mm,size_y_mm,height_mm,note\nx,X,disc,,1,1,\n")
    with pytest.raises(BadInput, match="size_x_mm"):
        read_dimensions(bad)


@needs_shared
def test_table_covers_the_published_objects(dims) -> None:
    with (SHARED / "ycb" / "objects.csv").open(newline="", encoding="utf-8") as f:
        published = {r["ycb_id"]: r for r in csv.DictReader(f)}
    ours = {d.ycb_id for d in dims}
    assert ours <= set(published)
    # left out: the objects without published dimensions
    assert set(published) - ours == {k for k, r in published.items() if not r["size_x_mm"]} == {"052_extra_large_clamp"}


@needs_shared
def test_drawn_area_is_close_to_the_real_scan(dims, drawn) -> None:
    sys.path.insert(0, str(ROOT / "bench"))
    from catalog_vs_real import compare

    rows = compare(SHARED, drawn_masks=drawn)
    assert len(rows) == len(dims)
    devs = {}
    for r in rows:
        print(f"{r['ycb_id']:22} drawn {r['drawn_area']:6d} real {r['real_area']:6d} ratio {r['ratio']:.2f}")
        devs[r["ycb_id"]] = abs(r["ratio"] - 1)
    bad = {k: round(v, 3) for k, v in devs.items() if v > AREA_TOLERANCE}
    assert not bad, f"drawn area off by more than {AREA_TOLERANCE:.0%}: {bad}"
    assert np.mean(list(devs.values())) <= MEAN_AREA_TOLERANCE
