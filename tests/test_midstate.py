"""Replanning from a mid-disassembly state: the optimal rest against the enumerator."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from helpers import oracle
from hrcd import generate, load_product, solve
from hrcd.planning.midstate import (
    ActiveTask,
    DisassemblyState,
    FaultyTask,
    StateError,
    load_state,
    parse_state,
    takeover,
)
from hrcd.product import Product


def _random_run(product: Product, rng: np.random.Generator) -> list[dict[str, Any]]:
    """The jobs of one random feasible disassembly with robot failures: a random role for
    each task in a random precedence order, earliest start, and a failing robot screw task
    handed to the human for its remaining screws."""
    order, done_at, free = [], {}, {"human": 0, "robot": 0}
    pending = list(range(len(product.tasks)))
    jobs: list[dict[str, Any]] = []
    while pending:
        ready = [i for i in pending if all(p in done_at for p in product.tasks[i].after)]
        i = int(rng.choice(ready))
        pending.remove(i)
        order.append(i)
        t = product.tasks[i]
        role = str(rng.choice(list(t.roles)))
        spec = t.spec(role)  # type: ignore[arg-type]
        assert spec is not None
        s = max([free[role], *(done_at[p] for p in t.after)])
        if role == "robot" and t.human is not None and rng.random() < 0.4:
            u = max(1, t.screws)  # a task without screws fails as one unit
            f = int(rng.integers(0, u))  # fails on unit f (0-based)
            d = max(1, -(-(f + 1) * spec.duration // u))
            jobs.append(
                {
                    "task": t.id,
                    "role": "robot",
                    "start": s,
                    "end": s + d,
                    "cost": spec.cost * (f + 1) / u,
                    "fails": u - f,
                }
            )
            free["robot"] = s + d
            take = takeover(product, t.id, u - f)
            h = max(free["human"], s + d) + int(rng.integers(0, 3))  # the human may be late
            jobs.append(
                {
                    "task": t.id,
                    "role": "human",
                    "start": h,
                    "end": h + take.duration,
                    "cost": take.cost,
                    "fails": 0,
                }
            )
            free["human"] = done_at[t.id] = h + take.duration
        else:
            jobs.append(
                {
                    "task": t.id,
                    "role": role,
                    "start": s,
                    "end": s + spec.duration,
                    "cost": spec.cost,
                    "fails": 0,
                }
            )
            free[role] = done_at[t.id] = s + spec.duration
    return jobs


def _state_at(product: Product, jobs: list[dict[str, Any]], T: int) -> DisassemblyState:
    """The state of that disassembly at time T (a job starting at T has not started)."""
    done, active, faulty, cost = [], [], [], 0.0
    last: dict[str, dict[str, Any]] = {}
    for j in jobs:
        if j["start"] < T:
            cost += j["cost"]
            last[j["task"]] = j
    for tid, j in last.items():
        if j["end"] > T:
            active.append(ActiveTask(tid, j["role"], j["end"] - T))
        elif j["fails"]:
            faulty.append(FaultyTask(tid, j["fails"]))
        else:
            done.append(tid)
    return DisassemblyState(T, cost, tuple(done), tuple(active), tuple(faulty))


def _products() -> list[Product]:
    out = []
    for seed in range(60):
        n = 3 + seed % 4  # 3..6 tasks
        mode = "layered" if seed % 2 else "dag"
        out.append(
            generate(
                n,
                mode,
                100 + seed,
                fail_prob=0.3,
                fail_screwless=seed % 3 == 0,
                max_verify=3 * (seed % 3 != 1),
                single_role_share=0.25,
                max_duration=4,
            )
        )
    return out


@pytest.mark.parametrize("chunk", range(4))
def test_replanning_matches_the_enumerator(chunk: int) -> None:
    """On 240 reachable mid-states (both modes, with faulty and active tasks), the plan
    from the state has the enumerator's J, and its schedule holds everything not done."""
    rng = np.random.default_rng(chunk)
    kinds = {"faulty": 0, "active": 0, "states": 0}
    for product in _products()[chunk::4]:
        jobs = _random_run(product, rng)
        span = max(j["end"] for j in jobs)
        failed = {j["end"] for j in jobs if j["fails"]}  # the moment a failure is reported
        for T in sorted({int(x) for x in rng.integers(0, span + 1, 4)} | failed):
            state = _state_at(product, jobs, T)
            parse_state(product, state.to_json())  # a reachable state is a valid one
            kinds["faulty"] += bool(state.faulty)
            kinds["active"] += bool(state.active)
            kinds["states"] += 1
            plan = solve(product, state=state)
            assert plan.optimal
            assert plan.objective == pytest.approx(oracle.optimum(product, state=state), abs=1e-6)
            rest = {e.task for e in plan.schedule}
            assert rest == {t.id for t in product.tasks} - set(state.done)
            assert all(e.start >= T for e in plan.schedule)
            assert math.isclose(plan.objective, plan.total_cost + product.time_cost * plan.makespan)
    assert kinds["faulty"] >= 5 and kinds["active"] >= 20
    assert kinds["states"] >= 50, kinds  # four chunks: at least 200 states in all


