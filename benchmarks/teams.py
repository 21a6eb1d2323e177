"""Time to the proven team optimum against product size, team size and tool changes.

    python benchmarks/teams.py [--sizes 10,20,40,71] [--teams 2,3,4,6] [--seeds 2]
                               [--time-limit 60] [--modes dag,layered]

Products are ``hrcd.generate`` products in a cell made by ``hrcd.product.generate.with_team``: a
team of N is one operator (two from 4 agents on) and N − 1 robots, the first carrying the
nutrunner, gripper and vacuum cup, the others one tool each. "changes on": the first robot
changes tools in 2 steps at a cost of 1; "off": its changes take no time and cost nothing
(the model then needs no circuit, and a layered product splits by levels). One row per
(tasks, mode, team, changes): median and max wall seconds over the seeds, how many were
proven optimal, the worst gap to the bound of those that were not, and the median number
of tool changes in the plans.
"""

from __future__ import annotations

import argparse
import statistics
import time

from hrcd import generate, solve
from hrcd.product.generate import with_team


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", default="10,20,40,71")
    ap.add_argument("--teams", default="2,3,4,6")
    ap.add_argument("--modes", default="dag,layered")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2, help="CP-SAT workers (2: this machine)")
    args = ap.parse_args()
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


if __name__ == "__main__":
    main()
