"""QMIX-HRC and its baselines with a team: N agents sharing one network, the mixer over N,
plans read off the policies and checked by the plan checker."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest
import yaml

import hrcd
from helpers.command import hrcd as run_hrcd
from hrcd import generate, load_product
from hrcd.planning.plan import make_plan, plan_from_json
from hrcd.product.generate import with_team

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TEAM = EXAMPLES / "ms372p5s_team.yaml"


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return [
            {k: v for k, v in row.items() if "second" not in k and k != "time"}
            for row in csv.DictReader(f)
        ]


def test_train_a_team_then_plan_with_the_plan_checker(tmp_path: Path) -> None:
    """``hrcd plan RUN`` reads the plan as the run did (here from 8 rollouts, the run's
    ``plan_samples``): the run's own plan.json, checked by the plan checker."""
    run = tmp_path / "run"
    r = run_hrcd(
        "train", str(TEAM), "--seed", "0", "--episodes", "16", "--set", "plan_samples=8",
        "--out", str(run),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "J* = 153.2" in r.stdout
    r = run_hrcd("plan", str(run), "--json")
    product = load_product(TEAM)
    if (run / "plan.json").exists():
        assert r.returncode == 0, r.stderr
        data = json.loads(r.stdout)
        assert data == json.loads((run / "plan.json").read_text())
        assert {e["agent"] for e in data["schedule"]} <= {a.id for a in product.team}
        plan = plan_from_json(product, data)
        again = make_plan(product, plan.schedule, plan.tool_changes)
        assert again.objective == pytest.approx(data["objective"])
        assert again.objective >= 153.2 - 1e-9
    else:
        assert r.returncode == 2 and "does not finish" in r.stderr


@pytest.mark.parametrize("algo", ["qmix", "vdn", "iql", "dqn", "qmix-attention"])
def test_every_algorithm_trains_three_agents_and_a_seed_fixes_the_run(
    algo: str, tmp_path: Path
) -> None:
    """Same seed, same rows and plan, on the NumPy core and on the compiled kernels."""
    product = load_product(TEAM)
    algo, _, mixer = algo.partition("-")
    extra: dict[str, Any] = {"mixer": mixer} if mixer else {}
    extra |= {"eval_interval": 6}
    first = hrcd.train(
        product, algo=algo, seed=3, episodes=12, out=tmp_path / "a", env_backend="numpy", **extra
    )
    again = hrcd.train(
        product, algo=algo, seed=3, episodes=12, out=tmp_path / "b", env_backend="numba", **extra
    )
    assert first.optimum == pytest.approx(153.2)
    assert _rows(tmp_path / "a" / "metrics.csv") == _rows(tmp_path / "b" / "metrics.csv")
    assert first.rollout is not None and again.rollout is not None
    assert first.rollout.actions == again.rollout.actions
    assert all(len(joint) == 3 for joint in first.rollout.actions)


def test_a_team_learns_from_the_solver_s_demonstrations_and_says_so(tmp_path: Path) -> None:
    r = run_hrcd(
        "train", str(TEAM), "--recipe", "demonstrations", "--episodes", "8",
        "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "demonstration" in " ".join(r.stdout.split())


def test_simulate_a_trained_team_run_against_its_own_plan(tmp_path: Path) -> None:
    """``hrcd simulate --strategies RUN`` with a team run: each robot fails by its own column
    of the common draws; without failures every episode is the run's own greedy episode
    (its cost in rollout.json) and its retimed plan (plan.json's J)."""
    product = tmp_path / "p.yaml"
    team = with_team(generate(4, "layered", 7, fail_prob=0.2), 1, 2, seed=1)
    product.write_text(yaml.safe_dump(team.to_dict()))
    run = tmp_path / "run"
    r = run_hrcd(
        "train", str(product), "--fail-scale", "2", "--episodes", "64", "--out", str(run),
        "--recipe", "demonstrations", "--set", "plan_samples=1", "--set", "num_envs=8",
        "--set", "eval_interval=8",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    stored = str(run / "product.yaml")

    def simulate(scale: str) -> dict[str, Any]:
        s = run_hrcd(
            "simulate", stored, "--strategies", f"static,{run}", "--episodes", "200",
            "--fail-scale", scale, "--json",
        )  # fmt: skip
        assert s.returncode == 0, s.stderr
        return dict(json.loads(s.stdout)["strategies"])

    calm = simulate("0")
    plan = json.loads((run / "plan.json").read_text())
    rollout = json.loads((run / "rollout.json").read_text())
    assert calm["run"]["finished_share"] == 1.0
    assert calm["run"]["mean"] == pytest.approx(rollout["cost"])
    assert calm["run (retimed)"]["mean"] == pytest.approx(plan["objective"])
    rough = simulate("1")
    assert rough["run"]["finished_share"] == rough["run (retimed)"]["finished_share"]
    if rough["run"]["finished_share"] > 0:  # the same episodes without walking: never dearer
        assert rough["run (retimed)"]["mean"] <= rough["run"]["mean"] + 1e-9
