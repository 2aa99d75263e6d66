"""`traypack demo`: the main job end to end on shipped data (photos -> collect -> pack -> localize -> report)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from cli.common import handles_bad_input
from traypack.demo import run_demo


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)


@handles_bad_input
def demo(
    out: Annotated[Path, typer.Option("--out", help="Output folder (created; only a previous demo's folder is reused).")] = Path("out/demo"),
) -> None:
    """Synthetic photos of the demo objects -> collect (classical) -> pack (default and the paper's baselines) ->
    synthetic tray photo with marker -> localize -> report. Writes only inside --out."""
    from traypack.report.compare import table_text

    t0 = time.perf_counter()
    res = run_demo(out)
    for note in res.notes:
        typer.echo(f"note: {note}")
    typer.echo(f"collected {res.figures.get('collected')} footprints from synthetic photos into {res.db}")
    typer.echo(table_text([{**_row(k, p)} for k, p in res.plans.items()]))
    e = res.figures.get("exp2_recovery_error_mm") or {}
    avg = res.figures.get("exp2_average_shift_cm")
    if isinstance(e, dict) and e.get("mean") is not None:
        typer.echo(f"experiment II: {e['matched']}/{e['placed']} objects matched, average shift {avg:.2f} cm; "
                   f"measured vs simulated shift: mean error {e['mean']:.2f} mm, max {e['max']:.2f} mm")
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in res.timing_s.items() if k != "total")
    typer.echo(f"stages: {stages}")
    typer.echo(f"demo done in {time.perf_counter() - t0:.1f} s; outputs in {out}/")
    typer.echo(f"report: {res.report}")


def _row(label: str, plan):  # type: ignore[no-untyped-def]
    from traypack.report.compare import table_row

    return table_row(label, plan)
