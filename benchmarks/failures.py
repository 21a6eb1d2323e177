"""QMIX-HRC trained with robot failures, judged by E[J] in the grid world.

    python benchmarks/failures.py [--product examples/ms372p5s_module.yaml] [--fail-scale 4]
                                  [--seeds 10] [--jobs 2] [--episodes 4000] [--draws 20000]
                                  [--set FIELD=VALUE ...]

Each seed trains with failures on (``hrcd train --fail-scale K``); its greedy policy then
runs ``--draws`` failure draws in the grid world (the same draws for every seed). Printed
per seed: the policy's E[J] with walking and its 95 % interval, the gap to the grid world's
exact expected optimum (value iteration over the env's dynamics), and the same episodes
retimed without walking against the schedule-level E[J]*. Last, how many seeds are within
2 % of the grid world's optimum.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path
from typing import Any

import yaml

from hrcd import load_product
from hrcd.env.value_iteration import env_expected_optimum
from hrcd.experiments.parallel import run_parallel, threads_per_job
from hrcd.learn.config import parse_overrides
from hrcd.learn.strategy import policy_runners
from hrcd.learn.training import run_training
from hrcd.product import scale_failures
from hrcd.uncertain.dp import ExpectedDP
from hrcd.uncertain.process import Model
from hrcd.uncertain.simulate import stats

ROOT = Path(__file__).resolve().parents[1]


def _train(job: tuple[str, float, int, int, str, dict[str, Any]]) -> str:
    path, scale, seed, episodes, out, overrides = job
    product = scale_failures(load_product(path), scale)
    run_training(
        product,
        Path(path),
        Path(out),
        seed=seed,
        episodes=episodes,
        train_failures=True,
        overwrite=True,
        product_text=yaml.safe_dump(product.to_dict(), sort_keys=False),
        **overrides,
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--fail-scale", type=float, default=4.0)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=4000)
    ap.add_argument("--draws", type=int, default=20_000)
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE config override")
    args = ap.parse_args()
    overrides = parse_overrides(args.set)
    written = load_product(args.product)
    model = Model(written, args.fail_scale)
    grid = env_expected_optimum(written, args.fail_scale).expected_cost
    schedule = ExpectedDP(model).value()
    draws = model.draw(args.draws, 0)
    print(
        f"{written.name}, failures × {args.fail_scale:g}; {args.seeds} seeds of "
        f"{args.episodes:,} episodes, {args.jobs} at a time ({threads_per_job(args.jobs)} "
        f"torch threads each); overrides {overrides or 'none'}; {args.draws:,} draws"
    )
    print(f"grid world's expected optimum {grid:.2f}; schedule-level E[J]* {schedule:.2f}")
    print(f"{'seed':>4} {'E[J] grid':>10} {'± 95 %':>7} {'gap':>7} {'E[J] retimed':>13} {'gap':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        jobs = [
            (args.product, args.fail_scale, seed, args.episodes, f"{tmp}/s{seed}", overrides)
            for seed in range(args.seeds)
        ]
        gaps = []
        for seed, run in enumerate(run_parallel(_train, jobs, args.jobs)):
            walk, retimed = policy_runners(Path(run))
            w, r = stats(walk(model, draws)), stats(retimed(model, draws))
            gaps.append((w.mean - grid) / grid)
            print(
                f"{seed:>4} {w.mean:>10.2f} {w.ci95:>7.2f} {gaps[-1]:>7.2%} {r.mean:>13.2f} "
                f"{(r.mean - schedule) / schedule:>7.2%}",
                flush=True,
            )
    within = sum(g <= 0.02 for g in gaps)
    print(
        f"within 2 % of the grid optimum: {within}/{len(gaps)}; median gap "
        f"{statistics.median(gaps):.2%}"
    )


if __name__ == "__main__":
    main()
