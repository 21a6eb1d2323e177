"""Where a training run's wall time goes, with the NumPy env and the compiled env.

    python benchmarks/profile_train.py [--product examples/ms372p5s_module.yaml]
                                       [--episodes 1200] [--seed 0]

Trains the same run (same seed, one torch thread, no early stop) once per env backend under
cProfile and prints, side by side, the seconds and shares of: the env (vectorized steps and
resets, shaping potential included), acting (the agents' forward passes while collecting),
gradient updates, greedy evaluations, and the rest. Both runs give the same metrics rows
(the backends are bit-identical), so the difference is the env's cost alone.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from pathlib import Path

import torch

from hrcd import load_product
from hrcd.learn import train

ROOT = Path(__file__).resolve().parents[1]
PARTS = (
    "env (VecEnv step + reset)",
    "acting (collection minus env)",
    "updates (learner)",
    "evaluation (greedy rollout)",
)


def _cumulative(
    stats: dict[tuple[str, int, str], tuple[int, int, float, float, object]], file: str, fn: str
) -> float:
    return sum(v[3] for (f, _, name), v in stats.items() if f.endswith(file) and name == fn)


def profile(
    product_path: str, episodes: int, seed: int, backend: str
) -> tuple[float, dict[str, float], list[dict[str, float]]]:
    product = load_product(product_path)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    result = train(
        product, "qmix", seed=seed, episodes=episodes, stop_after_optimal=0, env_backend=backend
    )
    prof.disable()
    wall = time.perf_counter() - t0
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    env = _cumulative(stats, "env/vector.py", "step") + _cumulative(stats, "env/vector.py", "reset")
    parts = dict(
        zip(
            PARTS,
            (
                env,
                _cumulative(stats, "learn/acting.py", "collect") - env,
                _cumulative(stats, "learn/learner.py", "update"),
                _cumulative(stats, "learn/acting.py", "greedy_rollout"),
            ),
            strict=True,
        )
    )
    rows = [{k: v for k, v in m.items() if k != "wall_seconds"} for m in result.metrics]
    return wall, parts, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--episodes", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    results = {b: profile(args.product, args.episodes, args.seed, b) for b in ("numpy", "numba")}
    print(f"{args.episodes} episodes of qmix, seed {args.seed}, one torch thread, under cProfile")
    print(f"{'part':<30} {'numpy env: s':>13} {'share':>7} {'compiled env: s':>16} {'share':>7}")
    (wn, pn, rn), (wc, pc, rc) = results["numpy"], results["numba"]
    for label in PARTS:
        print(
            f"{label:<30} {pn[label]:>13.2f} {pn[label] / wn:>7.1%} "
            f"{pc[label]:>16.2f} {pc[label] / wc:>7.1%}"
        )
    on, oc = wn - sum(pn.values()), wc - sum(pc.values())
    print(f"{'the rest':<30} {on:>13.2f} {on / wn:>7.1%} {oc:>16.2f} {oc / wc:>7.1%}")
    print(f"{'whole run':<30} {wn:>13.2f} {1:>7.0%} {wc:>16.2f} {1:>7.0%}")
    print(f"same metrics rows with both env backends: {repr(rn) == repr(rc)}")


if __name__ == "__main__":
    main()
