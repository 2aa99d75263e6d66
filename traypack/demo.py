"""The main job on shipped data: build the catalog DB from data/catalog and plan the demo list.

Everything is written inside one output folder; nothing outside it is touched.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from traypack.db import MaskDB, import_folder
from traypack.errors import BadInput
from traypack.objects_file import read_objects_file
from traypack.pack import PackSettings, Tray, plan_objects
from traypack.plan import Plan, write_plan
from traypack.render import render_plan, write_png

REPO_DATA = Path(__file__).resolve().parents[1] / "data"
MARKER = ".traypack-demo"


@dataclass
class DemoResult:
    out: Path
    db: Path
    plans: dict[str, Plan] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)


def prepare_out(out: Path) -> None:
    """Create ``out``; an existing folder is reused only if an earlier demo made it (marker file)."""
    if out.exists():
        if not out.is_dir():
            raise BadInput(f"{out} exists and is not a folder", "pass a new folder with --out")
        if any(out.iterdir()) and not (out / MARKER).exists():
            raise BadInput(f"{out} is not empty and was not made by `traypack demo`", "pass a new or empty folder with --out")
        for p in out.iterdir():
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("made by traypack demo; the next demo run may empty this folder\n")


def run_demo(out: Path, data: Path = REPO_DATA) -> DemoResult:
    """Build ``out``/catalog.sqlite from ``data``/catalog and plan ``data``/demo_objects.txt into it."""
    catalog = data / "catalog"
    if not (catalog / "index.csv").is_file():
        raise BadInput(f"no shipped catalog at {catalog}", "run from a traypack clone (data/catalog is in the repository)")
    prepare_out(out)
    res = DemoResult(out=out, db=out / "catalog.sqlite")
    with MaskDB.create(res.db) as db:
        import_folder(db, catalog)
        names = read_objects_file(data / "demo_objects.txt")
        fps = db.footprints(names)
    by_name = {fp.name: fp for fp in fps}
    tray = Tray()
    plan = plan_objects(fps, tray, PackSettings())
    res.plans["default"] = plan
    write_plan(plan, out / "plan.json")
    write_png(str(out / "plan.png"), render_plan(plan, by_name))
    res.files += [res.db, out / "plan.json", out / "plan.png"]
    for strategy in ("first-fit", "fixed-slots"):
        p = plan_objects(fps, tray, PackSettings(strategy=strategy))
        res.plans[strategy] = p
        write_plan(p, out / f"plan_{strategy}.json")
        write_png(str(out / f"plan_{strategy}.png"), render_plan(p, by_name))
        res.files += [out / f"plan_{strategy}.json", out / f"plan_{strategy}.png"]
    summary = {k: v.metrics for k, v in res.plans.items()}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    res.files.append(out / "summary.json")
    return res
