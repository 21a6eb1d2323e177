"""Planning under failures: the DP against J*, against an enumeration of every failure draw
and against simulation; the order of the strategies; the CLI."""

from __future__ import annotations

import itertools
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from helpers.command import hrcd as cli
from hrcd import generate, load_product, solve
from hrcd.product import Product
from hrcd.product.generate import with_team
from hrcd.uncertain.dp import ExpectedDP
from hrcd.uncertain.expected import expected_optimum
from hrcd.uncertain.process import Model
from hrcd.uncertain.simulate import simulate
from hrcd.uncertain.strategies import (
    OptimalPolicy,
    QueuePolicy,
    ReplanPolicy,
    clairvoyant_episode,
    run_episode,
)

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"


def _small(seed: int, n: int | None = None) -> Product:
    return generate(
        n or 3 + seed % 3,
        "dag" if seed % 2 else "layered",
        500 + seed,
        fail_prob=0.35,
        fail_screwless=seed % 3 == 0,
        max_verify=3 * (seed % 4 != 1),
        max_duration=3,
    )


def _every_draw(model: Model) -> list[tuple[float, np.ndarray]]:
    """Every failure draw with its probability (the product of each task's outcome). Every
    robot that can do a task fails on it alike (no per-robot ``fail_prob``): with several
    robots a draw is the same column for each."""
    per_task = []
    robots = len(model.robots)
    for k, task in enumerate(model.product.tasks):
        u, q = model.units[k], task.robot.fail_prob if task.robot else 0.0
        if q == 0:
            per_task.append([(1.0, u)])
        else:
            per_task.append([(q * (1 - q) ** f, f) for f in range(u)] + [((1 - q) ** u, u)])
    out = []
    for combo in itertools.product(*per_task):
        prob = math.prod(p for p, _ in combo)
        row = np.array([f for _, f in combo], dtype=np.int64)
        out.append((prob, row if robots == 1 else np.repeat(row[:, None], robots, axis=1)))
    return out


def test_without_failures_the_expected_optimum_is_j_star() -> None:
    products = [load_product(PAPER)] + [
        generate(4 + i % 9, "dag" if i % 2 else "layered", 900 + i, fail_prob=0.3, max_verify=2)
        for i in range(50)
    ]
    for p in products:
        value = ExpectedDP(Model(p, 0.0)).value()
        assert value == pytest.approx(solve(p).objective, abs=1e-9), p.name


@pytest.mark.parametrize("chunk", range(3))
def test_the_dp_is_the_probability_weighted_sum_over_every_draw(chunk: int) -> None:
    """E[J] of the optimal and of the static policy, from the DP's recursion over hazards,
    equal the sum over every possible draw of P(draw) × J(episode run with that draw)."""
    checked = 0
    cases = [(_small(seed), 1.0) for seed in range(chunk, 30, 3)]
    if chunk == 0:
        cases.append((load_product(PAPER), 4.0))
    for p, k in cases:
        model = Model(p, k)
        draws = _every_draw(model)
        if len(draws) > 400:
            continue
        dp = ExpectedDP(model)
        static = QueuePolicy.of_plan(model, solve(p))
        optimal = sum(
            prob * run_episode(model, OptimalPolicy(dp), d).objective for prob, d in draws
        )
        planned = sum(prob * run_episode(model, static, d).objective for prob, d in draws)
        assert sum(prob for prob, _ in draws) == pytest.approx(1.0)
        assert optimal == pytest.approx(dp.value(), rel=1e-9), p.name
        assert planned == pytest.approx(ExpectedDP(model, policy=static).value(), rel=1e-9)
        # the order every strategy must respect, exactly
        clair = sum(prob * clairvoyant_episode(model, d).objective for prob, d in draws)
        replan = sum(
            prob * run_episode(model, ReplanPolicy(model, solve(p)), d).objective
            for prob, d in draws
        )
        assert clair <= optimal + 1e-9
        assert optimal <= planned + 1e-9 and optimal <= replan + 1e-9
        checked += 1
    assert checked >= 7


def test_a_draw_without_failures_is_the_deterministic_plan() -> None:
    p = load_product(PAPER)
    model = Model(p, 4.0)
    never = np.array(model.units)
    j = solve(p).objective
    assert clairvoyant_episode(model, never).objective == pytest.approx(j)
    assert run_episode(
        model, QueuePolicy.of_plan(model, solve(p)), never
    ).objective == pytest.approx(j)


