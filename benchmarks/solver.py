"""Solve time of the exact optimum against product size, for the pair and for teams.

    python benchmarks/solver.py [--seeds 3] [--time-limit 55] [--sizes 10,20,40,71,200]
    python benchmarks/solver.py --teams 2,3,4,6 [--seeds 2] [--time-limit 60]
                                [--sizes 10,20,40,71] [--modes dag,layered] [--workers 2]

The pair: layered products by the level decomposition and by the joint CP-SAT model side
by side, DAG products by the joint model. One row per (size, mode, method): median and max
wall seconds over the seeds, how many were proven optimal, the worst relative gap of those
that were not, and (layered) the largest difference between the two methods' J where the
joint model proved optimality.

Teams (``--teams``, team sizes): products are ``hrcd.generate`` products in a cell made by
``hrcd.product.generate.with_team``: a team of N is one operator (two from 4 agents on)
and N − 1 robots, the first carrying the nutrunner, gripper and vacuum cup, the others one
tool each. "changes on": the first robot changes tools in 2 steps at a cost of 1; "off":
its changes take no time and cost nothing (the model then needs no circuit, and a layered
product splits by levels). One row per (tasks, mode, team, changes): median and max wall
seconds over the seeds, how many were proven optimal, the worst gap to the bound of those
that were not, and the median number of tool changes in the plans.
"""

from __future__ import annotations

import argparse
import statistics
import time

from hrcd import generate, solve
from hrcd.planning.plan import Plan
from hrcd.product.generate import with_team


def pair_table(args: argparse.Namespace) -> None:
    """The pair's table (the module docstring)."""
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


def team_table(args: argparse.Namespace) -> None:
    """The teams' table (the module docstring)."""
    print(
        "| tasks | mode | team | changes | median s | max s | proven | max gap | changes made |\n"
        "|---:|---|---:|---|---:|---:|---:|---:|---:|"
    )
    for n in (int(x) for x in args.sizes.split(",")):
        for mode in args.modes.split(","):
            for size in (int(x) for x in args.teams.split(",")):
                humans = 1 if size < 4 else 2
                for changes in ("on", "off"):
                    times, plans = [], []
                    for seed in range(args.seeds):
                        p = with_team(
                            generate(n, mode, seed),
                            humans,
                            size - humans,
                            seed=seed,
                            tool_change=2 if changes == "on" else 0,
                            tool_change_cost=1.0 if changes == "on" else 0.0,
                        )
                        t0 = time.perf_counter()
                        plans.append(solve(p, time_limit=args.time_limit, workers=args.workers))
                        times.append(time.perf_counter() - t0)
                    proven = sum(p.optimal for p in plans)
                    gap = max(p.gap or 0.0 for p in plans)
                    made = statistics.median(len(p.tool_changes or ()) for p in plans)
                    print(
                        f"| {n} | {mode} | {size} | {changes} | {statistics.median(times):.2f} "
                        f"| {max(times):.2f} | {proven}/{args.seeds} | {gap:.2%} | {made:g} |",
                        flush=True,
                    )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--teams", default=None, help="team sizes, e.g. 2,3,4,6: the teams' table")
    ap.add_argument("--seeds", type=int, default=None, help="default 3 (pair), 2 (teams)")
    ap.add_argument("--time-limit", type=float, default=None, help="default 55 (pair), 60")
    ap.add_argument("--sizes", default=None, help="default 10,20,40,71,200 (pair), 10,20,40,71")
    ap.add_argument("--modes", default="dag,layered", help="teams: the product modes")
    ap.add_argument("--workers", type=int, default=2, help="teams: CP-SAT workers")
    args = ap.parse_args()
    teams = args.teams is not None
    if args.seeds is None:
        args.seeds = 2 if teams else 3
    if args.time_limit is None:
        args.time_limit = 60.0 if teams else 55.0
    if args.sizes is None:
        args.sizes = "10,20,40,71" if teams else "10,20,40,71,200"
    (team_table if teams else pair_table)(args)


if __name__ == "__main__":
    main()
