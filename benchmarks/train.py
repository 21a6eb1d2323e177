"""Training runs measured: time and env steps to the optimum and training throughput of
the algorithms side by side (``optimum``), where a run's wall time goes (``profile``), and
how torch's waiting threads treat two runs sharing the machine (``threads``).

    python benchmarks/train.py [optimum|profile|threads] [options]

``optimum`` (the default) — time to the optimum: QMIX-HRC, VDN, IQL, DQN and the online
PQN-QMIX over seeds on one product, side by side in one run.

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

``profile`` — where a training run's wall time goes, with the NumPy env and the compiled
env, or with the default config and a recipe.

    python benchmarks/train.py profile [--product examples/ms372p5s_module.yaml]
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

``threads`` — how torch's waiting threads treat a training run that shares the machine.

    python benchmarks/train.py threads [--product examples/ms372p5s_module.yaml]
                                       [--seconds 20] [--repeats 2] [--set FIELD=VALUE ...]

``hrcd train`` gives torch as many threads as the process has cores. Its OpenMP threads
(libgomp) spin for ``GOMP_SPINCOUNT`` iterations before they sleep; hrcd sets that to
``hrcd.basics.limits.SPIN_COUNT`` unless the environment does. For libgomp's own default (300,000)
and for hrcd's, side by side: the episodes per second of one ``hrcd train`` alone, and of
each of two started at once (two runs, twice the threads the cores have). Each run trains
for ``--seconds`` of its loop's wall clock (imports and the solver not counted); medians
over ``--repeats``, then the ratios hrcd's / libgomp's.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hrcd import load_product
from hrcd.basics.limits import SPIN_COUNT, usable_cores
from hrcd.basics.recipes import DEFAULT_RECIPE, RECIPES, recipe
from hrcd.experiments.parallel import run_parallel, threads_per_job
from hrcd.learn import TrainResult, train
from hrcd.learn.config import parse_overrides
from hrcd.learn.policy import policy_path
from hrcd.learn.trainer import Trainer

# ---------------------------------------------------------------------- optimum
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


def optimum_main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(
        prog="train.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--algos", default="qmix,vdn,iql,dqn,pqn-qmix")
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--jobs", type=int, default=1, help="seeds run in parallel processes")
    ap.add_argument("--recipe", default=DEFAULT_RECIPE, help=f"one of {', '.join(RECIPES)}")
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE config override")
    ap.add_argument("--init", default=None, help="a policy.pt to fine-tune from, or generalist")
    args = ap.parse_args(argv)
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


# ---------------------------------------------------------------------- profile
TIME_SHARES = (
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
            TIME_SHARES,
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


def profile_main(argv: list[str]) -> None:
    """``train.py profile``."""
    ap = argparse.ArgumentParser(
        prog="train.py profile",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--episodes", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--recipe", choices=list(RECIPES), default=None)
    ap.add_argument("--recipe-episodes", type=int, default=None, help="default: --episodes")
    args = ap.parse_args(argv)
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
    for label in (*TIME_SHARES, "the rest", "whole run"):
        print(
            f"{label:<30} {pn[label]:>{wa}.2f} {pn[label] / wn:>7.1%} "
            f"{pc[label]:>{wb}.2f} {pc[label] / wc:>7.1%}"
        )
    if args.recipe is None:
        print(f"same metrics rows with both env backends: {repr(rn) == repr(rc)}")


# ---------------------------------------------------------------------- threads
LIBGOMP_DEFAULT = "300000"


def _runs(product: str, n: int, spin: str, seconds: float, extra: list[str]) -> list[float]:
    """Episodes per second of each of ``n`` training runs started together."""
    env = {**os.environ, "GOMP_SPINCOUNT": spin}
    env.pop("OMP_NUM_THREADS", None)  # the threads hrcd chooses, as a user gets them
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / f"run{k}" for k in range(n)]
        cmd = [sys.executable, "-m", "hrcd", "train", product, "--seconds", str(seconds)]
        procs = [
            subprocess.Popen(
                [*cmd, "--seed", str(k), "--out", str(out), *extra],
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            for k, out in enumerate(outs)
        ]
        for p in procs:
            if p.wait() != 0:
                raise SystemExit(f"hrcd train exited with {p.returncode}")
        rates = []
        for out in outs:
            r = json.loads((out / "result.json").read_text())
            rates.append(r["episodes"] / r["wall_seconds"])
    return rates


def threads_main(argv: list[str]) -> None:
    """``train.py threads``."""
    ap = argparse.ArgumentParser(
        prog="train.py threads",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE config override")
    args = ap.parse_args(argv)
    extra = [x for kv in args.set for x in ("--set", kv)]
    print(
        f"product: {Path(args.product).name}; {usable_cores()} cores; {args.seconds:g} s of "
        f"training per run; median of {args.repeats}; overrides {args.set or 'none'}"
    )
    table: dict[str, dict[str, float]] = {}
    for spin in (LIBGOMP_DEFAULT, SPIN_COUNT):
        alone, pair = [], []
        for _ in range(args.repeats):
            alone += _runs(args.product, 1, spin, args.seconds, extra)
            pair += _runs(args.product, 2, spin, args.seconds, extra)
        table[spin] = {"alone": statistics.median(alone), "pair": statistics.median(pair)}
    print(f"{'GOMP_SPINCOUNT':<22} {'episodes/s alone':>17} {'each of two at once':>20}")
    for spin, row in table.items():
        name = f"{spin} ({'libgomp' if spin == LIBGOMP_DEFAULT else 'hrcd'})"
        print(f"{name:<22} {row['alone']:>17.1f} {row['pair']:>20.1f}")
    old, new = table[LIBGOMP_DEFAULT], table[SPIN_COUNT]
    print(
        f"{'ratio hrcd / libgomp':<22} {new['alone'] / old['alone']:>16.2f}× "
        f"{new['pair'] / old['pair']:>19.2f}×"
    )


PARTS = {
    "optimum": optimum_main,
    "profile": profile_main,
    "threads": threads_main,
}


def main() -> None:
    argv = sys.argv[1:]
    part = argv.pop(0) if argv and argv[0] in PARTS else "optimum"
    PARTS[part](argv)


if __name__ == "__main__":
    main()
