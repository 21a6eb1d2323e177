"""hrcd sweep on Ray Tune: the sweep file, and real Ray clusters started here (no mocks).

The cluster tests share one two-node cluster on 127.0.0.1 (tests/helpers/ray_cluster.py,
the ``cluster`` fixture) and run in one xdist group, in file order: the node-kill test comes
last because it takes the worker node away.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from helpers.procs import descendants, title
from helpers.ray_cluster import Cluster, kill
from hrcd.experiments.sweep_file import load_sweep
from hrcd.runs.sweep_dir import SweepError


def _write(path: Path, data: object) -> Path:
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


def _sweep(tmp_path: Path, paper_path: Path, **extra: object) -> Path:
    data: dict[str, object] = {
        "products": [str(paper_path)],
        "algos": ["qmix"],
        "seeds": 2,
        "episodes": 64,
        **extra,
    }
    return _write(tmp_path / "s.yaml", data)


# ---------------------------------------------------------------------- the sweep file


def test_a_sweep_file_expands_to_every_trial(tmp_path: Path, paper_path: Path) -> None:
    spec = load_sweep(
        _sweep(
            tmp_path,
            paper_path,
            products=[
                str(paper_path),
                {"generate": {"tasks": [4, 5], "mode": "dag", "seeds": [1]}},
            ],
            algos=["qmix", "vdn"],
            grid={"lr": [0.001, 0.002], "rnn": ["gru"]},
            random={"samples": 3, "seed": 7, "space": {"td_lambda": {"uniform": [0.3, 0.9]}}},
        )
    )
    assert list(spec.products) == ["ms372p5s_module", "gen4-dag-s1", "gen5-dag-s1"]
    assert len(spec.configs) == 2 * 3  # grid points × random draws
    assert len(spec.trials) == 3 * 6 * 2 * 2 and len({t.key for t in spec.trials}) == 72
    assert all(0.3 <= c["td_lambda"] <= 0.9 and c["rnn"] == "gru" for c in spec.configs.values())
    # the draws are the sweep file's: the same every time it is read, shared by all seeds
    assert load_sweep(spec.path).configs == spec.configs
    per_config = {t.config: t.settings for t in spec.trials}
    assert all(t.settings == per_config[t.config] for t in spec.trials)
    assert isinstance(spec.configs["c00"]["lr"], float)


def test_series_recipe_and_named_configurations(tmp_path: Path, paper_path: Path) -> None:
    """The benchmarks' generated set as products, a recipe under every configuration, and
    configurations by name."""
    from hrcd.basics.recipes import recipe
    from hrcd.product.generate import series

    spec = load_sweep(
        _sweep(
            tmp_path,
            paper_path,
            products=[{"series": {"count": 3, "tasks": [6, 10], "first_seed": 4}}],
            recipe="thorough",
            configs={"plain": None, "slow": {"lr": 0.001, "plan_samples": 4}},
        )
    )
    assert list(spec.products) == [f"gen{n}-{m}-s{s}" for n, m, s in series(3, 6, 10, 4)]
    assert list(spec.configs) == ["plain", "slow"]
    assert spec.configs["plain"] == recipe("thorough")
    assert spec.configs["slow"] == recipe("thorough") | {"lr": 0.001, "plan_samples": 4}
    assert len(spec.trials) == 3 * 2 * 2


def test_series_in_cells_and_a_policy_to_start_from(tmp_path: Path, paper_path: Path) -> None:
    """``series.teams`` puts product i of the set in the i-th cell, cycling, as a team
    product; ``init`` names a shipped policy or a policy file beside the sweep file."""
    from hrcd.experiments.sweep_file import GENERALISTS
    from hrcd.learn.policy import GENERALISTS as SHIPPED
    from hrcd.product.generate import generate, series, with_team

    spec = load_sweep(
        _sweep(
            tmp_path,
            paper_path,
            products=[{"series": {"count": 3, "tasks": [8, 10], "teams": ["1+2", "2+2"]}}],
            init="team-generalist",
        )
    )
    cells = [(1, 2), (2, 2), (1, 2)]
    expected = [(n, m, s, cells[i]) for i, (n, m, s) in enumerate(series(3, 8, 10, 0))]
    assert list(spec.products) == [f"gen{n}-{m}-s{s}-{h}+{r}" for n, m, s, (h, r) in expected]
    for (n, m, s, (h, r)), product in zip(expected, spec.products.values(), strict=True):
        assert product == with_team(generate(n, m, s), h, r, seed=s)  # type: ignore[arg-type]
    assert spec.init == "team-generalist" and set(GENERALISTS) == set(SHIPPED)
    (tmp_path / "p.pt").write_bytes(b"")
    assert load_sweep(_sweep(tmp_path, paper_path, init="p.pt")).init == str(tmp_path / "p.pt")


def test_the_shipped_sweep_files_read() -> None:
    from conftest import EXAMPLES

    files = sorted((EXAMPLES / "sweeps").glob("*.yaml"))
    benchmarks = sorted((EXAMPLES.parent / "benchmarks" / "sweeps").glob("*.yaml"))
    assert len(files) == 3 and len(benchmarks) == 16
    for f in files + benchmarks:
        assert load_sweep(f).trials


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"products": []}, "products: expected a list"),
        ({"products": ["nope.yaml"]}, "products[0]: "),
        ({"algos": ["qmix", "ppo"]}, "algos: expected a list of distinct names"),
        ({"seeds": 0}, "seeds: expected a count"),
        ({"episodes": 1.5}, "episodes: must be an integer from 1 to 10,000,000 or null, got 1.5"),
        ({"seconds": 0}, "seconds: expected seconds > 0, got 0"),
        ({"seeds": [2**40]}, "seeds: expected a count from 1 to 1000 or a list"),
        (
            {
                "grid": {
                    k: [0.1 * i for i in range(1, 11)]
                    for k in ("lr", "td_lambda", "epsilon_finish", "hysteresis", "gamma")
                }
            },
            "grid: 100,000 combinations; at most 10,000",
        ),
        ({"grid": {"lr": "fast"}}, "grid: lr: expected a list"),
        ({"grid": {"lr": ["fast"]}}, "grid: lr must be a number in (0, 1], got 'fast'"),
        ({"grid": {"seed": [1, 2]}}, "set algos, seeds, episodes and seconds at the top"),
        ({"grid": {"learning_rate": [1.0]}}, "'learning_rate' is not a TrainConfig field"),
        ({"random": {"samples": 2, "space": {"lr": {"normal": [0, 1]}}}}, "random.space.lr"),
        ({"random": {"samples": 2, "space": {"lr": {"loguniform": [0, 1]}}}}, "low > 0"),
        ({"asha": {"grace_episodes": 10}}, "asha: searches hyperparameters"),
        ({"cpus_per_trial": 0}, "cpus_per_trial"),
        ({"colour": "red"}, "colour: unknown key"),
        ({"products": [{"series": {"count": 0, "tasks": [8, 12]}}]}, "series.count"),
        ({"products": [{"series": {"count": 2, "tasks": [12, 8]}}]}, "series.tasks"),
        ({"recipe": "fast"}, "recipe: expected one of pure-rl"),
        (
            {"products": [{"series": {"count": 2, "tasks": [8, 9], "teams": ["1+x"]}}]},
            "series.teams: expected a list of cells H+R",
        ),
        (
            {"products": [{"series": {"count": 2, "tasks": [8, 9], "teams": ["5+1"]}}]},
            "series.teams: 1 to 4 operators",
        ),
        ({"init": "nowhere.pt"}, "init: nowhere.pt: no policy file or run directory"),
        ({"init": "generalist", "recipe": "thorough"}, "recipe: a recipe is for runs from"),
        ({"configs": {"a": {"lr": 2}}}, "configs.a: lr must be a number in (0, 1]"),
        ({"configs": {"a b": {}}}, "configs: 'a b': name configurations"),
        ({"configs": {"a": {}}, "grid": {"lr": [0.1]}}, "configs: name the configurations, or"),
    ],
)
def test_a_bad_sweep_file_is_one_line_naming_the_item(
    tmp_path: Path, paper_path: Path, change: dict[str, object], needle: str
) -> None:
    path = _sweep(tmp_path, paper_path, **change)
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    assert str(err.value).startswith(f"{path}: ") and needle in str(err.value)
    assert "\n" not in str(err.value)


def test_hrcd_sweep_refuses_bad_input_with_exit_2_and_writes_nothing(tmp_path: Path) -> None:
    bad = _write(tmp_path / "s.yaml", "products: [\n")
    out = tmp_path / "out"
    for args, needle in (
        ([str(bad), "--out", str(out)], "YAML syntax error"),
        ([str(bad), "--resume", str(tmp_path / "none")], "give a sweep file, or --resume DIR"),
    ):
        r = subprocess.run(
            [sys.executable, "-m", "hrcd", "sweep", *args], capture_output=True, text=True
        )
        assert r.returncode == 2 and needle in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_resume_needs_a_sweep_directory(tmp_path: Path) -> None:
    from hrcd.experiments.sweep import run_sweep

    with pytest.raises(SweepError, match="no sweep to resume"):
        run_sweep(None, tmp_path / "none", resume=True)
    assert not (tmp_path / "none").exists()


# ---------------------------------------------------------------------- a real cluster


def _hrcd_sweep(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "hrcd", "sweep", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "COLUMNS": "200"},
    )


def _finish(proc: subprocess.Popen[str], timeout: float = 300) -> tuple[str, str]:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return out, err


def _outcomes(out: Path) -> dict[str, dict[str, object]]:
    return dict(json.loads((out / "sweep.json").read_text())["trials"])


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in r.items() if k != "wall_seconds"} for r in csv.DictReader(f)]


def _wait(until: object, what: str, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not until():  # type: ignore[operator]
        assert time.monotonic() < deadline, what
        time.sleep(0.2)


@pytest.mark.slow
@pytest.mark.xdist_group("ray-cluster")
def test_a_sweep_runs_on_both_nodes_and_gives_a_local_run_s_rows(
    cluster: Cluster, tmp_path: Path, paper_path: Path
) -> None:
    import torch

    from hrcd import load_product
    from hrcd.learn.training import run_training
    from hrcd.report.html import write_report

    sweep = _sweep(tmp_path, paper_path, grid={"lr": [0.002, 0.001], "num_envs": [8]})
    out = tmp_path / "out"
    stdout, _ = _finish(_hrcd_sweep(str(sweep), "--out", str(out), "--address", cluster.address))
    outcomes = _outcomes(out)
    assert len(outcomes) == 4 and {o["status"] for o in outcomes.values()} == {"finished"}
    assert len({o["node_id"] for o in outcomes.values()}) == 2  # both nodes ran trials
    assert stdout.count("| ms372p5s_module | c0") == 2 and "2/2" in stdout
    assert stdout.count("-qmix-seed") == 4 and stdout.count(": finished, ") == 4  # a line each
    assert "Best configuration" in (out / "table.md").read_text()
    # same seed and settings: the very rows of a run trained here with one torch thread
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run_training(
            load_product(paper_path),
            paper_path,
            tmp_path / "local",
            seed=1,
            episodes=64,
            lr=0.001,
            num_envs=8,
        )
    finally:
        torch.set_num_threads(threads)
    ray_run = out / "runs" / "ms372p5s_module-c01-qmix-seed1"
    assert _rows(ray_run / "metrics.csv") == _rows(tmp_path / "local" / "metrics.csv")
    page = write_report(out).read_text()
    assert "lr=0.001" in page and "Best configuration" in page


@pytest.mark.slow
@pytest.mark.xdist_group("ray-cluster")
def test_a_killed_driver_s_sweep_resumes_without_rerunning_finished_trials(
    cluster: Cluster, tmp_path: Path, paper_path: Path
) -> None:
    sweep = _sweep(tmp_path, paper_path, seeds=3, episodes=128)
    out = tmp_path / "out"
    driver = _hrcd_sweep(str(sweep), "--out", str(out), "--address", cluster.address)
    runs = out / "runs"
    _wait(lambda: any((d / "result.json").exists() for d in runs.glob("*")), "a trial finishes")
    driver.kill()  # SIGKILL: no cleanup of any kind
    driver.communicate()
    finished = {d.name for d in runs.glob("*") if (d / "result.json").exists()}
    assert 1 <= len(finished) < 3
    before = {
        f: (f.stat().st_mtime_ns, f.read_bytes())
        for d in finished
        for f in (runs / d).iterdir()
        if f.is_file()
    }
    stdout, _ = _finish(_hrcd_sweep("--resume", str(out), "--address", cluster.address))
    after = {f: (f.stat().st_mtime_ns, f.read_bytes()) for f in before}
    assert after == before  # the finished trials' run directories were not touched
    outcomes = _outcomes(out)
    assert len(outcomes) == 3 and {o["status"] for o in outcomes.values()} == {"finished"}
    assert "| 3/3 |" in stdout


@pytest.mark.slow
@pytest.mark.xdist_group("ray-cluster")
def test_asha_stops_trials_early_and_the_table_says_so(
    cluster: Cluster, tmp_path: Path, paper_path: Path
) -> None:
    grid = {"lr": [0.002, 1e-5, 1e-6]}
    sweep = _sweep(tmp_path, paper_path, seeds=1, episodes=96, grid=grid)
    sweep.write_text(sweep.read_text() + "asha: {grace_episodes: 16, reduction_factor: 2}\n")
    out = tmp_path / "out"
    stdout, _ = _finish(
        _hrcd_sweep(str(sweep), "--out", str(out), "--address", cluster.address, "--jobs", "1")
    )
    outcomes = _outcomes(out)
    assert len(outcomes) == 3 and {o["status"] for o in outcomes.values()} <= {
        "finished",
        "stopped",
    }
    for key, o in outcomes.items():
        run = out / "runs" / key
        last = int(_rows(run / "metrics.csv")[-1]["episode"])
        # a stopped trial has no result and fewer episodes; a finished one has its result
        assert (run / "result.json").exists() == (o["status"] == "finished"), key
        if o["status"] == "stopped":
            assert last < 96
    stopped = sum(o["status"] == "stopped" for o in outcomes.values())
    assert stdout.count("1 stopped early") == stopped  # one seed per configuration here


@pytest.mark.slow
@pytest.mark.xdist_group("ray-cluster")
def test_a_trial_that_fails_every_attempt_is_listed_with_its_error(
    cluster: Cluster, tmp_path: Path, paper_path: Path
) -> None:
    # no CUDA here: the second configuration's trial fails in its worker, every time
    sweep = _sweep(tmp_path, paper_path, seeds=1, episodes=16, grid={"device": ["cpu", "cuda"]})
    out = tmp_path / "out"
    stdout, _ = _finish(_hrcd_sweep(str(sweep), "--out", str(out), "--address", cluster.address))
    outcomes = _outcomes(out)
    ok, bad = outcomes["ms372p5s_module-c00-qmix-seed0"], outcomes["ms372p5s_module-c01-qmix-seed0"]
    assert ok["status"] == "finished" and bad["status"] == "error"
    assert "CUDA" in str(bad["error"]) and "\n" not in str(bad["error"])
    assert "its worker failed; retrying it" in stdout  # FailureConfig: one retry, then listed
    table = (out / "table.md").read_text()
    assert "Failed trials:" in table and "ms372p5s_module-c01-qmix-seed0: " in table
    assert "| c01 | device=cuda | 0/1, 1 failed |" in table


@pytest.mark.slow
@pytest.mark.xdist_group("ray-cluster")
def test_a_killed_worker_node_s_trials_are_retried_on_the_head(
    cluster: Cluster, tmp_path: Path, paper_path: Path
) -> None:
    sweep = _sweep(tmp_path, paper_path, seeds=2, episodes=160)
    out = tmp_path / "out"
    driver = _hrcd_sweep(str(sweep), "--out", str(out), "--address", cluster.address)
    runs = out / "runs"
    _wait(lambda: len(list(runs.glob("*/metrics.csv"))) >= 2, "a trial on each node reports")
    kill(cluster.worker)
    stdout, stderr = _finish(driver)
    outcomes = _outcomes(out)
    assert len(outcomes) == 2 and {o["status"] for o in outcomes.values()} == {"finished"}
    assert len({o["node_id"] for o in outcomes.values()}) == 1  # all ended on the head
    assert "retrying it" in stdout + stderr
    assert "| 2/2 |" in stdout


@pytest.mark.slow
def test_sigterm_stops_a_sweep_s_trials_which_ran_at_nice_0(
    tmp_path: Path, paper_path: Path
) -> None:
    """Without --address the sweep starts its own Ray, whose workers must not be niced:
    Ray's default (nice 15) starves the trials beside any other busy process."""
    sweep = _sweep(tmp_path, paper_path, seeds=2, episodes=4000)
    out = tmp_path / "out"
    driver = _hrcd_sweep(str(sweep), "--out", str(out), "--jobs", "2")
    metrics = out / "runs"
    try:
        _wait(lambda: len(list(metrics.glob("*/metrics.csv"))) == 2, "both trials report")
        workers = [p for p in descendants(driver.pid) if title(p).startswith("ray::")]
        niceness = {p: os.getpriority(os.PRIO_PROCESS, p) for p in workers}
    finally:  # also when the wait fails: no 4,000-episode trials left running
        driver.send_signal(signal.SIGTERM)
        driver.communicate(timeout=60)
    assert driver.returncode != 0
    assert len(workers) >= 2 and set(niceness.values()) == {0}, niceness
    sizes = {f: f.stat().st_size for f in metrics.glob("*/metrics.csv")}
    time.sleep(2)  # a trial still training would append a row every few tenths of a second
    assert {f: f.stat().st_size for f in sizes} == sizes


