"""Risk benchmark: used length and measured risk of safe plans, uniform clearance against the risk-aware planner.

    python bench/risk_bench.py                      # seven objects (HSR and no hand) + 16 capacity draws (long)
    python bench/risk_bench.py --only seven         # the seven objects only
    python bench/risk_bench.py --draws 4 --sigmas 2.4

For each case and each placement error sigma (with the issue's yaw sigma: 1 mm -> 0.2 deg, 2.4 mm -> 0.5 deg, 5 mm
-> 1 deg, else 0.2 deg per mm; sigma 0: the plain plan), in one run, on the same inputs:

- (a) uniform clearance, the report's answer made complete: the optimiser (``--time-budget``, seed 0) with one gap
  between objects and one margin along the walls, raised rung by rung (``traypack.pack.safe.rung``) until the plan's
  P(collision or overhang) meets ``--max-risk`` (95% upper bound, 2000 trials); the report's own ``safe_gap``
  (gap only, collision only) is printed beside it;
- (b) the risk-aware planner (``traypack pack --placement-sigma-mm``, ``traypack.pack.safe.plan_with_risk``).

Both plans' risk is measured again by an independent re-rasterising Monte-Carlo (``independent``: every perturbed
footprint re-rasterised on a padded tray grid with the plan checker's cell-centre rule, fresh draws). The cases:
the seven YCB objects of the issue (../shared/ycb/masks) with the HSR hand and with none, and ``--draws`` capacity
draws of ``bench/density_bench.py`` (draw d: 40 objects drawn with ``numpy.random.default_rng(1000 + d)``), of
each the first ``--objects`` (6) objects the HSR hand can hold, planned with the HSR hand (a draw whose objects
do not all fit on the tray even without error is skipped for the next). The figures go to stdout and to
``bench/results/risk_bench.txt``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench.ycb_data import load_ycb  # noqa: E402
from traypack.footprint import Footprint  # noqa: E402
from traypack.pack import HSR, PackSettings, Tray, plan_objects  # noqa: E402
from traypack.pack.fields import footprint_field  # noqa: E402
from traypack.pack.optimise import optimise  # noqa: E402
from traypack.pack.risk import PlacementError, plan_risk  # noqa: E402
from traypack.pack.safe import TAU_STEP, RiskSettings, plan_with_risk, rung, start_tau  # noqa: E402
from traypack.pack.validate import footprint_cells  # noqa: E402
from traypack.plan import Plan  # noqa: E402
from traypack.report.robustness import safe_gap  # noqa: E402

SEVEN = ["007_tuna_fish_can", "061_foam_brick", "010_potted_meat_can", "005_tomato_soup_can", "006_mustard_bottle",
         "025_mug", "003_cracker_box"]
RESULTS = Path(__file__).resolve().parent / "results" / "risk_bench.txt"
#: the issue's yaw error (deg) with each translation error (mm); others: 0.2 deg per mm
YAW_OF = {1.0: 0.2, 2.4: 0.5, 5.0: 1.0}


def independent(plan: Plan, fps: dict[str, Footprint], err: PlacementError, trials: int, seed: int) -> tuple[float, float]:
    """(P(collision), P(overhang)) by re-rasterising every perturbed footprint (no fields, no screening)."""
    tray = Tray()
    pad = 60.0
    big = Tray(tray.length_mm + 2 * pad, tray.width_mm + 2 * pad)
    usable = np.zeros(big.shape, bool)
    usable[60 : 60 + 290, 60 : 60 + 370] = True
    rng = np.random.default_rng(seed)
    placed = plan.placed
    coll = over = 0
    for _ in range(trials):
        count = np.zeros(big.shape, np.int16)
        o = False
        for p in placed:
            dx, dy = rng.normal(0, err.sigma_mm, 2)
            c = footprint_cells(fps[p.name], p.x_mm + dx + pad, p.y_mm + dy + pad,
                                p.yaw_deg + rng.normal(0, err.yaw_sigma_deg), big)
            o |= bool((c & ~usable).any())
            count += c
        coll += bool((count > 1).any())
        over += o
    return coll / trials, over / trials


def uniform(fps: list[Footprint], hand, err: PlacementError, bound: float, budget: float) -> tuple[Plan | None, float, float]:  # type: ignore[no-untyped-def]
    """(plan, gap, margin) of the lowest uniform rung whose plan meets the bound (None when none up to 12 rungs)."""
    tau0 = start_tau(len(fps), bound)
    found: tuple[Plan, float, float] | None = None
    k = 0
    while -6 < k < 12:
        gap, margin = rung(tau0 + TAU_STEP * k, err, fps, 1.0, 2.0, 0.0)
        plan = optimise(fps, Tray(margin_mm=margin), PackSettings(hand=hand, gap_mm=gap), budget, seed=0,
                        wall_cap_s=math.inf)
        ok = plan.metrics["placed"] == len(fps) and \
            plan_risk(plan, fps, Tray(), err, 2000, 0).p_either_upper95 <= bound
        if ok:
            found = (plan, gap, margin)
            k -= 1
            if k < -5:
                break
            continue
        if found is not None or plan.metrics["placed"] < len(fps):
            break
        k += 1
    return found if found is not None else (None, math.nan, math.nan)


def case(label: str, fps: list[Footprint], hand, sigmas: list[float], budget: float, bound: float,  # type: ignore[no-untyped-def]
         out: list[str]) -> list[dict]:
    by_name = {f.name: f for f in fps}
    rows = []
    base = optimise(fps, Tray(), PackSettings(hand=hand), budget, seed=0, wall_cap_s=math.inf)
    L0 = base.metrics["used_length_mm"]
    for s in sigmas:
        err = PlacementError(s, YAW_OF.get(s, round(0.2 * s, 3)))
        if s == 0:
            line = f"{label:34s} sigma 0   : plain plan {L0:.0f} mm"
            print(line, flush=True)
            out.append(line)
            continue
        t0 = time.perf_counter()
        ua, gap, margin = uniform(fps, hand, err, bound, budget)
        ta = time.perf_counter() - t0
        sg = safe_gap(base, by_name, s, 300, err.yaw_sigma_deg, 0, bound, 1.0, 40.0)
        t0 = time.perf_counter()
        pb = plan_with_risk(fps, Tray(), PackSettings(hand=hand), RiskSettings(err, bound), budget, 0, math.inf)
        tb = time.perf_counter() - t0
        La = ua.metrics["used_length_mm"] if ua is not None else math.nan
        Lb = pb.metrics["used_length_mm"] if pb.metrics["placed"] == len(fps) else math.nan
        ra = independent(ua, by_name, err, 400, 77) if ua is not None else (math.nan, math.nan)
        rb = independent(pb, by_name, err, 400, 77)
        sr = pb.metrics["risk"]
        fields = {f.name: footprint_field(f) for f in fps}
        times = []
        for _ in range(5):
            t1 = time.perf_counter()
            plan_risk(pb, by_name, Tray(), err, sr["trials"], 0, fields)
            times.append(1000 * (time.perf_counter() - t1))
        t1 = time.perf_counter()
        plan_risk(pb, by_name, Tray(), err, sr["trials"], 0)
        t_cold = 1000 * (time.perf_counter() - t1)
        line = (f"{label:34s} sigma {s:<4g}: (a) uniform gap {gap:g} margin {margin:g}: {La:.0f} mm, indep. P(coll) "
                f"{ra[0]:.3f} P(over) {ra[1]:.3f} [{ta:.0f} s] | (b) risk-aware {Lb:.0f} mm, stated P(either) "
                f"{sr['p_either']:.3f} (<= {sr['p_either_upper95']:.3f}), indep. P(coll) {rb[0]:.3f} P(over) {rb[1]:.3f} "
                f"[{tb:.0f} s] | b/a {Lb / La:.3f}, b/plain {Lb / L0:.3f} | stated risk of b: median "
                f"{statistics.median(times):.0f} ms ({t_cold:.0f} ms with its fields) | report safe gap: "
                f"{'none' if sg.gap_mm is None else f'{sg.gap_mm:g} mm, {sg.used_length_mm:.0f} mm'}")
        print(line, flush=True)
        out.append(line)
        rows.append({"case": label, "sigma": s, "plain": L0, "a": La, "b": Lb, "ra": ra, "rb": rb,
                     "stated": sr["p_either"]})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=["seven", "draws"], action="append", help="parts to run (default both)")
    ap.add_argument("--draws", type=int, default=16)
    ap.add_argument("--objects", type=int, default=6, help="objects of each capacity draw planned")
    ap.add_argument("--sigmas", default="0,1,2.4,5", help="placement errors (mm), comma-separated")
    ap.add_argument("--budget", type=float, default=1.0, help="--time-budget of every plan (work-counted)")
    ap.add_argument("--max-risk", type=float, default=0.05)
    ap.add_argument("--no-results", action="store_true", help="do not write bench/results/risk_bench.txt")
    args = ap.parse_args()
    sigmas = [float(x) for x in args.sigmas.split(",")]
    parts = args.only or ["seven", "draws"]
    all_fps = load_ycb()
    out = [f"# python bench/risk_bench.py --sigmas {args.sigmas} --budget {args.budget} --max-risk {args.max_risk} "
           f"--draws {args.draws} --objects {args.objects} ({time.strftime('%Y-%m-%d')})"]
    rows = []
    if "seven" in parts:
        seven = [all_fps[n] for n in SEVEN]
        rows += case("seven YCB objects, HSR", seven, HSR, sigmas, args.budget, args.max_risk, out)
        rows += case("seven YCB objects, no hand", seven, None, sigmas, args.budget, args.max_risk, out)
    if "draws" in parts:
        names = sorted(all_fps)
        done, d = 0, 0
        while done < args.draws:
            seq = [all_fps[names[i]] for i in np.random.default_rng(1000 + d).integers(len(names), size=40)]
            d += 1
            held = [f for f in seq if HSR.grasp(f)[2] is None][: args.objects]  # objects the HSR can hold
            plain = plan_objects(held, Tray(), PackSettings(hand=HSR))
            if len(held) < args.objects or plain.metrics["placed"] < len(held):
                continue  # a draw whose objects do not all fit even without error
            rows += case(f"draw {d - 1}, {args.objects} held, HSR", held, HSR, sigmas, args.budget, args.max_risk, out)
            done += 1
    for s in sorted({r["sigma"] for r in rows}):
        rs = [r for r in rows if r["sigma"] == s and not math.isnan(r["a"]) and not math.isnan(r["b"])]
        if rs:
            line = (f"summary sigma {s:g}: {len(rs)} cases, b shorter than a in {sum(r['b'] < r['a'] for r in rs)}, "
                    f"equal in {sum(r['b'] == r['a'] for r in rs)}; median b/a {statistics.median(r['b'] / r['a'] for r in rs):.3f}, "
                    f"median b/plain {statistics.median(r['b'] / r['plain'] for r in rs):.3f}; independent P(coll) / P(over) "
                    f"of b at most {max(r['rb'][0] for r in rs):.3f} / {max(r['rb'][1] for r in rs):.3f}")
            print(line)
            out.append(line)
    if not args.no_results:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        with RESULTS.open("a") as f:
            f.write("\n".join(out) + "\n\n")


if __name__ == "__main__":
    main()
