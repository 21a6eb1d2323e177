"""Team products under robot failures: the exact expected-cost programme, the strategies,
plans from a mid-disassembly state, against independent references."""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from helpers import oracle
from hrcd import load_product, parse_product, solve
from hrcd.basics.limits import TooLargeError
from hrcd.planning.midstate import DisassemblyState, StateError, parse_state
from hrcd.planning.solve import solve_knowing_failures
from hrcd.product import Product, ProductError
from hrcd.uncertain.dp import ExpectedDP
from hrcd.uncertain.process import Model, State
from hrcd.uncertain.simulate import simulate
from hrcd.uncertain.strategies import (
    OptimalPolicy,
    QueuePolicy,
    ReplanPolicy,
    Strategy,
    clairvoyant_episode,
    known_outcomes,
    run_episode,
)
from test_teamsolver import _team_products, random_team_product
from test_uncertain import _every_draw

ROOT = Path(__file__).resolve().parents[1]
TEAM = ROOT / "examples" / "ms372p5s_team.yaml"


def _failing_team_products(count: int, max_tasks: int, max_agents: int) -> list[Product]:
    """Random team products (every rule of a team file in play) whose robots fail on about
    half of their tasks, at one probability per task for every robot."""
    out: list[Product] = []
    seed = 0
    while len(out) < count:
        seed += 1
        rng = random.Random(seed)
        mode = "dag" if seed % 2 else "layered"
        doc = random_team_product(seed, 2 + seed % (max_tasks - 1), mode)
        if len(doc["team"]) > max_agents:
            continue
        for t in doc["tasks"]:
            if t["robot"] is not None and rng.random() < 0.5:
                t["robot"]["fail_prob"] = 0.3
        try:
            out.append(parse_product(doc, f"failing-team-{seed}"))
        except ProductError:
            continue  # a task nobody of its team can do, or a failing one no human can finish
    return out


def test_without_failures_the_team_expected_optimum_is_the_team_optimum() -> None:
    """The programme over the step-by-step process (tool changes as jobs, zones checked
    at each start) and the CP-SAT model share no code: equal J on 60 random team products."""
    for p in _team_products(60, 6):
        assert ExpectedDP(Model(p)).value() == pytest.approx(solve(p).objective, abs=1e-9), p.name


@pytest.mark.parametrize("chunk", range(3))
def test_the_team_programme_is_the_probability_weighted_sum_over_every_draw(chunk: int) -> None:
    """E[J] of the optimal and of the static policy equal the sum over every draw of
    P(draw) × J(episode); clairvoyant <= optimal <= static and replan, exactly."""
    checked = 0
    for p in _failing_team_products(18, 5, 3)[chunk::3]:
        model = Model(p)
        draws = _every_draw(model)
        if len(draws) > 200:
            continue
        dp = ExpectedDP(model)
        plan = solve(p)
        static = QueuePolicy.of_plan(model, plan)
        optimal = sum(pr * run_episode(model, OptimalPolicy(dp), d).objective for pr, d in draws)
        planned = sum(pr * run_episode(model, static, d).objective for pr, d in draws)
        replan = sum(
            pr * run_episode(model, ReplanPolicy(model, plan), d).objective for pr, d in draws
        )
        assert optimal == pytest.approx(dp.value(), rel=1e-9), p.name
        assert planned == pytest.approx(ExpectedDP(model, policy=static).value(), rel=1e-9)
        assert optimal <= planned + 1e-9 and optimal <= replan + 1e-9
        clair = sum(pr * clairvoyant_episode(model, d).objective for pr, d in draws)
        assert clair <= optimal + 1e-9
        checked += 1
    assert checked >= 5


