"""The HTML report: self-contained, opens in headless Chromium with its images; experiment I golden."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.conftest import GOLDEN
from tests.report_scenes import DEMO7, assert_image_close, catalog_db, footprints
from traypack.pack import PackSettings, Tray
from traypack.report.build import Report
from traypack.report.compare import compare, side_by_side

GOLD = GOLDEN / "report"
CHROMIUM = next((p for p in (shutil.which("chromium"), shutil.which("chromium-browser"), shutil.which("google-chrome")) if p), None)


@pytest.fixture(scope="module")
def comp_fps(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    fps = footprints(catalog_db(tmp_path_factory.mktemp("cat")))
    return compare(fps, Tray(), PackSettings()), {f.name: f for f in fps}


def test_experiment_one_golden(comp_fps, regen_golden: bool) -> None:  # type: ignore[no-untyped-def]
    comp, fps = comp_fps
    rows = [{k: v for k, v in r.items() if k != "time_ms"} for r in comp.table()]
    path = GOLD / "compare_demo7.json"
    if regen_golden:
        path.write_text(json.dumps({"objects": DEMO7, "rows": rows}, indent=2) + "\n")
    want = json.loads(path.read_text())["rows"]
    assert [r["method"] for r in rows] == [r["method"] for r in want]
    for g, w in zip(rows, want, strict=True):
        for k in ("stored", "requested", "collisions", "falls", "unplaced_other"):
            assert g[k] == w[k], (g["method"], k)
        for k in ("remaining_usable_ratio", "fill_ratio"):
            assert g[k] == pytest.approx(w[k], abs=0.01), (g["method"], k)
        assert g["used_length_mm"] == pytest.approx(w["used_length_mm"], abs=5)
    by = {r["strategy"]: r for r in rows}
    assert by["compact"]["stored"] == 7 and by["compact"]["collisions"] == 0
    assert by["fixed-slots"]["stored"] == 6 and by["fixed-slots"]["collisions"] + by["fixed-slots"]["falls"] == 1
    assert by["compact"]["remaining_usable_ratio"] > by["first-fit"]["remaining_usable_ratio"] > by["fixed-slots"]["remaining_usable_ratio"]
    assert_image_close(side_by_side(comp, fps), GOLD / "compare_demo7.png", regen_golden)


def _report(comp, fps, out: Path) -> Path:  # type: ignore[no-untyped-def]
    rep = Report("traypack report test", fps, subtitle="seven objects")
    rep.add_comparison(comp)
    for label, p in comp.plans.items():
        rep.add_plan(label, p)
    rep.write(out)
    return out / "report.html"


def test_html_is_self_contained(comp_fps, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    comp, fps = comp_fps
    page = _report(comp, fps, tmp_path / "rep").read_text(encoding="utf-8")
    srcs = re.findall(r'src="([^"]*)"', page)
    assert len(srcs) == 4 and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "http://" not in page and "https://" not in page and "<script" not in page
    for needle in ("objects stored", "remaining usable space", "largest free rectangle", "fill ratio", "timing",
                   "collision", "not placed"):
        assert needle in page.lower(), needle
    data = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert data["compare"]["rows"][0]["stored"] == 7
    assert (tmp_path / "rep" / "compare.png").is_file()


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian: apt-get install -y chromium); "
                                             "the headless-browser check of the HTML report is skipped")
def test_html_renders_in_headless_chromium(comp_fps, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    comp, fps = comp_fps
    page = _report(comp, fps, tmp_path / "rep")
    shot = tmp_path / "shot.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1400,1400", f"--screenshot={shot}",
           page.resolve().as_uri()]
    subprocess.run(cmd, capture_output=True, timeout=60, check=False)
    assert shot.is_file(), "chromium wrote no screenshot"
    img = cv2.cvtColor(cv2.imread(str(shot)), cv2.COLOR_BGR2RGB).astype(np.int16)
    # the tray floor colour of the plan pictures (236, 232, 222) appears only if the embedded images rendered
    floor = (np.abs(img - np.array([236, 232, 222])).max(axis=2) <= 3).mean()
    assert floor > 0.05, f"only {floor:.1%} of the screenshot shows plan pictures"
    # and the footprints' colours are there too (the first palette colour, lightened as render_plan fills)
    fill = np.array([31, 119, 180]) * 0.55 + 255 * 0.45
    assert (np.abs(img - fill.astype(int)).max(axis=2) <= 4).sum() > 500