def test_simulated_optimal_lies_in_its_ci_of_the_exact_value() -> None:
    """20,000 simulated episodes of the optimal policy: E[J]* inside the 95 % interval,
    on the paper module at fail_scale 4 and on a generated product with verification.
    (One seed: a 95 % interval misses one seed in twenty, seed 1 on the paper module is
    2.1 σ off. The exact check is the enumeration of every draw above.)"""
    for p, k in ((load_product(PAPER), 4.0), (_small(4, 8), 1.0)):
        sim = simulate(p, ["static", "optimal"], episodes=20_000, seed=0, fail_scale=k)
        assert sim.expected_optimum is not None
        opt = sim.strategies["optimal"]
        assert abs(opt.mean - sim.expected_optimum) <= opt.ci95, (p.name, opt.mean)
        for name in ("static", "optimal"):
            assert sim.strategies["clairvoyant"].mean <= sim.strategies[name].mean + 1e-9
        assert opt.mean <= sim.strategies["static"].mean + sim.strategies["static"].ci95


def test_same_seed_same_simulation() -> None:
    p = _small(2, 6)
    a = simulate(p, ["static", "replan"], episodes=500, seed=3).to_json()
    b = simulate(p, ["static", "replan"], episodes=500, seed=3).to_json()
    c = simulate(p, ["static", "replan"], episodes=500, seed=4).to_json()
    assert a == b
    assert a != c


def test_a_large_product_gets_a_labelled_a_priori_plan() -> None:
    p = generate(12, "dag", 3, fail_prob=0.2)
    r = expected_optimum(p, max_states=2_000)
    assert r.method == "a-priori" and r.states is None and r.ci95 is not None
    assert "upper bound" in r.note
    assert r.expected_objective <= r.static_expected + 1e-9
    assert r.expected_objective >= r.deterministic_objective - r.ci95


def test_solve_expected_json_on_the_paper_module() -> None:
    out = cli("solve", str(PAPER), "--expected", "--json", "--fail-scale", "4")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["method"] == "dp" and data["fail_scale"] == 4.0
    assert data["deterministic_objective"] == pytest.approx(155.2)
    assert data["expected_objective"] > data["deterministic_objective"]
    assert data["first_decisions"] == {"human": "remove_upper_cover", "robot": None}
    zero = json.loads(cli("solve", str(PAPER), "--expected", "--json", "--fail-scale", "0").stdout)
    assert zero["expected_objective"] == pytest.approx(155.2, abs=1e-9)
    text = cli("solve", str(PAPER))
    assert "assumes nothing fails" in text.stdout and "--expected" in text.stdout


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "x"])
def test_bad_fail_scale_is_one_line(value: str, tmp_path: Path) -> None:
    for cmd in (
        ["solve", str(PAPER), "--expected"],
        ["simulate", str(PAPER), "--out", str(tmp_path / "s")],
    ):
        out = cli(*cmd, f"--fail-scale={value}")
        assert out.returncode == 2, out
        assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
        assert "fail-scale" in out.stderr
    assert not (tmp_path / "s").exists()


def test_simulate_cli_json_and_files(tmp_path: Path) -> None:
    out = cli(
        "simulate",
        str(PAPER),
        "--episodes",
        "3000",
        "--fail-scale",
        "4",
        "--json",
        "--strategies",
        "static,replan,optimal",
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) >= {"product", "fail_scale", "episodes", "strategies"}
    assert set(data["strategies"]) == {"static", "replan", "optimal", "clairvoyant"}
    for stats in data["strategies"].values():
        assert set(stats) == {
            "mean",
            "ci95",
            "p50",
            "p95",
            "makespan_mean",
            "takeover_share",
            "finished_share",
        }
    bad = cli("simulate", str(PAPER), "--strategies", "static,nonsense")
    assert bad.returncode == 2 and "nonsense" in bad.stderr and bad.stderr.count("\n") == 1
    sim = tmp_path / "sim"
    ok = cli(
        "simulate",
        str(PAPER),
        "--episodes",
        "500",
        "--sweep-fail-scale",
        "0,2,4",
        "--out",
        str(sim),
    )
    assert ok.returncode == 0, ok.stderr
    for name in ("simulation.json", "simulation.png", "fail_sweep.json", "fail_sweep.png"):
        assert (sim / name).stat().st_size > 0
    sweep = json.loads((sim / "fail_sweep.json").read_text())
    assert sweep["fail_scales"] == [0.0, 2.0, 4.0]
    assert sweep["means"]["optimal"][0] == pytest.approx(155.2)
    assert sweep["means"]["optimal"][0] <= sweep["means"]["optimal"][2]


