"""Density benchmarks of the density issue: the native engine (constructive + anytime optimiser) and sparrow
(spyrrow) on the same inputs in one run, printed side by side.

    python bench/density_bench.py                       # 1. seven objects, 2. budget curve, 3. capacity
    python bench/density_bench.py --draws 50            # capacity over 50 draws (default 50)
    python bench/density_bench.py --only esicup --seconds 60   # 4. ESICUP instances, 60 s each (long)

1. The 7 YCB objects of the foundation issue (../shared/ycb/masks), 370x290 tray, gap 2 mm (the default) and
   0 mm: used length (mm) of the default engine with a 1 s budget and of sparrow with 5 s, ``--hand none``;
   then with the HSR hand model (the cost of the clearance = with hand - without). sparrow cannot model the
   hand: its finger conflicts are counted.
2. Budget curve on the same 7 objects (--hand none): used length after 0 (constructive), 0.1, 0.3, 1, 3 s.
3. Capacity: draw d (d = 0..draws-1) is 40 objects drawn with replacement from the 29 footprints by
   ``numpy.random.default_rng(1000 + d).integers(29, size=40)`` (names sorted); an engine's capacity is the
   largest n such that its plan of the first n objects places all n (n = 1, 2, ... until the first failure),
   on 370x290, gap 2 mm, ``--hand none`` for every engine (sparrow cannot model the hand). Engines: default
   (constructive, then the 1 s optimiser whenever the constructive plan leaves one out: the optimiser never
   places fewer), first-fit, fixed-slots, sparrow (1 s, searched around the default's capacity).
4. ESICUP strip packing (../shared/esicup): each instance searched on a grid of ``strip_height / rows`` units per
   cell, rows = min(ROWS, floor(sqrt(MAX_GRID x strip_height / L))) (ROWS = 400 by default, `--rows`; MAX_GRID =
   260,000 cells, `--max-grid`; L the strip length at 85% density): 400 cells across, fewer on long strips, whose
   grids would make every DFT move slow (albano 352, trousers 283 rows; the others 400); the masks and plans
   on the grid FINE = 4 times finer (`--fine`; 1600 cells across, albano 1408, trousers 1132: the two-level search
   of `traypack.pack.fine`, ``PackSettings.search_res_mm``; `--fine 1`: one grid, the benchmark until the eleventh
   stop);
   each polygon's mask its tightest cover over 8 x 8 sub-cell positions (every cell whose interior the
   polygon's interior meets: conservative; `traypack.pack.polygon_mask`), and every plan's placed polygons
   checked for overlaps independently of the masks (`placed_overlap`, printed);
   density = polygon area / (strip length x strip height), the strip length the placed polygons need (x_max -
   x_min of the placed polygons, the layout moved to the strip's start; "masks %": the masks' used length, at most a
   cell more at either end), next to sparrow run here (same seconds, 1 thread; `--workers N`: the native engine runs
   seeds S..S+N-1 in N processes and keeps the best plan, `traypack.pack.portfolio`, and sparrow gets N threads;
   S = `--first-seed`, 0 by default: the seeds the constants were chosen on, which flatter them) and
   sparrow's published median (README there) and the *raster ceiling*: the published median divided by how much
   the masks' area exceeds the polygons' (what sparrow's median layout would score with these footprints).
5. Seed spread (`--only spread --seeds N`): the default engine at 1 s on the seven objects, gap 0 and 2, without
   and with the HSR hand, over seeds 0..N-1 (N = 16 by default): mean, min, max.
Every plan is checked with traypack.pack.validate.check_plan. sparrow and native both use one thread (but for
ESICUP's `--workers`). The native
engine's search stops on its work budget alone (``--wall-cap`` sets a wall-clock cap): its figures are the same on
any machine; the wall times printed are this machine's.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ycb_data import SHARED, load_ycb  # noqa: E402
from traypack.footprint import Footprint
from traypack.pack import HSR, PackSettings, Tray, plan_objects
from traypack.pack.optimise import optimise
from traypack.pack.portfolio import optimise_portfolio
from traypack.pack.polygon_mask import placed_extent, placed_overlap, polygon_area, polygon_cover
from traypack.pack.validate import check_plan

SEVEN = ["007_tuna_fish_can", "061_foam_brick", "010_potted_meat_can", "005_tomato_soup_can",
         "006_mustard_bottle", "025_mug", "003_cracker_box"]
#: Wall-clock cap of every optimiser run (s; ``--wall-cap``). Infinite by default: the search then stops on its
#: work budget alone, so every figure is the same on any machine (the wall time it took is printed).
WALL_CAP = math.inf
PUBLISHED = {"albano": 89.53, "dagli": 89.31, "fu": 92.39, "jakobs1": 89.08, "jakobs2": 84.73, "mao": 86.03,
             "marques": 90.97, "shirts": 89.73, "swim": 78.30, "trousers": 91.73}


def have_sparrow() -> bool:
    try:
        import spyrrow  # noqa: F401
    except ImportError:
        return False
    return True


def load_all() -> dict[str, Footprint]:
    return load_ycb()


def checked(plan, fps, tray, hand, gap) -> str:
    v = check_plan(plan, fps, tray, hand=hand, gap_mm=gap)
    return "ok" if v.ok else f"INVALID ({v.problems[0]})"


def used(plan) -> str:
    m = plan.metrics
    s = f"{m['used_length_mm']:.0f}"
    return s if m["placed"] == m["requested"] else s + f" ({m['placed']}/{m['requested']})"


def seven(all_fps: dict[str, Footprint], sparrow: bool) -> None:
    fps = [all_fps[n] for n in SEVEN]
    tray = Tray()
    area = sum(f.area_mm2 for f in fps) / tray.width_mm
    print(f"1. seven YCB objects, 370x290 tray, used length along x (mm); area lower bound {area:.0f} mm")
    print(f"   {'engine':28s} {'gap':>4s} {'hand':>5s} {'used':>10s} {'time s':>7s}  check / notes")
    res: dict[tuple[str, float, str], float] = {}
    for gap in (2.0, 0.0):
        for hand, hname in ((None, "none"), (HSR, "hsr")):
            s = PackSettings(hand=hand, gap_mm=gap)
            t = time.perf_counter()
            p0 = plan_objects(fps, tray, s)
            t0 = time.perf_counter() - t
            t = time.perf_counter()
            p1 = optimise(fps, tray, s, time_budget_s=1.0, seed=0, wall_cap_s=WALL_CAP)
            t1 = time.perf_counter() - t
            res[("constructive", gap, hname)] = p0.metrics["used_length_mm"]
            res[("default", gap, hname)] = p1.metrics["used_length_mm"]
            print(f"   {'constructive (budget 0)':28s} {gap:4.0f} {hname:>5s} {used(p0):>10s} {t0:7.2f}  {checked(p0, fps, tray, hand, gap)}")
            print(f"   {'default, 1 s budget':28s} {gap:4.0f} {hname:>5s} {used(p1):>10s} {t1:7.2f}  "
                  f"{checked(p1, fps, tray, hand, gap)}; {p1.settings['optimiser']['moves']} moves, "
                  f"stopped by {p1.settings['optimiser']['stopped_by']}")
            if sparrow:
                from traypack.pack.sparrow import plan_sparrow

                t = time.perf_counter()
                ps = plan_sparrow(fps, tray, s, time_budget_s=5, seed=0)
                ts = time.perf_counter() - t
                res[("sparrow", gap, hname)] = ps.metrics["used_length_mm"]
                note = checked(ps, fps, tray, None, gap)
                if hand is not None:
                    note += f"; finger conflicts at {ps.metrics['finger_conflicts']} of 7 steps (not modelled)"
                print(f"   {'sparrow, 5 s':28s} {gap:4.0f} {hname:>5s} {used(ps):>10s} {ts:7.2f}  {note} "
                      f"(strip {ps.metrics['sparrow_strip_length_mm']:.1f} mm)")
    for gap in (2.0, 0.0):
        a, b = res[("default", gap, "none")], res[("default", gap, "hsr")]
        print(f"   cost of the HSR finger clearance (default, gap {gap:.0f}): {b - a:+.0f} mm ({b:.0f} vs {a:.0f})")
    print("   target: default (1 s, --hand none) <= 179 mm (sparrow's 5 s figure in the issue)")


def curve(all_fps: dict[str, Footprint], budgets: list[float]) -> None:
    fps = [all_fps[n] for n in SEVEN]
    tray = Tray()
    print("2. budget vs quality, seven objects, --hand none, gap 2 mm, seeds 0-2 (used length mm; search wall s)")
    for b in budgets:
        vals, ts = [], []
        for seed in (0, 1, 2):
            t = time.perf_counter()
            p = optimise(fps, tray, PackSettings(hand=None), time_budget_s=b, seed=seed, wall_cap_s=WALL_CAP)
            ts.append(time.perf_counter() - t)
            vals.append(p.metrics["used_length_mm"])
        print(f"   budget {b:4.1f} s: used {', '.join(f'{v:.0f}' for v in vals)} (mean {statistics.mean(vals):.1f}); "
              f"wall {statistics.mean(ts):.2f} s per plan incl. the constructive start")


def spread(all_fps: dict[str, Footprint], seeds: int, budget: float = 1.0) -> None:
    """The default engine's result over many seeds (the search is deterministic per seed, so one seed is one
    sample of its quality): seven objects, 1 s, seeds 0..seeds-1, work-based budget (no wall-clock cap)."""
    fps = [all_fps[n] for n in SEVEN]
    tray = Tray()
    print(f"5. seed spread, seven objects, default engine, {budget:g} s budget, seeds 0-{seeds - 1} (used length mm)")
    for gap in (0.0, 2.0):
        for hand, hname in ((None, "none"), (HSR, "hsr")):
            vals = [optimise(fps, tray, PackSettings(hand=hand, gap_mm=gap), time_budget_s=budget, seed=sd,
                             wall_cap_s=math.inf).metrics["used_length_mm"] for sd in range(seeds)]
            print(f"   gap {gap:.0f} hand {hname:4s}: mean {statistics.mean(vals):.1f}, min {min(vals):.0f}, "
                  f"max {max(vals):.0f}, <= 179 mm in {sum(v <= 179 for v in vals)} of {seeds}", flush=True)


def capacity(all_fps: dict[str, Footprint], draws: int, sparrow: bool) -> None:
    names = sorted(all_fps)
    tray = Tray()
    s = PackSettings(hand=None)
    print(f"3. capacity: objects placed on 370x290 (--hand none, gap 2 mm) before the next does not fit; {draws} draws")
    caps: dict[str, list[int]] = {"default (1 s)": [], "first-fit": [], "fixed-slots": [], "sparrow (1 s)": []}
    invalid = 0
    t_start = time.perf_counter()
    for d in range(draws):
        seq = [all_fps[names[i]] for i in np.random.default_rng(1000 + d).integers(len(names), size=40)]
        # default: constructive while it places all, then the optimiser (never fewer) until it fails too
        n = 0
        use_opt = False
        while n < len(seq):
            sub = seq[: n + 1]
            p = optimise(sub, tray, s, 1.0, seed=0, wall_cap_s=WALL_CAP) if use_opt else plan_objects(sub, tray, s)
            if p.metrics["placed"] < len(sub):
                if use_opt:
                    break
                use_opt = True
                continue
            if not check_plan(p, sub, tray, gap_mm=2.0).ok:
                invalid += 1
            n += 1
        caps["default (1 s)"].append(n)
        for strat in ("first-fit", "fixed-slots"):
            m = 0
            while m < len(seq) and plan_objects(seq[: m + 1], tray, PackSettings(strategy=strat, hand=None)).metrics["placed"] == m + 1:
                m += 1
            caps[strat].append(m)
        if sparrow:
            from traypack.pack.sparrow import plan_sparrow

            def fits(k: int) -> bool:
                p = plan_sparrow(seq[:k], tray, s, time_budget_s=1, seed=0)
                return p.metrics["placed"] == k

            k = max(1, n)
            if fits(k):
                while k < len(seq) and fits(k + 1):
                    k += 1
            else:
                k -= 1
                while k > 0 and not fits(k):
                    k -= 1
            caps["sparrow (1 s)"].append(k)
        if d % 10 == 9:
            print(f"   ... {d + 1} draws, {time.perf_counter() - t_start:.0f} s", flush=True)
    best = max(statistics.mean(v) for v in caps.values() if v)
    for name, v in caps.items():
        if v:
            print(f"   {name:16s} mean placed {statistics.mean(v):6.2f} (min {min(v)}, max {max(v)}); "
                  f"{100 * statistics.mean(v) / best:5.1f}% of the best")
    print(f"   default plans failing check_plan: {invalid}; target: default within 5% of the best")


def esicup_footprints(path: Path, rows: int) -> tuple[list[Footprint], float, float, int, float, list[np.ndarray]]:
    """Footprints of one ESICUP instance: (footprints with demand copies, strip height, cell size, rotations,
    total polygon area, each footprint's polygon in its mask's cell coordinates (n, 2): u along columns, v along
    rows). Each mask is the polygon's tightest cover over 8 x 8 sub-cell positions
    (:func:`traypack.pack.polygon_mask.polygon_cover`: every cell whose interior the polygon's interior meets).
    The covers hold their polygons at quarter turns only (all ten instances allow 0/180 or 0/90/180/270 deg); at
    other yaws the printed polygon overlap would show it."""
    d = json.loads(path.read_text())
    h = float(d["strip_height"])
    res = h / rows
    fps: list[Footprint] = []
    polys: list[np.ndarray] = []
    total = 0.0
    rots = 1
    for it in d["items"]:
        poly = np.asarray(it["shape"]["data"], dtype=np.float64)
        area = polygon_area(poly)
        ori = it.get("allowed_orientations")
        rots = max(rots, 24 if ori is None else len(ori))
        mask, uv = polygon_cover(poly, res)
        fp = Footprint(f"{path.stem}_{it['id']}", mask, res, 1.0)
        for _ in range(int(it["demand"])):
            fps.append(fp)
            polys.append(uv)
            total += area
    return fps, h, res, rots, total, polys


#: ESICUP: the masks and plans on a grid FINE times finer than the search's (``--fine``; 1: one grid; why 4:
#: bench/results/density_history.md)
FINE = 4
#: ESICUP search grids: at most this many cells (rows x the strip length at 85% density), see the module docstring
MAX_GRID = 260_000


def esicup_rows(d: dict, rows: int, max_grid: float = MAX_GRID) -> int:
    """Cells across the strip for the parsed ESICUP instance ``d``: ``rows``, fewer where the grid of the strip at
    85% density would hold more than ``max_grid`` cells (a DFT move's cost grows with the grid, the covers' excess
    area only slowly as the cells grow on large pieces)."""
    h = float(d["strip_height"])
    total = sum(polygon_area(np.asarray(it["shape"]["data"], dtype=np.float64)) * int(it["demand"])
                for it in d["items"])
    return int(min(rows, math.sqrt(max_grid * h / (total / h / 0.85))))


def slid(plan, dens: float, extent: float) -> str:
    """What the tray-grid phase of a two-level plan did: its slide moves, its shortening attempts (and how many
    succeeded), its time, and the density before it (about: the polygons' strip length plus what the phase took
    off the masks' used length)."""
    opt = plan.settings["optimiser"]
    before = dens * extent / (extent + opt["mapped_used_length_mm"] - plan.metrics["used_length_mm"])
    return (f"{opt['slide_moves']} slide moves, {opt.get('shorten_done', 0)} of {opt.get('shorten_attempts', 0)} "
            f"shortenings in {plan.timing_ms['fine'] / 1e3:.1f} s, {before:.2f}% before them")


def esicup(seconds: float, rows: int, sparrow: bool, names: list[str], workers: int = 1,
           max_grid: float = MAX_GRID, first_seed: int = 0, fine: int = FINE) -> None:
    how = (f"one thread, seed {first_seed}" if workers == 1 else
           f"{workers} workers (seeds {first_seed}-{first_seed + workers - 1}, the best kept; sparrow {workers} threads)")
    grid = (f"masks and plans on a {fine} times finer grid, searched on a grid of {rows} cells across the strip "
            f"(fewer where it would exceed {max_grid:,.0f} cells)" if fine > 1 else
            f"raster {rows} cells across the strip (fewer where the grid would exceed {max_grid:,.0f} cells)")
    print(f"4. ESICUP strip packing, {seconds:g} s each, {grid}, gap 0, {how}")
    print(f"   {'instance':9s} {'items':>5s} {'rows':>5s} {'cell':>7s} {'native %':>9s} {'masks %':>8s} {'sparrow here %':>15s} {'published median':>17s}"
          f" {'raster ceiling':>15s}")
    diffs, losses = [], []
    for name in names:
        path = SHARED / "esicup" / f"{name}.json"
        d = json.loads(path.read_text())
        n_rows = esicup_rows(d, rows, max_grid) * fine  # the plans' grid; the search's is fine times coarser
        fps, h, res, rots, total, polys = esicup_footprints(path, n_rows)
        est = total / h
        length = max(est / 0.45, max(max(f.shape_px) * res for f in fps) * 1.2)
        tray = Tray(length, h, res)
        s = PackSettings(hand=None, gap_mm=0.0, rotations=rots, order="area",
                         search_res_mm=fine * res if fine > 1 else None)
        t = time.perf_counter()
        p = optimise_portfolio(fps, tray, s, time_budget_s=seconds, seed=first_seed, workers=workers, wall_cap_s=WALL_CAP)
        tn = time.perf_counter() - t
        ok = check_plan(p, fps, tray).ok
        overlap = placed_overlap(p, fps, polys)
        full = p.metrics["placed"] == len(fps)
        # the strip length the placed polygons need (x_max - x_min: at most the masks' used length)
        x0, x1, y0, y1 = placed_extent(p, fps, polys) if full else (0.0, math.nan, 0.0, 0.0)
        inside = full and y0 >= -1e-4 and y1 <= h + 1e-4  # the plan rounds positions to 1e-4 units
        dens = 100 * total / ((x1 - x0) * h) if full else float("nan")
        dens_mask = 100 * total / (p.metrics["used_length_mm"] * h) if full else float("nan")
        sp = float("nan")
        if sparrow:
            import spyrrow

            items = [spyrrow.Item(str(it["id"]), [tuple(map(float, xy)) for xy in it["shape"]["data"][:-1]],
                                  demand=int(it["demand"]), allowed_orientations=it.get("allowed_orientations"))
                     for it in d["items"]]
            inst = spyrrow.StripPackingInstance(name, h, items)
            sol = inst.solve(spyrrow.StripPackingConfig(early_termination=False, total_computation_time=int(seconds),
                                                        num_workers=workers, seed=first_seed))
            sp = 100 * sol.density
        pub = PUBLISHED[name]
        diffs.append(pub - dens)
        # the raster's own cost: the masks cover the polygons, so their area exceeds the polygons' by a factor;
        # sparrow's median layout drawn with these masks would have density pub / factor
        inflation = sum(float(f.mask.sum()) for f in fps) * res * res / total
        ceiling = pub / inflation
        losses.append(pub - ceiling)
        print(f"   {name:9s} {len(fps):5d} {n_rows:5d} {res:7.3f} {dens:9.2f} {dens_mask:8.2f} {sp:15.2f} {pub:17.2f} {ceiling:15.2f}  "
              f"(placed {p.metrics['placed']}/{len(fps)}, check {'ok' if ok else 'INVALID'}, polygon overlap {overlap:.3g}, "
              f"{'inside the strip' if inside else 'OUTSIDE THE STRIP'}, {tn:.0f} s, "
              f"{p.settings.get('optimiser', {}).get('moves', 0)} moves"
              + (f", {slid(p, dens, x1 - x0)}" if fine > 1 and "slide_moves" in p.settings.get("optimiser", {}) else "")
              + ")", flush=True)
    good = [x for x in diffs if not math.isnan(x)]
    if good:
        print(f"   mean gap to sparrow's published median: {statistics.mean(good):.2f} points over {len(good)} "
              f"instances (target: within 5); of it, the raster's own cost (published median - raster ceiling): "
              f"{statistics.mean(losses):.2f} points")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", choices=["seven", "curve", "capacity", "esicup", "spread"], action="append",
                    help="run only these parts (repeatable); default: seven, curve, capacity")
    ap.add_argument("--draws", type=int, default=50, help="capacity draws (seeds 1000..1000+draws-1)")
    ap.add_argument("--seconds", type=float, default=60.0, help="ESICUP seconds per instance and engine")
    ap.add_argument("--rows", type=int, default=400, help="ESICUP raster cells across the strip (at most)")
    ap.add_argument("--max-grid", type=float, default=MAX_GRID,
                    help="ESICUP: fewer rows where the strip's grid would exceed this many cells (inf: always --rows)")
    ap.add_argument("--workers", type=int, default=1,
                    help="ESICUP: seeds S..S+workers-1 (S: --first-seed) in parallel processes, the best kept "
                         "(sparrow as many threads)")
    ap.add_argument("--first-seed", type=int, default=0,
                    help="ESICUP: the first seed (seeds S..S+workers-1; the tuning was chosen on 0)")
    ap.add_argument("--fine", type=int, default=FINE,
                    help="ESICUP: masks and plans on a grid this many times finer than the search's (1: one grid)")
    ap.add_argument("--instances", default=",".join(PUBLISHED), help="ESICUP instances, comma-separated")
    ap.add_argument("--no-sparrow", action="store_true", help="skip the sparrow columns")
    ap.add_argument("--seeds", type=int, default=16, help="seed spread: seeds 0..seeds-1")
    ap.add_argument("--wall-cap", type=float, default=math.inf,
                    help="wall-clock cap of each optimiser run in s (default: none, the work budget alone)")
    args = ap.parse_args()
    if args.fine < 1:
        ap.error("--fine must be 1 or more")
    global WALL_CAP
    WALL_CAP = args.wall_cap
    cv2.setNumThreads(1)
    parts = args.only or ["seven", "curve", "capacity"]
    sparrow = have_sparrow() and not args.no_sparrow
    if not have_sparrow():
        print("note: spyrrow is not installed (pip install 'traypack[sparrow]'): sparrow columns are skipped")
    all_fps = load_all() if set(parts) - {"esicup"} else {}
    if "seven" in parts:
        seven(all_fps, sparrow)
    if "curve" in parts:
        curve(all_fps, [0.0, 0.1, 0.3, 1.0, 3.0])
    if "capacity" in parts:
        capacity(all_fps, args.draws, sparrow)
    if "esicup" in parts:
        esicup(args.seconds, args.rows, sparrow, args.instances.split(","), args.workers, args.max_grid,
               args.first_seed, args.fine)
    if "spread" in parts:
        spread(all_fps, args.seeds)


if __name__ == "__main__":
    main()
