"""`traypack demo`: the main job end to end on shipped data."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from cli.common import handles_bad_input
from cli.pack_cmd import print_plan_summary
from traypack.demo import run_demo


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)


@handles_bad_input
def demo(
    out: Annotated[Path, typer.Option("--out", help="Output folder (created; only a previous demo's folder is reused).")] = Path("out/demo"),
) -> None:
    """Build the shipped catalog DB and plan the demo object list with the default strategy and the paper's baselines."""
    t0 = time.perf_counter()
    res = run_demo(out)
    for name, plan in res.plans.items():
        typer.echo(f"== {name} ==")
        print_plan_summary(plan)
    typer.echo(f"demo done in {time.perf_counter() - t0:.1f} s; outputs in {out}/:")
    for f in res.files:
        typer.echo(f"  {f}")
