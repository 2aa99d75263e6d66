"""Time and peak memory of refused requests (each must stay under 2 GB and 10 s), and how the plan-memory estimate
(traypack.inputs.sizing) compares with the measured peak of accepted requests.

    .venv/bin/python bench/refusal_bench.py [--no-estimate] [--out bench/results/refusal_bench.txt]

Every command runs as its own process (``python -c 'from cli.main import main'``) with an 8 GiB address-space
cap; its peak RSS is its VmHWM (tests/fuzz_cases.run_limited). The baseline measured in the same run is ``traypack --help`` (interpreter and
imports). The estimate section needs ../shared/ycb/masks (skipped with a note when absent).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.fuzz_cases import MAX_RSS_MB, MAX_SECONDS, big_png, build_template, run_limited  # noqa: E402

SHARED = ROOT.parent / "shared" / "ycb" / "masks"


def refusal_cases(ws) -> list[tuple[str, list[str]]]:  # type: ignore[no-untyped-def]
    w, o, db = ws.work, ws.out, str(ws.db)
    pack = ["pack", "--db", db, "box_a", "disc_b", "box_c", "--out", str(o / "p.json")]
    (w / "many.txt").write_text("box_a x1000000000\n", encoding="utf-8")
    big_png(w / "huge_mask.png", 20000, 20000)
    big_png(w / "huge_photo.png", 30000, 20000)
    return [
        ("pack --tray 100000x100000", pack + ["--tray", "100000x100000"]),
        ("pack --tray 10000x10000 (the largest tray, 1 mm)", pack + ["--tray", "10000x10000"]),
        ("pack --gap-mm 1e9", pack + ["--gap-mm", "1e9"]),
        ("pack --resolution 0.05 (3 objects)", pack + ["--resolution", "0.05"]),
        ("pack --resolution 1e-6", pack + ["--resolution", "1e-6"]),
        ("pack --rotations 3600 --resolution 0.25", pack + ["--rotations", "3600", "--resolution", "0.25"]),
        ("objects file 'box_a x1000000000'", ["pack", "--db", db, "--objects-file", str(w / "many.txt"),
                                              "--out", str(o / "p.json")]),
        ("report --compare --tray-size 100000x100000", ["report", "--compare", "box_a", "disc_b", "--db", db,
                                                        "--tray-size", "100000x100000", "--out", str(o / "rep")]),
        ("report --trials 1000000000", ["report", str(ws.plan), "--db", db, "--shift-sigma-mm", "2",
                                        "--trials", "1000000000", "--out", str(o / "rep")]),
        ("db add of a 20000x20000 px mask", ["db", "add", "huge", "--mask", str(w / "huge_mask.png"),
                                             "--mm-per-px", "0.1", "--height-mm", "30", "--db", db]),
        ("localize a 30000x20000 px photo", ["localize", "--image", str(w / "huge_photo.png"), "--camera",
                                             str(ws.camera), "--tray", str(ws.tray), "--plan", str(ws.plan),
                                             "--out", str(o / "poses.json")]),
        ("replan --observed --res-mm 0.001", ["replan", "--plan", str(ws.plan), "--observed", str(ws.photo),
                                              "--camera", str(ws.camera), "--tray", str(ws.tray), "--db", db,
                                              "--out", str(o / "new.json"), "--res-mm", "0.001"]),
        ("marker --dpi 10000 --size-mm 1000", ["marker", "--out", str(o / "m.png"), "--id", "3", "--dpi", "10000",
                                               "--size-mm", "1000"]),
    ]


def estimate_cases(db: Path, out: Path) -> list[tuple[str, list[str], dict]]:  # type: ignore[type-arg]
    names29 = sorted(p.stem for p in SHARED.glob("*.png"))
    three = ["025_mug", "061_foam_brick", "007_tuna_fish_can"]
    base = ["pack", "--db", str(db), "--out", str(out / "p.json")]
    return [
        ("3 objects, 1 mm, budget 0", base + three + ["--time-budget", "0"], {"names": three, "res": 1.0, "rot": 24}),
        ("3 objects, 0.25 mm, budget 0", base + three + ["--time-budget", "0", "--resolution", "0.25"],
         {"names": three, "res": 0.25, "rot": 24}),
        ("29 objects, 1 mm, budget 0", base + names29 + ["--time-budget", "0"], {"names": names29, "res": 1.0, "rot": 24}),
        ("29 objects, 1 mm, budget 1 s", base + names29, {"names": names29, "res": 1.0, "rot": 24}),
        ("29 objects, 1 mm, 96 yaws, budget 0", base + names29 + ["--time-budget", "0", "--rotations", "96"],
         {"names": names29, "res": 1.0, "rot": 96}),
        ("29 objects, 0.5 mm, budget 0", base + names29 + ["--time-budget", "0", "--resolution", "0.5"],
         {"names": names29, "res": 0.5, "rot": 24}),
        ("29 objects, 0.25 mm, budget 0", base + names29 + ["--time-budget", "0", "--resolution", "0.25"],
         {"names": names29, "res": 0.25, "rot": 24}),
    ]


def open_cost(tmp: Path) -> list[str]:
    """Time of MaskDB.open (header, quick_check, schema text, migrate) on DBs of 30 and 3000 objects."""
    import sqlite3
    import time

    import numpy as np

    from traypack.db import MaskDB
    from traypack.footprint import Footprint

    rng = np.random.default_rng(0)
    out = []
    for n in (30, 3000):
        p = tmp / f"open{n}.sqlite"
        fps = []
        for i in range(n):
            m = np.zeros((120, 160), bool)
            m[10:110, 10:150] = rng.random((100, 140)) < 0.9  # ~ a real mask's PNG size (a few kB)
            fps.append(Footprint(f"obj_{i}", m, 1.0, 50.0))
        with MaskDB.create(p) as d:
            d.add_many(fps)
        ts, qs = [], []
        for _ in range(5):
            t0 = time.perf_counter()
            with MaskDB.open(p):
                pass
            ts.append(time.perf_counter() - t0)
            c = sqlite3.connect(p)
            t0 = time.perf_counter()
            c.execute("PRAGMA quick_check").fetchall()
            qs.append(time.perf_counter() - t0)
            c.close()
        out.append(f"  {n:>5} objects, {p.stat().st_size / 2**20:6.1f} MiB: open {1000 * statistics.median(ts):7.1f} ms, "
                   f"of which quick_check {1000 * statistics.median(qs):7.1f} ms")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-estimate", action="store_true", help="skip the estimate-vs-measured section")
    ap.add_argument("--repeat", type=int, default=3, help="runs per refused case (the median is printed)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "refusal_bench.txt")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="refusal-bench-"))
    ws = build_template(tmp / "ws")
    lines = [f"refused requests: median of {args.repeat} runs each, one process per run (limits: "
             f"{MAX_RSS_MB:.0f} MB, {MAX_SECONDS:g} s)", ""]
    base = [run_limited(["--help"], ws.work) for _ in range(args.repeat)]
    b_s = statistics.median(o.seconds for o in base)
    b_mb = statistics.median(o.max_rss_mb or 0 for o in base)
    lines.append(f"{'case':<50} {'exit':>4} {'wall s':>7} {'peak MB':>8} {'x base s':>8}  message")
    lines.append(f"{'baseline: traypack --help':<50} {base[0].code!s:>4} {b_s:>7.2f} {b_mb:>8.0f} {1.0:>8.2f}")
    worst_s = worst_mb = 0.0
    for label, argv in refusal_cases(ws):
        runs = [run_limited(argv, ws.work) for _ in range(args.repeat)]
        s = statistics.median(o.seconds for o in runs)
        mb = statistics.median(o.max_rss_mb or 0 for o in runs)
        worst_s, worst_mb = max(worst_s, s), max(worst_mb, mb)
        msg = (runs[0].stderr.strip().splitlines() or [runs[0].note or ""])[-1][:110]
        lines.append(f"{label:<50} {runs[0].code!s:>4} {s:>7.2f} {mb:>8.0f} {s / b_s:>8.2f}  {msg}")
    lines += ["", f"worst refused request: {worst_s:.2f} s, {worst_mb:.0f} MB peak RSS "
              f"({'within' if worst_s < MAX_SECONDS and worst_mb < MAX_RSS_MB else 'OVER'} the limits)"]
    if not args.no_estimate:
        lines += ["", "plan-memory estimate (traypack.inputs.sizing.estimate_plan_bytes) vs measured peak RSS, accepted requests:"]
        if not (SHARED / "index.csv").is_file():
            lines.append(f"  skipped: {SHARED} is absent")
        else:
            from traypack.db import MaskDB, import_folder
            from traypack.inputs.sizing import estimate_plan_bytes
            from traypack.pack import HSR

            db = tmp / "ycb.sqlite"
            with MaskDB.create(db) as m:
                import_folder(m, SHARED)
            lines.append(f"  {'case':<40} {'estimate MB':>11} {'peak MB':>8} {'peak/est':>8} {'wall s':>7}")
            for label, argv, spec in estimate_cases(db, ws.out):
                with MaskDB.open(db) as m:
                    fps = m.footprints(spec["names"])
                est, _ = estimate_plan_bytes(370, 290, spec["res"], fps, spec["rot"], 2.0, HSR)
                o = run_limited(argv, ws.work, timeout_s=600)
                peak = o.max_rss_mb or 0
                lines.append(f"  {label:<40} {est / 2**20:>11.0f} {peak:>8.0f} {peak / (est / 2**20):>8.2f} "
                             f"{o.seconds:>7.1f}" + ("" if o.code in (0, 1) else f"  exit {o.code}: {o.stderr[-100:]}"))
    lines += ["", "cost of the checks on opening a DB (MaskDB.open + close, median of 5; quick_check share):"]
    lines += open_cost(tmp)
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
