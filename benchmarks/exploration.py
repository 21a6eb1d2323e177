"""How often ε's random exploration finishes an episode, by step limit and random action rule.

    python benchmarks/exploration.py [--sizes 10,12,20] [--modes dag,layered] [--products 5]
                                     [--limits 1,2,4] [--episodes 200] [--seed 0]

For each generated product (size, mode, product seed 0..P-1) it plays ``--episodes`` episodes
at ε = 1 (every action random, as in the first training episodes) in the vectorized env with
the run's default step limit × each factor of ``--limits``, and prints the share that finish
every task: with the random action uniform over the available ones (PyMARL's ε-greedy, the
default) and with ``explore_moves`` (standing only where no move is available). An agent
that never sees a finished episode never learns what finishing is worth (docs/results.md,
"Why pure RL does not finish a 20-task product").
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
import torch

from hrcd import generate
from hrcd.env.core import N_ACTIONS
from hrcd.env.options import EnvOptions
from hrcd.env.vector import VecEnv
from hrcd.learn import TrainConfig
from hrcd.learn.acting import select_actions
from hrcd.learn.setup import solve_setup


def finished_share(vec: VecEnv, moves: bool, seed: int) -> float:
    """The share of ``vec``'s episodes (one per env) that random actions finish."""
    rng = np.random.default_rng(seed)
    _, _, avail = vec.reset()
    q = torch.zeros(vec.num_envs, vec.core.n_agents, N_ACTIONS)
    finished = np.zeros(vec.num_envs, dtype=bool)
    ended = np.zeros(vec.num_envs, dtype=bool)
    for _ in range(vec.core.max_steps):
        out = vec.step(select_actions(q, avail, 1.0, rng, masked=True, moves=moves))
        finished |= out.terminated & ~ended
        ended |= out.terminated | out.truncated
        avail = out.avail
        if ended.all():
            break
    return float(finished.mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="10,12,20")
    ap.add_argument("--modes", default="dag,layered")
    ap.add_argument("--products", type=int, default=5)
    ap.add_argument("--limits", default="1,2,4", help="factors of the default step limit")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    factors = [float(x) for x in args.limits.split(",")]
    print(
        f"{args.episodes} episodes at ε = 1 per product; share finished (median over "
        f"{args.products} products, min–max), uniform random / explore_moves"
    )
    head = " | ".join(f"limit × {f:g}" for f in factors)
    print(f"| tasks | mode | default limit (median) | {head} |")
    print("|---|---|---|" + "---|" * len(factors))
    for n in (int(x) for x in args.sizes.split(",")):
        for mode in args.modes.split(","):
            limits: list[int] = []
            cells: dict[float, dict[bool, list[float]]] = {
                f: {False: [], True: []} for f in factors
            }
            for pseed in range(args.products):
                product = generate(n, mode, pseed)
                setup, _ = solve_setup(product, TrainConfig())
                limits.append(setup.step_limit)
                for f in factors:
                    steps = max(1, round(f * setup.step_limit))
                    vec = VecEnv(
                        product, args.episodes, EnvOptions(max_steps=steps), seed=args.seed
                    )
                    for moves in (False, True):
                        cells[f][moves].append(finished_share(vec, moves, args.seed))
            row = " | ".join(
                " / ".join(_spread(cells[f][moves]) for moves in (False, True)) for f in factors
            )
            print(f"| {n} | {mode} | {statistics.median(limits):g} | {row} |", flush=True)


def _spread(shares: list[float]) -> str:
    return f"{statistics.median(shares):.0%} ({min(shares):.0%}–{max(shares):.0%})"


if __name__ == "__main__":
    main()
