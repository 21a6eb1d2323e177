"""QMIX-HRC on generated products: the gap of the learned plan to J*, product by product.

    python benchmarks/generated.py [--products 6] [--tasks 8-12] [--seconds 300] [--jobs 2]
                                   [--algo qmix] [--seed 0] [--seeds 1] [--recipe NAME]
                                   [--set FIELD=VALUE ...] [--init POLICY|generalist]
                                   [--teams H+R,...]

Products are ``hrcd.generate(n, mode, seed)`` with n spread over the task range, the modes
alternating (layered, dag) and the product seed = its index; with ``--teams`` (e.g.
``1+2,2+2,1+3``) product i is put in a cell of the i-th composition, cycling
(``hrcd.product.generate.with_team``: H operators and R robots, the first robot changing tools).
Every run uses the training seeds ``--seed`` to ``--seed + --seeds − 1``, the default config
(or ``--recipe``'s, plus ``--set`` overrides) and the wall budget;
``--init`` starts every run from a policy's weights (``generalist``: the shipped one), as
``hrcd train --init`` does.
Prints one row per product and the median gap, counting a plan that does not finish as an
infinite gap:

- ``J*``: CP-SAT's optimum; ``env best``: the cost of the grid world's best episode (exact
  search, walking included) and, after the slash, the J of that episode's retimed plan
  (pair products only: the search over 4^N joint actions is for small teams);
- ``episode``: the cost of the learned policy's greedy episode, ``plan J`` its retimed plan;
- ``gap``: the run's plan (the best evaluated policy's) against J*; ``last``: the gap of
  the last policy's plan (what ``last_plan.json`` holds); ``vs env``: the episode cost
  against the env's best, which is what the agents optimise (the env's best plan can itself
  be above J*: the episode with the least walking need not carry the best schedule).
"""

from __future__ import annotations

import argparse
import math
import statistics
from typing import Any

from hrcd import env_optimum, generate
from hrcd.basics.recipes import DEFAULT_RECIPE, RECIPES, recipe
from hrcd.experiments.parallel import run_parallel
from hrcd.learn import train
from hrcd.learn.config import parse_overrides
from hrcd.learn.policy import policy_path
from hrcd.planning.plan import at_optimum
from hrcd.planning.plan import gap as relative_gap
from hrcd.product.generate import series, with_team

Job = tuple[int, str, int, tuple[int, int] | None, str, int, float, str | None, dict[str, Any]]


