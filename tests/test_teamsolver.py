"""Team products (several humans and robots, end-effectors, tool changes, zones): the file's
rules, the exact optimum against the independent enumerator, the plan checker."""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any

import pytest
import yaml

from helpers import oracle
from hrcd import generate, load_product, parse_product, solve
from hrcd.planning.plan import ScheduledTask, ScheduleError, ToolChange, make_plan, plan_from_json
from hrcd.product import ProductError

ROOT = Path(__file__).resolve().parents[1]
TEAM = ROOT / "examples" / "ms372p5s_team.yaml"
TOOLS = ("nutrunner", "gripper", "vacuum")


def random_team_product(seed: int, tasks: int, mode: str) -> dict[str, Any]:
    """A product file (as data) of ``tasks`` tasks with a random team of 2–4 agents, tools,
    changes, zones and per-agent overrides: every rule of a team file in play."""
    rng = random.Random(seed)
    doc = generate(tasks, mode, seed).to_dict()  # type: ignore[arg-type]
    humans = rng.choice([1, 1, 2])
    robots = rng.randint(1, 4 - humans)
    team: list[dict[str, Any]] = [{"id": f"h{k}", "kind": "human"} for k in range(humans)]
    for k in range(robots):
        tools = rng.sample(TOOLS, rng.randint(1, 3))
        agent: dict[str, Any] = {"id": f"r{k}", "kind": "robot", "tools": tools}
        if rng.random() < 0.7:
            agent["tool_change"] = rng.randint(0, 3)
            agent["tool_change_cost"] = rng.choice([0, 0.5, 2])
        if rng.random() < 0.3:
            agent["start_tool"] = rng.choice(tools)
        team.append(agent)
    if rng.random() < 0.3:  # two identical robots: the symmetry the solver breaks
        twin = dict(team[-1], id="twin")
        team.append(twin) if len(team) < 5 else None
    doc["team"] = team
    owned = sorted({x for a in team for x in a.get("tools", [])})
    for t in doc["tasks"]:
        if t["robot"] is not None:
            t["robot"]["fail_prob"] = 0.0
        if rng.random() < 0.6:
            t["tool"] = rng.choice(owned)
        if rng.random() < 0.4:
            t["zone"] = rng.choice(["z0", "z1"])
        if rng.random() < 0.3:
            who = rng.choice(team)
            spec = t["human"] if who["kind"] == "human" else t["robot"]
            if spec is not None:
                t["by"] = {
                    who["id"]: None
                    if rng.random() < 0.4
                    else {"duration": rng.randint(1, 4), "cost": float(rng.randint(0, 20))}
                }
    return doc


def _team_products(count: int, max_tasks: int) -> list[Any]:
    out = []
    seed = 0
    while len(out) < count:
        seed += 1
        n = 2 + seed % (max_tasks - 1)
        mode = "dag" if seed % 2 else "layered"
        try:
            out.append(parse_product(random_team_product(seed, n, mode), f"team-{seed}"))
        except ProductError:
            continue  # a draw nobody of its team can do a task of: drawn again
    return out


@pytest.mark.slow
def test_the_team_optimum_equals_the_enumerator_on_random_products() -> None:
    """160 random team products of 2–7 tasks, both modes, 2–4 agents (some of them
    identical), tools, changes, zones and overrides: CP-SAT's J equals the independent
    enumerator's exactly, and every plan passes the plan checker."""
    products = _team_products(160, 7)
    changing = 0
    for p in products:
        plan = solve(p)
        assert plan.optimal, p.source
        assert plan.objective == pytest.approx(oracle.team_optimum(p), abs=1e-6), p.source
        again = make_plan(p, plan.schedule, plan.tool_changes)
        assert again.objective == pytest.approx(plan.objective)
        changing += bool(plan.tool_changes)
    assert changing > 10  # the plans do change tools: that part of the model is exercised


def test_levels_and_joint_agree_on_layered_team_products_without_tool_changes() -> None:
    checked = 0
    for p in _team_products(80, 7):
        if p.mode != "layered" or any(a.changes_tools for a in p.team):
            continue
        joint = solve(p, method="joint")
        levels = solve(p, method="levels")
        assert levels.objective == pytest.approx(joint.objective, abs=1e-6), p.source
        checked += 1
    assert checked >= 5


