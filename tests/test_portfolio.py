"""The portfolio: several seeds in worker processes, the best plan wins, and it is exactly that seed's plan."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import disc_mask, rect_mask
from traypack.db import MaskDB
from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack import PackSettings, Tray
from traypack.pack.optimise import optimise
from traypack.pack.portfolio import optimise_portfolio, plan_key
from traypack.pack.validate import check_plan
from traypack.plan import Plan


def _fps() -> list[Footprint]:
    fps = [Footprint(f"b{i}", rect_mask(20 + 7 * i, 14 + 5 * i), 1.0, 10.0 + i) for i in range(4)]
    return fps + [Footprint("disc", disc_mask(30), 1.0, 5.0), Footprint("d2", disc_mask(22), 1.0, 6.0)]


def _poses(plan: Plan) -> list[tuple]:
    return [(p.name, p.placed, p.x_mm, p.y_mm, p.yaw_deg) for p in plan.placements]


def test_the_best_seed_wins_and_its_plan_is_that_seeds_own() -> None:
    fps, tray = _fps(), Tray(200.0, 90.0)
    s = PackSettings(hand=None, rotations=8, gap_mm=1.0)
    best = optimise_portfolio(fps, tray, s, time_budget_s=0.2, seed=4, workers=3, wall_cap_s=math.inf)
    alone = {sd: optimise(fps, tray, s, time_budget_s=0.2, seed=sd, wall_cap_s=math.inf) for sd in (4, 5, 6)}
    assert len({alone[sd].metrics["used_length_mm"] for sd in alone}) > 1  # the seeds end differently here
    info = best.settings["optimiser"]
    assert info["portfolio"]["seeds"] == [4, 5, 6]
    # each worker's figure is what that seed gives alone in this process
    assert info["portfolio"]["used_length_mm"] == [alone[sd].metrics["used_length_mm"] for sd in (4, 5, 6)]
    winner = min((4, 5, 6), key=lambda sd: plan_key(alone[sd], sd))
    assert info["seed"] == winner
    assert _poses(best) == _poses(alone[winner])
    assert best.metrics["used_length_mm"] == min(info["portfolio"]["used_length_mm"])
    assert check_plan(best, fps, tray, gap_mm=1.0).ok


def test_one_worker_and_no_search_run_in_process() -> None:
    fps, tray = _fps(), Tray(150.0, 80.0)
    s = PackSettings(hand=None, rotations=8)
    one = optimise_portfolio(fps, tray, s, time_budget_s=0.2, seed=2, workers=1, wall_cap_s=math.inf)
    assert "portfolio" not in one.settings["optimiser"]
    assert _poses(one) == _poses(optimise(fps, tray, s, time_budget_s=0.2, seed=2, wall_cap_s=math.inf))
    zero = optimise_portfolio(fps, tray, s, time_budget_s=0.0, workers=4)
    assert "optimiser" not in zero.settings
    with pytest.raises(ValueError, match="workers"):
        optimise_portfolio(fps, tray, s, workers=0)
    for bad in ({"time_budget_s": -1.0}, {"time_budget_s": math.nan}, {"wall_cap_s": 0.0}):
        with pytest.raises(BadInput):
            optimise_portfolio(fps, tray, s, workers=3, **bad)


def test_cli_workers(tmp_path) -> None:
    """`traypack pack --workers 2` as a user runs it: the plan names the winning seed, and a bad count is one line,
    exit 2, no plan written."""
    db = tmp_path / "m.sqlite"
    with MaskDB.create(db) as d:
        for fp in _fps():
            d.add(fp)
    names = [fp.name for fp in _fps()]
    exe = Path(sys.executable).with_name("traypack")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "cli.main"]
    base = [*cmd, "pack", "--db", str(db), *names, "--tray", "200x90", "--hand", "none",
            "--time-budget", "0.3", "--wall-cap", "inf"]
    out = tmp_path / "p.json"
    r = subprocess.run([*base, "--workers", "2", "--seed", "7", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    info = json.loads(out.read_text())["settings"]["optimiser"]
    assert info["portfolio"]["seeds"] == [7, 8] and info["seed"] in (7, 8)
    bad = tmp_path / "bad.json"
    r = subprocess.run([*base, "--workers", "0", "--out", str(bad)], capture_output=True, text=True)
    lines = [ln for ln in (r.stdout + r.stderr).strip().splitlines() if ln]
    assert r.returncode == 2 and len(lines) == 1 and "--workers" in lines[0], r.stdout + r.stderr
    assert not bad.exists()
