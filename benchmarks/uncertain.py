"""Planning under failures: how long the exact expected-cost optimum takes and how fast
strategies simulate (``speed``), where adapting to failures pays (``strategies``), and
QMIX-HRC trained with failures against the grid world's expected optimum (``learned``).

    python benchmarks/uncertain.py [speed|strategies|learned] [options]

``speed`` (the default) — how long the exact expected-cost optimum takes, and how fast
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

``strategies`` — where adapting to failures pays: static, replan and optimal side by side.

    python benchmarks/uncertain.py strategies [--products 30] [--draws 2000] [--jobs 2]

Part 1, one row per product (the paper module at fail_scale 1 and 4, then ``--products``
generated 8–12-task products with failures: fail_prob 0.05–0.3 on robot tasks, screwless
failures on every other one, verification 0–3 steps): J*, the exact E[J] of ``static`` (the
deterministic plan, a faulty rest to the human first) and of ``optimal`` (E[J]*), and on
``--draws`` common draws ``replan``'s mean and the clairvoyant bound, with the paired 95 %
interval of replan − static. Savings are relative to static.

Part 2: the pack top cover (19 tasks, beyond the exact DP): static, replan and clairvoyant
on the same draws.

Part 3: the paper module against the failure scale: E[J]* against static and whether the
optimal policy (when nothing fails) gives any task another role than the plan.

``learned`` — QMIX-HRC trained with robot failures, judged by E[J] in the grid world.

    python benchmarks/uncertain.py learned [--product examples/ms372p5s_module.yaml]
                                   [--fail-scale 4] [--seeds 10] [--jobs 2]
                                   [--episodes 4000] [--draws 20000] [--set FIELD=VALUE ...]

Each seed trains with failures on (``hrcd train --fail-scale K``); its greedy policy then
runs ``--draws`` failure draws in the grid world (the same draws for every seed). Printed
per seed: the policy's E[J] with walking and its 95 % interval, the gap to the grid world's
exact expected optimum (value iteration over the env's dynamics), and the same episodes
retimed without walking against the schedule-level E[J]*. Last, how many seeds are within
2 % of the grid world's optimum.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from hrcd import generate, load_product, solve
from hrcd.basics.limits import TooLargeError
from hrcd.env.value_iteration import EnvExpected, env_expected_optimum
from hrcd.experiments.parallel import run_parallel, threads_per_job
from hrcd.learn.config import parse_overrides
from hrcd.learn.strategy import policy_runners
from hrcd.learn.training import run_training
from hrcd.product import Product, scale_failures
from hrcd.uncertain.dp import ExpectedDP
from hrcd.uncertain.expected import expected_optimum
from hrcd.uncertain.process import Model
from hrcd.uncertain.simulate import run_clairvoyant, run_strategy, stats
from hrcd.uncertain.strategies import (
    Episode,
    OptimalPolicy,
    QueuePolicy,
    ReplanPolicy,
    Strategy,
    run_episode,
)

# ---------------------------------------------------------------------- speed
PAPER = Path(__file__).resolve().parents[1] / "examples" / "ms372p5s_module.yaml"


def _median_seconds(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _speed_part1(repeats: int) -> None:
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


def _speed_part2(episodes: int, repeats: int) -> None:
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


def speed_main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(
        prog="uncertain.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=20_000)
    args = ap.parse_args(argv)
    _speed_part1(args.repeats)
    _speed_part2(args.episodes, args.repeats)


# ---------------------------------------------------------------------- strategies
ROOT = Path(__file__).resolve().parents[1]
PROBS = (0.05, 0.1, 0.2, 0.3)


def products(count: int) -> list[tuple[str, Product, float]]:
    paper = load_product(ROOT / "examples" / "ms372p5s_module.yaml")
    out = [("paper module", paper, 1.0), ("paper module", paper, 4.0)]
    for i in range(count):
        n = 8 + i % 5
        p = generate(
            n,
            "dag" if i % 2 else "layered",
            1000 + i,
            fail_prob=PROBS[i % 4],
            fail_screwless=i % 2 == 1,
            max_verify=3,
        )
        out.append((f"gen {n} {'dag' if i % 2 else 'lay'} p{PROBS[i % 4]}", p, 1.0))
    return out


def one(job: tuple[str, Product, float, int]) -> dict[str, float | str]:
    name, p, k, draws_n = job
    model = Model(p, k)
    plan = solve(model.product)
    static = QueuePolicy.of_plan(model, plan)
    dp = ExpectedDP(model)
    best = dp.value()
    exact_static = ExpectedDP(model, policy=static).value()
    draws = model.draw(draws_n, 0)
    js, _, _ = run_strategy(model, static, draws)
    jr, _, _ = run_strategy(model, ReplanPolicy(model, plan), draws)
    jc, _, _ = run_clairvoyant(model, draws)
    diff = jr - js
    return {
        "name": name,
        "k": k,
        "n": len(p.tasks),
        "states": dp.states,
        "j_star": plan.objective,
        "static": exact_static,
        "optimal": best,
        "replan": float(jr.mean()),
        "replan_minus_static": float(diff.mean()),
        "diff_ci": 1.96 * float(diff.std(ddof=1)) / math.sqrt(len(diff)),
        "static_sim": float(js.mean()),
        "clairvoyant": float(jc.mean()),
    }


def _strategies_part1(count: int, draws: int, jobs: int) -> None:
    rows = run_parallel(one, [(*c, draws) for c in products(count)], jobs)
    print(
        f"{'product':<24} {'K':>3} {'J*':>7} {'static':>8} {'optimal':>8} {'save':>6} "
        f"{'replan':>8} {'save':>6} {'± paired':>8} {'clairv.':>8} {'states':>8}"
    )
    opt_save, rep_save, worse = [], [], []
    for r in rows:
        s = float(r["static"])
        o_save = (s - float(r["optimal"])) / s
        r_save = -float(r["replan_minus_static"]) / float(r["static_sim"])
        opt_save.append(o_save)
        rep_save.append(r_save)
        if float(r["replan_minus_static"]) > float(r["diff_ci"]):
            worse.append(str(r["name"]))
        print(
            f"{r['name']:<24} {r['k']:>3g} {r['j_star']:>7.1f} {s:>8.2f} {r['optimal']:>8.2f} "
            f"{o_save:>6.2%} {r['replan']:>8.2f} {r_save:>6.2%} {r['diff_ci']:>8.2f} "
            f"{r['clairvoyant']:>8.2f} {r['states']:>8,}",
            flush=True,
        )
    gen_opt, gen_rep = opt_save[2:], rep_save[2:]
    print(
        f"\ngenerated products ({len(gen_opt)}): optimal saves median "
        f"{statistics.median(gen_opt):.2%}"
        f" (max {max(gen_opt):.2%}) over static; replan median {statistics.median(gen_rep):.2%}"
        f" (max {max(gen_rep):.2%}); replan gets {_share(gen_rep, gen_opt)} of optimal's saving"
        f" (median over products where optimal saves > 0.5 %); replan worse than static "
        f"beyond the paired CI on {len(worse)}: {', '.join(worse) or 'none'}"
    )


def _share(rep: list[float], opt: list[float]) -> str:
    shares = [r / o for r, o in zip(rep, opt, strict=True) if o > 0.005]
    return f"{statistics.median(shares):.0%}" if shares else "—"


def _strategies_part2(draws: int) -> None:
    p = load_product(ROOT / "examples" / "pack_top_cover.yaml")
    print(f"\npack top cover (19 tasks), {draws:,} draws, fail_scale 1 and 4")
    for k in (1.0, 4.0):
        model = Model(p, k)
        plan = solve(model.product)
        d = model.draw(draws, 0)
        js, _, _ = run_strategy(model, QueuePolicy.of_plan(model, plan), d)
        jr, _, _ = run_strategy(model, ReplanPolicy(model, plan), d)
        jc, _, _ = run_clairvoyant(model, d)
        diff = jr - js
        ci = 1.96 * float(diff.std(ddof=1)) / math.sqrt(len(diff))
        print(
            f"K {k:g}: J* {plan.objective:.1f}; static {js.mean():.2f}; replan {jr.mean():.2f} "
            f"(replan − static {diff.mean():+.2f} ± {ci:.2f}); clairvoyant {jc.mean():.2f}"
        )


def part3() -> None:
    p = load_product(ROOT / "examples" / "ms372p5s_module.yaml")
    plan = solve(p)
    roles = {e.task: e.role for e in plan.schedule}
    print("\npaper module against the failure scale (per-screw p = 0.05 K)")
    print(f"{'K':>5} {'p':>5} {'E[J]*':>8} {'static':>8} {'save':>6}  tasks to another role")
    for k in (1, 2, 4, 6, 8, 10, 12, 14, 16, 18, 19.8):
        r = expected_optimum(p, k)
        moved = sorted({e.task for e in r.nominal if e.role != roles[e.task]})
        save = (r.static_expected - r.expected_objective) / r.static_expected
        print(
            f"{k:>5g} {min(0.99, 0.05 * k):>5.2f} {r.expected_objective:>8.2f} "
            f"{r.static_expected:>8.2f} {save:>6.2%}  {', '.join(moved) or '—'}"
        )


def strategies_main(argv: list[str]) -> None:
    """``uncertain.py strategies``."""
    ap = argparse.ArgumentParser(
        prog="uncertain.py strategies",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--products", type=int, default=30)
    ap.add_argument("--draws", type=int, default=2000)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    _strategies_part1(args.products, args.draws, args.jobs)
    _strategies_part2(args.draws // 2)
    part3()


# ---------------------------------------------------------------------- learned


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


def learned_main(argv: list[str]) -> None:
    """``uncertain.py learned``."""
    ap = argparse.ArgumentParser(
        prog="uncertain.py learned",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--fail-scale", type=float, default=4.0)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=4000)
    ap.add_argument("--draws", type=int, default=20_000)
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE config override")
    args = ap.parse_args(argv)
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


PARTS = {
    "speed": speed_main,
    "strategies": strategies_main,
    "learned": learned_main,
}


def main() -> None:
    argv = sys.argv[1:]
    part = argv.pop(0) if argv and argv[0] in PARTS else "speed"
    PARTS[part](argv)


if __name__ == "__main__":
    main()