def _one(job: Job) -> dict[str, Any]:
    n, mode, pseed, team, algo, seed, seconds, init, overrides = job
    product = generate(n, mode, pseed)  # type: ignore[arg-type]
    if team is not None:
        product = with_team(product, *team, seed=pseed)
    r = train(product, algo, seed=seed, seconds=seconds, init=init, **overrides)
    best = env_optimum(product) if product.is_pair else None
    return {
        "env_best": math.nan if best is None else -best.best_return,
        "env_plan": math.nan if best is None else best.plan.objective,
        "seed": seed,
        "episode_cost": r.episode_cost if r.plan is not None else math.inf,
        "name": product.name + ("" if team is None else f" {team[0]}+{team[1]}"),
        "tasks": n,
        "mode": mode,
        "optimum": r.optimum,
        "plan": None if r.plan is None else r.plan.objective,
        "gap": math.inf if r.gap is None else r.gap,
        "last_gap": math.inf if r.last_gap is None else r.last_gap,
        "converged": r.converged_episode,
        "episodes": r.metrics[-1]["episode"] if r.metrics else 0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--products", type=int, default=6)
    ap.add_argument("--tasks", default="8-12", help="task range, e.g. 8-12")
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--algo", default="qmix")
    ap.add_argument("--seed", type=int, default=0, help="training seed of every run")
    ap.add_argument("--seeds", type=int, default=1, help="training seeds per product")
    ap.add_argument("--teams", default=None, help="team compositions H+R, e.g. 1+2,2+2,1+3")
    ap.add_argument("--recipe", default=DEFAULT_RECIPE, help=f"one of {', '.join(RECIPES)}")
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE config override")
    ap.add_argument("--init", default=None, help="a policy.pt to fine-tune from, or generalist")
    args = ap.parse_args()
    lo, hi = (int(x) for x in args.tasks.split("-"))
    try:
        overrides = recipe(args.recipe) | parse_overrides(args.set)
    except ValueError as exc:
        raise SystemExit(f"--recipe/--set: {exc}") from None
    if args.init is not None and args.recipe != DEFAULT_RECIPE:
        # as hrcd train: a fine-tuning run learns the policy's return, not the recipe's
        raise SystemExit("--recipe is for runs from random weights; not with --init")
    init = None if args.init is None else str(policy_path(args.init))
    teams: list[tuple[int, int] | None] = [None]
    if args.teams:
        pairs = [c.split("+") for c in args.teams.split(",")]
        teams = [(int(h), int(r)) for h, r in pairs]
    jobs: list[Job] = []
    for i, (n, mode, pseed) in enumerate(series(args.products, lo, hi)):
        team = teams[i % len(teams)]
        for seed in range(args.seed, args.seed + args.seeds):
            jobs.append((n, mode, pseed, team, args.algo, seed, args.seconds, init, overrides))
    seeds = f"{args.seed}" if args.seeds == 1 else f"{args.seed}–{args.seed + args.seeds - 1}"
    print(
        f"{args.algo}, training seeds {seeds}, {args.seconds:g} s per run, overrides "
        f"{overrides or 'none'}; {'from ' + args.init if args.init else 'from random weights'}"
    )
    print(
        f"{'product':<40} {'seed':>4} {'J*':>7} {'env best':>15} {'episode':>8} {'plan J':>8} "
        f"{'gap':>10} "
        f"{'last':>7} {'vs env':>7} {'converged':>10} {'episodes':>9}"
    )
    rows = run_parallel(_one, jobs, args.jobs)
    for r in rows:
        plan = "—" if r["plan"] is None else f"{r['plan']:.6g}"
        # (J − J*) can come out as −1e-15 at J*: print that as 0
        gap = "unfinished" if math.isinf(r["gap"]) else f"{max(0.0, r['gap']):.2%}"
        last = "—" if math.isinf(r["last_gap"]) else f"{max(0.0, r['last_gap']):.2%}"
        conv = "—" if r["converged"] is None else str(r["converged"])
        env, vs = "—", "—"
        if not math.isnan(r["env_best"]):
            env = f"{r['env_best']:.6g} / {r['env_plan']:.6g}"
            vs = f"{max(0.0, relative_gap(r['episode_cost'], r['env_best'])):.2%}"
        print(
            f"{r['name']:<40} {r['seed']:>4} {r['optimum']:>7.6g} {env:>15} "
            f"{r['episode_cost']:>8.6g} {plan:>8} {gap:>10} {last:>7} {vs:>7} {conv:>10} "
            f"{int(r['episodes']):>9}"
        )
    med = statistics.median(r["gap"] for r in rows)
    med_last = statistics.median(r["last_gap"] for r in rows)
    reached = sum(r["plan"] is not None and at_optimum(r["plan"], r["optimum"]) for r in rows)
    unfinished = sum(r["plan"] is None for r in rows)
    gaps = sorted(max(0.0, r["gap"]) for r in rows)
    spread = f"worst {gaps[-1]:.2%}" if not math.isinf(gaps[-1]) else "worst: no plan"
    line = (
        f"median gap {med:.2%}, {spread} (last policies' plans: {max(0.0, med_last):.2%}); "
        f"at J*: {reached}/{len(rows)}; without a plan: {unfinished}/{len(rows)}"
    )
    paired = [r for r in rows if not math.isnan(r["env_best"])]
    if paired:
        env_gap = statistics.median(
            max(0.0, relative_gap(r["env_plan"], r["optimum"])) for r in paired
        )
        at_env = sum(at_optimum(r["episode_cost"], r["env_best"]) for r in paired)
        line += (
            f"; the env's best episodes' plans: median gap {env_gap:.2%}; the learned episode "
            f"at the env's best: {at_env}/{len(paired)}"
        )
    print(line)


if __name__ == "__main__":
    main()
