"""``hrcd sweep``: a sweep's trials on Ray Tune (``pip install -e '.[ray]'``).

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
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import ray
from ray import tune
from ray.tune import Callback
from ray.tune.schedulers import ASHAScheduler
from rich.console import Console

from hrcd.files import write_atomic
from hrcd.learn.config import EPISODES, TrainConfig, run_budget
from hrcd.learn.on_ray import ray_session
from hrcd.learn.parallel import sigterm_stops
from hrcd.learn.sweep_spec import SweepSpec, load_sweep, product_texts
from hrcd.planning.plan import gap
from hrcd.report.progress import ProgressDisplay
from hrcd.runs import RunDir, RunError
from hrcd.runs.sweep import (
    SWEEP_FILE,
    SweepData,
    SweepError,
    SweepTrial,
    counted,
    read_sweep_dir,
    run_of,
    write_outcomes,
    write_sweep_tables,
    write_trials,
)

__all__ = ["run_sweep"]

NO_PLAN_GAP = 10.0
"""The gap reported to Tune (and so to ASHA) while the greedy plan does not finish: 1,000 %."""

_display: ProgressDisplay | None = None  # the driver's bars; the Tune callback updates them


def run_sweep(
    sweep_file: Path | None,
    out: Path,
    *,
    address: str | None = None,
    jobs: int | None = None,
    console: Console | None = None,
    resume: bool = False,
    overwrite: bool = False,
) -> SweepData:
    """Run the sweep ``sweep_file`` into ``out``, or (``resume``) finish the one there."""
    out = out.resolve()
    if resume and not (out / "trials.json").exists():  # before the lock makes the directory
        raise SweepError(f"{out}: no sweep to resume (no trials.json)")
    here = RunDir(out)
    with here.lock():
        if not resume:
            assert sweep_file is not None
            spec = load_sweep(sweep_file)
            if (out / "trials.json").exists() and not overwrite:
                raise SweepError(
                    f"{out}: holds a sweep; finish it with --resume or start afresh with "
                    "--overwrite"
                )
            _prepare(spec, sweep_file, out)
        return _run(out, address, jobs, console)


def _prepare(spec: SweepSpec, sweep_file: Path, out: Path) -> None:
    from hrcd.planning.solve import solve

    for sub in ("runs", "tune", "products"):
        shutil.rmtree(out / sub, ignore_errors=True)
    (out / "sweep.json").unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / SWEEP_FILE, sweep_file.read_text())
    for name, text in product_texts(spec).items():
        write_atomic(out / "products" / f"{name}.yaml", text)
    optima = {name: solve(p).objective for name, p in spec.products.items()}
    budget = {
        "episodes": spec.episodes,
        # ASHA's horizon: the longest budget of any trial (the default grows with the product)
        "max_episodes": max(
            run_budget(TrainConfig(episodes=spec.episodes), len(p.tasks), len(p.team))["episodes"]
            for p in spec.products.values()
        ),
        "seconds": spec.seconds,
        "cpus_per_trial": spec.cpus_per_trial,
        "retries": spec.retries,
        "asha": None
        if spec.asha is None
        else {
            "grace_episodes": spec.asha.grace_episodes,
            "reduction_factor": spec.asha.reduction_factor,
        },
    }
    write_trials(out, spec.trials, spec.configs, optima, budget)


def _trial_config(out: Path, data: SweepData, t: SweepTrial) -> dict[str, Any]:
    """What a trial's worker needs, all in the config Tune stores (and restores)."""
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
    }


def _gap(objective: float | None, optimum: float) -> float:
    if objective is None or math.isnan(objective):
        return NO_PLAN_GAP
    return min(gap(objective, optimum), NO_PLAN_GAP)


def _trial(config: Mapping[str, Any]) -> None:
    """One trial, in a Ray worker: train (or continue) its run directory, reporting each
    evaluation's gap to Tune."""
    import torch

    from hrcd.learn.training import resume_training, run_training
    from hrcd.product import load_product

    t = config["trial"]
    torch.set_num_threads(int(t["threads"]))
    node = ray.get_runtime_context().get_node_id()
    run = RunDir(Path(t["run_dir"]))

    def report(episode: int, objective: float | None, final: bool) -> None:
        tune.report(
            {
                "episode": episode,
                "gap": _gap(objective, float(t["optimum"])),
                "node_id": node,
                "final": final,
            }
        )

    # Finished before the driver was cut off (Tune saves its state every few seconds, so a
    # restored experiment may not know): report it, touching nothing.
    if not run.result_path.exists():
        _wait_for(run)
    if run.result_path.exists():
        done = run.read_result()
        report(int(done["episodes"]), done["plan_objective"], True)
        return

    def on_row(row: Mapping[str, float]) -> None:
        # A function trainable's report waits for the driver to take it: only ASHA, which
        # ranks trials as they go, is worth that pause at every evaluation.
        if t.get("report_rows", True):
            report(int(row["episode"]), row["plan_objective"], False)

    if run.checkpoint_path.exists():
        result = resume_training(run.path, on_row=on_row)
    else:
        product_file = Path(t["product_file"])
        result = run_training(
            load_product(product_file),
            product_file,
            run.path,
            algo=t["algo"],
            seed=int(t["seed"]),
            episodes=t["episodes"],
            seconds=t["seconds"],
            on_row=on_row,
            overwrite=True,  # a retried trial: what the failed attempt left is not kept
            **t["settings"],
        )
    report(
        run.read_result()["episodes"], None if result.plan is None else result.plan.objective, True
    )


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
    trials = [_trial_config(out, data, t) for t in data.trials]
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


def _run(out: Path, address: str | None, jobs: int | None, console: Console | None) -> SweepData:
    global _display
    data = read_sweep_dir(out)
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
            outcomes[key] = {"status": "error", "error": _one_line(r.error), "node_id": None}
        else:
            status = "finished" if metrics.get("final") else "stopped"
            outcomes[key] = {"status": status, "error": None, "node_id": metrics.get("node_id")}
    write_outcomes(out, outcomes)
    done = read_sweep_dir(out)
    write_sweep_tables(done)
    return done


def _alive_nodes() -> int:
    nodes: list[dict[str, Any]] = ray.nodes()  # type: ignore[no-untyped-call]
    return len([n for n in nodes if n["Alive"]])


def describe_data(data: SweepData) -> str:
    products = len({t.product for t in data.trials})
    return (
        f"{counted(len(data.trials), 'trial')} over {counted(products, 'product')} and "
        f"{counted(len(data.configs), 'configuration')}"
    )


def _one_line(error: BaseException) -> str:
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip()]
    return f"{type(error).__name__}: {lines[-1] if lines else ''}"
