"""``hrcd compare``: several algorithms × seeds on one product, in parallel processes.

DIR/runs/ALGO-seedS/   one run directory per (algorithm, seed), as ``hrcd train`` writes it
DIR/compare.json       what was run (product, algorithms, seeds, budget), J* and every run's
                       Table 7 summary
DIR/table7.csv         the Table 7 analogue: median and IQR over seeds per algorithm
DIR/table7.md          the same as a markdown table
DIR/curves.png         the Fig. 9 analogue: median line and IQR band per algorithm, J* as a line

The runs are independent processes (spawned, so each has its own torch), ``jobs`` at a time;
the torch threads of the machine's cores are shared among them. A run's metrics do not
depend on how many run beside it: same seed, same rows (only the wall seconds differ).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import queue
import shutil
from collections.abc import Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from hrcd.learn.config import ALGOS
from hrcd.product import Product, load_product
from hrcd.report.convergence import RunSummary, summarize_run, table7, write_table7
from hrcd.report.plots import comparison_curves

__all__ = ["Comparison", "load_comparison", "run_comparison"]


@dataclass(frozen=True)
class Comparison:
    product: Product
    out: Path
    optimum: float
    summaries: list[RunSummary]
    table: list[dict[str, float | str | int]]
    budget: dict[str, Any]
    metrics: dict[str, list[list[dict[str, float]]]]
    """Per algorithm, every seed's metrics rows (in seed order)."""

    def run_dir(self, algo: str, seed: int) -> Path:
        return run_dir(self.out, algo, seed)


def run_dir(out: Path, algo: str, seed: int) -> Path:
    """Where a comparison keeps the run directory of (algo, seed)."""
    return out / "runs" / f"{algo}-seed{seed}"


def _train_one(job: dict[str, Any], threads: int, events: Any) -> dict[str, Any]:
    """One run in a worker process; evaluation rows go to ``events`` for the progress display."""
    import torch

    from hrcd.learn.run import run_training

    torch.set_num_threads(threads)
    algo, seed = job["algo"], job["seed"]

    def on_row(row: dict[str, float]) -> None:
        events.put((algo, seed, int(row["episode"]), row["plan_objective"]))

    result = run_training(
        load_product(job["product"]),
        Path(job["product"]),
        Path(job["run_dir"]),
        algo=algo,
        seed=seed,
        episodes=job["episodes"],
        seconds=job["seconds"],
        on_row=on_row,
    )
    return {
        "algo": algo,
        "seed": seed,
        "optimum": result.optimum,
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
    unknown = [a for a in algos if a not in ALGOS]
    if unknown:
        raise ValueError(f"unknown algorithm '{unknown[0]}' (expected one of {', '.join(ALGOS)})")
    load_product(product_path)  # fail on a bad file before any process starts
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(product_path, out / "product.yaml")
    cores = os.cpu_count() or 1
    n_jobs = max(1, min(jobs or cores, len(algos) * seeds))
    threads = max(1, cores // n_jobs)
    todo = [
        {
            "product": str(product_path),
            "algo": algo,
            "seed": seed,
            "episodes": episodes,
            "seconds": seconds,
            "run_dir": str(run_dir(out, algo, seed)),
        }
        for algo in algos
        for seed in range(seeds)
    ]
    finished: list[dict[str, Any]] = []
    ctx = multiprocessing.get_context("spawn")  # fresh interpreters: no forked torch threads
    with (
        ctx.Manager() as manager,
        Progress(
            TextColumn("[bold]{task.description:<5}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} seeds"),
            TextColumn("{task.fields[status]}"),
            TimeElapsedColumn(),
            console=console,
            disable=console is None or not console.is_terminal,
        ) as bar,
    ):
        events = manager.Queue()
        bars = {a: bar.add_task(a, total=seeds, status="") for a in algos}
        latest: dict[tuple[str, int], tuple[int, float]] = {}
        with ProcessPoolExecutor(n_jobs, mp_context=ctx) as pool:
            futures: list[Future[dict[str, Any]]] = [
                pool.submit(_train_one, job, threads, events) for job in todo
            ]
            pending = set(futures)
            while pending:
                try:
                    algo, seed, episode, j = events.get(timeout=0.5)
                    latest[(algo, seed)] = (episode, j)
                except queue.Empty:
                    pass
                for f in [f for f in pending if f.done()]:
                    pending.discard(f)
                    if f.exception() is not None:  # a worker failed: start no more runs
                        pool.shutdown(wait=False, cancel_futures=True)
                    res = f.result()  # and its exception surfaces here
                    finished.append(res)
                    latest.pop((res["algo"], res["seed"]), None)
                    bar.advance(bars[res["algo"]])
                for a in algos:
                    bar.update(bars[a], status=_status(latest, a))
    optimum = finished[0]["optimum"]
    finals = {(r["algo"], r["seed"]): r["final_objective"] for r in finished}
    budget = {"episodes": episodes, "seconds": seconds, "jobs": n_jobs, "threads_per_job": threads}
    meta = {
        "product": str(product_path),
        "algos": list(algos),
        "seeds": seeds,
        "budget": budget,
        "optimum": optimum,
        "final_objective": [
            {"algo": a, "seed": s, "objective": finals[(a, s)]} for a in algos for s in range(seeds)
        ],
    }
    (out / "compare.json").write_text(json.dumps(meta, indent=2) + "\n")
    return load_comparison(out)


def load_comparison(out: Path) -> Comparison:
    """Rebuild a comparison from its directory (its runs' metrics.csv) and rewrite the tables."""
    from hrcd.learn.run import read_metrics

    meta = json.loads((out / "compare.json").read_text())
    product = load_product(out / "product.yaml")
    optimum = float(meta["optimum"])
    summaries: list[RunSummary] = []
    metrics: dict[str, list[list[dict[str, float]]]] = {a: [] for a in meta["algos"]}
    for entry in meta["final_objective"]:
        algo, seed = entry["algo"], int(entry["seed"])
        rows = read_metrics(run_dir(out, algo, seed))
        metrics[algo].append(rows)
        summaries.append(summarize_run(algo, seed, rows, optimum, entry["objective"]))
    table = table7(summaries)
    write_table7(table, out / "table7.csv", out / "table7.md")
    comparison_curves(metrics, optimum, out / "curves.png", title=product.name)
    return Comparison(product, out, optimum, summaries, table, dict(meta["budget"]), metrics)
