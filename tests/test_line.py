"""Lines of stations: the file's rules, the exact optimum against the independent
enumerator, the line plan checker, and a line of one station as the station itself."""

from __future__ import annotations

import itertools
import json
import random
from pathlib import Path
from typing import Any

import pytest
import yaml

from helpers import oracle
from helpers.command import hrcd
from hrcd import generate, load_product, parse_product, solve
from hrcd.planning.line import line_plan_from_json, make_line_plan
from hrcd.planning.linemodel import solve_line_model
from hrcd.planning.lines import one_worker, solve_line
from hrcd.planning.plan import ScheduledTask, ScheduleError
from hrcd.product import Product, ProductError

ROOT = Path(__file__).resolve().parents[1]
TOOLS = ("nutrunner", "gripper")
POOL: list[dict[str, Any]] = [
    {"id": "op", "kind": "human"},
    {"id": "op2", "kind": "human"},
    {"id": "arm", "kind": "robot", "tools": ["nutrunner", "gripper"], "tool_change": 1},
    {"id": "arm2", "kind": "robot", "tools": ["gripper"], "tool_change_cost": 1.5},
]


def random_line(seed: int, tasks: int, mode: str) -> dict[str, Any]:
    """A line file (as data): 1–3 layouts of 1–3 agents drawn from a pool, layout costs and
    limits, tools and changes, zones, per-agent overrides, a given or a free cycle time."""
    rng = random.Random(seed)
    doc = generate(tasks, mode, seed).to_dict()  # type: ignore[arg-type]
    doc["time_cost"] = rng.choice([0, 0.5, 1, 2])
    layouts = []
    for k in range(rng.randint(1, 3)):
        team = [dict(a) for a in rng.sample(POOL, rng.randint(1, 3))]
        layout: dict[str, Any] = {"id": f"L{k}", "team": team, "cost": rng.choice([0, 2, 5])}
        if rng.random() < 0.4:
            layout["limit"] = rng.randint(1, 2)
        layouts.append(layout)
    solo = rng.random() < 0.2  # one operator: the line is SALBP
    if solo:
        layouts = [{"id": "solo", "team": [{"id": "op", "kind": "human"}], "cost": 1}]
    line: dict[str, Any] = {"station_cost": rng.choice([0, 1, 4]), "layouts": layouts}
    for t in doc["tasks"]:
        if solo and t["human"] is None:
            t["human"] = {"beta": 1.0}
        t["screws"] = 0
        if t["robot"] is not None:
            t["robot"]["fail_prob"] = 0.0
            t["robot"]["duration"] = rng.randint(1, 4)
        if t["human"] is not None:
            t["human"]["duration"] = rng.randint(1, 5)
        if rng.random() < 0.5:
            t["tool"] = rng.choice(TOOLS)
        if rng.random() < 0.3:
            t["zone"] = "z0"
        if rng.random() < 0.2 and t["human"] is not None:
            t["by"] = {"op2": {"duration": rng.randint(1, 3), "cost": float(rng.randint(0, 9))}}
    if rng.random() < 0.5:
        line["cycle_time"] = rng.randint(4, 10)
        if rng.random() < 0.5:
            line["stations"] = rng.randint(1, tasks)
    else:
        line["stations"] = rng.randint(1, tasks)
    doc["line"] = line
    return doc


def random_lines(count: int, max_tasks: int) -> list[Product]:
    out: list[Product] = []
    seed = 0
    while len(out) < count:
        seed += 1
        n = 2 + seed % (max_tasks - 1)
        mode = "dag" if seed % 2 else "layered"
        try:
            out.append(parse_product(random_line(seed, n, mode), f"line-{seed}"))
        except ProductError:
            continue  # a draw no layout can do a task of: drawn again
    return out


