"""Comparison directories: what ``hrcd compare`` writes.

    DIR/product.yaml       the product every run trained on
    DIR/optimum.json       its exact optimum (plan JSON)
    DIR/runs/ALGO-seedS/   one run directory per (algorithm, seed), as ``hrcd train`` writes it
    DIR/compare.json       what was run (product, algorithms, seeds, budget), J* and every
                           run's plan J (its best evaluated policy's)
    DIR/table7.csv         the Table 7 analogue: median and IQR over seeds per algorithm
    DIR/table7.md          the same as a markdown table
    DIR/curves.png         the Fig. 9 analogue: median line and IQR band per algorithm

:func:`read_comparison` reads it all back (checked, one :class:`RunError` line for a damaged
file) and reduces every run to its Table 7 summary; it needs neither torch nor the learner.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hrcd.planning.plan import Plan
from hrcd.product import Product, ProductError, load_product
from hrcd.runs.convergence import RunSummary, summarize_run, table7
from hrcd.runs.rundir import RunDir, RunError, read_json, write_json

__all__ = ["ComparisonData", "read_comparison", "run_dir", "write_comparison_meta"]


def run_dir(out: Path, algo: str, seed: int) -> RunDir:
    """Where a comparison keeps the run directory of (algo, seed)."""
    return RunDir(out / "runs" / f"{algo}-seed{seed}")


@dataclass(frozen=True)
class ComparisonData:
    """A comparison directory, read back."""

    out: Path
    product: Product
    optimum: float
    optimum_plan: Plan | None
    """The stored CP-SAT optimum (None in directories written before it was stored)."""
    algos: list[str]
    seeds: int
    budget: dict[str, Any]
    summaries: list[RunSummary]
    table: list[dict[str, float | str | int]]
    metrics: dict[str, list[list[dict[str, float]]]]
    """Per algorithm, every seed's metrics rows (in seed order)."""

    def run_dir(self, algo: str, seed: int) -> RunDir:
        return run_dir(self.out, algo, seed)


def write_comparison_meta(
    out: Path,
    product_file: Path,
    algos: Sequence[str],
    seeds: int,
    budget: Mapping[str, Any],
    optimum: float,
    finals: Mapping[tuple[str, int], float | None],
) -> None:
    write_json(
        out / "compare.json",
        {
            "product": str(product_file),
            "algos": list(algos),
            "seeds": seeds,
            "budget": dict(budget),
            "optimum": optimum,
            "final_objective": [
                {"algo": a, "seed": s, "objective": finals[(a, s)]}
                for a in algos
                for s in range(seeds)
            ],
        },
    )


def read_comparison(out: Path) -> ComparisonData:
    """Every file of a comparison directory, checked, with each run's Table 7 summary."""
    meta_path = out / "compare.json"
    meta = read_json(meta_path)
    try:
        algos = [str(a) for a in meta["algos"]]
        seeds = int(meta["seeds"])
        optimum = float(meta["optimum"])
        budget = dict(meta["budget"])
        finals = [
            (
                str(e["algo"]),
                int(e["seed"]),
                None if e["objective"] is None else float(e["objective"]),
            )
            for e in meta["final_objective"]
        ]
    except (KeyError, TypeError, ValueError) as exc:
        raise RunError(f"{meta_path}: damaged ({exc!r})") from None
    try:
        product = load_product(out / "product.yaml")
    except ProductError as exc:
        raise RunError(str(exc)) from None
    summaries: list[RunSummary] = []
    metrics: dict[str, list[list[dict[str, float]]]] = {a: [] for a in algos}
    for algo, seed, final in finals:
        if algo not in metrics:
            raise RunError(f"{meta_path}: a run of '{algo}', which is not among 'algos'")
        rows = run_dir(out, algo, seed).read_metrics()
        metrics[algo].append(rows)
        summaries.append(summarize_run(algo, seed, rows, optimum, final))
    return ComparisonData(
        out,
        product,
        optimum,
        RunDir(out).read_optimum(product),
        algos,
        seeds,
        budget,
        summaries,
        table7(summaries),
        metrics,
    )
