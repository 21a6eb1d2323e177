"""Solve time of the exact CP-SAT model against product size, both modes.

    python benchmarks/solver.py [--seeds 3] [--time-limit 60]

Prints one row per (size, mode): median wall seconds over the seeds, how many were proven
optimal, and the worst relative gap of those that were not.
"""

from __future__ import annotations

import argparse
import statistics
import time

from hrcd import generate, solve


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--time-limit", type=float, default=55.0)
    ap.add_argument("--sizes", default="10,20,40,71")
    args = ap.parse_args()
    print(f"{'tasks':>5} {'mode':>8} {'median s':>9} {'max s':>7} {'optimal':>8} {'max gap':>8}")
    for n in (int(x) for x in args.sizes.split(",")):
        for mode in ("layered", "dag"):
            times, gaps, optimal = [], [], 0
            for seed in range(args.seeds):
                p = generate(n, mode, seed)
                t0 = time.perf_counter()
                plan = solve(p, time_limit=args.time_limit)
                times.append(time.perf_counter() - t0)
                optimal += plan.optimal
                gaps.append(plan.gap or 0.0)
            print(
                f"{n:>5} {mode:>8} {statistics.median(times):>9.2f} {max(times):>7.2f} "
                f"{optimal:>5}/{args.seeds} {max(gaps):>8.2%}",
                flush=True,
            )


if __name__ == "__main__":
    main()
