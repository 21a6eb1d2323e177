"""A policy file planning products it never saw, against CP-SAT's J*, product by product.

    python benchmarks/zero_shot.py [POLICY] [--products 30] [--tasks 9-12] [--sizes 6,10,20,40]
                                   [--per-size 3]

POLICY is a ``policy.pt`` (``hrcd train --products`` writes one in its run directory) or a
run directory; without it, the generalist shipped with hrcd. Three sets, every product
planned zero-shot (no training) by the greedy policy in the deterministic grid world:

- ``generated``: ``--products`` products ``hrcd.generate(n, mode, seed)`` with n spread over
  ``--tasks``, the modes alternating and the product seed = its index (the set of
  ``benchmarks/generated.py``; a pool of ``hrcd train --products`` draws its seeds from
  1,000,000 up, so none of these is in it);
- ``examples``: the two shipped product files;
- ``sizes``: ``--per-size`` products of each size in ``--sizes`` (DAG and layered in turn,
  seeds 100 + k).

Each row: J*, the plan's J (or "unfinished": the rollout hit its step limit) and the gap;
each set ends with the finished share, the median gap (an unfinished plan counts as an
infinite gap) and the worst finished gap, and the seconds per plan (solving J* included).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import torch

from hrcd import generate, load_product
from hrcd.learn.policy import POLICY_FILE, Policy, generalist_path, load_policy_file
from hrcd.product import Product
from hrcd.schedule import gap

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _row(policy: Policy, product: Product) -> tuple[float, float]:
    setup, rollout = policy.plan(product)
    if rollout.plan is None:
        return setup.optimum, math.inf
    return setup.optimum, max(0.0, gap(rollout.plan.objective, setup.optimum))


def _set(policy: Policy, name: str, products: list[Product]) -> None:
    if not products:
        return
    print(f"\n{name}")
    print(f"{'product':<34} {'tasks':>5} {'J*':>8} {'gap':>11}")
    gaps, start = [], time.perf_counter()
    for p in products:
        optimum, g = _row(policy, p)
        gaps.append(g)
        shown = "unfinished" if math.isinf(g) else f"{g:.2%}"
        print(f"{p.name[:34]:<34} {len(p.tasks):>5} {optimum:>8.6g} {shown:>11}")
    seconds = (time.perf_counter() - start) / len(products)
    finished = [g for g in gaps if math.isfinite(g)]
    median = statistics.median(gaps)
    worst = f"{max(finished):.2%}" if finished else "—"
    print(
        f"{name}: {len(finished)}/{len(gaps)} finished, median gap "
        f"{'unfinished' if math.isinf(median) else f'{median:.2%}'}, worst finished {worst}, "
        f"{seconds:.2f} s per plan"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("policy", nargs="?", type=Path, default=None)
    ap.add_argument("--products", type=int, default=30)
    ap.add_argument("--tasks", default="9-12")
    ap.add_argument("--sizes", default="6,10,20,40")
    ap.add_argument("--per-size", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    path = args.policy or generalist_path()
    if path.is_dir():
        path = path / POLICY_FILE
    policy = load_policy_file(path)
    print(f"policy: {path}")
    lo, hi = (int(x) for x in args.tasks.split("-"))
    generated = [
        generate(
            lo + round(i * (hi - lo) / max(1, args.products - 1)), ("layered", "dag")[i % 2], i
        )
        for i in range(args.products)
    ]
    _set(policy, f"generated ({args.products} products, {args.tasks} tasks)", generated)
    _set(policy, "examples", [load_product(f) for f in sorted(EXAMPLES.glob("*.yaml"))])
    sized = [
        generate(n, ("dag", "layered")[k % 2], 100 + k)
        for n in (int(s) for s in args.sizes.split(","))
        for k in range(args.per_size)
    ]
    _set(policy, "sizes", sized)


if __name__ == "__main__":
    main()
