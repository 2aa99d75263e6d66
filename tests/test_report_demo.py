"""`traypack demo`: the main job end to end on shipped data, inside its output folder only."""

from __future__ import annotations

import json
import time
from pathlib import Path

from typer.testing import CliRunner

from cli.main import app

runner = CliRunner()


def test_demo_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    t0 = time.perf_counter()
    r = runner.invoke(app, ["demo", "--out", str(out)])
    wall = time.perf_counter() - t0
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]  # nothing outside --out
    page = out / "report" / "report.html"
    assert page.is_file() and f"report: {page}" in r.output
    html = page.read_text(encoding="utf-8")
    for needle in ("Experiment I", "Experiment II", "Robot poses", "Robustness", "Feedback", "data:image/png;base64,"):
        assert needle in html, needle
    for f in ("plan.json", "plan.png", "plan_first-fit.json", "plan_fixed-slots.json", "poses.json", "demo.sqlite",
              "tray/photo.png", "tray/camera.yml", "tray/tray.yml", "report/figure6.png", "report/compare.png"):
        assert (out / f).is_file(), f
    rep = json.loads((out / "report" / "report.json").read_text())
    rows = {row["strategy"]: row for row in rep["compare"]["rows"]}
    assert rows["compact"]["stored"] == 7
    assert len(rep["actual"]["objects"]) == 7 and not rep["actual"]["not_found"]
    if "collect stage unavailable" not in r.output:
        assert (out / "photos" / "manifest.csv").is_file()
        assert "collected 7 footprints" in r.output
    print(f"demo wall time {wall:.1f} s")
    assert wall < 90


def test_demo_refuses_a_foreign_folder(tmp_path: Path) -> None:
    (tmp_path / "mine.txt").write_text("keep me")
    r = runner.invoke(app, ["demo", "--out", str(tmp_path)])
    assert r.exit_code == 2
    assert (tmp_path / "mine.txt").read_text() == "keep me"
