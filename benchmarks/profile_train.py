"""Where a training run's wall time goes, with the NumPy env and the compiled env, or with
the default config and a recipe.

    python benchmarks/profile_train.py [--product examples/ms372p5s_module.yaml]
                                       [--episodes 1200] [--seed 0]
                                       [--recipe NAME --recipe-episodes N]

Trains the same run (same seed, one torch thread, no early stop) once per env backend under
cProfile and prints, side by side, the seconds and shares of: the env (vectorized steps and
resets, shaping potential included), acting (the agents' forward passes while collecting),
gradient updates, evaluations (greedy or sampled rollouts), and the rest (the solver and
the demonstration's walk among it). Both runs give the same metrics rows (the backends are
bit-identical), so the difference is the env's cost alone.

With ``--recipe`` the columns are instead the default config for ``--episodes`` and the
recipe for ``--recipe-episodes`` (both on the compiled env where installed): each run for
about the episodes it needs to reach J*, so the table says where the time to J* goes.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from pathlib import Path

import torch

from hrcd import load_product
from hrcd.basics.recipes import DEFAULT_RECIPE, RECIPES
from hrcd.learn import train

ROOT = Path(__file__).resolve().parents[1]
PARTS = (
    "env (VecEnv step + reset)",
    "acting (collection minus env)",
    "updates (learner)",
    "evaluation (plan rollouts)",
)


def _cumulative(
    stats: dict[tuple[str, int, str], tuple[int, int, float, float, object]], file: str, fn: str
) -> float:
    return sum(v[3] for (f, _, name), v in stats.items() if f.endswith(file) and name == fn)


def profile(
    product_path: str, episodes: int, seed: int, backend: str, recipe: str = DEFAULT_RECIPE
) -> tuple[float, dict[str, float], list[dict[str, float]]]:
    product = load_product(product_path)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    result = train(
        product,
        "qmix",
        seed=seed,
        episodes=episodes,
        recipe=recipe,
        stop_after_optimal=0,
        env_backend=backend,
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
    ap.add_argument("--recipe", choices=list(RECIPES), default=None)
    ap.add_argument("--recipe-episodes", type=int, default=None, help="default: --episodes")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.recipe is not None:
        more = args.recipe_episodes or args.episodes
        a, b = f"default, {args.episodes} episodes: s", f"{args.recipe}, {more} episodes: s"
        wn, pn, rn = profile(args.product, args.episodes, args.seed, "auto")
        wc, pc, rc = profile(args.product, more, args.seed, "auto", args.recipe)
        print(f"qmix, seed {args.seed}, one torch thread, under cProfile")
    else:
        a, b = "numpy env: s", "compiled env: s"
        wn, pn, rn = profile(args.product, args.episodes, args.seed, "numpy")
        wc, pc, rc = profile(args.product, args.episodes, args.seed, "numba")
        print(f"{args.episodes} episodes of qmix, seed {args.seed}, one torch thread, cProfile")
    wa, wb = len(a), len(b)
    print(f"{'part':<30} {a} {'share':>7} {b} {'share':>7}")
    pn["the rest"], pc["the rest"] = wn - sum(pn.values()), wc - sum(pc.values())
    pn["whole run"], pc["whole run"] = wn, wc
    for label in (*PARTS, "the rest", "whole run"):
        print(
            f"{label:<30} {pn[label]:>{wa}.2f} {pn[label] / wn:>7.1%} "
            f"{pc[label]:>{wb}.2f} {pc[label] / wc:>7.1%}"
        )
    if args.recipe is None:
        print(f"same metrics rows with both env backends: {repr(rn) == repr(rc)}")


if __name__ == "__main__":
    main()
