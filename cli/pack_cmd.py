"""`traypack pack`: plan an object list onto a tray."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import DbOption, handles_bad_input
from traypack.db import MaskDB
from traypack.errors import BadInput
from traypack.inputs.numbers import integer, number
from traypack.inputs.paths import check_distinct, check_output_file
from traypack.inputs.sizing import check_plan_request
from traypack.objects_file import read_objects_file
from traypack.pack import PackSettings, Tray, parse_tray_size
from traypack.pack.fine import search_factor
from traypack.pack.optimise import DEFAULT_TIME_BUDGET_S
from traypack.pack.portfolio import MAX_WORKERS
from traypack.pack.request import PlanRequest, make_plan, plan_meets, risk_warnings
from traypack.pack.risk import DEFAULT_TRIALS
from traypack.pack.robot import resolve_robot
from traypack.pack.safe import RiskSettings
from traypack.pack.settings import DEFAULT_GAP_MM
from traypack.pack.strategies import STRATEGIES
from traypack.pack.tray import is_tray_size, load_grid_image
from traypack.outputs import Outputs
from traypack.plan import Plan, dumps_plan
from traypack.render import encode_png, render_plan


def register(app: typer.Typer) -> None:
    app.command("pack")(pack)


def print_plan_summary(plan: Plan) -> None:
    """Print the placements table and the metrics."""
    typer.echo(f"{'step':>4}  {'name':<28} {'x_mm':>8} {'y_mm':>8} {'yaw':>7} {'h_mm':>6}  note")
    for p in sorted(plan.placements, key=lambda p: (p.step is None, p.step or 0)):
        if p.placed:
            typer.echo(f"{p.step + 1:>4}  {p.name:<28} {p.x_mm:>8.1f} {p.y_mm:>8.1f} {p.yaw_deg:>7.1f} {p.height_mm:>6.1f}")
        else:
            typer.echo(f"{'-':>4}  {p.name:<28} {'':>8} {'':>8} {'':>7} {p.height_mm:>6.1f}  NOT PLACED: {p.reason}")
    m = plan.metrics
    w, h = m["largest_free_rect_mm"]
    typer.echo(f"placed {m['placed']}/{m['requested']} | used length {m['used_length_mm']:.0f} mm | "
               f"fill {100 * m['fill_ratio']:.1f}% | largest free rectangle {w:.0f}x{h:.0f} mm "
               f"({100 * m['remaining_usable_ratio']:.1f}% of the tray) | {plan.timing_ms.get('total', 0):.0f} ms")
    keepouts = plan.tray.get("keepouts") or []
    if keepouts:
        typer.echo(f"kept free: {', '.join(k['label'] for k in keepouts)} (tray calibration "
                   f"{str(plan.tray.get('calibration_sha256', ''))[:12]})")
    r = m.get("risk")
    if r:
        typer.echo(f"risk at placement error {r['sigma_mm']:g} mm / {r['yaw_sigma_deg']:g} deg: P(collision) "
                   f"{100 * r['p_collision']:.1f}%, P(overhang) {100 * r['p_overhang']:.1f}%, P(either) "
                   f"{100 * r['p_either']:.1f}% (95% bound {100 * r['p_either_upper95']:.1f}%, {r['trials']} trials)")


def resolve_tray(spec: str, resolution: float, margin_mm: float, tray_mask: Path | None,
                 occupied: Path | None) -> Tray:
    """The tray of ``--tray``: a size ``LENGTHxWIDTH`` (mm) or a tray calibration YAML (its size, and its markers
    on the floor as keep-outs), with the floor and occupied images when given."""
    if is_tray_size(spec):
        length, width = parse_tray_size(spec)
        t = Tray(length, width, resolution, margin_mm)
        make = lambda **kw: Tray(length, width, resolution, margin_mm, **kw)  # noqa: E731
    else:
        from traypack.frames.calibration import read_tray_calibration

        if not Path(spec).is_file():
            raise BadInput(f"--tray {spec!r} is neither LENGTHxWIDTH nor a tray calibration file",
                           "pass e.g. --tray 370x290 or --tray tray.yml")
        calib = read_tray_calibration(spec)
        t = Tray.from_calibration(calib, resolution, margin_mm)
        make = lambda **kw: Tray.from_calibration(calib, resolution, margin_mm, **kw)  # noqa: E731
    if tray_mask is not None or occupied is not None:
        t = make(floor=load_grid_image(tray_mask, t.shape, "tray mask") if tray_mask else None,
                 occupied=load_grid_image(occupied, t.shape, "occupied") if occupied else None)
    return t


@handles_bad_input
def pack(
    names: Annotated[list[str] | None, typer.Argument(help="Object names from the DB (repeat a name for two).", show_default=False)] = None,
    objects_file: Annotated[Path | None, typer.Option("--objects-file", help="Text file: one object name per line.")] = None,
    out: Annotated[Path, typer.Option("--out", help="Where to write plan.json.")] = Path("plan.json"),
    png: Annotated[Path | None, typer.Option("--png", help="Also draw the plan as a PNG.")] = None,
    tray: Annotated[str, typer.Option("--tray", help="Inner tray size LENGTHxWIDTH in mm, or the tray calibration YAML that localize reads: its size, and its markers on the floor (grown by their quiet zone) kept free.")] = "370x290",
    resolution: Annotated[float, typer.Option("--resolution", help="Planning grid, mm per cell.")] = 1.0,
    search_resolution: Annotated[float | None, typer.Option("--search-resolution", help="The optimiser's search grid, mm per cell: a whole multiple of --resolution (default: --resolution itself). The search runs on the coarser grid, the plan is then compacted and checked on the --resolution grid: fine plans at the coarse grid's search speed.", show_default=False)] = None,
    margin_mm: Annotated[float, typer.Option("--margin-mm", help="Keep-out band along the walls, mm.")] = 0.0,
    tray_mask: Annotated[Path | None, typer.Option("--tray-mask", help="PNG of the tray floor: white = usable (dividers black), far edge at the top.")] = None,
    occupied: Annotated[Path | None, typer.Option("--occupied", help="PNG of what already stands on the tray: white = occupied.")] = None,
    strategy: Annotated[str, typer.Option("--strategy", help=f"One of {', '.join(STRATEGIES)}.")] = "compact",
    order: Annotated[str, typer.Option("--order", help="Execution order: height (lowest first), given, area.")] = "height",
    gap_mm: Annotated[float, typer.Option("--gap-mm", help="Clearance between objects, mm.")] = DEFAULT_GAP_MM,
    rotations: Annotated[int, typer.Option("--rotations", help="Number of evenly spaced yaws to try (24 = every 15 deg).")] = 24,
    hand: Annotated[str | None, typer.Option("--hand", help="Finger clearance: hsr, none, or WIDTH,THICKNESS,OPENING in mm (default: the --robot's hand, else hsr).", show_default=False)] = None,
    robot: Annotated[str | None, typer.Option("--robot", help="Robot profile: a shipped name (hsr) or a YAML file with the hand and the placement error (docs/safety.md).", show_default=False)] = None,
    placement_sigma_mm: Annotated[float | None, typer.Option("--placement-sigma-mm", help="The robot's placement error, 1-sigma per axis, mm (default: the --robot's, else 0 = plan without error).", show_default=False)] = None,
    placement_yaw_sigma_deg: Annotated[float | None, typer.Option("--placement-yaw-sigma-deg", help="The robot's yaw error, 1-sigma, degrees (default: the --robot's, else 0).", show_default=False)] = None,
    max_risk: Annotated[float, typer.Option("--max-risk", help="With a placement error: the plan's P(some collision or overhang) must stay at most this.")] = 0.05,
    risk_trials: Annotated[int, typer.Option("--risk-trials", help="Monte-Carlo trials of the plan's stated risk.")] = DEFAULT_TRIALS,
    time_budget: Annotated[float, typer.Option("--time-budget", help="Search seconds after the constructive plan (default strategy; 0 = constructive only). With --engine sparrow: sparrow's seconds (whole, >= 1).")] = DEFAULT_TIME_BUDGET_S,
    seed: Annotated[int, typer.Option("--seed", help="Random seed of the search: same inputs and seed, same plan.")] = 0,
    wall_cap: Annotated[float | None, typer.Option("--wall-cap", help="Wall-clock safety cap of the search, s (default 3 x budget + 2). The search stops on its work budget, so the plan depends only on the inputs and --seed unless this cap stops it first (recorded as stopped_by: clock); inf = no cap.", show_default=False)] = None,
    workers: Annotated[int, typer.Option("--workers", help="Search processes, one seed each (--seed, --seed + 1, ...), each with the whole --time-budget; the best plan wins (most placed, shortest, largest free rectangle, lowest seed). Use the idle cores: the wall time stays that of one search. With a placement error: processes for the risk-aware planner's searches (the same plan, sooner).")] = 1,
    engine: Annotated[str, typer.Option("--engine", help="native (ours: raster masks, execution order, finger clearance) or sparrow (needs traypack[sparrow]).")] = "native",
    observed: Annotated[Path | None, typer.Option("--observed", help="Feedback: photo of the tray as it is now (marker visible); with --plan, --camera and --tray TRAY.yml.", show_default=False)] = None,
    observed_mask: Annotated[Path | None, typer.Option("--observed-mask", help="Feedback: top-view mask of the tray floor (white = occupied), with --plan.", show_default=False)] = None,
    plan_in: Annotated[Path | None, typer.Option("--plan", help="Feedback: the plan being executed.", show_default=False)] = None,
    camera: Annotated[Path | None, typer.Option("--camera", help="Feedback: intrinsics of the --observed photo.", show_default=False)] = None,
    db: DbOption = None,
) -> None:
    """Plan objects onto a tray (lowest first) and write plan.json. Exit 0: all placed; 1: some unplaced; 2: bad input.

    With --observed PHOTO (or --observed-mask PNG) and --plan PLAN.json: observe the tray as it actually is,
    keep what stands on it and every still-feasible planned position, and re-plan the rest around it
    (the same as `traypack replan`; --tray is then the tray calibration YAML).
    """
    if observed is not None or observed_mask is not None or plan_in is not None:
        from cli.report_cmd import replan

        if plan_in is None:
            raise BadInput("--observed/--observed-mask re-plan an existing plan", "pass --plan PLAN.json")
        if names or objects_file:
            raise BadInput("a re-plan takes its objects from --plan", "drop the object names / --objects-file")
        tray_yml = Path(tray) if observed is not None else None
        replan(plan=plan_in, out=out, observed=observed, observed_mask=observed_mask, camera=camera,
               tray=tray_yml, db=db, png=png, report_dir=None, observed_margin_mm=1.0, res_mm=0.5)
        return
    if not (time_budget >= 0 and time_budget < 1e6):
        raise BadInput(f"--time-budget must be >= 0 seconds, got {time_budget}", "pass e.g. --time-budget 1")
    if not 1 <= workers <= MAX_WORKERS:
        raise BadInput(f"--workers must be 1..{MAX_WORKERS}, got {workers}", "pass e.g. --workers 2 (one per idle core)")
    integer(seed, "--seed", ge=0, le=2**32 - 1)
    number(resolution, "--resolution", gt=0, le=100, fix="pass e.g. --resolution 1 (mm per grid cell)")
    if search_resolution is not None:
        number(search_resolution, "--search-resolution", gt=0, le=100, fix="pass e.g. --search-resolution 2")
    if wall_cap is not None:
        number(wall_cap, "--wall-cap", gt=0, allow_inf=True, fix="pass seconds, or inf for no cap")
    for path, what in ((out, "--out"), (png, "--png")):
        if path is not None:
            check_output_file(path, what)
    check_distinct([("--out", out), ("--png", png)], [("--objects-file", objects_file), ("--tray-mask", tray_mask),
                                                       ("--occupied", occupied)])
    if engine == "sparrow":
        from traypack.pack.sparrow import require_spyrrow

        require_spyrrow()
    requested = list(names or [])
    if objects_file is not None:
        requested += read_objects_file(objects_file)
    if not requested:
        raise BadInput("no objects to plan", "name objects as arguments or pass --objects-file")
    the_hand, error, profile = resolve_robot(robot, hand, placement_sigma_mm, placement_yaw_sigma_deg)
    settings = PackSettings(strategy=strategy, order=order, gap_mm=gap_mm, rotations=rotations, hand=the_hand,
                            search_res_mm=search_resolution)
    req = PlanRequest(settings, RiskSettings(error, max_risk, risk_trials), engine, time_budget, seed, workers,
                      wall_cap, profile)
    t = resolve_tray(tray, resolution, margin_mm, tray_mask, occupied)
    number(gap_mm, "--gap-mm", ge=0, le=max(t.length_mm, t.width_mm),
           fix="pass a clearance like --gap-mm 2 (at most the tray's length)")
    if search_resolution is not None:
        search_factor(search_resolution, t.mm_per_px)
    with MaskDB.open(db) as d:
        fps = d.footprints(requested)
    check_plan_request(t.length_mm, t.width_mm, t.mm_per_px, fps, rotations, gap_mm, settings.hand, processes=workers)
    if profile is not None:
        typer.echo(f"robot {profile.name}: placement error {error.sigma_mm:g} mm / {error.yaw_sigma_deg:g} deg "
                   f"(1-sigma; from {profile.path}: {'; '.join(profile.sources) or 'no sources given'})")
    plan = make_plan(fps, t, req)
    _write_and_report(plan, req, fps, out, png)


def _write_and_report(plan: Plan, req: PlanRequest, fps: list, out: Path, png: Path | None) -> None:  # type: ignore[type-arg]
    """Write plan.json (and the PNG) all or none, print the summary and the risk's warnings, exit 0 when every
    object is placed within the risk bound, else 1."""
    outputs = Outputs()
    outputs.add(out, dumps_plan(plan), "--out")
    if png is not None:
        outputs.add(png, encode_png(render_plan(plan, {fp.name: fp for fp in fps})), "--png")
    outputs.commit()  # every output or none
    print_plan_summary(plan)
    typer.echo(f"wrote {out}" + (f" and {png}" if png else ""))
    for line in risk_warnings(plan, req):
        typer.echo(f"warning: {line}", err=True)
    raise typer.Exit(0 if plan_meets(plan, req) else 1)
