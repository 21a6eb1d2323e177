"""Time to the optimum: QMIX-HRC, VDN, IQL, DQN and the online PQN-QMIX over seeds on one
product, side by side in one run.

    python benchmarks/train.py [--product examples/ms372p5s_module.yaml] [--seeds 10]
                               [--algos qmix,vdn,iql,dqn] [--seconds 120] [--jobs 1]
                               [--recipe NAME] [--set FIELD=VALUE ...]
                               [--init POLICY|generalist]

``--jobs 1`` (the default) runs the seeds one after another, each on every core (torch threads
= cores): the time a user waits for ``hrcd train``. ``--jobs 2`` runs two at a time, the
cores shared out between them (throughput, not latency).

``--recipe`` names a setting (``hrcd train --recipe``; ``demonstrations`` is not pure RL),
and ``--set`` overrides a TrainConfig field for every run (e.g. ``--set episode_limit=50``), to
measure a setting against the defaults with the same seeds. ``--init`` starts every run from
a policy's weights (``generalist``: the shipped one), as ``hrcd train --init`` does: its
architecture and a lower starting ε come with it, so those runs are fine-tuning, not
training from scratch; report them apart.

For each algorithm and seed, a run with the default config and the given wall budget.
"Reached" means the greedy plan hit J* and stayed there to the end of the run (the run stops
early after ``stop_after_optimal`` optimal evaluations in a row). Prints, per algorithm, how
many seeds reached J*, and over those the median [IQR] of the episodes, env steps and wall
seconds to the first evaluation of the final optimal streak, the final gap over all seeds,
training updates per second, the run's env steps per second (all of it: collecting,
learning, evaluating), the share of the run's time in the learner's updates, and the
seconds of the whole ``train`` call (the exact solve and the set-up included; the
interpreter's start and imports are not).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from hrcd import load_product
from hrcd.basics.recipes import DEFAULT_RECIPE, RECIPES, recipe
from hrcd.experiments.parallel import run_parallel, threads_per_job
from hrcd.learn import TrainResult, train
from hrcd.learn.config import parse_overrides
from hrcd.learn.policy import policy_path
from hrcd.learn.trainer import Trainer

ROOT = Path(__file__).resolve().parents[1]


def iqr(xs: list[float], digits: int = 0) -> str:
    if not xs:
        return "—"
    q1, med, q3 = np.percentile(xs, [25, 50, 75])
    return f"{med:,.{digits}f} [{q1:,.{digits}f}–{q3:,.{digits}f}]"


def _one(
    job: tuple[str, str, int, float, str | None, dict[str, Any]],
) -> tuple[TrainResult, float, float]:
    """One run: its result, the seconds of the whole call and of its learner's updates."""
    path, algo, seed, seconds, init, overrides = job
    spent = [0.0]
    update = Trainer.update

    def timed(self: Trainer) -> float:
        t0 = time.perf_counter()
        try:
            return update(self)
        finally:
            spent[0] += time.perf_counter() - t0

    Trainer.update = timed  # type: ignore[method-assign]
    try:
        t0 = time.perf_counter()
        r = train(load_product(path), algo, seed=seed, seconds=seconds, init=init, **overrides)
        return r, time.perf_counter() - t0, spent[0]
    finally:
        Trainer.update = update  # type: ignore[method-assign]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--algos", default="qmix,vdn,iql,dqn,pqn-qmix")
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--jobs", type=int, default=1, help="seeds run in parallel processes")
    ap.add_argument("--recipe", default=DEFAULT_RECIPE, help=f"one of {', '.join(RECIPES)}")
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE config override")
    ap.add_argument("--init", default=None, help="a policy.pt to fine-tune from, or generalist")
    args = ap.parse_args()
    try:
        overrides = recipe(args.recipe) | parse_overrides(args.set)
    except ValueError as exc:
        raise SystemExit(f"--recipe/--set: {exc}") from None
    if args.init is not None and args.recipe != DEFAULT_RECIPE:
        # as hrcd train: a fine-tuning run learns the policy's return, not the recipe's
        raise SystemExit("--recipe is for runs from random weights; not with --init")
    product = load_product(args.product)
    init = None if args.init is None else str(policy_path(args.init))
    print(
        f"product: {product.name}; budget {args.seconds:g} s per run; {args.seeds} seeds; "
        f"{args.jobs} at a time, {threads_per_job(args.jobs)} torch threads each; "
        f"overrides {overrides or 'none'}; "
        f"{'from ' + args.init if args.init else 'from random weights'}"
    )
    print(
        f"{'algo':<9} {'reached':>8} {'episodes':>20} {'env steps':>24} {'seconds':>16} "
        f"{'final gap':>10} {'updates/s':>10} {'steps/s':>8} {'updates':>8} {'call s':>16}"
    )
    for algo in args.algos.split(","):
        eps, steps, secs, gaps, rates, reached = [], [], [], [], [], 0
        speeds, shares, calls = [], [], []
        jobs = [
            (args.product, algo, seed, args.seconds, init, overrides) for seed in range(args.seeds)
        ]
        results = run_parallel(_one, jobs, args.jobs)
        for r, call, learning in results:
            gaps.append(r.gap if r.gap is not None else float("inf"))
            calls.append(call)
            last = r.metrics[-1] if r.metrics else None
            if last is not None and last["wall_seconds"] > 0:
                rates.append(r.updates / last["wall_seconds"])
                speeds.append(last["env_steps"] / last["wall_seconds"])
                shares.append(learning / last["wall_seconds"])
            if r.converged_episode is not None:
                reached += 1
                row = next(m for m in r.metrics if m["episode"] == r.converged_episode)
                eps.append(row["episode"])
                steps.append(row["env_steps"])
                secs.append(row["wall_seconds"])
        med_gap = statistics.median(gaps)
        print(
            f"{algo:<9} {reached:>5}/{args.seeds} {iqr(eps):>20} {iqr(steps):>24} "
            f"{iqr(secs, 1):>16} {med_gap:>10.2%} {statistics.median(rates or [0]):>10.1f} "
            f"{statistics.median(speeds or [0]):>8,.0f} {statistics.median(shares or [0]):>8.0%} "
            f"{iqr(calls, 1):>16}",
            flush=True,
        )


if __name__ == "__main__":
    main()
