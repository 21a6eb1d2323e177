"""Where adapting to failures pays: static, replan and optimal side by side.

    python benchmarks/strategies.py [--products 30] [--draws 2000] [--jobs 2]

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
"""

from __future__ import annotations

import argparse
import math
import statistics
from pathlib import Path

from hrcd import generate, load_product, solve
from hrcd.experiments.parallel import run_parallel
from hrcd.product import Product
from hrcd.uncertain.dp import ExpectedDP
from hrcd.uncertain.expected import expected_optimum
from hrcd.uncertain.process import Model
from hrcd.uncertain.simulate import run_clairvoyant, run_strategy
from hrcd.uncertain.strategies import QueuePolicy, ReplanPolicy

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


def part1(count: int, draws: int, jobs: int) -> None:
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


def part2(draws: int) -> None:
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--products", type=int, default=30)
    ap.add_argument("--draws", type=int, default=2000)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    part1(args.products, args.draws, args.jobs)
    part2(args.draws // 2)
    part3()


if __name__ == "__main__":
    main()