@pytest.mark.slow
def test_the_line_optimum_equals_the_enumerator_on_random_lines() -> None:
    """220 random lines of 2–5 tasks, both modes, 1–3 layouts, limits, tools, changes,
    zones, overrides, a given or a free cycle: the solver's J (the CP-SAT line model, or
    the one-worker search) equals the enumerator's exactly (both say when no line exists),
    and every plan passes the line plan checker."""
    products = random_lines(220, 5)
    kinds = {"given": 0, "free": 0, "none": 0, "several layouts": 0, "one worker": 0}
    for p in products:
        assert p.line is not None
        kinds["one worker"] += one_worker(p)
        want = oracle.line_optimum(p)
        plan = solve_line(p, workers=2)
        if want == float("inf"):
            assert plan is None, p.source
            kinds["none"] += 1
            continue
        assert plan is not None and plan.optimal, p.source
        assert plan.objective == pytest.approx(want, abs=1e-6), p.source
        again = line_plan_from_json(p, plan.to_json())
        assert again.objective == pytest.approx(plan.objective)
        kinds["given" if p.line.cycle_time is not None else "free"] += 1
        kinds["several layouts"] += len({s.layout for s in plan.stations}) > 1
    assert min(kinds.values()) >= 5, kinds


def test_a_line_of_one_station_is_the_station_itself() -> None:
    """Every shipped example with ``line: {stations: 1}`` (no cycle time, layouts or station
    cost) has the J* of the example as it is."""
    checked = 0
    for path in sorted((ROOT / "examples").glob("*.yaml")):
        p = load_product(path)
        if p.line is not None or len(p.tasks) > 40:
            continue
        doc = p.to_dict()
        doc["line"] = {"stations": 1}
        line = parse_product(doc, str(path))
        plan = solve_line(line, time_limit=60, workers=2)
        assert plan is not None and plan.optimal
        assert plan.objective == pytest.approx(solve(p, 60).objective, abs=1e-6), path
        checked += 1
    assert checked >= 3


def _small() -> Product:
    return parse_product(
        {
            "name": "three",
            "time_cost": 0,
            "line": {
                "cycle_time": 10,
                "station_cost": 1,
                "layouts": [
                    {"id": "manual", "team": [{"id": "op", "kind": "human"}]},
                    {
                        "id": "hrc",
                        "team": [
                            {"id": "op", "kind": "human"},
                            {"id": "arm", "kind": "robot", "tools": ["a", "b"], "tool_change": 1},
                        ],
                        "cost": 2,
                        "limit": 1,
                    },
                ],
            },
            "tasks": [
                {"id": "t1", "base_cost": 1, "human": {"duration": 4}, "robot": {"duration": 3}},
                {"id": "t2", "base_cost": 1, "after": ["t1"], "human": {"duration": 5}},
                {
                    "id": "t3",
                    "base_cost": 2,
                    "after": ["t1"],
                    "robot": None,
                    "human": {"duration": 6},
                },
            ],
        },
        "three.yaml",
    )


def _e(task: str, start: int, end: int, agent: str = "op") -> ScheduledTask:
    return ScheduledTask(task, "robot" if agent == "arm" else "human", start, end, agent)


def test_the_checker_refuses_what_a_line_forbids() -> None:
    p = _small()
    ok = make_line_plan(
        p, [("manual", [_e("t1", 0, 4), _e("t3", 4, 10)], None), ("manual", [_e("t2", 0, 5)], None)]
    )
    assert ok.objective == 6 and ok.cycle_time == 10 and ok.bound == 6
    bad = {
        "comes after": [
            ("manual", [_e("t2", 0, 5)], None),
            ("manual", [_e("t1", 0, 4), _e("t3", 4, 10)], None),
        ],
        "after the cycle time": [
            ("manual", [_e("t1", 0, 4), _e("t2", 4, 9), _e("t3", 9, 15)], None)
        ],
        "is at no station": [("manual", [_e("t1", 0, 4), _e("t3", 4, 10)], None)],
        "more than 1 stations": [
            ("hrc", [_e("t1", 0, 3, "arm"), _e("t3", 3, 9)], None),
            ("hrc", [_e("t2", 0, 5)], None),
        ],
        "unknown layout": [("robotic", [_e("t1", 0, 4)], None)],
        "starts before its predecessor": [
            ("manual", [_e("t1", 0, 4), _e("t3", 2, 8)], None),
            ("manual", [_e("t2", 0, 5)], None),
        ],
        "is no robot of the team": [
            ("manual", [_e("t1", 0, 3, "arm"), _e("t3", 4, 10)], None),
            ("manual", [_e("t2", 0, 5)], None),
        ],
        "cannot do it": [
            ("hrc", [_e("t1", 0, 4), _e("t3", 4, 10, "arm")], None),
            ("manual", [_e("t2", 0, 5)], None),
        ],
    }
    for words, stations in bad.items():
        with pytest.raises(ScheduleError, match=words):
            make_line_plan(p, stations)


