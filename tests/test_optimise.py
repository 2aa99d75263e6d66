"""The anytime optimiser: always valid (independent raster check), deterministic per seed, never worse than
the constructive plan it starts from."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import disc_mask, rect_mask
from tests.test_planner import SEVEN, footprint_sets, no_timing
from traypack.db import MaskDB
from traypack.footprint import Footprint
from traypack.pack import Hand, PackSettings, Tray, plan_objects
from traypack.pack.optimise import optimise
from traypack.pack.validate import check_plan
from traypack.plan import Plan

HAND = Hand("t", 20.0, 8.0, 80.0)


def key(plan: Plan) -> tuple[float, float]:
    m = plan.metrics
    return (m["requested"] - m["placed"], m["used_length_mm"])


def strip(plan: Plan) -> str:
    plan.settings.pop("optimiser", None)
    return no_timing(plan)


@given(
    fps=footprint_sets(),
    length=st.integers(60, 160), width=st.integers(50, 120),
    res=st.sampled_from([1.0, 2.0]), margin=st.sampled_from([0.0, 3.0]),
    gap=st.sampled_from([0.0, 2.0]), rotations=st.sampled_from([1, 4, 12]),
    hand=st.sampled_from([None, HAND]), preoccupied=st.booleans(), seed=st.integers(0, 3),
)
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_optimised_plans_are_valid_and_never_worse(fps, length, width, res, margin, gap, rotations, hand,
                                                   preoccupied, seed):
    tray = Tray(float(length), float(width), res, margin)
    if preoccupied:
        occ = np.zeros(tray.shape, bool)
        occ[: tray.shape[0] // 3, : tray.shape[1] // 4] = True
        occ[-3:, -tray.shape[1] // 3 :] = True
        tray = Tray(float(length), float(width), res, margin, occupied=occ)
    s = PackSettings(gap_mm=gap, rotations=rotations, hand=hand)
    start = plan_objects(fps, tray, s)
    plan = optimise(fps, tray, s, time_budget_s=0.05, seed=seed, wall_cap_s=math.inf)
    v = check_plan(plan, fps, tray, hand=hand, gap_mm=gap)
    assert v.ok, v.problems
    assert key(plan) <= key(start)
    if key(plan) == key(start):
        a = plan.metrics["largest_free_rect_mm"]
        b = start.metrics["largest_free_rect_mm"]
        assert a[0] * a[1] >= b[0] * b[1] - 1e-9
    steps = [p.step for p in plan.placed]
    assert steps == list(range(len(steps)))
    heights = [p.height_mm for p in plan.placed]
    assert heights == sorted(heights)  # still executed lowest first


def test_deterministic_per_seed_and_zero_budget_is_constructive() -> None:
    fps = [Footprint(f"b{i}", rect_mask(30 + 7 * i, 22 + 3 * i), 1.0, 10.0 + i) for i in range(5)]
    fps.append(Footprint("disc", disc_mask(36), 1.0, 5.0))
    tray = Tray(200.0, 90.0)
    s = PackSettings(hand=HAND, rotations=8)
    a = optimise(fps, tray, s, time_budget_s=0.3, seed=3, wall_cap_s=math.inf)
    b = optimise(fps, tray, s, time_budget_s=0.3, seed=3, wall_cap_s=math.inf)
    assert a.settings["optimiser"]["moves"] > 0
    assert a.settings["optimiser"] == b.settings["optimiser"]
    assert strip(a) == strip(b)
    zero = optimise(fps, tray, s, time_budget_s=0.0, seed=3)
    assert no_timing(zero) == no_timing(plan_objects(fps, tray, s))


def test_improves_the_seven_ycb_objects(ycb_db) -> None:
    """On the foundation issue's 7 objects (--hand none) a short search already shortens the plan."""
    with MaskDB.open(ycb_db) as db:
        fps = db.footprints(SEVEN)
    s = PackSettings(hand=None)
    start = plan_objects(fps, Tray(), s)
    plan = optimise(fps, Tray(), s, time_budget_s=1.5, seed=0, wall_cap_s=math.inf)
    assert check_plan(plan, fps, Tray(), gap_mm=2.0).ok
    assert plan.metrics["placed"] == 7
    assert plan.metrics["used_length_mm"] <= start.metrics["used_length_mm"]


