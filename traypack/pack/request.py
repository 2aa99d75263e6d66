"""A planning request as `traypack pack` and the ROS node make it: which planner, and what the plan says of its
risk.

:func:`make_plan` picks the planner (the risk-aware one of :mod:`traypack.pack.safe` when a placement error is
declared for the default strategy and engine, sparrow, or the optimiser's portfolio), states the risk of every plan
made with an error declared (``metrics.risk``), and records the robot profile (``settings.robot``);
:func:`risk_warnings` says, one line each, what a user must know about that risk.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.portfolio import optimise_portfolio
from traypack.pack.risk import plan_risk
from traypack.pack.robot import RobotProfile
from traypack.pack.safe import RiskSettings, plan_with_risk
from traypack.pack.settings import PackSettings
from traypack.pack.tray import Tray
from traypack.plan import Plan

ENGINES = ("native", "sparrow")


@dataclass(frozen=True)
class PlanRequest:
    """How to plan: the planner's settings, the risk to plan for, the engine, the search's budget (s, work-counted),
    seed, worker processes and wall-clock cap (s; None: the optimiser's default), and the robot profile (or None)."""

    settings: PackSettings
    risk: RiskSettings
    engine: str = "native"
    time_budget_s: float = 1.0
    seed: int = 0
    workers: int = 1
    wall_cap_s: float | None = None
    robot: RobotProfile | None = None

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise BadInput(f"unknown engine {self.engine!r}", "pass --engine native or --engine sparrow")
        if self.engine == "sparrow" and self.settings.strategy != "compact":
            raise BadInput("--engine sparrow replaces the strategy", "drop --strategy or use --engine native")
        if self.engine == "sparrow" and self.settings.search_res_mm is not None:
            raise BadInput("--search-resolution is the native engine's search grid", "drop it, or use --engine native")
        if self.risk_aware and self.settings.search_res_mm is not None:
            raise BadInput("the risk-aware planner (a placement error declared) searches on one grid",
                           "drop --search-resolution, or plan without --placement-sigma-mm")

    @property
    def risk_aware(self) -> bool:
        """True when the plan is the risk-aware one: an error declared, the default strategy and engine."""
        return self.risk.error.declared and self.engine == "native" and self.settings.strategy == "compact"


def make_plan(footprints: Sequence[Footprint], tray: Tray, req: PlanRequest) -> Plan:
    """The plan of ``footprints`` on ``tray`` for ``req`` (see the module docstring)."""
    if req.risk_aware:
        plan = plan_with_risk(footprints, tray, req.settings, req.risk, time_budget_s=req.time_budget_s,
                              seed=req.seed, wall_cap_s=req.wall_cap_s, workers=req.workers)
    elif req.engine == "sparrow":
        from traypack.pack.sparrow import plan_sparrow

        budget = req.time_budget_s if req.time_budget_s > 0 else 5.0
        plan = plan_sparrow(footprints, tray, req.settings, time_budget_s=budget, seed=req.seed)
    else:
        plan = optimise_portfolio(footprints, tray, req.settings, time_budget_s=req.time_budget_s, seed=req.seed,
                                  workers=req.workers, wall_cap_s=req.wall_cap_s)
    if req.risk.error.declared and "risk" not in plan.metrics:
        plan.metrics["risk"] = plan_risk(plan, footprints, tray, req.risk.error, req.risk.trials, req.seed).to_json()
    if req.robot is not None:
        plan.settings["robot"] = req.robot.to_json()
    return plan


def risk_warnings(plan: Plan, req: PlanRequest) -> list[str]:
    """What the plan's stated risk means for its user, one line each (none when the plan meets the bound or no
    error was declared): the bound not met (by the risk-aware planner, or by a strategy that is not risk-aware),
    objects left out for the risk, the search stopped by the clock."""
    r = plan.metrics.get("risk")
    if not r:
        return []
    out = []
    bound = req.risk.max_risk
    if r["p_either"] > bound:
        worst = sorted(r["objects"], key=lambda o: -o["p_either"])[:3]
        most = ", ".join(f"{o['name']} {100 * o['p_either']:.1f}%" for o in worst)
        head = ("no plan found meets" if req.risk_aware else
                f"this plan (--strategy {req.settings.strategy}, --engine {req.engine}: not risk-aware) does not meet")
        out.append(f"{head} --max-risk {bound:g}: its P(either) is {100 * r['p_either']:.1f}% (95% bound "
                   f"{100 * r['p_either_upper95']:.1f}%); most at risk: {most}")
    left = plan.settings.get("risk_left_out")
    if left:
        out.append(f"left out to stay within --max-risk {bound:g}: {left}")
    if (plan.settings.get("risk_planner") or {}).get("stopped_by") == "clock":
        out.append("the risk-aware search was stopped by its wall-clock guard: the plan depends on this machine's speed")
    return out


def plan_meets(plan: Plan, req: PlanRequest) -> bool:
    """Every requested object placed and, with an error declared, the stated P(either) within the bound."""
    r = plan.metrics.get("risk")
    return plan.metrics["placed"] == plan.metrics["requested"] and (not r or r["p_either"] <= req.risk.max_risk)
