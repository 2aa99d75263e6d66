"""Census of the fuzz suite's cases: draw N cases per class (tests/fuzz_cases.py), run each, count the problems.

    .venv/bin/python bench/fuzz_census.py [--per-class 40] [--label NAME] [--out bench/results/fuzz_census_NAME.txt]

Prints, per class of bad input, how many cases were drawn and how many ended in each kind of problem (a
traceback, accepted with exit 0/1, not one error line, files or the DB changed, over 2 GB, over 10 s, killed),
then a few examples per problem; writes the same text to --out. Run it from the tree to measure (the repository
root is taken from this file's location), e.g. on the code before the hardening to show what the suite finds.
Each case runs as its own process (8 GiB address-space cap, killed after 30 s), unless --in-process.
"""

from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402

from tests.fuzz_cases import CLASSES, STRATEGIES, build_template, run_case  # noqa: E402

KINDS = ["traceback", "exit", "not one error line", "changed", "memory", "time", "runaway"]


def kind_of(problem: str) -> str:
    return next(k for k in KINDS if problem.startswith(k))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-class", type=int, default=40)
    ap.add_argument("--label", default=None, help="name of the tree measured (default: its git commit)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--classes", default=",".join(CLASSES))
    ap.add_argument("--in-process", action="store_true",
                    help="run the cases in this process (faster; a runaway of the tree measured can kill the census)")
    args = ap.parse_args()
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    label = args.label or (rev + ("+changes" if dirty else ""))
    out_path = args.out or ROOT / "bench" / "results" / f"fuzz_census_{label}.txt"
    tmp = Path(tempfile.mkdtemp(prefix="fuzz-census-"))
    template = build_template(tmp / "template")
    counter = iter(range(10**9))
    mode = "in this process" if args.in_process else "each as its own process"
    lines = [f"fuzz census of {label} ({ROOT}), {args.per_class} drawn cases per class (derandomized), {mode}", ""]
    examples: dict[tuple[str, str], list[str]] = collections.defaultdict(list)
    totals: collections.Counter[str] = collections.Counter()
    t_all = time.perf_counter()
    header = f"{'class':<8} {'cases':>5} {'bad':>5}  " + " ".join(f"{k[:10]:>10}" for k in KINDS)
    lines += [header, "-" * len(header)]
    print("\n".join(lines), flush=True)
    for cls in args.classes.split(","):
        counts: collections.Counter[str] = collections.Counter()
        n = [0, 0]

        @settings(max_examples=args.per_class, deadline=None, database=None, derandomize=True,
                  phases=[Phase.generate], suppress_health_check=list(HealthCheck))
        @given(case=STRATEGIES[cls])
        def census(case) -> None:  # type: ignore[no-untyped-def]
            o, probs = run_case(case, template, tmp / f"ex{next(counter)}", subprocess=not args.in_process)
            n[0] += 1
            n[1] += bool(probs)
            for k in sorted({kind_of(p) for p in probs}):
                counts[k] += 1
                if len(examples[(cls, k)]) < 3:
                    detail = next(p for p in probs if p.startswith(k))
                    examples[(cls, k)].append(f"{case.label}: {detail}")

        census()
        totals.update(counts)
        totals["cases"] += n[0]
        totals["bad"] += n[1]
        row = f"{cls:<8} {n[0]:>5} {n[1]:>5}  " + " ".join(f"{counts[k]:>10}" for k in KINDS)
        lines.append(row)
        print(row, flush=True)
    lines.append("-" * len(header))
    lines.append(f"{'all':<8} {totals['cases']:>5} {totals['bad']:>5}  " + " ".join(f"{totals[k]:>10}" for k in KINDS))
    lines += ["", "columns: cases drawn; bad = cases with at least one problem; then cases per problem:"]
    lines += ["  traceback: a Python traceback; exit: accepted (exit 0/1) instead of refused; not one error line: exit 2"
              " but stderr is not exactly one 'error: ' line; changed: a file of the sandbox or the DB content"
              " changed; memory: peak RSS over 2 GB; time: over 10 s; runaway: killed (signal, 30 s cap or 8 GB"
              " address-space cap)", ""]
    lines.append("classes: " + "; ".join(f"{k}: {v}" for k, v in CLASSES.items()))
    lines.append("")
    lines.append("examples (up to 3 per class and problem):")
    for (cls, k), ex in sorted(examples.items()):
        for e in ex:
            lines.append(f"  [{cls}/{k}] {e}")
    lines.append("")
    lines.append(f"wall time {time.perf_counter() - t_all:.0f} s")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {out_path}")


if __name__ == "__main__":
    main()