def test_bad_budget_is_bad_input() -> None:
    import pytest

    from traypack.errors import BadInput

    with pytest.raises(BadInput, match="time-budget"):
        optimise([Footprint("b", rect_mask(10, 10), 1.0, 1.0)], Tray(), PackSettings(), time_budget_s=-1)


def test_cli_options(tmp_path) -> None:
    """--time-budget/--seed/--engine: deterministic per seed, 0 = constructive, bad values are one-line errors."""
    from typer.testing import CliRunner

    from cli.main import app
    from traypack.plan import read_plan

    db = tmp_path / "m.sqlite"
    with MaskDB.create(db) as d:
        for i in range(4):
            d.add(Footprint(f"b{i}", rect_mask(40 + 9 * i, 30 + 4 * i), 1.0, 10.0 + i))
    names = [f"b{i}" for i in range(4)]
    runner = CliRunner()

    def pack(*extra: str, out: str = "p.json"):
        return runner.invoke(app, ["pack", "--db", str(db), *names, "--tray", "160x100", "--out", str(tmp_path / out), *extra])

    assert pack("--time-budget", "0.2", "--seed", "5", "--wall-cap", "inf", out="a.json").exit_code in (0, 1)
    assert pack("--time-budget", "0.2", "--seed", "5", "--wall-cap", "inf", out="b.json").exit_code in (0, 1)
    a, b = read_plan(tmp_path / "a.json"), read_plan(tmp_path / "b.json")
    assert [(p.x_mm, p.y_mm, p.yaw_deg) for p in a.placements] == [(p.x_mm, p.y_mm, p.yaw_deg) for p in b.placements]
    assert a.settings["optimiser"]["seed"] == 5
    assert pack("--time-budget", "0", out="c.json").exit_code in (0, 1)
    assert "optimiser" not in read_plan(tmp_path / "c.json").settings
    for args, needle in ((["--time-budget", "-1"], "time-budget"), (["--engine", "magic"], "unknown engine"),
                         (["--wall-cap", "0"], "wall-cap"), (["--wall-cap", "nan"], "wall-cap")):
        r = pack(*args, out="bad.json")
        lines = [ln for ln in r.output.strip().splitlines() if ln]
        assert r.exit_code == 2 and len(lines) == 1 and needle in lines[0], r.output
        assert not (tmp_path / "bad.json").exists()


def test_long_side_along_x_family() -> None:
    """The order search's second decoder keeps, per object, only the yaws that lay it long side along x."""
    from traypack.pack.kernels import build_kernels
    from traypack.pack.raster import yaws
    from traypack.pack.search.order_search import long_side_along_x

    tray = Tray(300.0, 200.0)
    box = Footprint("box", rect_mask(20, 70), 1.0, 10.0)  # long side along the mask's rows (y) at yaw 0
    el = rect_mask(30, 60)
    el[:30, :15] = False  # an L: not symmetric under a half turn
    ell = Footprint("ell", el, 1.0, 10.0)
    objs = [build_kernels(fp, tray, PackSettings(hand=None, rotations=24), yaws(24)) for fp in (box, ell)]
    fam = long_side_along_x(objs)
    for o, f in zip(objs, fam):
        assert f.kernels and all(k in o.kernels for k in f.kernels)
        for k in f.kernels:
            c0, c1, r0, r1 = k.bbox
            assert c1 - c0 > r1 - r0  # long side along x
            assert min(abs(k.yaw_deg - 90.0), abs(k.yaw_deg - 270.0)) < 1e-6  # the 70 mm side turned onto x
    assert len(fam[1].kernels) == 2  # the L keeps both half-turn yaws


def test_tiny_tray() -> None:
    """A tray one cell wide (its planner's coarse bound grid is a single row): the optimiser still returns a valid
    plan no worse than the constructive one."""
    fps = [Footprint("a", rect_mask(1, 6), 1.0, 1.0), Footprint("b", rect_mask(1, 4), 1.0, 2.0)]
    tray = Tray(30.0, 1.5)
    s = PackSettings(hand=None, gap_mm=0.0, rotations=2)
    plan = optimise(fps, tray, s, time_budget_s=0.05, seed=0, wall_cap_s=math.inf)
    assert check_plan(plan, fps, tray, gap_mm=0.0).ok
    assert key(plan) <= key(plan_objects(fps, tray, s))