@pytest.mark.parametrize(
    ("line", "words"),
    [
        ({}, "give cycle_time, stations or both"),
        ({"cycle_time": 3}, "task 't3' field 'duration': takes longer than the cycle time 3"),
        (
            {"stations": 2, "layouts": [{"id": "a", "team": [{"id": "x", "kind": "human"}]}] * 2},
            "duplicate layout id 'a'",
        ),
        (
            {
                "stations": 2,
                "layouts": [
                    {"id": "a", "team": [{"id": "x", "kind": "human"}]},
                    {"id": "b", "team": [{"id": "x", "kind": "robot"}]},
                ],
            },
            "layout 'b' team 'x' field 'kind': is a human in another layout",
        ),
        (
            {"stations": 2, "layouts": [{"id": "a", "team": [{"id": "x", "kind": "robot"}]}]},
            "task 't3' field 'human': no agent of any layout can do this task",
        ),
        ({"stations": 0}, "field 'line.stations'"),
        (
            {"stations": 2, "layouts": [{"id": "a", "team": [{"id": "x", "kind": "cobot"}]}]},
            "layout 'a' team 'x' field 'kind'",
        ),
        ({"stations": 2, "belts": 1}, "field 'line.belts': unknown key"),
    ],
)
def test_line_files_are_refused_in_one_line(line: dict[str, Any], words: str) -> None:
    doc = _small().to_dict()
    doc["line"] = line
    doc.pop("team", None)
    with pytest.raises(ProductError, match=words) as err:
        parse_product(doc, "bad.yaml")
    assert "\n" not in str(err.value) and str(err.value).startswith("bad.yaml: ")


def test_a_top_level_team_with_layouts_is_refused() -> None:
    doc = _small().to_dict()
    doc["team"] = [{"id": "op", "kind": "human"}]
    with pytest.raises(ProductError, match="a top-level team and layouts"):
        parse_product(doc, "bad.yaml")


def test_a_line_file_reads_back_as_it_was_written() -> None:
    p = _small()
    assert parse_product(p.to_dict(), "again") == p
    assert parse_product(p.to_dict(minimal=True), "again") == p


ALB = ROOT / "benchmarks" / "data" / "salbp" / "graphs" / "Jackson.alb"


def test_an_imported_salbp_instance_solves_to_its_published_optimum(tmp_path: Path) -> None:
    """Jackson at cycle time 10 needs 5 stations (Scholl's table); as SALBP-2 with those 5
    stations its cycle time is at most 10, and the one-worker search and the CP-SAT line
    model agree on both."""
    out = tmp_path / "jackson.yaml"
    r = hrcd("import", str(ALB), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "skipped section <order strength>" in " ".join(r.stderr.split())
    doc = yaml.safe_load(out.read_text())
    doc["line"]["cycle_time"] = 10
    out.write_text(yaml.safe_dump(doc))
    r = hrcd("solve", str(out), "--json")
    plan = json.loads(r.stdout)
    assert (plan["objective"], plan["stations_used"], plan["optimal"]) == (5, 5, True)
    assert solve_line_model(load_product(out), None, 2, 0).objective == 5  # type: ignore[union-attr]
    two = tmp_path / "jackson2.yaml"
    assert hrcd("import", str(ALB), "--stations", "5", "--out", str(two)).returncode == 0
    plan = json.loads(hrcd("solve", str(two), "--json").stdout)
    model = solve_line_model(load_product(two), None, 2, 0)
    assert plan["optimal"] and plan["objective"] <= 10
    assert model is not None and model.objective == plan["objective"]


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (("1,2", "1 2 2"), ":20: an OR relation"),
        (("1,2", "1 2 7"), ":20: the third field of a relation is 1"),
        (("1 6", "1 six"), ":8: task time: 'six' is not an integer"),
        (("1 6", "1 0"), ":8: task time: 0 is not in 1..100000"),
        (("1,2", "1,12"), ":20: task: 12 is not in 1..11"),
        (("<task times>", "<times>"), "task 1 has no time"),
    ],
)
def test_bad_alb_files_are_refused_with_their_line(
    tmp_path: Path, change: tuple[str, str], words: str
) -> None:
    bad = tmp_path / "bad.alb"
    bad.write_text(ALB.read_text().replace(change[0], change[1], 1))
    out = tmp_path / "out.yaml"
    r = hrcd("import", str(bad), "--out", str(out))
    assert r.returncode == 2 and words in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not out.exists()


