"""Environment steps per second: the single PettingZoo env vs the vectorized env.

    python benchmarks/env.py [--product examples/ms372p5s_module.yaml] [--seconds 3]

Agents take uniformly random *available* actions (failures on). One "env step" is one
environment advancing one time step (both agents acting). Each row is the median of
``--repeats`` timed runs; the ratio column is against the single PettingZoo env.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hrcd import load_product
from hrcd.env import VecEnv, make_env
from hrcd.product import Product

ROOT = Path(__file__).resolve().parents[1]


def single_rate(product: Product, seconds: float) -> float:
    env = make_env(product, seed=0)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        obs, *_ = env.step(acts)
        steps += 1
        if not env.agents:
            obs, _ = env.reset()
    return steps / (time.perf_counter() - t0)


def vec_rate(product: Product, num_envs: int, seconds: float) -> float:
    env = VecEnv(product, num_envs, seed=0)
    rng = np.random.default_rng(0)
    _, _, avail = env.reset()
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        actions = np.argmax(rng.random(avail.shape) * avail, axis=-1)  # random available action
        avail = env.step(actions).avail
        steps += num_envs
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batches", default="1,64,1024,4096")
    args = ap.parse_args()
    product = load_product(args.product)
    rows: list[tuple[str, Callable[[], float]]] = [
        ("PettingZoo single env", lambda: single_rate(product, args.seconds))
    ]
    for b in (int(x) for x in args.batches.split(",")):
        rows.append((f"VecEnv B={b}", functools.partial(vec_rate, product, b, args.seconds)))
    print(f"product: {product.name} ({len(product.tasks)} tasks), one core (numpy)")
    print(f"{'env':<24} {'steps/s (median)':>18} {'× single':>10}")
    base = None
    for name, fn in rows:
        rate = statistics.median(fn() for _ in range(args.repeats))
        base = base or rate
        print(f"{name:<24} {rate:>18,.0f} {rate / base:>10.1f}", flush=True)


if __name__ == "__main__":
    main()
