"""A trained policy file on products it never trained on: planned zero-shot against
CP-SAT's J* (``zero-shot``), and as the start of training against training from scratch
(``fine-tune``).

    python benchmarks/policy.py [zero-shot|fine-tune] [POLICY] [options]

``zero-shot`` (the default) — a policy file planning products it never saw, against
CP-SAT's J*, product by product.

    python benchmarks/policy.py [POLICY] [--products 30] [--tasks 9-12] [--sizes 6,10,20,40]
                                [--per-size 3] [--samples 64] [--first-seed 0]
                                [--teams H+R,...]

POLICY is a ``policy.pt`` (``hrcd train --products`` writes one in its run directory) or a
run directory; without it, the generalist shipped with hrcd. Three sets, every product
planned zero-shot (no training) in the deterministic grid world twice, side by side: by the
greedy rollout alone and by the best of ``--samples`` rollouts (the greedy one and the rest
sampled near-greedily, as ``hrcd plan --product`` reads plans):

- ``generated``: ``--products`` products ``hrcd.generate(n, mode, seed)`` with n spread over
  ``--tasks``, the modes alternating and the product seed = ``--first-seed`` + its index
  (from 0: the generated set of the benchmarks' sweeps, ``series`` in a sweep file; a
  pool of ``hrcd train --products`` draws its seeds from 1,000,000 up, so none of these is in it);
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

``fine-tune`` — fine-tuning from a policy against training from scratch, on one product,
seed by seed.

    python benchmarks/policy.py fine-tune [POLICY] [--product examples/ms372p5s_module.yaml]
                                          [--seeds 10] [--jobs 2] [--set FIELD=VALUE ...]
                                          [--tune-set FIELD=VALUE ...]

POLICY is a ``policy.pt`` or a run directory (default: the shipped generalist). Every seed
trains twice with the same config: from random weights and from POLICY's (``--init``); both
take POLICY's architecture (observation, mixer, sizes), the return it learned (its reward
scale, shaping and time-out charge, which ``hrcd train --init`` takes) and ``--set``, so the
start is the only difference but for the lower starting ε of a fine-tuning run and
``--tune-set``.
Each run stops as the default run does (15 evaluations in a row at J*, or the budget).
Prints per seed the first evaluation episode from which the greedy plan stays at J*
(``converged``), the first at J* at all, and the wall seconds; then the medians and the
ratio scratch / fine-tuned (a run that never converges counts as its whole budget).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import torch

from hrcd import generate, load_product
from hrcd.basics.limits import PLAN_SAMPLES
from hrcd.experiments.parallel import run_parallel
from hrcd.learn import TrainConfig, train
from hrcd.learn.config import ARCHITECTURE, RETURN_DEFINITION, parse_overrides
from hrcd.learn.policy import Policy, load_policy_file, policy_path
from hrcd.planning.plan import Plan, at_optimum, gap, make_plan
from hrcd.product import Product
from hrcd.product.generate import series, with_drawn_team
from hrcd.runs import RunError

# ---------------------------------------------------------------------- zero-shot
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


def zero_shot_main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(
        prog="policy.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("policy", nargs="?", type=Path, default=None)
    ap.add_argument("--products", type=int, default=30)
    ap.add_argument("--tasks", default="9-12")
    ap.add_argument("--sizes", default="6,10,20,40")
    ap.add_argument("--per-size", type=int, default=3)
    ap.add_argument("--samples", type=int, default=PLAN_SAMPLES)
    ap.add_argument("--first-seed", type=int, default=0, help="the generated set's first seed")
    ap.add_argument("--teams", default="", help="team compositions in turn, e.g. 2+2,1+3")
    args = ap.parse_args(argv)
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


# ---------------------------------------------------------------------- fine-tune
ROOT = Path(__file__).resolve().parents[1]


def _one(job: tuple[str, str | None, int, dict[str, Any]]) -> dict[str, Any]:
    product_path, init, seed, overrides = job
    r = train(load_product(product_path), seed=seed, init=init, **overrides)
    first = next(
        (int(m["episode"]) for m in r.metrics if at_optimum(m["plan_objective"], r.optimum)),
        None,
    )
    budget = r.setup.episodes if r.setup is not None else 0
    return {
        "init": init is not None,
        "seed": seed,
        "converged": r.converged_episode,
        "first": first,
        "budget": budget,
        "seconds": r.metrics[-1]["wall_seconds"] if r.metrics else 0.0,
    }


def fine_tune_main(argv: list[str]) -> None:
    """``policy.py fine-tune``."""
    ap = argparse.ArgumentParser(
        prog="policy.py fine-tune",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("policy", nargs="?", type=Path, default=None)
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE config override")
    ap.add_argument(
        "--tune-set", action="append", default=[], help="FIELD=VALUE for the fine-tuned runs only"
    )
    args = ap.parse_args(argv)
    policy = policy_path(args.policy or "generalist")
    overrides = parse_overrides(args.set)
    tuning = {**overrides, **parse_overrides(args.tune_set)}
    from hrcd.learn.policy import fine_tune_config, load_policy_file

    # what a fine-tuning run takes from the policy but its weights and its lower ε
    tuned = fine_tune_config(TrainConfig(), load_policy_file(policy))
    taken = (*ARCHITECTURE, *RETURN_DEFINITION, "reward_scale")
    scratch: dict[str, Any] = {k: getattr(tuned, k) for k in taken}
    jobs: list[tuple[str, str | None, int, dict[str, Any]]] = [
        (args.product, None, s, {**scratch, **overrides}) for s in range(args.seeds)
    ]
    jobs += [(args.product, str(policy), s, tuning) for s in range(args.seeds)]
    rows = run_parallel(_one, jobs, args.jobs)
    print(f"{args.product}, policy {policy}, overrides {overrides or 'none'}")
    print(f"fine-tuned runs' overrides: {tuning or 'none'}")
    print(f"{'start':<11} {'seed':>4} {'converged':>10} {'first J*':>9} {'seconds':>8}")
    for r in rows:
        conv = "—" if r["converged"] is None else str(r["converged"])
        first = "—" if r["first"] is None else str(r["first"])
        start = "fine-tuned" if r["init"] else "scratch"
        print(f"{start:<11} {r['seed']:>4} {conv:>10} {first:>9} {r['seconds']:>8.1f}")
    med = {}
    for init in (False, True):
        group = [r for r in rows if r["init"] == init]
        med[init] = (
            statistics.median(r["converged"] or r["budget"] for r in group),
            statistics.median(r["first"] or r["budget"] for r in group),
            statistics.median(r["seconds"] for r in group),
            sum(r["converged"] is not None for r in group),
        )
    for init, (conv, first, secs, n) in med.items():
        print(
            f"{'fine-tuned' if init else 'scratch'}: {n}/{args.seeds} converge; median "
            f"converged episode {conv:g}, first at J* {first:g}, {secs:.1f} s"
        )
    print(
        f"ratio scratch / fine-tuned: converged {med[False][0] / max(1, med[True][0]):.2f}×, "
        f"first at J* {med[False][1] / max(1, med[True][1]):.2f}×"
    )


PARTS = {
    "zero-shot": zero_shot_main,
    "fine-tune": fine_tune_main,
}


def main() -> None:
    argv = sys.argv[1:]
    part = argv.pop(0) if argv and argv[0] in PARTS else "zero-shot"
    PARTS[part](argv)


if __name__ == "__main__":
    main()