def test_from_the_start_is_the_plain_optimum(paper_path: Path) -> None:
    p = load_product(paper_path)
    assert solve(p, state=DisassemblyState()).objective == pytest.approx(solve(p).objective)
    assert oracle.optimum(p, state=DisassemblyState()) == pytest.approx(solve(p).objective)


def test_a_finished_disassembly_costs_what_it_cost(paper_path: Path) -> None:
    p = load_product(paper_path)
    state = DisassemblyState(30, 120.0, tuple(t.id for t in p.tasks))
    plan = solve(p, state=state)
    assert plan.schedule == () and plan.objective == pytest.approx(120.0 + 2.0 * 30)


BAD_STATES = [
    ({"done": ["zz"]}, "task 'zz': unknown task"),
    (
        {
            "done": ["remove_upper_cover"],
            "active": [{"task": "remove_upper_cover", "role": "human", "left": 1}],
        },
        "listed as done and as active",
    ),
    (
        {"active": [{"task": "loosen_m6_screws", "role": "human", "left": 1}]},
        "predecessor 'remove_upper_cover' is not done",
    ),
    (
        {
            "done": [
                "remove_upper_cover",
                "loosen_m6_screws",
                "remove_m6_screws",
                "remove_bms",
                "loosen_m4_screws",
                "remove_m4_screws",
                "remove_cells",
            ],
            "active": [{"task": "remove_upper_cover_plate", "role": "robot", "left": 1}],
        },
        "unknown task",
    ),
    ({"active": [{"task": "remove_upper_cover", "role": "robot", "left": 9}]}, "9 steps left"),
    (
        {"active": [{"task": "remove_upper_cover", "role": "cyborg", "left": 1}]},
        "field 'active.0.role'",
    ),
    ({"time": -1}, "field 'time'"),
    ({"cost": float("inf")}, "field 'cost'"),
    ({"time": True}, "field 'time'"),
    ({"faulty": [{"task": "remove_upper_cover", "screws_left": 2}]}, "without screws is one unit"),
    (
        {
            "done": ["remove_upper_cover"],
            "faulty": [{"task": "loosen_m6_screws", "screws_left": 3}],
        },
        "3 screws left of 2",
    ),
    ({"extra": 1}, "field 'extra'"),
    ([1, 2], "expected a JSON object"),
]


@pytest.mark.parametrize(("data", "needle"), BAD_STATES)
def test_bad_states_are_one_line(paper_path: Path, data: Any, needle: str) -> None:
    with pytest.raises(StateError) as info:
        parse_state(load_product(paper_path), data, "s.json")
    assert needle in str(info.value) and "\n" not in str(info.value)
    assert str(info.value).startswith("s.json: ")


def test_cli_solve_from_a_state(paper_path: Path, tmp_path: Path) -> None:
    import subprocess
    import sys

    state = tmp_path / "s.json"
    state.write_text(
        json.dumps(
            {
                "time": 2,
                "cost": 2.0,
                "done": ["remove_upper_cover"],
                "active": [{"task": "loosen_m6_screws", "role": "robot", "left": 1}],
            }
        )
    )
    run = [sys.executable, "-m", "hrcd.cli", "solve", str(paper_path), "--from", str(state)]
    r = subprocess.run([*run, "--json"], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    plan = json.loads(r.stdout)
    expected = oracle.optimum(
        load_product(paper_path), state=load_state(load_product(paper_path), state)
    )
    assert plan["objective"] == pytest.approx(expected)
    assert {"task": "loosen_m6_screws", "role": "robot", "start": 2, "end": 3} in plan["schedule"]
    r = subprocess.run(run, capture_output=True, text=True, check=False)
    assert r.returncode == 0 and "from the state at step 2" in r.stdout
    state.write_text('{"done": ["nope"]}')
    r = subprocess.run(run, capture_output=True, text=True, check=False)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "unknown task" in r.stderr
    state.write_text("{not json")
    r = subprocess.run(run, capture_output=True, text=True, check=False)
    assert r.returncode == 2 and "not a JSON state" in r.stderr
