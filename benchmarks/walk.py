"""The solver's plans walked through the grid world: how many can be, and at what J.

    python benchmarks/walk.py [--sizes 8,12,20,30,40] [--products 5]

For each size and mode, ``--products`` generated products (seeds 0..): CP-SAT's optimal
plan, then ``hrcd.env.walk.walk_plan`` of its task orders. Prints how many walked to the
end, the median and worst gap of the walked plan's J to J* (a block can bar the way to the
plan's next task, and the grid world has no move up, so the walk may reorder or hand a task
over). These walks are what ``TrainConfig.demonstrations`` puts in the replay.
"""

from __future__ import annotations

import argparse
import statistics

from hrcd import generate
from hrcd.env.walk import WalkError, walk_plan
from hrcd.solver import solve


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", default="8,12,20,30,40")
    ap.add_argument("--products", type=int, default=5)
    args = ap.parse_args()
    print(f"{'tasks':>5} {'mode':<8} {'walked':>7} {'at J*':>6} {'gap med':>8} {'worst':>7}")
    for n in (int(x) for x in args.sizes.split(",")):
        for mode in ("layered", "dag"):
            gaps, walked = [], 0
            for seed in range(args.products):
                product = generate(n, mode, seed)
                best = solve(product)
                try:
                    walk = walk_plan(product, best.task_orders())
                except WalkError:
                    continue
                walked += 1
                gaps.append(max(0.0, (walk.plan.objective - best.objective) / best.objective))
            at = sum(g < 1e-9 for g in gaps)
            med = f"{statistics.median(gaps):.2%}" if gaps else "—"
            worst = f"{max(gaps):.2%}" if gaps else "—"
            print(
                f"{n:>5} {mode:<8} {f'{walked}/{args.products}':>7} "
                f"{f'{at}/{walked}':>6} {med:>8} {worst:>7}"
            )


if __name__ == "__main__":
    main()
