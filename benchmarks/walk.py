"""The solver's plans walked through the grid world: how many can be, and at what J.

    python benchmarks/walk.py [--sizes 8,12,20,30,40] [--products 5] [--each]
                              [--optimum] [--expansions 2000000]

For each size and mode, ``--products`` generated products (seeds 0..), two walks side by
side: ``hrcd.env.walk.walk_plan`` of CP-SAT's optimal plan's task orders, and
``hrcd.env.walk.demonstration_walk`` (the better of that walk and the walk of the solver's
best plan in level order), which is what ``TrainConfig.demonstrations`` puts in the replay.
Prints, for each, how many walked to the end and the median and worst gap of the walked
plan's J to J* (a block can bar the way to the plan's next task, and the grid world has no
move up, so the walk may reorder or hand a task over), and the median of the walk's episode
cost (−return: J plus the walking and waiting the grid world charges) above J*: what a
policy that walks an optimal plan this way pays in the env's own return. ``--each`` also
prints every product's J*, and each walk's J and episode cost.

``--optimum`` adds a third column: the grid world's own cheapest episode (``hrcd.env_optimum``,
exact A* over the env's dynamics, at most ``--expansions`` states a product; "walked" counts
the products it proved within that) and the J of its retimed plan. That episode is the best a
learner of the env's return can do, so its plan's gap to J* is the ceiling on what pure RL
reaches by the greedy policy alone.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable

from hrcd import env_optimum, generate
from hrcd.env.walk import Walk, WalkError, demonstration_walk, walk_plan
from hrcd.planning.plan import Plan
from hrcd.planning.solve import solve
from hrcd.product import Product

WALKS: dict[str, Callable[[Product, Plan], Walk]] = {
    "optimal plan": lambda product, best: walk_plan(product, best.agent_orders()),
    "demonstration": demonstration_walk,
}
OPTIMUM = "env optimum"
TITLES = {"optimal plan": "the optimal plan walked", "demonstration": "the demonstration"}


def _env_best(expansions: int) -> Callable[[Product, Plan], Walk]:
    def best(product: Product, _: Plan) -> Walk:
        try:
            found = env_optimum(product, batch=256, max_expansions=expansions)
        except RuntimeError as exc:  # more states than the cap: not proved, not counted
            raise WalkError(str(exc)) from None
        return Walk(found.actions, -found.best_return, found.plan)

    return best


def _cells(gaps: list[float], costs: list[float], products: int) -> str:
    at = sum(g < 1e-9 for g in gaps)
    med = f"{statistics.median(gaps):.2%}" if gaps else "—"
    worst = f"{max(gaps):.2%}" if gaps else "—"
    cost = f"{statistics.median(costs):.2%}" if costs else "—"
    return f"{f'{len(gaps)}/{products}':>7} {f'{at}/{len(gaps)}':>6} {med:>8} {worst:>7} {cost:>9}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", default="8,12,20,30,40")
    ap.add_argument("--products", type=int, default=5)
    ap.add_argument("--each", action="store_true", help="a line per product too")
    ap.add_argument("--optimum", action="store_true", help="the env's own best episode too")
    ap.add_argument("--expansions", type=int, default=2_000_000, help="the search's cap")
    args = ap.parse_args()
    walks = dict(WALKS)
    if args.optimum:
        walks[OPTIMUM] = _env_best(args.expansions)
    head = f"{'walked':>7} {'at J*':>6} {'gap med':>8} {'worst':>7} {'cost med':>9}"
    titles = [TITLES.get(name, name) for name in walks]
    print(f"{'':14} " + " | ".join(f"{t:<41}" for t in titles).rstrip())
    print(f"{'tasks':>5} {'mode':<8} " + " | ".join([head] * len(walks)))
    for n in (int(x) for x in args.sizes.split(",")):
        for mode in ("layered", "dag"):
            gaps: dict[str, list[float]] = {name: [] for name in walks}
            costs: dict[str, list[float]] = {name: [] for name in walks}
            for seed in range(args.products):
                product = generate(n, mode, seed)
                best = solve(product)
                for name, walk in walks.items():
                    try:
                        walked = walk(product, best)
                    except WalkError:
                        continue
                    j = walked.plan.objective
                    gaps[name].append(max(0.0, (j - best.objective) / best.objective))
                    costs[name].append(walked.cost / best.objective - 1)
                    if args.each:
                        print(
                            f"      {product.name}: J* {best.objective:g}, {name}: "
                            f"J {j:g}, episode cost {walked.cost:g}"
                        )
            cells = " | ".join(_cells(gaps[k], costs[k], args.products) for k in walks)
            print(f"{n:>5} {mode:<8} {cells}")


if __name__ == "__main__":
    main()