# ---------------------------------------------------------------------- the local engine
@pytest.mark.slow
def test_a_local_sweep_gives_a_lone_run_s_rows_and_resumes_without_rerunning(
    tmp_path: Path, paper_path: Path
) -> None:
    import torch

    from hrcd import load_product
    from hrcd.learn.training import run_training

    sweep = _sweep(tmp_path, paper_path, episodes=48, grid={"num_envs": [8]})
    out = tmp_path / "out"
    args = ("--out", str(out), "--engine", "local", "--jobs", "2")
    stdout, _ = _finish(_hrcd_sweep(str(sweep), *args))
    outcomes = _outcomes(out)
    assert len(outcomes) == 2 and {o["status"] for o in outcomes.values()} == {"finished"}
    assert "2 at a time on this machine" in stdout and "| 2/2 |" in stdout
    assert (
        "| c00 | num_envs=8 | qmix | 2 | 0/2 | 0/2 | unfinished |" in (out / "table.md").read_text()
    )
    assert not (out / "tune").exists()  # no Ray involved
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # what each of two jobs on two cores gets
    try:
        run_training(
            load_product(paper_path), paper_path, tmp_path / "lone", seed=1, episodes=48, num_envs=8
        )
    finally:
        torch.set_num_threads(threads)
    run = out / "runs" / "ms372p5s_module-c00-qmix-seed1"
    assert _rows(run / "metrics.csv") == _rows(tmp_path / "lone" / "metrics.csv")
    before = {f: f.stat().st_mtime_ns for f in run.iterdir() if f.is_file()}
    again, _ = _finish(_hrcd_sweep("--resume", str(out), "--engine", "local"))
    assert {f: f.stat().st_mtime_ns for f in before} == before  # read back, not rerun
    assert "| 2/2 |" in again


