"""Solve time of the exact optimum against product size: layered products by the level
decomposition and by the joint CP-SAT model side by side, DAG products by the joint model.

    python benchmarks/solver.py [--seeds 3] [--time-limit 55] [--sizes 10,20,40,71,200]

Prints one row per (size, mode, method): median and max wall seconds over the seeds, how
many were proven optimal, the worst relative gap of those that were not, and (layered) the
largest difference between the two methods' J where the joint model proved optimality.
"""

from __future__ import annotations

import argparse
import statistics
import time

from hrcd import generate, solve
from hrcd.planning.plan import Plan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--time-limit", type=float, default=55.0)
    ap.add_argument("--sizes", default="10,20,40,71,200")
    args = ap.parse_args()
    print(
        f"{'tasks':>5} {'mode':>8} {'method':>7} {'median s':>9} {'max s':>7} {'optimal':>8} "
        f"{'max gap':>8} {'|ΔJ| vs joint':>14}"
    )
    for n in (int(x) for x in args.sizes.split(",")):
        for mode, methods in (("layered", ("levels", "joint")), ("dag", ("joint",))):
            plans: dict[str, list[Plan]] = {}
            for method in methods:
                times, plans[method] = [], []
                for seed in range(args.seeds):
                    p = generate(n, mode, seed)  # type: ignore[arg-type]
                    t0 = time.perf_counter()
                    plans[method].append(solve(p, time_limit=args.time_limit, method=method))  # type: ignore[arg-type]
                    times.append(time.perf_counter() - t0)
                got = plans[method]
                optimal = sum(p.optimal for p in got)
                diff = "—"
                if method == "levels":
                    pass
                elif "levels" in plans:
                    pairs = [(a, b) for a, b in zip(plans["levels"], got, strict=True) if b.optimal]
                    diff = (
                        f"{max((abs(a.objective - b.objective) for a, b in pairs), default=0):.2g}"
                    )
                    diff += f" ({len(pairs)})"
                print(
                    f"{n:>5} {mode:>8} {method:>7} {statistics.median(times):>9.3f} "
                    f"{max(times):>7.3f} {optimal:>5}/{args.seeds} "
                    f"{max(p.gap or 0.0 for p in got):>8.2%} {diff:>14}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