GRID_PRODUCTS = [
    generate(
        4 + i % 2,
        "dag" if i % 2 else "layered",
        40 + i,
        fail_prob=0.3,
        fail_screwless=i % 2 == 0,
        max_verify=2,
    )
    for i in range(4)
]


def _check_grid_expected(p: Product, scales: tuple[float, ...]) -> None:
    from hrcd.env import env_optimum
    from hrcd.env.value_iteration import env_expected_optimum

    assert env_expected_optimum(p, 0.0).expected_cost == pytest.approx(
        -env_optimum(p).best_return, abs=1e-9
    )
    for k in scales:
        grid = env_expected_optimum(p, k).expected_cost
        assert grid >= ExpectedDP(Model(p, k)).value() - 1e-9


def test_grid_world_expected_optimum() -> None:
    """At fail_scale 0 the value iteration finds A*'s deterministic optimum; with failures it
    is never below the schedule-level E[J]* (walking only adds)."""
    for p in [load_product(PAPER), *GRID_PRODUCTS]:
        _check_grid_expected(p, (1.0, 3.0))


def test_grid_world_expected_optimum_with_a_team() -> None:
    """The same for teams of three: two robots whose branches combine (a tool change comes
    before an attempt's clock starts) under failures; two operators and a robot without."""
    _check_grid_expected(with_team(GRID_PRODUCTS[0], 1, 2, seed=1), (2.0,))
    _check_grid_expected(with_team(GRID_PRODUCTS[2], 2, 1, seed=3), ())


