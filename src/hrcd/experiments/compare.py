"""``hrcd compare``: several algorithms × seeds on one product, in parallel processes.

Every (algorithm, seed) is an ordinary run directory under ``DIR/runs/``; the comparison's
own files (``compare.json``, the Table 7 analogue, the Fig. 9 curves) are described in
:mod:`hrcd.runs.comparison`. The runs go through :func:`hrcd.experiments.parallel.run_parallel`,
``jobs`` at a time; a run's metrics do not depend on how many run beside it: same seed,
same rows (only the wall seconds differ).
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rich.console import Console

from hrcd.basics.algorithms import algorithm
from hrcd.basics.limits import usable_cores
from hrcd.basics.recipes import DEFAULT_RECIPE
from hrcd.experiments.parallel import report_event, run_parallel, threads_per_job
from hrcd.learn.config import TrainConfig, run_budget
from hrcd.learn.training import resume_training, run_config, run_training
from hrcd.planning.plan import Plan
from hrcd.planning.solve import MACHINE_FREE_WORKERS, solve
from hrcd.product import Product, load_product
from hrcd.report.plots import comparison_curves
from hrcd.report.progress import ProgressDisplay
from hrcd.runs import (
    ComparisonData,
    RunDir,
    RunError,
    read_comparison,
    run_dir,
    write_comparison_meta,
)
from hrcd.runs.convergence import write_table7

__all__ = ["Comparison", "comparison_settings", "load_comparison", "run_comparison"]

Comparison = ComparisonData

PER_RUN = {"algo": "--algos", "seed": "--seeds", "episodes": "--episodes", "seconds": "--seconds"}
"""The TrainConfig fields a comparison sets per run (and the options that give them)."""


def comparison_settings(recipe: str, overrides: Mapping[str, Any]) -> None:
    """Check the settings every run of a comparison shares: a ``ValueError`` for a field the
    comparison sets per run, an unknown recipe or a bad value."""
    for key, option in PER_RUN.items():
        if key in overrides:
            raise ValueError(f"{key} is set per run by the comparison: use {option}")
    run_config(recipe, overrides)


def _train_one(job: dict[str, Any]) -> dict[str, Any]:
    """One run in a worker process; its evaluation rows go to the parent's progress display."""
    algo, seed = job["algo"], job["seed"]
    if job["resume"]:
        result = resume_training(Path(job["run_dir"]))
        return {"algo": algo, "seed": seed, "final_objective": _objective(result.plan)}
    result = run_training(
        load_product(job["product"]),
        Path(job["product"]),
        Path(job["run_dir"]),
        algo=algo,
        seed=seed,
        episodes=job["episodes"],
        seconds=job["seconds"],
        recipe=job["recipe"],
        **job["overrides"],
        on_row=lambda row: report_event((algo, seed, int(row["episode"]), row["plan_objective"])),
        overwrite=True,  # the parent decided: nothing worth keeping is there
    )
    return {"algo": algo, "seed": seed, "final_objective": _objective(result.plan)}


def _objective(plan: Plan | None) -> float | None:
    return None if plan is None else plan.objective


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
    overwrite: bool = False,
    engine: str = "local",
    address: str | None = None,
    recipe: str = DEFAULT_RECIPE,
    overrides: Mapping[str, Any] | None = None,
) -> Comparison:
    """Train every (algorithm, seed) pair and write the Table 7 and Fig. 9 analogues. Every
    run's config is :func:`~hrcd.learn.training.run_config`'s for ``recipe`` and
    ``overrides`` (TrainConfig fields but those :data:`PER_RUN`), with its own algorithm and
    seed and the budget given.

    Into a directory that holds an earlier comparison of the same product, budget and
    settings, the finished runs are kept, interrupted ones resumed from their checkpoints,
    and only the rest trained; a different product, budget or setting there is refused
    unless ``overwrite``, which starts afresh. ``engine``: ``local`` (a process pool) or
    ``ray`` (Ray tasks: a local Ray for the call, or the cluster at ``address``).
    """
    if engine not in ("local", "ray"):
        raise ValueError(f"engine: expected 'local' or 'ray', got '{engine}'")
    for a in algos:
        algorithm(a)  # an unknown name fails before any process starts
    shared = dict(overrides or {})
    comparison_settings(recipe, shared)
    product = load_product(product_path)
    here = RunDir(out)
    with here.lock():
        return _run_locked(
            product_path,
            out,
            algos,
            seeds,
            episodes,
            seconds,
            jobs,
            console,
            overwrite,
            product,
            engine,
            address,
            recipe,
            shared,
        )


