"""``hrcd sweep --engine ray``: a sweep's trials on Ray Tune (``pip install -e '.[ray]'``).

Every trial is one :func:`~hrcd.learn.training.run_training` into its own run directory under
the sweep directory, given the CPUs of its Tune resources and as many torch threads. Tune
schedules the trials over the cluster (a local Ray started for the command, or the one at
``address``), retries a trial whose worker or node died (``FailureConfig``), stops poor
configurations early with ASHA where the sweep asks, and keeps its experiment state in
``DIR/tune`` so that an interrupted sweep resumes (``Tuner.restore``): finished trials are
not rerun, and a trial cut off mid-run continues from its run directory's checkpoint.

The directory must be reachable at the same path from every node (a shared mount on a
cluster): the trials write their run directories there and Tune its state.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import ray
from ray import tune
from ray.tune import Callback
from ray.tune.schedulers import ASHAScheduler
from rich.console import Console

from hrcd.experiments.parallel import sigterm_stops
from hrcd.experiments.ray_tasks import ray_session
from hrcd.experiments.trial import one_line, run_trial, trial_job
from hrcd.learn.config import EPISODES
from hrcd.planning.plan import gap
from hrcd.report.progress import ProgressDisplay
from hrcd.runs.sweep_dir import (
    SweepData,
    counted,
    describe_data,
)

__all__ = ["run_on_tune"]

NO_PLAN_GAP = 10.0
"""The gap reported to Tune (and so to ASHA) while the greedy plan does not finish: 1,000 %."""

_display: ProgressDisplay | None = None  # the driver's bars; the Tune callback updates them


def _gap(objective: float | None, optimum: float) -> float:
    if objective is None or math.isnan(objective):
        return NO_PLAN_GAP
    return min(gap(objective, optimum), NO_PLAN_GAP)


def _trial(config: Mapping[str, Any]) -> None:
    """One trial, in a Ray worker, reporting each evaluation's gap to Tune."""
    import torch

    job = config["trial"]
    torch.set_num_threads(int(job["threads"]))
    node = ray.get_runtime_context().get_node_id()

    def report(episode: int, objective: float | None, final: bool) -> None:
        tune.report(
            {
                "episode": episode,
                "gap": _gap(objective, float(job["optimum"])),
                "node_id": node,
                "final": final,
            }
        )

    run_trial(job, report)


def _name(trial: Any) -> str:
    return str(trial.config["trial"]["key"])


class _Bars(Callback):
    """A line per trial that ends, and the bar of its product moved on."""

    def on_trial_complete(self, iteration: int, trials: Any, trial: Any, **info: Any) -> None:
        last = trial.last_result or {}
        gap = last.get("gap")
        how = "finished" if last.get("final") else "stopped early by ASHA"
        plan = "no plan" if gap is None or gap >= NO_PLAN_GAP else f"final gap {float(gap):.2%}"
        self._advance(trial, f"{_name(trial)}: {how}, {plan}")

    def on_trial_error(self, iteration: int, trials: Any, trial: Any, **info: Any) -> None:
        self._advance(trial, f"{_name(trial)}: failed")

    def on_trial_recover(self, iteration: int, trials: Any, trial: Any, **info: Any) -> None:
        if _display is not None:
            _display.note(f"{_name(trial)}: its worker failed; retrying it")

    def _advance(self, trial: Any, line: str) -> None:
        if _display is not None:
            _display.note(line)
            _display.update(str(trial.config["trial"]["product"]), advance=1)


def _trainable(data: SweepData) -> Any:
    return tune.with_resources(_trial, {"cpu": int(data.budget["cpus_per_trial"])})


def _tuner(out: Path, data: SweepData, jobs: int | None) -> Any:
    budget = data.budget
    trials = [trial_job(out, data, t) for t in data.trials]
    asha = budget.get("asha")
    scheduler = None
    if asha:
        scheduler = ASHAScheduler(
            time_attr="episode",
            # one past the budget: ASHA stops a trial at max_t, which would cut off the last
            # evaluation of a trial that ran its whole budget before it wrote its result
            max_t=int(budget.get("max_episodes") or budget["episodes"] or EPISODES) + 1,
            grace_period=int(asha["grace_episodes"]),
            reduction_factor=int(asha["reduction_factor"]),
        )
    return tune.Tuner(
        _trainable(data),
        param_space={"trial": tune.grid_search(trials)},
        tune_config=tune.TuneConfig(
            metric="gap" if asha else None,
            mode="min" if asha else None,
            scheduler=scheduler,
            max_concurrent_trials=jobs,
            reuse_actors=True,  # a fresh actor per trial would import torch and hrcd again
            trial_name_creator=_name,
            trial_dirname_creator=_name,
        ),
        run_config=tune.RunConfig(
            name="tune",
            storage_path=str(out),
            failure_config=tune.FailureConfig(max_failures=int(budget["retries"])),
            verbose=0,
            callbacks=[_Bars()],
        ),
    )


def run_on_tune(
    out: Path, data: SweepData, address: str | None, jobs: int | None, console: Console | None
) -> dict[str, dict[str, Any]]:
    """Every trial of the sweep in ``out`` on Ray Tune; each trial's outcome by key."""
    global _display
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # Tune's own tables: ours are below
    with ray_session(address):
        if console is not None:
            console.print(
                f"{out}: {describe_data(data)}; "
                f"{int(ray.cluster_resources().get('CPU', 0))} CPUs on "
                f"{counted(_alive_nodes(), 'Ray node')}"
            )
        try:
            with sigterm_stops(), ProgressDisplay(console, "trials") as bars:
                for product in dict.fromkeys(t.product for t in data.trials):
                    bars.add(product, sum(1 for t in data.trials if t.product == product))
                _display = bars
                experiment = out / "tune"
                if tune.Tuner.can_restore(str(experiment)):
                    tuner = tune.Tuner.restore(
                        str(experiment),
                        trainable=_trainable(data),
                        resume_unfinished=True,
                        restart_errored=True,
                    )
                else:
                    tuner = _tuner(out, data, jobs)
                results = tuner.fit()
        finally:
            _display = None
    outcomes = {}
    for i in range(len(results)):
        r = results[i]
        key = str((r.config or {})["trial"]["key"])
        metrics = r.metrics or {}
        if r.error is not None:
            outcomes[key] = {"status": "error", "error": one_line(r.error), "node_id": None}
        else:
            status = "finished" if metrics.get("final") else "stopped"
            outcomes[key] = {"status": status, "error": None, "node_id": metrics.get("node_id")}
    return outcomes


def _alive_nodes() -> int:
    nodes: list[dict[str, Any]] = ray.nodes()  # type: ignore[no-untyped-call]
    return len([n for n in nodes if n["Alive"]])
