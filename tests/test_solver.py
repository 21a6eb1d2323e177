from __future__ import annotations

import itertools

import pytest

from helpers import oracle
from hrcd import generate, make_plan, parse_product, solve
from hrcd.planning.plan import ScheduledTask
from hrcd.product import Product


def _random_products() -> list[Product]:
    out = []
    for seed in range(220):
        n = 2 + seed % 6  # 2..7 tasks
        mode = "layered" if seed % 2 else "dag"
        out.append(generate(n, mode, seed, single_role_share=0.3, max_duration=4))
    return out


PRODUCTS = _random_products()


@pytest.mark.parametrize("chunk", range(4))
def test_solver_matches_enumerator(chunk: int) -> None:
    """CP-SAT's J equals the independent enumerator's on 220 random small products."""
    products = PRODUCTS[chunk::4]
    single_role = 0
    for p in products:
        plan = solve(p)
        assert plan.optimal
        assert plan.objective == pytest.approx(oracle.optimum(p), abs=1e-6), p.name
        # make_plan re-checks feasibility from scratch; J must be reproducible from the schedule
        again = make_plan(p, plan.schedule)
        assert again.objective == pytest.approx(plan.objective)
        single_role += sum(1 for t in p.tasks if len(t.roles) == 1)
    assert single_role > 0


def test_both_modes_and_sizes_are_covered() -> None:
    assert {p.mode for p in PRODUCTS} == {"layered", "dag"}
    assert {len(p.tasks) for p in PRODUCTS} == set(range(2, 8))


def test_alternatives_of_different_durations() -> None:
    """One task, two roles of different sizes: the pattern seen to give a wrong OPTIMAL
    in ortools 9.15."""
    p = parse_product(
        {
            "name": "x",
            "time_cost": 5,
            "tasks": [
                {
                    "id": "a",
                    "base_cost": 1,
                    "human": {"duration": 1},
                    "robot": {"alpha": 2, "duration": 5},
                },
                {
                    "id": "b",
                    "base_cost": 1,
                    "human": {"duration": 5},
                    "robot": {"alpha": 2, "duration": 1},
                },
                {
                    "id": "c",
                    "base_cost": 1,
                    "after": ["a", "b"],
                    "human": {"duration": 2},
                    "robot": {"duration": 3},
                },
            ],
        }
    )
    plan = solve(p)
    assert plan.objective == pytest.approx(oracle.optimum(p))
    assert plan.allocation() == {"a": "human", "b": "robot", "c": "human"}


def test_brute_force_on_a_tiny_product() -> None:
    """A second, even plainer check: every allocation × every start time grid."""
    p = generate(3, "dag", 5, max_duration=2)
    best = float("inf")
    horizon = 6
    for roles in itertools.product(("human", "robot"), repeat=3):
        if any(t.spec(r) is None for t, r in zip(p.tasks, roles, strict=True)):
            continue
        for starts in itertools.product(range(horizon), repeat=3):
            sched = []
            for t, r, s in zip(p.tasks, roles, starts, strict=True):
                spec = t.spec(r)
                assert spec is not None
                sched.append(ScheduledTask(t.id, r, s, s + spec.duration))
            try:
                best = min(best, make_plan(p, sched).objective)
            except ValueError:
                continue
    assert solve(p).objective == pytest.approx(best)


@pytest.mark.parametrize("limit", [0.001, 0.05, 0.5])
def test_time_limit_reports_bound(limit: float) -> None:
    p = generate(40, "dag", 3)
    plan = solve(p, time_limit=limit)
    assert plan.bound is not None and plan.bound <= plan.objective + 1e-9
    assert plan.gap is not None and plan.gap >= 0
    if not plan.optimal:
        assert plan.to_json()["optimal"] is False