def test_the_team_example_plan() -> None:
    """The paper module with an operator and two robots: all three work, J below the pair's
    155.2, and the plan JSON names each entry's agent and lists the tool changes."""
    p = load_product(TEAM)
    plan = solve(p)
    assert plan.optimal and plan.objective == pytest.approx(oracle.team_optimum(p))
    assert plan.objective < 155.2
    doc = plan.to_json()
    assert {e["agent"] for e in doc["schedule"]} == {"operator", "nutrunner_arm", "gripper_arm"}
    assert doc["tool_changes"] == [] and all(
        e["role"] in ("human", "robot") for e in doc["schedule"]
    )
    assert plan_from_json(p, json.loads(json.dumps(doc))).objective == plan.objective


def test_tool_changes_take_their_time_and_cost() -> None:
    """One robot with two tools and a change of 3 steps costing 2; three tasks alternating
    tools: the plan changes twice, J = costs + 2 × 2 + makespan; the checker refuses a
    change that is missing, too short or in the wrong gap."""
    doc = {
        "name": "changes",
        "team": [
            {
                "id": "arm",
                "kind": "robot",
                "tools": ["a", "b"],
                "tool_change": 3,
                "tool_change_cost": 2.0,
            },
        ],
        "tasks": [
            {"id": "t1", "after": [], "base_cost": 1, "tool": "a", "human": None},
            {"id": "t2", "after": ["t1"], "base_cost": 1, "tool": "b", "human": None},
            {"id": "free", "after": ["t2"], "base_cost": 1, "human": None},
            {"id": "t3", "after": ["free"], "base_cost": 1, "tool": "a", "human": None},
        ],
    }
    p = parse_product(doc, "changes")
    plan = solve(p)
    assert plan.tool_changes == (ToolChange("arm", "b", 1, 4), ToolChange("arm", "a", 6, 9))
    assert plan.makespan == 10 and plan.objective == pytest.approx(4 + 2 * 2 + 10)
    assert plan.objective == pytest.approx(oracle.team_optimum(p))
    assert plan.tool_changes is not None
    with pytest.raises(ScheduleError, match="1 tool changes given, the sequences need 2"):
        make_plan(p, plan.schedule, plan.tool_changes[:1])
    with pytest.raises(ScheduleError, match="does not fit"):
        make_plan(p, plan.schedule, [ToolChange("arm", "b", 2, 4), plan.tool_changes[1]])
    shifted = [ScheduledTask(e.task, e.role, e.start, e.end, "arm") for e in plan.schedule]
    with pytest.raises(ScheduleError, match="does not fit"):
        make_plan(p, shifted, [ToolChange("arm", "b", 0, 3), plan.tool_changes[1]])


def test_zones_keep_their_tasks_apart() -> None:
    doc = {
        "name": "zones",
        "team": [{"id": "h1", "kind": "human"}, {"id": "h2", "kind": "human"}],
        "tasks": [
            {
                "id": "a",
                "after": [],
                "base_cost": 1,
                "zone": "top",
                "robot": None,
                "human": {"duration": 2},
            },
            {
                "id": "b",
                "after": [],
                "base_cost": 1,
                "zone": "top",
                "robot": None,
                "human": {"duration": 2},
            },
            {"id": "c", "after": [], "base_cost": 1, "robot": None, "human": {"duration": 2}},
        ],
    }
    p = parse_product(doc, "zones")
    plan = solve(p)
    assert plan.makespan == 4  # a and b one after the other, c beside them
    apart = {e.task: e for e in plan.schedule}
    assert apart["a"].end <= apart["b"].start or apart["b"].end <= apart["a"].start
    together = [
        ScheduledTask("a", "human", 0, 2, "h1"),
        ScheduledTask("b", "human", 0, 2, "h2"),
        ScheduledTask("c", "human", 2, 4, "h1"),
    ]
    with pytest.raises(ScheduleError, match="zone 'top' has 'a' and 'b' at once"):
        make_plan(p, together)


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (
            {"team": [{"id": "x", "kind": "human"}, {"id": "x", "kind": "robot"}]},
            "team 'x' field 'id': duplicate agent id",
        ),
        ({"team": [{"id": "x", "kind": "cyborg"}]}, "team 'x' field 'kind'"),
        (
            {"team": [{"id": "x", "kind": "robot", "tools": ["a"], "start_tool": "b"}]},
            "field 'start_tool': 'b' is not one of its tools",
        ),
        (
            {"team": [{"id": "x", "kind": "human", "tools": ["a"]}]},
            "field 'tools': only robots have tools",
        ),
        ({"team": [{"id": f"a{k}", "kind": "human"} for k in range(17)]}, "field 'team'"),
        ({"task": {"by": {"ghost": None}}}, "field 'by.ghost': not an agent of the team"),
        ({"task": {"tool": "laser"}}, "field 'tool': 'laser' is the tool of no robot of the team"),
        (
            {"task": {"human": None, "robot": None, "by": {"op": {"duration": 2}}}},
            "by cannot enable it",
        ),
        ({"task": {"by": {"op": {"alpha": 2}}}}, "field 'by.op.alpha': unknown key"),
        ({"task": {"robot": None, "by": {"op": None}}}, "nobody of the team can do this task"),
        ({"task": {"robot": {"fail_prob": 0.1}, "by": {"op": None}}}, "no human can do it"),
    ],
)
def test_a_bad_team_file_is_one_line_naming_the_item(
    change: dict[str, Any], needle: str, tmp_path: Path
) -> None:
    from helpers.command import hrcd

    doc: dict[str, Any] = {
        "name": "bad team",
        "team": [{"id": "op", "kind": "human"}, {"id": "arm", "kind": "robot", "tools": ["grip"]}],
        "tasks": [{"id": "t", "after": [], "base_cost": 2}],
    }
    if "team" in change:
        doc["team"] = change["team"]
    doc["tasks"][0] |= change.get("task", {})
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    r = hrcd("validate", str(path))
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert needle in r.stderr and str(path) in r.stderr, r.stderr


