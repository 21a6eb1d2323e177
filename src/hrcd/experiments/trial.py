"""One trial of a sweep, whichever engine runs it: its run directory trained, continued
from its checkpoint, or (finished already) read back."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from hrcd.runs import RunDir, RunError
from hrcd.runs.sweep_dir import SweepData, SweepTrial, run_of

__all__ = ["Report", "one_line", "run_trial", "trial_job"]

Report = Callable[[int, float | None, bool], None]
"""Told (episode, the plan's J or None, final) at each evaluation and at the end."""


def trial_job(out: Path, data: SweepData, t: SweepTrial) -> dict[str, Any]:
    """What a trial's worker needs, as plain data (Tune stores it, and restores it)."""
    return {
        "key": t.key,
        "product_file": str(out / "products" / f"{t.product}.yaml"),
        "run_dir": str(run_of(out, t.key).path),
        "algo": t.algo,
        "seed": t.seed,
        "episodes": data.budget["episodes"],
        "seconds": data.budget["seconds"],
        "settings": t.settings,
        "optimum": data.optima[t.product],
        "threads": int(data.budget["cpus_per_trial"]),
        "product": t.product,
        "report_rows": bool(data.budget.get("asha")),
        "init": data.budget.get("init"),
    }


def run_trial(job: Mapping[str, Any], report: Report) -> None:
    """Train (or continue) the trial's run directory, telling ``report`` each evaluation
    (where the job asks for rows) and the end."""
    from hrcd.learn.policy import policy_path
    from hrcd.learn.training import resume_training, run_training
    from hrcd.product import load_product

    run = RunDir(Path(job["run_dir"]))
    # Finished before the driver was cut off (an engine's own state may not know): report
    # it, touching nothing.
    if not run.result_path.exists():
        _wait_for(run)
    if run.result_path.exists():
        done = run.read_result()
        report(int(done["episodes"]), done["plan_objective"], True)
        return

    def on_row(row: Mapping[str, float]) -> None:
        # reporting waits for the driver to take it: only early stopping, which ranks
        # trials as they go, is worth that pause at every evaluation
        if job.get("report_rows", True):
            report(int(row["episode"]), row["plan_objective"], False)

    if run.checkpoint_path.exists():
        result = resume_training(run.path, on_row=on_row)
    else:
        product_file = Path(job["product_file"])
        result = run_training(
            load_product(product_file),
            product_file,
            run.path,
            algo=job["algo"],
            seed=int(job["seed"]),
            episodes=job["episodes"],
            seconds=job["seconds"],
            on_row=on_row,
            overwrite=True,  # a retried trial: what the failed attempt left is not kept
            init=policy_path(job["init"]) if job.get("init") else None,
            **job["settings"],
        )
    objective = None if result.plan is None else result.plan.objective
    report(run.read_result()["episodes"], objective, True)


def _wait_for(run: RunDir, seconds: float = 30.0) -> None:
    """Until no one holds the run directory: the attempt this one replaces (its driver or
    node cut off) may still be winding down."""
    deadline = time.monotonic() + seconds
    while True:
        try:
            with run.lock():
                return
        except RunError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def one_line(error: BaseException) -> str:
    """A trial's error as the sweep's outcomes record it."""
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip()]
    return f"{type(error).__name__}: {lines[-1] if lines else ''}"
