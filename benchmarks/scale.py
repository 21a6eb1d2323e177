"""QMIX-HRC against product size: gap to J*, finished plans, time, and the solver's time.

    python benchmarks/scale.py [--sizes 10,20,30,40] [--modes dag,layered] [--products 3]
                               [--seeds 3] [--first-seed 0] [--episodes N] [--seconds 600]
                               [--jobs 2] [--recipe NAME] [--set FIELD=VALUE ...]
                               [--label TEXT]

Every (size, mode, product seed 0..P-1, training seed 0..S-1) is one run of ``hrcd.train``
with the default config plus ``--set`` overrides, ``--jobs`` at a time; without
``--episodes`` each run has the default budget of its product's size (4,000 episodes per 10
tasks). Per size and mode it prints: the runs that end with a plan (a run's plan is its
best evaluated policy's), the median and worst gap of those plans (a run without one counts
as an infinite gap, printed "none"), the same for the last policy's plans
(``last_plan.json``), the runs at J*, the median seconds to the run's plan (the evaluation
where it first appeared), and CP-SAT's median time to prove J*.

``--recipe demonstrations`` (or ``--set demonstrations=64``) measures learning from the
solver's demonstrations, which is not pure RL: report such rows apart from the default's.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from typing import Any

from hrcd import generate
from hrcd.basics.recipes import DEFAULT_RECIPE, RECIPES, recipe
from hrcd.experiments.parallel import run_parallel
from hrcd.learn import train
from hrcd.learn.config import parse_overrides
from hrcd.planning.plan import at_optimum
from hrcd.planning.solve import solve

Job = tuple[int, str, int, int, int | None, float, dict[str, Any]]


def _one(job: Job) -> dict[str, Any]:
    n, mode, pseed, seed, episodes, seconds, overrides = job
    product = generate(n, mode, pseed)  # type: ignore[arg-type]
    t0 = time.perf_counter()
    solve(product)
    solver_s = time.perf_counter() - t0
    r = train(product, "qmix", seed=seed, episodes=episodes, seconds=seconds, **overrides)
    best_s = math.inf
    if r.best_episode is not None:
        best_s = next(row["wall_seconds"] for row in r.metrics if row["episode"] >= r.best_episode)
    return {
        "name": product.name,
        "seed": seed,
        "episodes": r.metrics[-1]["episode"] if r.metrics else 0,
        "tasks": n,
        "mode": mode,
        "gap": math.inf if r.gap is None else max(0.0, r.gap),
        "last_gap": math.inf if r.last_gap is None else max(0.0, r.last_gap),
        "at_optimum": r.plan is not None and at_optimum(r.plan.objective, r.optimum),
        "best_seconds": best_s,
        "solver_seconds": solver_s,
    }


def _print_run(r: dict[str, Any]) -> None:
    print(
        f"  {r['name']:<26} seed {r['seed']}: result {_pct(r['gap']):>7}, last "
        f"{_pct(r['last_gap']):>7}, {int(r['episodes']):,} episodes",
        flush=True,
    )


def _pct(x: float) -> str:
    return "none" if math.isinf(x) else f"{x:.2%}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", default="10,20,30,40")
    ap.add_argument("--modes", default="dag,layered")
    ap.add_argument("--products", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0, help="training seeds from this one")
    ap.add_argument("--episodes", type=int, default=None, help="default: by product size")
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--recipe", default=DEFAULT_RECIPE, help=f"one of {', '.join(RECIPES)}")
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE config override")
    ap.add_argument("--label", default="", help="a name for the overrides in the table")
    args = ap.parse_args()
    try:
        overrides = recipe(args.recipe) | parse_overrides(args.set)
    except ValueError as exc:
        raise SystemExit(f"--recipe/--set: {exc}") from None
    sizes = [int(s) for s in args.sizes.split(",")]
    modes = args.modes.split(",")
    jobs: list[Job] = [
        (n, mode, p, s, args.episodes, args.seconds, overrides)
        for n in sizes
        for mode in modes
        for p in range(args.products)
        for s in range(args.first_seed, args.first_seed + args.seeds)
    ]
    named = [f"--recipe {args.recipe}"] if args.recipe != DEFAULT_RECIPE else []
    label = args.label or " ".join(named + args.set) or "defaults (pure RL)"
    print(
        f"qmix, {label}; {args.products} products × {args.seeds} seeds per size and mode; "
        f"{'the default budget' if args.episodes is None else f'{args.episodes:,} episodes'} "
        f"or {args.seconds:g} s per run, {args.jobs} at a time",
        flush=True,
    )
    t0 = time.perf_counter()
    # each run's line as it finishes: a long sweep that is cut keeps what it measured
    rows = run_parallel(_one, jobs, args.jobs, on_done=lambda _, r: _print_run(r))
    print(
        f"{'tasks':>5} {'mode':<8} {'finished':>9} {'gap med':>8} {'worst':>8} "
        f"{'last med':>9} {'worst':>8} {'at J*':>6} {'s to best':>10} {'CP-SAT s':>9}"
    )
    for n in sizes:
        for mode in modes:
            rs = [r for r in rows if r["tasks"] == n and r["mode"] == mode]
            done = sum(not math.isinf(r["gap"]) for r in rs)
            gaps = [r["gap"] for r in rs]
            last = [r["last_gap"] for r in rs]
            secs = [r["best_seconds"] for r in rs if not math.isinf(r["best_seconds"])]
            at = sum(r["at_optimum"] for r in rs)
            to_best = f"{statistics.median(secs):.0f}" if secs else "—"
            solver = statistics.median(r["solver_seconds"] for r in rs)
            print(
                f"{n:>5} {mode:<8} {f'{done}/{len(rs)}':>9} {_pct(statistics.median(gaps)):>8} "
                f"{_pct(max(gaps)):>8} {_pct(statistics.median(last)):>9} {_pct(max(last)):>8} "
                f"{f'{at}/{len(rs)}':>6} {to_best:>10} {solver:>9.2f}"
            )
    print(f"wall {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