def test_a_team_product_round_trips_through_its_file_form() -> None:
    for p in [load_product(TEAM), *_team_products(20, 6)]:
        again = parse_product(yaml.safe_load(yaml.safe_dump(p.to_dict())), "again")
        assert again == p


@pytest.mark.slow
def test_a_product_without_a_team_gives_the_stored_pair_outputs() -> None:
    """validate's and solve's output, the plan JSON and the file form of the examples and
    three generated products, byte for byte as tests/data/pair_outputs.json holds them."""
    from helpers import pair_golden

    want = json.loads(pair_golden.FILE.read_text())
    got = pair_golden.outputs()
    assert got.keys() == want.keys()
    for name in want:
        assert got[name] == want[name], name


def test_compare_teams_lists_every_size_and_more_agents_never_cost_more() -> None:
    """--compare-teams on the paper module (copies of its pair) and on the team example (its
    own agents): every composition, 1H+1R at the pair's J*, and J never rises when a team
    gains an agent (the larger team can leave it idle)."""
    from helpers.command import hrcd

    for path, labels in (
        (ROOT / "examples" / "ms372p5s_module.yaml", ["1H+1R", "1H+2R", "2H+1R", "2H+2R"]),
        (TEAM, ["1H+1R", "1H+2R"]),
    ):
        r = hrcd("solve", str(path), "--compare-teams", "--json")
        assert r.returncode == 0, r.stderr
        rows = {row["team"]: row for row in json.loads(r.stdout)}
        assert list(rows) == labels
        j = {k: row["plan"]["objective"] for k, row in rows.items()}
        assert j["1H+1R"] == pytest.approx(155.2)
        for small, large in (("1H+1R", "1H+2R"), ("1H+1R", "2H+1R"), ("2H+1R", "2H+2R")):
            if large in j:
                assert j[large] <= j[small] + 1e-9, (path.name, small, large)
    assert j["1H+2R"] == pytest.approx(153.2)  # the team example: its second robot pays


def test_a_hinted_team_solve_returns_the_same_plan_every_time() -> None:
    """A layered product whose robot changes tools is solved with the free-change plan as
    a hint; among its several optimal plans the solver returns one, whatever the process
    allocated before (a training run's demonstration and step limit come from it)."""
    from hrcd.learn.pool import PoolSpec
    from hrcd.product.generate import with_drawn_team

    product = with_drawn_team(PoolSpec.parse("tasks=5-6").product(3), 2, 1, 1_000_003)
    assert product.mode == "layered" and any(a.changes_tools for a in product.team)
    plans, ballast = set(), []
    for k in range(6):
        ballast.append(bytearray(1 + 37_000 * k))  # what the process allocated before
        plan = solve(product, workers=2)
        plans.add(tuple((e.task, e.agent, e.start) for e in plan.schedule))
    assert len(plans) == 1
