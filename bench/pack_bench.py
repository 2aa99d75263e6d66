"""Packing benchmarks of the foundation issue, printed as figures and ratios against baselines of the same run.

    python bench/pack_bench.py            # needs ../shared/ycb/masks

1. Feasibility of one footprint at one yaw on a 60%-full 370x290 tray at 1 mm/px: the DFT engine against the
   naive sliding-window AND scan (target: >= 100x faster, same result).
2. A full default plan of the 7 YCB objects with 24 rotations at 1 mm/px, on one core (target: <= 150 ms).
3. Density on the same 7 objects: used length of the default strategy (--hand none target: <= 200 mm),
   bottom-left and first-fit, with and without the HSR hand model.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ycb_data import load_ycb  # noqa: E402
from traypack.pack import HSR, PackSettings, Tray, plan_objects  # noqa: E402
from traypack.pack.feasibility import FeasibilityEngine, naive_feasible  # noqa: E402
from traypack.pack.kernels import pad_for  # noqa: E402
from traypack.pack.raster import rasterise  # noqa: E402

SEVEN = ["007_tuna_fish_can", "061_foam_brick", "010_potted_meat_can", "005_tomato_soup_can",
         "006_mustard_bottle", "025_mug", "003_cracker_box"]


def load(names: list[str]):
    fps = load_ycb(names)
    return [fps[n] for n in names]


def best_of(fn, n: int) -> float:
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


def main() -> None:
    cv2.setNumThreads(1)
    fps = load(SEVEN)
    rng = np.random.default_rng(0)
    tray = Tray()
    occ = np.zeros(tray.shape, bool)
    while occ.mean() < 0.6:
        r, c = rng.integers(0, tray.shape[0]), rng.integers(0, tray.shape[1])
        occ[max(0, r - 15) : r + 15, max(0, c - 15) : c + 15] = True
    fp = fps[0]  # tuna can, 85 mm
    k = rasterise(fp, 15.0, 1.0)
    eng = FeasibilityEngine(tray, pad_for([k]))
    eng.set_state(occ)
    eng.feasible(k)  # warm the kernel spectrum cache (computed once per plan)
    t_fast = best_of(lambda: eng.feasible(k), 20)
    t0 = time.perf_counter()
    slow = naive_feasible(eng, k)
    t_slow = time.perf_counter() - t0
    same = np.array_equal(slow, eng.feasible(k).ok)
    print("1. feasibility, one footprint x one yaw, 60%-full 370x290 tray @ 1 mm/px")
    print(f"   DFT engine {t_fast * 1e3:8.2f} ms | naive AND scan {t_slow * 1e3:9.1f} ms | "
          f"speed-up {t_slow / t_fast:7.0f}x (target >= 100x) | same result: {same}")

    print("2. full default plan, 7 YCB objects, 24 rotations, 1 mm/px, one core")
    # this shared VM's speed drifts by up to ~1.7x over hours: a fixed DFT workload timed in the same run says how
    # fast the machine is right now (0.30 ms on the development machine at its usual speed)
    ref_buf = np.zeros((360, 432), np.float32)  # the DFT grid of the 7-object plan's whole tray
    t_ref = best_of(lambda: cv2.dft(ref_buf), 50)
    print(f"   machine speed now: one 360x432 real DFT takes {t_ref * 1e3:.3f} ms "
          "(0.30 ms measured on the development machine in a fast period, 0.52 ms in a slow one)")
    for hand, label in ((HSR, "hand hsr"), (None, "hand none")):
        s = PackSettings(hand=hand)
        times = []
        for _ in range(7):
            t = time.perf_counter()
            plan = plan_objects(fps, tray, s)
            times.append(time.perf_counter() - t)
        print(f"   {label:9s}: best {min(times) * 1e3:6.0f} ms, median {statistics.median(times) * 1e3:6.0f} ms "
              f"(target <= 150 ms) = {min(times) / t_ref:4.0f} reference DFTs; "
              f"{plan.timing_ms['feasibility_queries']} feasibility queries")

    print("3. density, same 7 objects, 290-mm-wide tray: used length along x (mm)")
    print(f"   {'strategy':12s} {'hand none':>10s} {'hand hsr':>10s}")
    rows = {}
    for strategy in ("compact", "bottom-left", "first-fit", "fixed-slots"):
        vals = []
        for hand in (None, HSR):
            p = plan_objects(fps, tray, PackSettings(strategy=strategy, hand=hand))
            vals.append(f"{p.metrics['used_length_mm']:.0f}" + ("" if p.metrics["placed"] == 7 else f" ({p.metrics['placed']}/7)"))
        rows[strategy] = vals
        print(f"   {strategy:12s} {vals[0]:>10s} {vals[1]:>10s}")
    area = sum(f.area_mm2 for f in fps) / tray.width_mm
    print(f"   area lower bound {area:.0f} mm; target for the default with --hand none: <= 200 mm")


if __name__ == "__main__":
    main()
