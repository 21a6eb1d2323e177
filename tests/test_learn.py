"""The training loop and its runs: seeds, run directories, the best evaluated policy,
resuming, TensorBoard, the golden rows, cores."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest
import torch

from helpers import golden
from hrcd import generate, load_product
from hrcd.basics.limits import usable_cores
from hrcd.experiments.parallel import threads_per_job
from hrcd.learn import TrainConfig, Trainer, TrainSetup, train
from hrcd.learn.checkpoint import load_run
from hrcd.learn.training import run_training, solve_setup
from hrcd.runs import converged_episode

SMALL = generate(4, "layered", 2)


def test_converged_episode_means_stays_at_optimum() -> None:
    rows = [
        {"episode": e, "plan_objective": j}
        for e, j in [(8, 12.0), (16, 10.0), (24, 11.0), (32, 10.0), (40, 10.0)]
    ]
    assert converged_episode(rows, 10.0) == 32  # type: ignore[arg-type]
    assert converged_episode(rows[:3], 10.0) is None  # type: ignore[arg-type]


def test_same_seed_same_metrics() -> None:
    kw = {"episodes": 48, "eval_interval": 8, "stop_after_optimal": 0}
    a = train(SMALL, "qmix", seed=3, **kw)
    b = train(SMALL, "qmix", seed=3, **kw)

    def strip(metrics: list[dict[str, float]]) -> str:  # NaN-safe comparison
        return repr([{k: v for k, v in m.items() if k != "wall_seconds"} for m in metrics])

    assert strip(a.metrics) == strip(b.metrics)
    c = train(SMALL, "qmix", seed=4, **kw)
    assert [m["loss"] for m in c.metrics] != [m["loss"] for m in a.metrics]


@pytest.mark.parametrize("algo", ["qmix", "vdn", "iql", "dqn"])
def test_run_directory(tmp_path: Path, algo: str, paper_path: Path) -> None:
    p = load_product(paper_path)
    run = tmp_path / algo
    result = run_training(
        p,
        paper_path,
        run,
        algo=algo,
        seed=0,
        episodes=40,
        eval_interval=8,
        checkpoint_interval=16,
        num_envs=8,
    )
    assert {f.name for f in run.iterdir()} >= {
        "config.json",
        "product.yaml",
        "metrics.csv",
        "checkpoint.pt",
        "curve.png",
    }
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [int(r["episode"]) for r in rows] == [8, 16, 24, 32, 40]
    assert json.loads((run / "config.json").read_text())["algo"] == algo
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert state["counters"]["episode"] == 40
    _, plan, optimum = load_run(run)
    assert optimum == pytest.approx(155.2)
    if result.plan is not None:
        assert plan is not None and plan.objective == pytest.approx(result.plan.objective)
        assert json.loads((run / "plan.json").read_text())["objective"] == result.plan.objective


def test_the_result_is_the_best_evaluated_policy_kept_saved_and_resumed(
    tmp_path: Path,
    paper_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A run that ends on a worse policy hands over the best policy it evaluated: its plan
    in plan.json and result.json, its weights in the checkpoint for hrcd plan; the last
    policy's plan beside it (--last)."""
    from hrcd.cli import main
    from hrcd.learn.acting import GreedyRollout
    from hrcd.learn.checkpoint import load_policy
    from hrcd.planning.retime import manual_plan
    from hrcd.planning.solve import solve

    p = load_product(paper_path)
    best, worse = solve(p), manual_plan(p)
    # evaluations at episodes 8, 16, ...: unfinished, manual only, the optimum, worse again
    script = iter([None, worse, best, worse] + [None] * 10)
    weights: list[dict[str, torch.Tensor]] = []

    def evaluate(self: Trainer) -> GreedyRollout:
        weights.append({k: v.clone() for k, v in self.agent.state_dict().items()})
        return GreedyRollout(next(script), float(len(weights)), ((len(weights) % 4, 0),))

    monkeypatch.setattr(Trainer, "evaluate", evaluate)
    run = tmp_path / "run"
    result = run_training(
        p, paper_path, run, seed=0, episodes=40, eval_interval=8, num_envs=8, buffer_size=64
    )
    assert result.plan is not None and result.best_episode == 24
    assert result.plan.objective == pytest.approx(best.objective)
    assert result.last_plan is None  # the last evaluation did not finish
    assert result.rollout is not None and result.rollout.actions == ((3, 0),)  # the 3rd's
    saved = json.loads((run / "result.json").read_text())
    assert saved["best_episode"] == 24 and saved["gap"] == pytest.approx(0.0, abs=1e-9)
    assert saved["last_plan_objective"] is None and saved["last_gap"] is None
    assert json.loads((run / "plan.json").read_text())["objective"] == best.objective
    assert not (run / "last_plan.json").exists()
    assert json.loads((run / "rollout.json").read_text())["actions"] == [[3, 0]]
    # the best policy's weights (those evaluated at episode 24) against the last ones
    at_best, at_end = weights[2], weights[-1]
    assert any(not torch.equal(at_best[k], at_end[k]) for k in at_best)  # it trained on
    _, _, _, agent = load_policy(run)
    assert all(torch.equal(v, at_best[k]) for k, v in agent.state_dict().items())
    _, _, _, agent = load_policy(run, last=True)
    assert all(torch.equal(v, at_end[k]) for k, v in agent.state_dict().items())
    from hrcd.report.html import write_report

    page = write_report(run).read_text()
    assert "the best evaluated policy, episode 24" in page
    assert "The last policy's greedy rollout did not finish" in page
    # the checkpoint carries it: a trainer restored from it knows the best policy
    cfg = TrainConfig(num_envs=8, buffer_size=64)
    restored = Trainer(p, cfg, TrainSetup(best.objective, 0.99, 60))
    restored.load_state_dict(torch.load(run / "checkpoint.pt", weights_only=True))
    assert restored.best is not None and restored.best[0] == 24
    assert restored.best[1].plan is not None
    assert restored.best[1].plan.objective == pytest.approx(best.objective)
    assert restored.best[1].actions == ((3, 0),)
    assert restored.best_agent is not None
    assert all(torch.equal(v, at_best[k]) for k, v in restored.best_agent.items())
    # hrcd train heads with the result and says where the last policy's plan is
    script = iter([worse, best] + [None] * 10)
    monkeypatch.setattr(
        "sys.argv",
        ["hrcd", "train", str(paper_path), "--out", str(tmp_path / "cli"), "--episodes", "40"],
    )
    with pytest.raises(SystemExit) as done:
        main()
    out = " ".join(capsys.readouterr().out.split())
    assert done.value.code == 0 and "gap 0.00% (the policy of episode 32)" in out
    assert "the last policy is worse: its rollout does not finish" in out
    assert f"hrcd plan {tmp_path / 'cli'} --last" in out