def test_plan_json_shape(paper_path) -> None:  # type: ignore[no-untyped-def]
    from hrcd import load_product

    p = load_product(paper_path)
    j = solve(p).to_json()
    assert set(j) >= {"product", "objective", "total_cost", "makespan", "optimal", "schedule"}
    assert j["objective"] == pytest.approx(j["total_cost"] + p.time_cost * j["makespan"])
    assert {"task", "role", "start", "end"} == set(j["schedule"][0])
    assert j["schedule"] == sorted(j["schedule"], key=lambda e: (e["start"], e["role"], e["task"]))


def test_71_task_dag_solves_with_a_gap_or_optimal() -> None:
    p = generate(71, "dag", 0)
    plan = solve(p, time_limit=3)  # benchmarks/solver.py measures the full 60 s budget
    assert plan.bound is not None
    assert plan.optimal or plan.gap is not None


LAYERED = [
    generate(n, "layered", seed, single_role_share=0.3) for seed in range(40) for n in (6, 13)
]


@pytest.mark.parametrize("enumerate_up_to", [2**16, 0])  # enumeration, or CP-SAT on every level
def test_level_decomposition_equals_the_joint_model(
    enumerate_up_to: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Layered products split exactly into their levels: the same J as the joint model
    wherever the joint model proves optimality (80 products of 6 and 13 tasks)."""
    import hrcd.planning.levels

    monkeypatch.setattr(hrcd.planning.levels, "ENUMERATE_UP_TO", enumerate_up_to)
    compared = 0
    for p in LAYERED:
        levels = solve(p, method="levels")
        joint = solve(p, method="joint", time_limit=20)
        assert levels.optimal and levels.bound == levels.objective
        make_plan(p, levels.schedule)  # feasible from scratch
        if joint.optimal:
            compared += 1
            assert levels.objective == pytest.approx(joint.objective, abs=1e-6), p.name
    assert compared >= 70


def test_large_layered_products_are_proven_optimal_by_levels() -> None:
    for n in (71, 200):
        plan = solve(generate(n, "layered", 0))
        assert plan.optimal and plan.gap == 0.0
    with pytest.raises(Exception, match="only layered"):
        solve(generate(5, "dag", 0), method="levels")


def test_the_solver_returns_the_same_optimal_plan_every_time() -> None:
    """This product has several optimal plans; parallel workers racing each other returned
    different ones from call to call, and a training run walks the plan it is given."""
    product = generate(40, "dag", 3)
    plans = [solve(product).task_orders() for _ in range(3)]
    assert plans[0] == plans[1] == plans[2]


def _in_level_order(p: Product, schedule: tuple[ScheduledTask, ...]) -> bool:
    level = {t.id: t.level for t in p.tasks}
    for role in ("human", "robot"):
        mine = sorted((e for e in schedule if e.role == role), key=lambda e: e.start)
        if any(level[a.task] > level[b.task] for a, b in itertools.pairwise(mine)):
            return False
    return True


def test_level_ordered_plans_match_the_enumerator() -> None:
    """``level_order``: the best plan in which each role starts its tasks in level order
    (what the grid world's agents can carry out as it is), equal to the enumerator's over
    the same plans; never below J*, and above it on some of these DAG products."""
    dags = [p for p in PRODUCTS if p.mode == "dag"][::2]
    above = 0
    for p in dags:
        plan = solve(p, level_order=True)
        assert plan.optimal
        assert _in_level_order(p, plan.schedule), p.name
        assert plan.objective == pytest.approx(oracle.optimum(p, level_order=True), abs=1e-6)
        best = solve(p).objective
        assert plan.objective >= best - 1e-9
        above += plan.objective > best + 1e-9
        make_plan(p, plan.schedule)  # feasible from scratch
    assert above > 0


def test_small_levels_enumerated_without_arrays_choose_as_the_arrays_do(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The enumeration of small levels in plain Python picks the very allocation the NumPy
    enumeration picks (same order, same sums), on 80 layered products."""
    import hrcd.planning.levels

    plain = [solve(p, method="levels").schedule for p in LAYERED]
    monkeypatch.setattr(hrcd.planning.levels, "SMALL_LEVEL", 0)
    assert [solve(p, method="levels").schedule for p in LAYERED] == plain
