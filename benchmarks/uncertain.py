"""Planning under failures: how long the exact expected-cost optimum takes, and how fast
strategies simulate.

    python benchmarks/uncertain.py [--repeats 3] [--episodes 20000]

Part 1, one row per product: the schedule-level dynamic programme (E[J]*, its states, the
median of ``--repeats`` wall times) and the grid world's expected optimum (value iteration
over the env's own dynamics). Products: the paper module at fail_scale 1 and 4, and three
generated 12-task DAG products with screw failures (p 0.2), and two where every task both
roles can do may fail, with verification up to 3 steps (a larger state space).

Part 2: episodes per second of ``static``, ``replan`` and ``optimal`` on the paper module at
fail_scale 4, side by side: the per-episode stepper on every draw, and the simulator, which
runs each distinct draw once (what ``hrcd simulate`` does); their ratio.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
import numpy.typing as npt

from hrcd import generate, load_product, solve
from hrcd.basics.limits import TooLargeError
from hrcd.env.value_iteration import EnvExpected, env_expected_optimum
from hrcd.product import Product
from hrcd.uncertain.dp import ExpectedDP
from hrcd.uncertain.process import Model
from hrcd.uncertain.simulate import run_strategy
from hrcd.uncertain.strategies import (
    Episode,
    OptimalPolicy,
    QueuePolicy,
    ReplanPolicy,
    Strategy,
    run_episode,
)

PAPER = Path(__file__).resolve().parents[1] / "examples" / "ms372p5s_module.yaml"


def _median_seconds(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def part1(repeats: int) -> None:
    paper = load_product(PAPER)
    cases: list[tuple[str, Product, float]] = [
        ("paper module", paper, 1.0),
        ("paper module", paper, 4.0),
    ]
    for seed in range(3):
        cases.append((f"12-task DAG seed {seed}", generate(12, "dag", seed, fail_prob=0.2), 1.0))
    for seed in range(2):  # every task both can do may fail, with verification: larger
        p = generate(12, "dag", seed, fail_prob=0.2, fail_screwless=True, max_verify=3)
        cases.append((f"12 DAG all-fail seed {seed}", p, 1.0))
    print(
        f"{'product':<22} {'K':>3} {'J*':>8} {'E[J]*':>9} {'states':>9} {'DP s':>7} "
        f"{'grid E*':>9} {'grid states':>11} {'grid s':>7}"
    )
    for name, p, k in cases:
        try:
            dp_s, value = _median_seconds(partial(_dp, p, k), repeats)
        except TooLargeError as exc:
            print(f"{name:<22} {k:>3g} {solve(p).objective:>8.2f}  {exc}")
            continue
        assert isinstance(value, tuple)
        grid = ""
        if len(p.tasks) <= 10:
            g_s, g = _median_seconds(partial(env_expected_optimum, p, k), repeats)
            assert isinstance(g, EnvExpected)
            grid = f"{g.expected_cost:>9.2f} {g.states:>11,} {g_s:>7.2f}"
        print(
            f"{name:<22} {k:>3g} {solve(p).objective:>8.2f} {value[0]:>9.2f} {value[1]:>9,} "
            f"{dp_s:>7.2f} {grid}"
        )


def _dp(p: Product, k: float) -> tuple[float, int]:
    dp = ExpectedDP(Model(p, k))
    return dp.value(), dp.states


def _every(model: Model, strategy: Strategy, draws: npt.NDArray[np.int64]) -> list[Episode]:
    return [run_episode(model, strategy, d) for d in draws]


def part2(episodes: int, repeats: int) -> None:
    p = load_product(PAPER)
    model = Model(p, 4.0)
    plan = solve(p)
    dp = ExpectedDP(model)
    dp.value()
    draws = model.draw(episodes, 0)
    strategies: dict[str, Callable[[], Strategy]] = {
        "static": lambda: QueuePolicy.of_plan(model, plan),
        "replan": lambda: ReplanPolicy(model, plan),
        "optimal": lambda: OptimalPolicy(dp),
    }
    print(f"\n{episodes:,} episodes of the paper module at fail_scale 4 (episodes per second)")
    print(f"{'strategy':<10} {'every draw':>12} {'distinct draws':>15} {'ratio':>7}")
    for name, make in strategies.items():
        strategy = make()
        strategy_b = make()
        t_all, _ = _median_seconds(partial(_every, model, strategy, draws), repeats)
        t_once, _ = _median_seconds(partial(run_strategy, model, strategy_b, draws), repeats)
        print(
            f"{name:<10} {episodes / t_all:>12,.0f} {episodes / t_once:>15,.0f} "
            f"{t_all / t_once:>6.1f}×"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=20_000)
    args = ap.parse_args()
    part1(args.repeats)
    part2(args.episodes, args.repeats)


if __name__ == "__main__":
    main()