def test_train_with_failures_and_simulate_the_run(tmp_path: Path) -> None:
    product = tmp_path / "p.yaml"
    product.write_text(
        __import__("yaml").safe_dump(generate(3, "layered", 7, fail_prob=0.2).to_dict())
    )
    run = tmp_path / "run"
    out = cli(
        "train",
        str(product),
        "--fail-scale",
        "2",
        "--episodes",
        "48",
        "--out",
        str(run),
        "--set",
        "num_envs=8",
        "--set",
        "eval_interval=8",
        "--set",
        "rnn=gru",
    )
    assert out.returncode == 0, out.stderr
    config = json.loads((run / "config.json").read_text())
    assert config["train_failures"] is True and config["rnn"] == "gru"
    stored = load_product(run / "product.yaml")
    written = load_product(product)
    for a, b in zip(stored.tasks, written.tasks, strict=True):
        if b.robot is not None:
            assert a.robot is not None
            assert a.robot.fail_prob == pytest.approx(min(0.99, 2 * b.robot.fail_prob))
    bad = cli("train", str(product), "--set", "lr=fast", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "lr must be a number in (0, 1]" in bad.stderr
    assert not (tmp_path / "x").exists()
    sim = cli(
        "simulate",
        str(run / "product.yaml"),
        "--strategies",
        f"static,{run}",
        "--episodes",
        "300",
        "--json",
        "--out",
        str(tmp_path / "sim"),
    )
    assert sim.returncode == 0, sim.stderr
    data = json.loads(sim.stdout)["strategies"]
    assert set(data) == {"static", "clairvoyant", "run", "run (retimed)"}
    for name in ("run", "run (retimed)"):
        assert 0.0 <= data[name]["finished_share"] <= 1.0
    # the retimed episodes are the grid world's finished ones, no more and no fewer
    assert data["run (retimed)"]["finished_share"] == data["run"]["finished_share"]
    if data["run"]["finished_share"] == 1.0:
        # the same episodes without walking: never dearer, never below the lower bound
        assert data["run (retimed)"]["mean"] <= data["run"]["mean"] + 1e-9
        assert data["clairvoyant"]["mean"] <= data["run (retimed)"]["mean"] + 1e-9
    report = cli("report", str(tmp_path / "sim"))
    assert report.returncode == 0, report.stderr
    html = (tmp_path / "sim" / "report.html").read_text()
    assert "Under uncertainty" in html and "run (retimed)" in html and "data:image/png" in html
    other = cli("simulate", str(PAPER), "--strategies", str(run), "--episodes", "10")
    assert other.returncode == 2 and "not on this product" in other.stderr


def test_clairvoyant_by_cp_sat_agrees_with_the_dp() -> None:
    """Two independent exact methods for a draw known in advance: the DP over the process
    with the outcomes fixed, and CP-SAT with the failed attempts and takeovers as
    intervals."""
    from hrcd.planning.solve import solve_knowing_failures

    checked = failed = 0
    for seed in range(16):
        p = _small(seed, 4 + seed % 4)
        model = Model(p)
        for draw in model.draw(5, seed):
            dp = clairvoyant_episode(model, draw)
            plan = solve_knowing_failures(p, {model.ids[k]: int(draw[k]) for k in range(model.n)})
            assert plan.optimal
            assert plan.objective == pytest.approx(dp.objective, abs=1e-6), (p.name, draw)
            assert plan.objective == pytest.approx(plan.total_cost + p.time_cost * plan.makespan)
            failed += any(int(draw[k]) < model.units[k] for k in range(model.n))
            checked += 1
    assert checked == 80 and failed >= 30


@pytest.fixture(scope="module")
def simulation(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulation directory with a failure sweep, for the tests that damage a copy."""
    sim = tmp_path_factory.mktemp("simulation") / "sim"
    ok = cli(
        "simulate", str(PAPER), "--episodes", "100", "--sweep-fail-scale", "0,1", "--out", str(sim)
    )
    assert ok.returncode == 0, ok.stderr
    return sim


@pytest.mark.parametrize(
    ("name", "text", "needle"),
    [
        ("simulation.json", "{", "not readable JSON"),
        ("simulation.json", '{"strategies": {}}', "'strategies' must be a non-empty object"),
        (
            "simulation.json",
            '{"strategies": {"static": {"mean": "x"}}, "fail_scale": 1, "episodes": 1}',
            "'static.mean' must be a finite number",
        ),
        ("fail_sweep.json", '{"fail_scales": [0, 1], "means": {"static": [1]}}', "one E[J] per"),
    ],
)
def test_a_damaged_simulation_directory_is_one_line(
    simulation: Path, tmp_path: Path, name: str, text: str, needle: str
) -> None:
    sim = tmp_path / "sim"
    shutil.copytree(simulation, sim)
    (sim / name).write_text(text)
    r = cli("report", str(sim))
    assert r.returncode == 2 and needle in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and not (sim / "report.html").exists()


def test_the_library_trains_with_a_failure_scale_as_the_command_line(tmp_path: Path) -> None:
    """``hrcd.train(product, fail_scale=4, ...)`` gives the rows of ``hrcd train
    --fail-scale 4``; a given ``--set episodes=N`` holds under a failure scale (only the
    default budget doubles)."""
    import csv

    import yaml

    import hrcd

    product = generate(4, "layered", 2, fail_prob=0.1)
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(product.to_dict(), sort_keys=False))
    sets = ("episodes=32", "eval_interval=16", "num_envs=8", "batch_size=8")
    args = ["train", str(path), "--fail-scale", "4", "--seed", "1", "--out", str(tmp_path / "c")]
    r = cli(*args, *(x for s in sets for x in ("--set", s)))
    assert r.returncode == 0, r.stderr
    with (tmp_path / "c" / "metrics.csv").open() as f:
        by_cli = list(csv.DictReader(f))
    assert [int(row["episode"]) for row in by_cli] == [16, 32]
    settings = {k: int(v) for k, v in (s.split("=") for s in sets)}
    result = hrcd.train(hrcd.load_product(path), seed=1, fail_scale=4, **settings)
    drop = ("wall_seconds",)
    by_library = [{k: v for k, v in row.items() if k not in drop} for row in result.metrics]
    assert len(by_library) == len(by_cli)
    for a, b in zip(by_library, by_cli, strict=True):
        for key, value in a.items():
            assert math.isclose(float(b[key]), value, rel_tol=1e-6) or (
                math.isnan(value) and b[key] == "nan"
            ), (key, a, b)
