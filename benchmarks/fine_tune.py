"""Fine-tuning from a policy against training from scratch, on one product, seed by seed.

    python benchmarks/fine_tune.py [POLICY] [--product examples/ms372p5s_module.yaml]
                                   [--seeds 10] [--jobs 2] [--set FIELD=VALUE ...]
                                   [--tune-set FIELD=VALUE ...]

POLICY is a ``policy.pt`` or a run directory (default: the shipped generalist). Every seed
trains twice with the same config: from random weights and from POLICY's (``--init``); both
take POLICY's architecture (observation, mixer, sizes), the return it learned (its reward
scale, shaping and time-out charge, which ``hrcd train --init`` takes) and ``--set``, so the
start is the only difference but for the lower starting ε of a fine-tuning run and
``--tune-set``.
Each run stops as the default run does (15 evaluations in a row at J*, or the budget).
Prints per seed the first evaluation episode from which the greedy plan stays at J*
(``converged``), the first at J* at all, and the wall seconds; then the medians and the
ratio scratch / fine-tuned (a run that never converges counts as its whole budget).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path
from typing import Any

from hrcd import load_product
from hrcd.experiments.parallel import run_parallel
from hrcd.learn import TrainConfig, train
from hrcd.learn.config import ARCHITECTURE, RETURN_DEFINITION, parse_overrides
from hrcd.learn.policy import policy_path
from hrcd.planning.plan import at_optimum

ROOT = Path(__file__).resolve().parents[1]


def _one(job: tuple[str, str | None, int, dict[str, Any]]) -> dict[str, Any]:
    product_path, init, seed, overrides = job
    r = train(load_product(product_path), seed=seed, init=init, **overrides)
    first = next(
        (int(m["episode"]) for m in r.metrics if at_optimum(m["plan_objective"], r.optimum)),
        None,
    )
    budget = r.setup.episodes if r.setup is not None else 0
    return {
        "init": init is not None,
        "seed": seed,
        "converged": r.converged_episode,
        "first": first,
        "budget": budget,
        "seconds": r.metrics[-1]["wall_seconds"] if r.metrics else 0.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("policy", nargs="?", type=Path, default=None)
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE config override")
    ap.add_argument(
        "--tune-set", action="append", default=[], help="FIELD=VALUE for the fine-tuned runs only"
    )
    args = ap.parse_args()
    policy = policy_path(args.policy or "generalist")
    overrides = parse_overrides(args.set)
    tuning = {**overrides, **parse_overrides(args.tune_set)}
    from hrcd.learn.policy import fine_tune_config, load_policy_file

    # what a fine-tuning run takes from the policy but its weights and its lower ε
    tuned = fine_tune_config(TrainConfig(), load_policy_file(policy))
    taken = (*ARCHITECTURE, *RETURN_DEFINITION, "reward_scale")
    scratch: dict[str, Any] = {k: getattr(tuned, k) for k in taken}
    jobs: list[tuple[str, str | None, int, dict[str, Any]]] = [
        (args.product, None, s, {**scratch, **overrides}) for s in range(args.seeds)
    ]
    jobs += [(args.product, str(policy), s, tuning) for s in range(args.seeds)]
    rows = run_parallel(_one, jobs, args.jobs)
    print(f"{args.product}, policy {policy}, overrides {overrides or 'none'}")
    print(f"fine-tuned runs' overrides: {tuning or 'none'}")
    print(f"{'start':<11} {'seed':>4} {'converged':>10} {'first J*':>9} {'seconds':>8}")
    for r in rows:
        conv = "—" if r["converged"] is None else str(r["converged"])
        first = "—" if r["first"] is None else str(r["first"])
        start = "fine-tuned" if r["init"] else "scratch"
        print(f"{start:<11} {r['seed']:>4} {conv:>10} {first:>9} {r['seconds']:>8.1f}")
    med = {}
    for init in (False, True):
        group = [r for r in rows if r["init"] == init]
        med[init] = (
            statistics.median(r["converged"] or r["budget"] for r in group),
            statistics.median(r["first"] or r["budget"] for r in group),
            statistics.median(r["seconds"] for r in group),
            sum(r["converged"] is not None for r in group),
        )
    for init, (conv, first, secs, n) in med.items():
        print(
            f"{'fine-tuned' if init else 'scratch'}: {n}/{args.seeds} converge; median "
            f"converged episode {conv:g}, first at J* {first:g}, {secs:.1f} s"
        )
    print(
        f"ratio scratch / fine-tuned: converged {med[False][0] / max(1, med[True][0]):.2f}×, "
        f"first at J* {med[False][1] / max(1, med[True][1]):.2f}×"
    )


if __name__ == "__main__":
    main()
