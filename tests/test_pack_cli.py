"""`traypack pack` as a user runs it: exit codes, outputs, bad input, golden plans."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.conftest import GOLDEN, REPO, db_fingerprint, rect_mask
from traypack.db import MaskDB, import_folder
from traypack.plan import read_plan

runner = CliRunner()
DEMO = (REPO / "data" / "demo_objects.txt").read_text().split()
DEMO = [n for n in DEMO if not n.startswith("#") and "_" in n and n[:3].isdigit()]


@pytest.fixture(scope="module")
def catalog_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("cat") / "catalog.sqlite"
    with MaskDB.create(p) as db:
        import_folder(db, REPO / "data" / "catalog")
    return p


def run(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def _strip(d: dict) -> dict:
    d = dict(d)
    d.pop("timing_ms", None)
    return d


@pytest.mark.parametrize("strategy", ["compact", "first-fit", "fixed-slots", "bottom-left"])
def test_golden_plans(strategy: str, catalog_db: Path, tmp_path: Path, regen_golden: bool) -> None:
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    r = run("pack", "--db", catalog_db, "--objects-file", REPO / "data" / "demo_objects.txt",
            "--strategy", strategy, "--out", out, "--png", png, "--wall-cap", "inf")
    assert r.exit_code in (0, 1), r.output
    got = json.loads(out.read_text())
    gj, gp = GOLDEN / "pack" / f"plan_{strategy}.json", GOLDEN / "pack" / f"plan_{strategy}.png"
    if regen_golden:
        (GOLDEN / "pack").mkdir(parents=True, exist_ok=True)
        gj.write_text(json.dumps(_strip(got), indent=2) + "\n")
        gp.write_bytes(png.read_bytes())
        pytest.skip("golden files regenerated")
    if not gj.exists():
        pytest.fail(f"missing golden {gj}: run pytest --regen-golden once and commit tests/golden/")
    assert _strip(got) == json.loads(gj.read_text())
    a = cv2.imread(str(png)).astype(np.int16)
    b = cv2.imread(str(gp)).astype(np.int16)
    assert a.shape == b.shape
    diff = np.abs(a - b)
    assert diff.mean() < 0.5 and (diff.max(axis=2) > 40).mean() < 0.002  # small tolerance for text rendering


def test_exit_codes_and_unplaced_reasons(tmp_path: Path) -> None:
    db = tmp_path / "m.sqlite"
    with MaskDB.create(db) as d:
        from traypack.footprint import Footprint
        d.add(Footprint("small", rect_mask(50, 40), 1.0, 20.0))
        d.add(Footprint("giant", rect_mask(400, 300), 1.0, 20.0))
        d.add(Footprint("wide", rect_mask(200, 150), 1.0, 20.0))
    out = tmp_path / "p.json"
    r = run("pack", "--db", db, "small", "--out", out)
    assert r.exit_code == 0, r.output
    r = run("pack", "--db", db, "small", "giant", "wide", "--out", out, "--png", tmp_path / "p.png")
    assert r.exit_code == 1, r.output
    plan = read_plan(out)
    reasons = {p.name: p.reason for p in plan.unplaced}
    assert "larger than the tray" in reasons["giant"] and "maximum opening" in reasons["wide"]
    assert (tmp_path / "p.png").stat().st_size > 1000
    r = run("pack", "--db", db, "wide", "--hand", "none", "--out", out)
    assert r.exit_code == 0, r.output


def test_bad_input(tmp_path: Path) -> None:
    db = tmp_path / "m.sqlite"
    with MaskDB.create(db) as d:
        from traypack.footprint import Footprint
        d.add(Footprint("small", rect_mask(50, 40), 1.0, 20.0))
    before = db_fingerprint(db)
    out = tmp_path / "p.json"
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"\x00" * 4096)
    cases = [
        (["--db", db, "nosuch"], "unknown object 'nosuch'"),
        (["--db", tmp_path / "missing.sqlite", "small"], "no mask DB"),
        (["--db", junk, "small"], "not a readable mask DB"),
        (["--db", db, "small", "--tray", "370"], "LENGTHxWIDTH"),
        (["--db", db, "small", "--tray", "0x290"], "positive"),
        (["--db", db, "small", "--gap-mm", "-1"], "gap"),
        (["--db", db, "small", "--rotations", "0"], "rotations"),
        (["--db", db, "small", "--strategy", "magic"], "unknown strategy"),
        (["--db", db, "small", "--hand", "robotic"], "unknown hand"),
        (["--db", db, "small", "--resolution", "-1"], "--resolution"),
        (["--db", db], "no objects"),
        (["--db", db, "--objects-file", tmp_path / "none.txt"], "no objects file"),
        (["--db", db, "small", "--tray-mask", tmp_path / "none.png"], "tray mask"),
    ]
    for args, needle in cases:
        r = run("pack", *args, "--out", out)
        lines = [ln for ln in r.output.strip().splitlines() if ln]
        assert r.exit_code == 2, (args, r.output)
        assert len(lines) == 1 and needle in lines[0], (args, r.output)
        assert not out.exists(), args
    assert db_fingerprint(db) == before


def test_library_api_matches_cli(catalog_db: Path, tmp_path: Path) -> None:
    """Robot code: load footprints, plan, write/read plans with plain calls; same plan as the CLI."""
    from traypack.pack import PackSettings, Tray
    from traypack.pack.optimise import DEFAULT_TIME_BUDGET_S, optimise
    from traypack.plan import write_plan

    with MaskDB.open(catalog_db) as db:
        fps = db.footprints(DEMO)
    # the CLI's default: the constructive plan improved by the anytime optimiser (deterministic per seed)
    # (no wall-clock cap on either side: a loaded machine must not stop one of them early)
    plan = optimise(fps, Tray(), PackSettings(), DEFAULT_TIME_BUDGET_S, seed=0, wall_cap_s=math.inf)
    write_plan(plan, tmp_path / "lib.json")
    run("pack", "--db", catalog_db, *DEMO, "--out", tmp_path / "cli.json", "--wall-cap", "inf")
    a, b = read_plan(tmp_path / "lib.json"), read_plan(tmp_path / "cli.json")
    assert [(p.name, p.x_mm, p.y_mm, p.yaw_deg) for p in a.placements] == [(p.name, p.x_mm, p.y_mm, p.yaw_deg) for p in b.placements]


def test_console_script_subprocess(catalog_db: Path, tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("traypack")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "cli.main"]
    r = subprocess.run(cmd + ["pack", "--db", str(catalog_db), "025_mug", "061_foam_brick", "--out",
                              str(tmp_path / "p.json")], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert read_plan(tmp_path / "p.json").metrics["placed"] == 2


def test_tray_mask_and_occupied_images(catalog_db: Path, tmp_path: Path) -> None:
    floor = np.full((290, 370), 255, np.uint8)
    floor[:, 180:190] = 0  # a divider across the tray
    cv2.imwrite(str(tmp_path / "floor.png"), floor)
    occ = np.zeros((290, 370), np.uint8)
    occ[:100, :100] = 255
    cv2.imwrite(str(tmp_path / "occ.png"), occ)
    out = tmp_path / "p.json"
    r = run("pack", "--db", catalog_db, *DEMO, "--tray-mask", tmp_path / "floor.png", "--occupied", tmp_path / "occ.png", "--out", out)
    assert r.exit_code in (0, 1), r.output
    from traypack.pack.tray import Tray
    from traypack.pack.validate import check_plan
    from traypack.pack.hand import HSR
    tray = Tray(floor=floor > 0, occupied=occ > 0)
    with MaskDB.open(catalog_db) as db:
        fps = db.footprints(DEMO)
    v = check_plan(read_plan(out), fps, tray, hand=HSR, gap_mm=2.0)
    assert v.ok, v.problems


def test_pack_and_db_never_import_torch(catalog_db: Path, tmp_path: Path) -> None:
    code = (
        "import sys\n"
        "from typer.testing import CliRunner\n"
        "from cli.main import app\n"
        f"r = CliRunner().invoke(app, ['pack', '--db', {str(catalog_db)!r}, '025_mug', '--out', {str(tmp_path / 'p.json')!r}])\n"
        f"r2 = CliRunner().invoke(app, ['db', 'list', '--db', {str(catalog_db)!r}])\n"
        "assert r.exit_code == 0 and r2.exit_code == 0, (r.output, r2.output)\n"
        "bad = sorted(m for m in ('torch', 'transformers', 'torchvision', 'segment_anything') if m in sys.modules)\n"
        "print('IMPORTED:' + ','.join(bad))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert "IMPORTED:\n" in r.stdout, r.stdout
