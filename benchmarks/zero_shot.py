"""A policy file planning products it never saw, against CP-SAT's J*, product by product.

    python benchmarks/zero_shot.py [POLICY] [--products 30] [--tasks 9-12] [--sizes 6,10,20,40]
                                   [--per-size 3] [--samples 64] [--first-seed 0]
                                   [--teams H+R,...]

POLICY is a ``policy.pt`` (``hrcd train --products`` writes one in its run directory) or a
run directory; without it, the generalist shipped with hrcd. Three sets, every product
planned zero-shot (no training) in the deterministic grid world twice, side by side: by the
greedy rollout alone and by the best of ``--samples`` rollouts (the greedy one and the rest
sampled near-greedily, as ``hrcd plan --product`` reads plans):

- ``generated``: ``--products`` products ``hrcd.generate(n, mode, seed)`` with n spread over
  ``--tasks``, the modes alternating and the product seed = ``--first-seed`` + its index
  (from 0: the set of ``benchmarks/generated.py``; a pool of ``hrcd train --products``
  draws its seeds from 1,000,000 up, so none of these is in it);
- ``examples``: the two shipped product files;
- ``sizes``: ``--per-size`` products of each size in ``--sizes`` (DAG and layered in turn,
  seeds 100 + k).

With ``--teams``, every generated and sized product is given a team, the compositions in
turn (``hrcd.product.generate.with_drawn_team`` seeded by the product's seed, as a training
pool gives them), and the examples are the two team files; a policy whose agents
cannot read a product's team (one trained with agent ids, on another team size) says so in
its row. Every plan is checked again by the plan checker (``hrcd.planning.make_plan``, or
``make_plan`` for a team: precedence, who can do what, one task at a time per agent and
zone, the tool changes), independently of the grid world, and its J recomputed.

Each row: J* and the two plans' gaps ("unfinished": no rollout reached the end within the
step limit); each set ends with the finished share, the median gap (an unfinished plan
counts as an infinite gap), the worst finished gap and the seconds per plan.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import torch

from hrcd import generate, load_product
from hrcd.cli.app import PLAN_SAMPLES
from hrcd.learn.policy import Policy, load_policy_file, policy_path
from hrcd.planning.plan import Plan, gap, make_plan
from hrcd.product import Product
from hrcd.product.generate import series, with_drawn_team
from hrcd.runs import RunError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _gap(plan: Plan | None, optimum: float) -> float:
    return math.inf if plan is None else max(0.0, gap(plan.objective, optimum))


def _checked(product: Product, plan: Plan | None) -> bool:
    """The plan passes the plan checker, which recomputes the same J (None passes: there
    is nothing to check)."""
    if plan is None:
        return True
    if product.is_pair:
        again = make_plan(product, plan.schedule)
    else:
        again = make_plan(product, plan.schedule, plan.tool_changes)
    return math.isclose(again.objective, plan.objective, rel_tol=1e-9, abs_tol=1e-9)


def teamed(product: Product, team: tuple[int, int] | None, seed: int) -> Product:
    """``product`` in a cell of ``team`` (humans, robots), seeded; None: as it is."""
    return product if team is None else with_drawn_team(product, *team, seed)


def _summary(gaps: list[float]) -> str:
    finished = [g for g in gaps if math.isfinite(g)]
    median = statistics.median(gaps)
    worst = f"{max(finished):.2%}" if finished else "—"
    shown = "unfinished" if math.isinf(median) else f"{median:.2%}"
    return f"{len(finished)}/{len(gaps)} finished, median gap {shown}, worst finished {worst}"


def _shown(g: float) -> str:
    return "unfinished" if math.isinf(g) else f"{g:.2%}"


def _set(policy: Policy, name: str, products: list[Product], samples: int) -> None:
    if not products:
        return
    print(f"\n{name}")
    best = f"best of {samples}"
    print(f"{'product':<34} {'tasks':>5} {'team':>5} {'J*':>8} {'greedy':>11} {best:>11}")
    greedy, sampled, seconds, checked = [], [], [0.0, 0.0], 0
    for p in products:
        start = time.perf_counter()
        try:
            setup, one = policy.plan(p)
        except RunError:
            print(f"{p.name[:34]:<34} {len(p.tasks):>5} {'':>8} {'refused: its team':>23}")
            continue
        seconds[0] += time.perf_counter() - start
        start = time.perf_counter()
        _, many = policy.plan(p, samples, setup=setup)
        seconds[1] += time.perf_counter() - start
        greedy.append(_gap(one.plan, setup.optimum))
        sampled.append(_gap(many.plan, setup.optimum))
        checked += _checked(p, one.plan) and _checked(p, many.plan)
        team = "+".join(str(sum(a.kind == k for a in p.team)) for k in ("human", "robot"))
        print(
            f"{p.name[:34]:<34} {len(p.tasks):>5} {team:>5} {setup.optimum:>8.6g} "
            f"{_shown(greedy[-1]):>11} {_shown(sampled[-1]):>11}"
        )
    n = len(greedy)
    if not n:
        return
    print(f"{name}, greedy: {_summary(greedy)}, {seconds[0] / n:.2f} s per plan (J* included)")
    print(f"{name}, {best}: {_summary(sampled)}, {seconds[1] / n:.2f} s per plan (J* known)")
    print(f"{name}: {checked}/{n} products' plans pass the plan checker with the same J")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("policy", nargs="?", type=Path, default=None)
    ap.add_argument("--products", type=int, default=30)
    ap.add_argument("--tasks", default="9-12")
    ap.add_argument("--sizes", default="6,10,20,40")
    ap.add_argument("--per-size", type=int, default=3)
    ap.add_argument("--samples", type=int, default=PLAN_SAMPLES)
    ap.add_argument("--first-seed", type=int, default=0, help="the generated set's first seed")
    ap.add_argument("--teams", default="", help="team compositions in turn, e.g. 2+2,1+3")
    args = ap.parse_args()
    teams: list[tuple[int, int] | None] = [
        (int(h), int(r)) for h, r in (t.split("+") for t in args.teams.split(",") if t)
    ] or [None]
    torch.set_num_threads(1)
    path = policy_path(args.policy or "generalist")
    policy = load_policy_file(path)
    print(f"policy: {path}")
    lo, hi = (int(x) for x in args.tasks.split("-"))
    k0 = args.first_seed
    generated = [
        teamed(generate(n, mode, seed), teams[i % len(teams)], seed)
        for i, (n, mode, seed) in enumerate(series(args.products, lo, hi, k0))
    ]
    name = f"generated ({args.products} products, {args.tasks} tasks, seeds from {k0})"
    _set(policy, name, generated, args.samples)
    examples = [
        p
        for p in (load_product(f) for f in sorted(EXAMPLES.glob("*.yaml")))
        if p.is_pair == (teams == [None])
    ]
    _set(policy, "examples", examples, args.samples)
    sized = [
        teamed(generate(n, ("dag", "layered")[k % 2], 100 + k), teams[k % len(teams)], 100 + k)
        for n in (int(s) for s in args.sizes.split(",") if s.strip())
        for k in range(args.per_size)
    ]
    _set(policy, "sizes", sized, args.samples)


if __name__ == "__main__":
    main()
