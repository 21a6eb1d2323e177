"""Environment steps per second: the single PettingZoo env, the NumPy vectorized env and
the compiled (numba) vectorized env, side by side in one run.

    python benchmarks/env.py [--product examples/ms372p5s_module.yaml] [--seconds 2]
                             [--batches 64,1024,4096] [--repeats 3]

Agents take uniformly random *available* actions (failures on). One "env step" is one
environment advancing one time step (both agents acting): masks, step, observation and
global state, as the trainer uses them. Each row is the median of ``--repeats`` timed runs
(the compiled kernels are compiled before timing); "× single" is against the PettingZoo
env, "× numpy" against the NumPy VecEnv of the same B. One core: run it with
``taskset -c 0`` on a shared machine.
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
from hrcd.env.vector import Backend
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


def vec_rate(product: Product, num_envs: int, seconds: float, backend: Backend) -> float:
    env = VecEnv(product, num_envs, seed=0, backend=backend)
    rng = np.random.default_rng(0)
    _, _, avail = env.reset()
    for _ in range(3):  # compiles the kernels (or loads them from numba's cache)
        avail = env.step(np.argmax(rng.random(avail.shape) * avail, axis=-1)).avail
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
    ap.add_argument("--batches", default="64,1024,4096")
    args = ap.parse_args()
    product = load_product(args.product)

    def median(fn: Callable[[], float]) -> float:
        return statistics.median(fn() for _ in range(args.repeats))

    print(f"product: {product.name} ({len(product.tasks)} tasks), one process, one thread")
    print(f"{'env':<26} {'steps/s (median)':>18} {'× single':>10} {'× numpy':>9}")
    single = median(lambda: single_rate(product, args.seconds))
    print(f"{'PettingZoo single env':<26} {single:>18,.0f} {1.0:>10.1f} {'':>9}", flush=True)
    for b in (int(x) for x in args.batches.split(",")):
        base = None
        for backend in ("numpy", "numba"):
            rate = median(functools.partial(vec_rate, product, b, args.seconds, backend))
            base = base or rate
            name = f"VecEnv {backend} B={b}"
            print(
                f"{name:<26} {rate:>18,.0f} {rate / single:>10.1f} {rate / base:>9.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