def _run_locked(
    product_path: Path,
    out: Path,
    algos: Sequence[str],
    seeds: int,
    episodes: int | None,
    seconds: float | None,
    jobs: int | None,
    console: Console | None,
    overwrite: bool,
    product: Product,
    engine: str,
    address: str | None,
    recipe: str,
    overrides: dict[str, Any],
) -> Comparison:
    here = RunDir(out)
    size = len(product.tasks), len(product.team)

    def config_of(algo: str, seed: int) -> TrainConfig:
        given = {**overrides, "algo": algo, "seed": seed, "episodes": episodes, "seconds": seconds}
        return run_config(recipe, given, None, None, *size)

    budget_episodes = run_budget(config_of(algos[0], 0), *size)["episodes"]
    if overwrite:
        shutil.rmtree(out / "runs", ignore_errors=True)
        (out / "compare.json").unlink(missing_ok=True)
    elif here.product_path.exists() and here.product_path.read_bytes() != product_path.read_bytes():
        raise RunError(f"{out}: holds a comparison of another product; use --overwrite")
    here.write_product(product_path)
    optimum = solve(product, workers=MACHINE_FREE_WORKERS)  # the plan the runs solve for
    here.write_optimum(optimum)
    todo, kept = [], {}
    for algo in algos:
        for seed in range(seeds):
            rd = run_dir(out, algo, seed)
            if rd.has_run() and not overwrite:
                _check_kept(rd, config_of(algo, seed))
                if rd.result_path.exists():
                    kept[(algo, seed)] = rd.read_result()["plan_objective"]
                    continue
            todo.append(
                {
                    "product": str(product_path),
                    "algo": algo,
                    "seed": seed,
                    "episodes": episodes,
                    "seconds": seconds,
                    "recipe": recipe,
                    "overrides": overrides,
                    "run_dir": str(rd.path),
                    "resume": rd.checkpoint_path.exists() and not overwrite,
                }
            )
    n_jobs = max(1, min(jobs or usable_cores(), max(1, len(todo))))
    if kept and console is not None:
        console.print(f"{out}: keeping {len(kept)} finished runs, training {len(todo)}")
    latest: dict[tuple[str, int], tuple[int, float]] = {}
    with ProgressDisplay(console, "seeds") as bars:
        for a in algos:
            bars.add(a, seeds, sum(1 for k in kept if k[0] == a))

        def on_event(event: tuple[str, int, int, float]) -> None:
            algo, seed, episode, j = event
            latest[(algo, seed)] = (episode, j)
            bars.update(algo, status=_status(latest, algo))

        def on_done(job: dict[str, Any], res: dict[str, Any]) -> None:
            latest.pop((job["algo"], job["seed"]), None)
            bars.update(job["algo"], advance=1, status=_status(latest, job["algo"]))

        if engine == "ray":
            from hrcd.experiments.ray_tasks import run_on_ray

            finished = run_on_ray(_train_one, todo, n_jobs, address=address, on_done=on_done)
        else:
            finished = run_parallel(_train_one, todo, n_jobs, on_event=on_event, on_done=on_done)
    finals = {**kept, **{(r["algo"], r["seed"]): r["final_objective"] for r in finished}}
    budget = {
        "episodes": budget_episodes,
        "seconds": seconds,
        "jobs": n_jobs,
        "threads_per_job": threads_per_job(n_jobs),
        "engine": engine,
        "recipe": recipe,
        "settings": overrides,
    }
    write_comparison_meta(out, product_path, algos, seeds, budget, optimum.objective, finals)
    return load_comparison(out)


def _check_kept(rd: RunDir, wanted: TrainConfig) -> None:
    """Refuse to keep a run trained with another budget or other settings than ``wanted``."""
    stored = {k: v for k, v in rd.read_config().items() if k != "product"}
    if (stored.get("episodes"), stored.get("seconds")) != (wanted.episodes, wanted.seconds):
        given = stored.get("episodes") or "the default"
        raise RunError(
            f"{rd.path}: trained with another budget ({given} episodes, "
            f"{stored.get('seconds')} s); use --overwrite"
        )
    try:
        same = TrainConfig.from_dict(stored) == wanted
    except ValueError:  # a field this version does not know
        same = False
    if not same:
        want = wanted.to_dict()
        differ = sorted(k for k in want.keys() | stored.keys() if stored.get(k) != want.get(k))
        raise RunError(
            f"{rd.path}: trained with other settings ({', '.join(differ)}); use --overwrite"
        )


def load_comparison(out: Path) -> Comparison:
    """Read a comparison back from its directory and rewrite its tables and curves."""
    comp = read_comparison(out)
    write_table7(comp.table, out / "table7.csv", out / "table7.md")
    comparison_curves(comp.metrics, comp.optimum, out / "curves.png", title=comp.product.name)
    return comp
