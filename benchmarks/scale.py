"""QMIX-HRC against product size: how close the learned plan gets, and whether it finishes.

    python benchmarks/scale.py [--sizes 10,20,30,40] [--products 3] [--seeds 3]
                               [--seconds 600] [--jobs 2]

For each size and mode, ``--products`` generated products (seeds 0..) × ``--seeds``
training seeds, each run with the default config and a wall budget of ``--seconds``. Per
(size, mode): the solver's median time to J*, the share of runs whose final greedy rollout
finished a plan, the median and worst gap of the best evaluated plan (NaN: none finished),
and the median seconds to that best plan.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from typing import Any, Literal

from hrcd import generate, solve
from hrcd.learn import TrainResult, train
from hrcd.learn.parallel import run_parallel, threads_per_job


def _one(job: tuple[int, str, int, int, float]) -> TrainResult:
    n, mode, product_seed, seed, seconds = job
    m: Literal["layered", "dag"] = "layered" if mode == "layered" else "dag"
    return train(generate(n, m, product_seed), "qmix", seed=seed, seconds=seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", default="10,20,30,40")
    ap.add_argument("--products", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    print(
        f"QMIX-HRC, default config, {args.seconds:g} s per run, {args.jobs} at a time "
        f"({threads_per_job(args.jobs)} torch threads each)"
    )
    print(
        f"{'tasks':>5} {'mode':>8} {'solve s':>8} {'runs':>5} {'finished':>9} "
        f"{'median gap':>11} {'worst gap':>10} {'s to best':>10}"
    )
    for n in (int(x) for x in args.sizes.split(",")):
        for mode in ("layered", "dag"):
            solve_times = []
            for ps in range(args.products):
                t0 = time.perf_counter()
                solve(generate(n, mode, ps), time_limit=60)
                solve_times.append(time.perf_counter() - t0)
            jobs = [
                (n, mode, ps, seed, args.seconds)
                for ps in range(args.products)
                for seed in range(args.seeds)
            ]
            results = run_parallel(_one, jobs, args.jobs)
            finished = sum(r.plan is not None for r in results)
            gaps = [r.best_gap if r.best_gap is not None else math.nan for r in results]
            known = [g for g in gaps if not math.isnan(g)]
            secs: list[Any] = [
                next(m["wall_seconds"] for m in r.metrics if m["episode"] == r.best_episode)
                for r in results
                if r.best_episode is not None
            ]
            print(
                f"{n:>5} {mode:>8} {statistics.median(solve_times):>8.2f} {len(results):>5} "
                f"{finished:>5}/{len(results):<3} "
                f"{(statistics.median(known) if known else math.nan):>11.2%} "
                f"{(max(known) if known else math.nan):>10.2%} "
                f"{(statistics.median(secs) if secs else math.nan):>10.0f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