def test_one_station_commands_refuse_a_line(tmp_path: Path) -> None:
    line = ROOT / "tests" / "data" / "small_line.yaml"
    for args in (
        ("solve", str(line), "--expected"),
        ("simulate", str(line)),
        ("render", str(line)),
        ("train", str(line), "--out", str(tmp_path / "run")),
        ("export", str(line), "--out", str(tmp_path / "line.csv")),
    ):
        r = hrcd(*args)
        assert r.returncode == 2 and r.stderr.count("\n") == 1, (args, r.stderr)
    assert list(tmp_path.iterdir()) == []


def test_compare_layouts_prices_each_robot() -> None:
    """More robots owned never make the line dearer; the small line's robot is worth
    nothing (the manual stations are cheaper), so every row is the same J."""
    rows = json.loads(
        hrcd(
            "solve", str(ROOT / "tests/data/small_line.yaml"), "--compare-layouts", "--json"
        ).stdout
    )
    js = [r["plan"]["objective"] for r in rows]
    assert [r["robots"] for r in rows] == [0, 1, 2, 3]
    assert all(a >= b for a, b in itertools.pairwise(js)) and js[0] == 6


SMALL_LINE = ROOT / "tests" / "data" / "small_line.yaml"


def test_a_line_plan_reports_and_draws_by_station(tmp_path: Path) -> None:
    out = tmp_path / "line"
    r = hrcd("solve", str(SMALL_LINE), "--out", str(out))
    assert r.returncode == 0, r.stderr
    plan = json.loads((out / "line_plan.json").read_text())
    assert plan["objective"] == 6 and (out / "product.yaml").read_text() == SMALL_LINE.read_text()
    r = hrcd("report", str(out))
    assert r.returncode == 0, r.stderr
    page = (out / "report.html").read_text()
    assert page.count("data:image/png") == 2 + plan["stations_used"]  # balance, graph, Gantts
    assert "Station 2 (manual)" in page and "Layouts" in page
    graph = tmp_path / "graph.svg"
    r = hrcd("graph", str(SMALL_LINE), "--plan", str(out / "line_plan.json"), "--out", str(graph))
    assert r.returncode == 0, r.stderr
    assert "S2 op 0–5" in graph.read_text() and "2: manual" in graph.read_text()
    plan["stations"][0]["schedule"][0]["end"] += 1  # a damaged plan is refused in one line
    (out / "line_plan.json").write_text(json.dumps(plan))
    r = hrcd("report", str(out))
    assert r.returncode == 2 and "station 1" in r.stderr and r.stderr.count("\n") == 1


@pytest.mark.slow
def test_one_station_of_a_line_is_served_live(tmp_path: Path) -> None:
    """``hrcd station LINE --station 1``: its tasks and its layout's team only; an event
    for a task of station 2 is refused (409) saying where it is done; the simulated
    operator finishes the station's pack."""
    from helpers.stations import Station, robot_sim

    st = Station(tmp_path, SMALL_LINE, extra=["--station", "1"])
    st.start()
    try:
        state = st.state()
        assert {e["task"] for e in state["plan"]["schedule"]} == {"t1", "t3"}, state["plan"]
        r = st.post(task="t2", event="start", agent="op", role="human")
        assert r.status_code == 409 and "done at station 2 of the line" in r.text
        sim = robot_sim(st, "--human-sim")
        assert sim.wait(timeout=120) == 0, sim.communicate()
        assert st.state()["finished"]
    finally:
        st.kill()
