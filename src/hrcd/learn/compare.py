"""``hrcd compare``: several algorithms × seeds on one product, in parallel processes.

Every (algorithm, seed) is an ordinary run directory under ``DIR/runs/``; the comparison's
own files (``compare.json``, the Table 7 analogue, the Fig. 9 curves) are described in
:mod:`hrcd.runs.comparison`. The runs go through :func:`hrcd.learn.parallel.run_parallel`,
``jobs`` at a time; a run's metrics do not depend on how many run beside it: same seed,
same rows (only the wall seconds differ).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console

from hrcd.algorithms import algorithm
from hrcd.learn.config import TrainConfig
from hrcd.learn.parallel import report_event, run_parallel, threads_per_job
from hrcd.learn.training import run_training
from hrcd.product import load_product
from hrcd.report.plots import comparison_curves
from hrcd.report.progress import ProgressDisplay
from hrcd.runs import ComparisonData, RunDir, read_comparison, run_dir, write_comparison_meta
from hrcd.runs.convergence import write_table7
from hrcd.solver import solve

__all__ = ["Comparison", "load_comparison", "run_comparison"]

Comparison = ComparisonData


def _train_one(job: dict[str, Any]) -> dict[str, Any]:
    """One run in a worker process; its evaluation rows go to the parent's progress display."""
    algo, seed = job["algo"], job["seed"]
    result = run_training(
        load_product(job["product"]),
        Path(job["product"]),
        Path(job["run_dir"]),
        algo=algo,
        seed=seed,
        episodes=job["episodes"],
        seconds=job["seconds"],
        on_row=lambda row: report_event((algo, seed, int(row["episode"]), row["plan_objective"])),
    )
    return {
        "algo": algo,
        "seed": seed,
        "final_objective": None if result.plan is None else result.plan.objective,
    }


def _status(latest: dict[tuple[str, int], tuple[int, float]], algo: str) -> str:
    """The running seeds of ``algo``: their episode and greedy plan J."""
    parts = []
    for (a, seed), (episode, j) in sorted(latest.items()):
        if a == algo:
            plan = "no plan yet" if math.isnan(j) else f"J {j:.5g}"
            parts.append(f"s{seed} ep {episode} {plan}")
    return "  ".join(parts)


def run_comparison(
    product_path: Path,
    out: Path,
    algos: Sequence[str],
    seeds: int,
    *,
    episodes: int | None = None,
    seconds: float | None = None,
    jobs: int | None = None,
    console: Console | None = None,
) -> Comparison:
    """Train every (algorithm, seed) pair and write the Table 7 and Fig. 9 analogues."""
    for a in algos:
        algorithm(a)  # an unknown name fails before any process starts
    product = load_product(product_path)
    out.mkdir(parents=True, exist_ok=True)
    here = RunDir(out)
    here.write_product(product_path)
    optimum = solve(product)
    here.write_optimum(optimum)
    n_jobs = max(1, min(jobs or os.cpu_count() or 1, len(algos) * seeds))
    todo = [
        {
            "product": str(product_path),
            "algo": algo,
            "seed": seed,
            "episodes": episodes,
            "seconds": seconds,
            "run_dir": str(run_dir(out, algo, seed).path),
        }
        for algo in algos
        for seed in range(seeds)
    ]
    latest: dict[tuple[str, int], tuple[int, float]] = {}
    with ProgressDisplay(console, "seeds") as bars:
        for a in algos:
            bars.add(a, seeds)

        def on_event(event: tuple[str, int, int, float]) -> None:
            algo, seed, episode, j = event
            latest[(algo, seed)] = (episode, j)
            bars.update(algo, status=_status(latest, algo))

        def on_done(job: dict[str, Any], res: dict[str, Any]) -> None:
            latest.pop((job["algo"], job["seed"]), None)
            bars.update(job["algo"], advance=1, status=_status(latest, job["algo"]))

        finished = run_parallel(_train_one, todo, n_jobs, on_event=on_event, on_done=on_done)
    finals = {(r["algo"], r["seed"]): r["final_objective"] for r in finished}
    budget = {
        "episodes": episodes if episodes is not None else TrainConfig.episodes,
        "seconds": seconds,
        "jobs": n_jobs,
        "threads_per_job": threads_per_job(n_jobs),
    }
    write_comparison_meta(out, product_path, algos, seeds, budget, optimum.objective, finals)
    return load_comparison(out)


def load_comparison(out: Path) -> Comparison:
    """Read a comparison back from its directory and rewrite its tables and curves."""
    comp = read_comparison(out)
    write_table7(comp.table, out / "table7.csv", out / "table7.md")
    comparison_curves(comp.metrics, comp.optimum, out / "curves.png", title=comp.product.name)
    return comp