def test_a_sweep_from_a_policy_gives_a_lone_fine_tuning_run_s_rows(
    tmp_path: Path, paper_path: Path
) -> None:
    """``init: generalist``: every trial starts from the shipped policy's weights, as
    ``hrcd train --init generalist`` does (the same rows)."""
    import torch

    from hrcd import load_product
    from hrcd.learn.policy import policy_path
    from hrcd.learn.training import run_training

    sweep = _sweep(tmp_path, paper_path, episodes=48, seeds=[3], init="generalist")
    out = tmp_path / "out"
    _finish(_hrcd_sweep(str(sweep), "--out", str(out), "--engine", "local", "--jobs", "2"))
    assert {o["status"] for o in _outcomes(out).values()} == {"finished"}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run_training(
            load_product(paper_path),
            paper_path,
            tmp_path / "lone",
            seed=3,
            episodes=48,
            init=policy_path("generalist"),
        )
    finally:
        torch.set_num_threads(threads)
    run = out / "runs" / "ms372p5s_module-c00-qmix-seed3"
    got, lone = _rows(run / "metrics.csv"), _rows(tmp_path / "lone" / "metrics.csv")
    # the same episodes, returns, plans and ε (0.2 at the start: a fine-tuning run's); the
    # loss to float rounding (the policy's weights are read in another process)
    assert [{k: v for k, v in r.items() if k != "loss"} for r in got] == [
        {k: v for k, v in r.items() if k != "loss"} for r in lone
    ]
    assert [float(r["loss"]) for r in got] == pytest.approx(
        [float(r["loss"]) for r in lone], nan_ok=True
    )
    assert float(got[0]["epsilon"]) <= 0.2


