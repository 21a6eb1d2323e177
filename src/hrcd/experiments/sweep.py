"""``hrcd sweep``: the trials of a sweep file, each an ordinary run directory under the
sweep directory, on one of two engines:

- ``local``: a pool of processes on this machine (:func:`hrcd.experiments.parallel.run_parallel`,
  as ``hrcd compare`` uses), every trial to the end of its budget; a failed trial is
  recorded and the others go on. Early stopping (``asha:``) needs Tune, and is refused.
- ``ray``: Ray Tune (:mod:`hrcd.experiments.sweep_tune`), on a local Ray or a cluster, with
  retries and ASHA.

Either engine resumes a sweep (``--resume``): a finished trial is read back, not rerun, and
one cut off continues from its run directory's checkpoint; a sweep started on one engine
can be finished on the other.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any, Literal

from rich.console import Console

from hrcd.basics.files import write_atomic
from hrcd.basics.limits import usable_cores
from hrcd.experiments.parallel import run_parallel, threads_per_job
from hrcd.experiments.sweep_file import SweepSpec, load_sweep, product_texts
from hrcd.experiments.trial import one_line, run_trial, trial_job
from hrcd.learn.config import TrainConfig, run_budget
from hrcd.report.progress import ProgressDisplay
from hrcd.runs import RunDir
from hrcd.runs.sweep_dir import (
    SWEEP_FILE,
    SweepData,
    SweepError,
    describe_data,
    read_sweep_dir,
    write_outcomes,
    write_sweep_tables,
    write_trials,
)

__all__ = ["ENGINES", "Engine", "run_sweep"]

Engine = Literal["local", "ray"]
ENGINES: tuple[Engine, ...] = ("local", "ray")


def run_sweep(
    sweep_file: Path | None,
    out: Path,
    *,
    engine: Engine = "ray",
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
    spec = None
    if not resume:
        assert sweep_file is not None
        spec = load_sweep(sweep_file)
        if engine == "local" and spec.asha is not None:  # before anything is written
            raise SweepError(f"{sweep_file}: 'asha' stops trials early on Ray Tune only")
    here = RunDir(out)
    with here.lock():
        if spec is not None:
            assert sweep_file is not None
            if (out / "trials.json").exists() and not overwrite:
                raise SweepError(
                    f"{out}: holds a sweep; finish it with --resume or start afresh with "
                    "--overwrite"
                )
            _prepare(spec, sweep_file, out)
        data = read_sweep_dir(out)
        if engine == "local":
            if data.budget.get("asha"):
                raise SweepError(f"{out}: its 'asha' stops trials early on Ray Tune only")
            outcomes = _run_local(out, data, jobs, console)
        else:
            from hrcd.experiments.sweep_tune import run_on_tune

            outcomes = run_on_tune(out, data, address, jobs, console)
        write_outcomes(out, outcomes)
        done = read_sweep_dir(out)
        write_sweep_tables(done)
        return done


def _run_local(
    out: Path, data: SweepData, jobs: int | None, console: Console | None
) -> dict[str, dict[str, Any]]:
    """Every trial in a pool of processes on this machine; each trial's outcome by key."""
    n_jobs = max(1, min(jobs or usable_cores(), len(data.trials)))
    if console is not None:
        console.print(
            f"{out}: {describe_data(data)}; {n_jobs} at a time on this machine, "
            f"{threads_per_job(n_jobs)} torch thread(s) each"
        )
    todo = [trial_job(out, data, t) for t in data.trials]
    outcomes: dict[str, dict[str, Any]] = {}
    with ProgressDisplay(console, "trials") as bars:
        for product in dict.fromkeys(t.product for t in data.trials):
            bars.add(product, sum(1 for t in data.trials if t.product == product))

        def on_done(job: dict[str, Any], outcome: dict[str, Any]) -> None:
            outcomes[job["key"]] = outcome
            said = "finished" if outcome["status"] == "finished" else outcome["error"]
            bars.note(f"{job['key']}: {said}")
            bars.update(job["product"], advance=1)

        run_parallel(_local_trial, todo, n_jobs, on_done=on_done)
    return outcomes


def _local_trial(job: dict[str, Any]) -> dict[str, Any]:
    """One trial in a pool worker, to the end of its budget; its error recorded, not
    raised, so that the other trials go on."""
    try:
        run_trial(job, lambda episode, objective, final: None)
    except Exception as exc:
        return {"status": "error", "error": one_line(exc), "node_id": None}
    return {"status": "finished", "error": None, "node_id": None}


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
        "init": spec.init,
        "asha": None
        if spec.asha is None
        else {
            "grace_episodes": spec.asha.grace_episodes,
            "reduction_factor": spec.asha.reduction_factor,
        },
    }
    write_trials(out, spec.trials, spec.configs, optima, budget)