def test_the_team_clairvoyant_by_cp_sat_agrees_with_the_programme() -> None:
    """Each draw's optimum knowing its failures: the programme over the known outcomes and
    the CP-SAT model with a chosen human's rest after each known failure, on 60 draws."""
    checked = 0
    for p in _failing_team_products(16, 6, 4):
        model = Model(p)
        for row in model.draw(5, 1):
            dp = ExpectedDP(known_outcomes(model, row), max_states=40_000)
            try:
                value = dp.value()
            except TooLargeError:
                continue
            fails = {
                (model.ids[k], model.agent_ids[a]): model.fail_unit(row, a, k)
                for a in model.robots
                for k in range(model.n)
                if model.can[a][k]
            }
            plan = solve_knowing_failures(p, fails)
            assert plan.optimal
            assert plan.objective == pytest.approx(value, abs=1e-6), p.name
            checked += 1
    assert checked >= 50, checked


def test_interchangeable_agents_share_their_states_and_not_their_value() -> None:
    """Two identical robots and two identical operators: the programme keeps one state of
    each relabelling, the value is that of the programme without the reduction."""
    doc = load_product(TEAM).to_dict()
    doc["tasks"] = doc["tasks"][:6]  # the first levels of a layered product
    for t in doc["tasks"]:
        t.pop("by", None)
    doc["team"] = [
        {"id": "op1", "kind": "human"},
        {"id": "op2", "kind": "human"},
        {"id": "arm1", "kind": "robot", "tools": ["nutrunner", "gripper"], "tool_change": 1},
        {"id": "arm2", "kind": "robot", "tools": ["nutrunner", "gripper"], "tool_change": 1},
    ]
    p = parse_product(doc, "twins")
    model = Model(p)
    assert model.twins == [[0, 1], [2, 3]]
    reduced = ExpectedDP(model)
    plain_model = Model(p)
    plain_model.twins = []
    plain = ExpectedDP(plain_model)
    assert reduced.value() == pytest.approx(plain.value(), rel=1e-12)
    assert reduced.states < plain.states / 2, (reduced.states, plain.states)


class _Recorder(Strategy):
    """A strategy that records each state it decides in (with its clock and cost)."""

    def __init__(self, inner: Strategy) -> None:
        self.inner = inner
        self.seen: list[tuple[State, int, float]] = []

    def reset(self) -> None:
        self.inner.reset()

    def decide(self, s: State, time: int, cost: float) -> tuple[int, ...]:
        self.seen.append((s, time, cost))
        return self.inner.decide(s, time, cost)


