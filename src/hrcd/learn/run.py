"""Run directories: what ``hrcd train`` writes and ``hrcd plan`` reads back.

DIR/config.json     TrainConfig + the product file it trained on
DIR/product.yaml    a copy of that product (so the directory stands alone)
DIR/metrics.csv     one row per evaluation (trainer.METRICS)
DIR/checkpoint.pt   weights, optimiser, counters, RNG states (loads with weights_only)
DIR/plan.json       the final greedy plan (plan JSON), when the rollout finishes
DIR/best_plan.json  the best greedy plan of any evaluation (same format; its episode is in
                    result.json): a run can end on a worse policy than one it had
DIR/result.json     J*, where the greedy plan converged, the final plan's J and gap, counters
DIR/curve.png       the Fig. 9-style learning curve
"""

from __future__ import annotations

import csv
import json
import shutil
from collections.abc import Callable
from dataclasses import replace
from math import nan
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from hrcd.learn.config import TrainConfig
from hrcd.learn.runner import greedy_rollout
from hrcd.learn.trainer import METRICS, Trainer, TrainResult
from hrcd.product import Product, load_product
from hrcd.report.plots import learning_curve
from hrcd.schedule import Plan, ScheduleError, plan_from_json

__all__ = ["load_best_plan", "load_run", "read_metrics", "resume_training", "run_training"]


def run_training(
    product: Product,
    product_path: Path,
    run_dir: Path,
    *,
    console: Console | None = None,
    episodes: int | None = None,
    on_row: Callable[[dict[str, float]], None] | None = None,
    **overrides: Any,
) -> TrainResult:
    """Train ``product`` into ``run_dir``; ``on_row`` sees every evaluation row as it comes."""
    cfg = replace(TrainConfig(), **overrides)
    if episodes is not None:
        cfg = replace(cfg, episodes=episodes)
    run_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("metrics.csv", "plan.json", "best_plan.json", "result.json"):
        (run_dir / stale).unlink(missing_ok=True)
    shutil.copyfile(product_path, run_dir / "product.yaml")
    _write_json(run_dir / "config.json", {"product": str(product_path), **cfg.to_dict()})
    return _run(Trainer(product, cfg, run_dir), console, on_row)


def resume_training(run_dir: Path, *, console: Console | None = None) -> TrainResult:
    """Continue an interrupted run from its last checkpoint.

    What came after the checkpoint is lost (at most one checkpoint interval) and its rows
    are dropped from metrics.csv, so the CSV stays continuous. The replay buffer is not in
    the checkpoint: it refills from the resumed policy.
    """
    _, trainer = _restore(run_dir)
    csv_path = run_dir / "metrics.csv"
    rows = [r for r in read_metrics(run_dir) if r["episode"] <= trainer.episode]
    trainer.metrics = rows
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=METRICS)
        w.writeheader()
        for r in rows:
            # a column added since the run started reads as NaN in its older rows
            w.writerow(
                {k: int(r[k]) if k in ("episode", "env_steps") else r.get(k, nan) for k in METRICS}
            )
    return _run(trainer, console)


def read_metrics(run_dir: Path) -> list[dict[str, float]]:
    """The rows of DIR/metrics.csv (empty if there is none yet)."""
    path = run_dir / "metrics.csv"
    if not path.exists():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def _restore(run_dir: Path, **overrides: Any) -> tuple[Product, Trainer]:
    ckpt = run_dir / "checkpoint.pt"
    if not ckpt.exists():
        raise FileNotFoundError(f"{run_dir}: no checkpoint.pt (not a training run directory)")
    product = load_product(run_dir / "product.yaml")
    state = torch.load(ckpt, map_location="cpu", weights_only=True)  # never executes code
    cfg = replace(TrainConfig.from_dict(state["config"]), **overrides)
    trainer = Trainer(product, cfg, run_dir if not overrides else None)
    trainer.load_state_dict(state)
    return product, trainer


def _run(
    trainer: Trainer,
    console: Console | None,
    on_row: Callable[[dict[str, float]], None] | None = None,
) -> TrainResult:
    cfg, run_dir, product = trainer.cfg, trainer.run_dir, trainer.product
    assert run_dir is not None
    show = console is not None and console.is_terminal
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} episodes"),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        console=console,
        disable=not show,
    ) as bar:
        task = bar.add_task(cfg.algo, total=cfg.episodes, status="", completed=trainer.episode)
        best = [float("inf")]

        def progress(row: dict[str, float]) -> None:
            j = row["plan_objective"]
            if j == j:  # not NaN
                best[0] = min(best[0], j)
            bar.update(
                task,
                completed=int(row["episode"]),
                status=f"plan J {j:.6g}  best {best[0]:.6g}  J* {trainer.optimum:.6g}  "
                f"gap {row['gap']:.1%}",
            )
            if on_row is not None:
                on_row(row)

        result = trainer.run(progress)
    if result.plan is not None:
        _write_json(run_dir / "plan.json", result.plan.to_json())
    if result.best_plan is not None:
        _write_json(run_dir / "best_plan.json", result.best_plan.to_json())
    _write_json(
        run_dir / "result.json",
        {
            "algo": cfg.algo,
            "seed": cfg.seed,
            "optimum": result.optimum,
            "converged_episode": result.converged_episode,
            "plan_objective": None if result.plan is None else result.plan.objective,
            "gap": result.gap,
            "best_plan_objective": None if result.best_plan is None else result.best_plan.objective,
            "best_gap": result.best_gap,
            "best_episode": result.best_episode,
            "episodes": trainer.episode,
            "env_steps": trainer.env_steps,
            "updates": result.updates,
            "wall_seconds": round(trainer.wall, 3),
        },
    )
    if result.metrics:
        learning_curve(
            result.metrics,
            result.optimum,
            run_dir / "curve.png",
            title=f"{product.name} — {cfg.algo}, seed {cfg.seed}",
        )
    return result


def load_run(
    run_dir: Path, frames: list[npt.NDArray[np.uint8]] | None = None
) -> tuple[Product, Plan | None, float]:
    """The product, the checkpoint's greedy plan and J* of a run directory (with ``frames``:
    also the pictures of that greedy rollout, see :func:`greedy_rollout`)."""
    product, trainer = _restore(run_dir, buffer_size=1, episodes=1)
    limit = trainer.vec.core.max_steps
    return (
        product,
        greedy_rollout(product, trainer.agent, trainer.device, limit, frames).plan,
        trainer.optimum,
    )


def load_best_plan(run_dir: Path) -> tuple[Product, Plan | None, float]:
    """The product, DIR/best_plan.json (None if no evaluation finished) and J* of a run."""
    result_path = run_dir / "result.json"
    if not result_path.exists():
        raise FileNotFoundError(f"{run_dir}: no result.json (not a finished training run)")
    product = load_product(run_dir / "product.yaml")
    optimum = _read_json(result_path).get("optimum")
    if not isinstance(optimum, int | float):
        raise ScheduleError(f"{result_path}: no numeric 'optimum'")
    path = run_dir / "best_plan.json"
    if not path.exists():
        return product, None, float(optimum)
    return product, plan_from_json(product, _read_json(path)), float(optimum)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ScheduleError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ScheduleError(f"{path}: expected a JSON object")
    return data


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