def test_resume_keeps_rows_written_before_a_column_was_added(tmp_path: Path) -> None:
    from hrcd.learn.training import resume_training

    path = tmp_path / "p.yaml"
    path.write_text(json.dumps(SMALL.to_dict()))
    run = tmp_path / "run"
    kw = {"eval_interval": 8, "checkpoint_interval": 16, "num_envs": 8, "stop_after_optimal": 0}
    run_training(SMALL, path, run, episodes=16, **kw)  # type: ignore[arg-type]
    with (run / "metrics.csv").open() as f:  # the file as an older hrcd wrote it
        old = [{k: v for k, v in r.items() if k != "train_deviation"} for r in csv.DictReader(f)]
    with (run / "metrics.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(old[0]))
        w.writeheader()
        w.writerows(old)
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    state["setup"]["episodes"] = 32  # a larger budget, so the resumed run trains on
    torch.save(state, run / "checkpoint.pt")
    resume_training(run)
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [int(r["episode"]) for r in rows] == [8, 16, 24, 32]
    assert rows[0]["train_deviation"] == "nan" and rows[-1]["train_deviation"] != "nan"


def test_tensorboard_extra_logs_every_evaluation(tmp_path: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    result = train(
        SMALL,
        "vdn",
        seed=0,
        episodes=32,
        out=tmp_path,
        tensorboard=True,
        num_envs=8,
        eval_interval=8,
        stop_after_optimal=0,
    )
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    steps = [e.step for e in acc.Scalars("epsilon")]
    assert steps == [int(m["episode"]) for m in result.metrics] == [8, 16, 24, 32]


@pytest.mark.slow
@pytest.mark.parametrize("case", golden.CASES)
def test_metrics_rows_equal_the_stored_golden_rows(case: str) -> None:
    """tests/data/golden_metrics.json holds the rows each case's seed gives: the same seed
    must give the very same rows (run in a process whose arithmetic is the same on any
    x86-64 machine; tests/helpers/golden.py says why)."""
    want = json.loads(golden.FILE.read_text())[case]
    got = golden.golden_rows(case)
    assert repr(got["rows"]) == repr(want["rows"])
    assert got["episode_cost"] == want["episode_cost"]


def test_a_run_solves_for_the_same_plan_on_a_one_core_and_a_four_core_machine(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """dag-40-seed2 has several optimal plans, and the solver's default worker count (the
    machine's cores) picks among them: a run's step limit and demonstration come from that
    plan, so the run solves with a fixed count."""
    import hrcd.planning
    import hrcd.planning.cpsat

    product = generate(40, "dag", 2)
    cfg = TrainConfig()
    plans, setups = [], []
    for cores in (1, 4):
        monkeypatch.setattr(hrcd.planning.cpsat, "usable_cores", lambda n=cores: n)
        plans.append(hrcd.planning.solve(product).schedule)
        setups.append(solve_setup(product, cfg))
    assert plans[0] != plans[1]  # what the default would do: another plan per machine
    (one, one_plan), (four, four_plan) = setups
    assert one_plan.schedule == four_plan.schedule
    assert one.step_limit == four.step_limit


def test_jobs_share_the_cores_this_process_may_run_on() -> None:
    # os.cpu_count() counts the machine's cores, also under taskset or a container's cpuset,
    # where two torch threads per job would then share one core
    cores = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {min(cores)})
        assert usable_cores() == 1 and threads_per_job(1) == 1
    finally:
        os.sched_setaffinity(0, cores)
    assert usable_cores() == len(cores) and threads_per_job(1) == len(cores)


def test_one_job_at_a_time_runs_here_with_a_lone_workers_threads() -> None:
    """No worker process for one job at a time: each job runs in this process with the torch
    threads a lone worker would get, its events reach ``on_event`` and the results come back
    in job order; this process's torch threads are as they were after, also after a job
    fails."""
    from hrcd.experiments.parallel import report_event, run_parallel

    def job(n: int) -> tuple[int, int, int]:
        report_event(("ran", n))
        if n < 0:
            raise ValueError("a job failed")
        return n, os.getpid(), torch.get_num_threads()

    events: list[object] = []
    done: list[int] = []
    before = torch.get_num_threads()
    results = run_parallel(
        job, [3, 1, 2], 1, on_event=events.append, on_done=lambda j, r: done.append(j)
    )
    assert results == [(n, os.getpid(), threads_per_job(1)) for n in (3, 1, 2)]
    assert events == [("ran", 3), ("ran", 1), ("ran", 2)] and done == [3, 1, 2]
    assert torch.get_num_threads() == before
    with pytest.raises(ValueError, match="a job failed"):
        run_parallel(job, [1, -1, 2], 1)
    assert torch.get_num_threads() == before
    report_event("outside a job")  # a no-op