def _reachable_states(p: Product, rng: np.random.Generator, count: int) -> list[DisassemblyState]:
    """States a static run of the optimum meets on random failure draws, with no tool
    change under way: ``count`` of them, half with a faulty task where a draw had one."""
    model = Model(p)
    rec = _Recorder(QueuePolicy.of_plan(model, solve(p)))
    for row in model.draw(5, int(rng.integers(1 << 30))):
        run_episode(model, rec, row)
    changing = [
        (s, t, c)
        for s, t, c in rec.seen
        if not any(model.job(s, a) < -1 or model.mounted(s, a)[1] for a in model.robots)
    ]
    # the states with a faulty task are few: half the picks from them where there are any
    faulty = [i for i, (s, _, _) in enumerate(changing) if s[1]]
    picks = list(rng.choice(faulty, size=min(count // 2, len(faulty)), replace=False))
    rest = [i for i in range(len(changing)) if i not in picks]
    picks += list(rng.choice(rest, size=min(count - len(picks), len(rest)), replace=False))
    return [model.midstate(*changing[i]) for i in sorted(picks)]


def test_a_team_plan_from_a_state_matches_the_enumerator() -> None:
    """On reachable mid-states of random failing team products (active tasks on named
    agents, faulty tasks, mounted tools), the plan from the state has the enumerator's J,
    holds every task not done, and starts nothing before the state's time."""
    rng = np.random.default_rng(7)
    kinds = {"faulty": 0, "active": 0, "tools": 0, "states": 0}
    for p in _failing_team_products(30, 6, 4):
        for state in _reachable_states(p, rng, 4):
            assert parse_state(p, state.to_json()) == state  # a reachable state is valid
            plan = solve(p, state=state)
            assert plan.optimal
            assert plan.objective == pytest.approx(oracle.team_optimum(p, state), abs=1e-6)
            assert {e.task for e in plan.schedule} == {t.id for t in p.tasks} - set(state.done)
            assert all(e.start >= state.time for e in plan.schedule)
            kinds["faulty"] += bool(state.faulty)
            kinds["active"] += bool(state.active)
            kinds["tools"] += any(tool != p.agent(a).start_tool for a, tool in state.tools)
            kinds["states"] += 1
    assert kinds["states"] >= 100 and kinds["faulty"] >= 20 and kinds["active"] >= 50, kinds
    assert kinds["tools"] >= 20, kinds


def _team_state(**changes: Any) -> dict[str, Any]:
    state: dict[str, Any] = {
        "time": 3,
        "cost": 20.0,
        "done": ["remove_upper_cover"],
        "active": [{"task": "loosen_m6_screws", "agent": "nutrunner_arm", "left": 1}],
        "tools": {"gripper_arm": "gripper"},
    }
    return state | changes


BAD_TEAM_STATES = [
    (
        {"active": [{"task": "loosen_m6_screws", "agent": "arm_z", "left": 1}]},
        "task 'loosen_m6_screws': unknown agent 'arm_z'",
    ),
    (
        {"active": [{"task": "loosen_m6_screws", "agent": "operator", "role": "robot", "left": 1}]},
        "'operator' is a human, not a robot",
    ),
    (
        {"active": [{"task": "loosen_m6_screws", "role": "robot", "left": 1}]},
        "the team has 2 robots: give its 'agent'",
    ),
    (
        {"active": [{"task": "loosen_m6_screws", "left": 1}]},
        "active, but for whom",
    ),
    (
        {"active": [{"task": "loosen_m6_screws", "agent": "gripper_arm", "left": 1}]},
        "active for the gripper_arm, who cannot do it",
    ),
    ({"tools": {"gripper_arm": "nutrunner"}}, "field 'tools.gripper_arm': 'nutrunner' is not"),
    ({"tools": {"operator": "gripper"}}, "field 'tools.operator': no robot of the team"),
    (
        {"tools": {"nutrunner_arm": "gripper"}},
        "it is doing 'loosen_m6_screws', which needs the nutrunner",
    ),
]


@pytest.mark.parametrize(("changes", "message"), BAD_TEAM_STATES)
def test_a_bad_team_state_is_one_line(changes: dict[str, Any], message: str) -> None:
    p = load_product(TEAM)
    parse_state(p, _team_state())  # the good one is good
    with pytest.raises(StateError) as err:
        parse_state(p, _team_state(**changes), source="s.json")
    assert message in str(err.value) and "\n" not in str(err.value), str(err.value)
    assert str(err.value).startswith("s.json: ")


def test_the_team_example_from_a_state_on_the_command_line(tmp_path: Path) -> None:
    from helpers.command import hrcd

    state = tmp_path / "state.json"
    state.write_text(json.dumps(_team_state()))
    r = hrcd("solve", str(TEAM), "--from", str(state), "--json")
    assert r.returncode == 0, r.stderr
    plan = json.loads(r.stdout)
    p = load_product(TEAM)
    assert plan["objective"] == pytest.approx(oracle.team_optimum(p, parse_state(p, _team_state())))
    first = next(e for e in plan["schedule"] if e["task"] == "loosen_m6_screws")
    assert (first["agent"], first["start"], first["end"]) == ("nutrunner_arm", 3, 4)
    assert all(e["start"] >= 3 for e in plan["schedule"])
    assert isinstance(plan["tool_changes"], list)


def test_the_team_example_expected_optimum_and_simulation() -> None:
    """The operator and two robots under the module's failure rates: E[J]* between the
    clairvoyant and the static plan's exact E[J]; 20,000 simulated episodes of the optimal
    policy put E[J]* inside their 95 % interval."""
    from helpers.command import hrcd

    r = hrcd("solve", str(TEAM), "--expected", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["method"] == "dp"
    assert list(doc["first_decisions"]) == ["operator", "nutrunner_arm", "gripper_arm"]
    assert doc["expected_objective"] <= doc["static_expected_objective"] + 1e-9
    assert doc["expected_objective"] > doc["deterministic_objective"]
    sim = simulate(load_product(TEAM), ["static", "optimal"], episodes=20_000, seed=0)
    assert sim.expected_optimum == pytest.approx(doc["expected_objective"])
    opt = sim.strategies["optimal"]
    assert abs(opt.mean - sim.expected_optimum) <= opt.ci95
    assert sim.strategies["clairvoyant"].mean <= opt.mean + 1e-9


def test_the_report_of_a_team_simulation_shows_the_team(tmp_path: Path) -> None:
    """``hrcd report`` on ``hrcd simulate --out`` of the team example: the product, the
    optimum with one column (and one Gantt lane) per agent, manual-only against this team,
    every smaller team, and the simulation."""
    from helpers.command import hrcd

    out = tmp_path / "sim"
    r = hrcd("simulate", str(TEAM), "--episodes", "300", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert load_product(out / "product.yaml") == load_product(TEAM)
    r = hrcd("report", str(out))
    assert r.returncode == 0, r.stderr
    page = (out / "report.html").read_text()
    for needle in (
        "<th>operator</th><th>nutrunner_arm</th><th>gripper_arm</th>",
        "HRC optimum, this team",
        "<h2>Team sizes</h2>",
        "1H+2R",
        "Gantt chart: Optimal plan",
        "<h2>Under uncertainty</h2>",
    ):
        assert needle in page, needle


def test_a_team_beyond_the_programme_gets_a_labelled_a_priori_plan() -> None:
    """With the programme's state limit below the team example's, E[J] is that of a fixed
    plan on simulated draws, said so, and not below E[J]* beyond its interval."""
    from hrcd.uncertain.expected import expected_optimum

    p = load_product(TEAM)
    exact = expected_optimum(p).expected_objective
    r = expected_optimum(p, max_states=100)
    assert r.method == "a-priori" and r.ci95 is not None and "upper bound" in r.note
    assert r.expected_objective + 3 * r.ci95 >= exact
    assert set(r.first_decisions) == {a.id for a in p.team}


def test_a_first_decision_that_changes_tool_names_the_task_it_is_for() -> None:
    """A robot whose first move is a change of end-effector starts the task that change is
    for: the first decisions name that task (not "waits"), by the exact programme and by the
    a-priori plan alike."""
    from hrcd.uncertain.expected import expected_optimum

    product = parse_product(
        {
            "name": "change first",
            "time_cost": 1.0,
            "team": [
                {"id": "op", "kind": "human"},
                {
                    "id": "arm",
                    "kind": "robot",
                    "tools": ["nutrunner", "gripper"],
                    "start_tool": "nutrunner",
                    "tool_change": 1,
                },
            ],
            "tasks": [
                {
                    "id": "lift_cover",
                    "level": 1,
                    "base_cost": 10,
                    "human": {"beta": 5, "duration": 6},
                    "robot": {"alpha": 1, "duration": 2},
                    "tool": "gripper",
                },
                {
                    "id": "unscrew",
                    "level": 2,
                    "base_cost": 2,
                    "human": {"beta": 1, "duration": 2},
                    "robot": {"alpha": 1, "duration": 2},
                    "tool": "nutrunner",
                },
            ],
        }
    )
    model = Model(product)
    dp = ExpectedDP(model)
    robot = model.agent_ids.index("arm")
    assert dp.decide(model.initial)[robot] <= -2  # the programme changes tool first
    exact = expected_optimum(product)
    assert exact.method == "dp" and exact.first_decisions["arm"] == "lift_cover"
    apriori = expected_optimum(product, max_states=1)
    assert apriori.method == "a-priori" and apriori.first_decisions["arm"] == "lift_cover"