def test_the_local_engine_refuses_asha_and_an_address(tmp_path: Path, paper_path: Path) -> None:
    sweep = _sweep(tmp_path, paper_path)
    searched = _sweep(tmp_path, paper_path, grid={"lr": [0.002, 0.001]}).read_text()
    asha = _write(tmp_path / "a.yaml", searched + "asha: {grace_episodes: 16}\n")
    sweep = _sweep(tmp_path, paper_path)
    for args, said in (
        ([str(asha), "--engine", "local"], "'asha' stops trials early on Ray Tune only"),
        ([str(sweep), "--engine", "local", "--address", "auto"], "only with --engine ray"),
        ([str(sweep), "--engine", "spark"], "expected 'local' or 'ray'"),
    ):
        out = tmp_path / "out"
        r = subprocess.run(
            [sys.executable, "-m", "hrcd", "sweep", *args, "--out", str(out)],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 2 and said in r.stderr and len(r.stderr.splitlines()) == 1
        assert not (out / "trials.json").exists()


def test_across_products_counts_plans_and_j_star_and_takes_median_and_worst_gaps() -> None:
    import math

    from hrcd.runs.convergence import RunSummary
    from hrcd.runs.sweep_dir import SweepData, SweepTrial, across_products

    def run(objective: float, optimum: float) -> RunSummary:
        gap = (objective - optimum) / optimum
        return RunSummary("qmix", 0, False, math.nan, math.nan, 1.0, math.nan, 0.0, objective,
                          gap, 10, 1.0)  # fmt: skip

    finals = {"a": (100.0, 100.0), "b": (110.0, 100.0), "c": (math.inf, 50.0)}
    trials = [SweepTrial(k, k, "c00", "qmix", 0, {}) for k in finals]
    data = SweepData(
        Path(),
        {"c00": {}},
        {k: opt for k, (_, opt) in finals.items()},
        {},
        trials,
        {},
        {k: run(*v) for k, v in finals.items()},
        [],
    )
    (row,) = across_products(data)
    assert row == ["c00", "defaults", "qmix", "3", "2/3", "1/3", "10.00%", "unfinished"]
