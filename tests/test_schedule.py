from __future__ import annotations

import pytest

from hrcd import ScheduledTask, ScheduleError, make_plan, manual_plan, parse_product, retime

P = parse_product(
    {
        "name": "s",
        "time_cost": 2,
        "tasks": [
            {
                "id": "a",
                "level": 1,
                "base_cost": 1,
                "human": {"duration": 2},
                "robot": {"duration": 1},
            },
            {"id": "b", "level": 1, "base_cost": 2, "human": {"duration": 1}, "robot": None},
            {
                "id": "c",
                "level": 2,
                "base_cost": 3,
                "human": {"beta": 2, "duration": 3},
                "robot": {"duration": 2},
            },
        ],
    }
)


def test_objective_is_cost_plus_weighted_makespan() -> None:
    plan = make_plan(
        P,
        [
            ScheduledTask("a", "robot", 0, 1),
            ScheduledTask("b", "human", 0, 1),
            ScheduledTask("c", "robot", 1, 3),
        ],
    )
    assert plan.total_cost == 1 + 2 + 3
    assert plan.makespan == 3
    assert plan.objective == 6 + 2 * 3


@pytest.mark.parametrize(
    ("schedule", "message"),
    [
        ([("a", "robot", 0, 1), ("b", "robot", 1, 2), ("c", "robot", 2, 4)], "robot cannot do"),
        ([("a", "robot", 0, 2), ("b", "human", 0, 1), ("c", "robot", 2, 4)], "needs 1 steps"),
        ([("a", "robot", 0, 1), ("b", "human", 1, 2), ("c", "robot", 1, 3)], "before its pred"),
        ([("a", "human", 0, 2), ("b", "human", 1, 2), ("c", "robot", 2, 4)], "at once"),
        ([("a", "robot", 0, 1), ("b", "human", 0, 1)], "'c' is not scheduled"),
        ([("a", "robot", 0, 1), ("a", "robot", 0, 1)], "twice"),
        ([("z", "robot", 0, 1)], "unknown task"),
    ],
)
def test_infeasible_schedules_are_rejected(schedule: list[tuple], message: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(ScheduleError, match=message):
        make_plan(P, [ScheduledTask(*e) for e in schedule])


def test_retime_is_earliest_start() -> None:
    plan = retime(P, {"human": ["b", "c"], "robot": ["a"]})
    got = {e.task: (e.role, e.start, e.end) for e in plan.schedule}
    assert got == {"a": ("robot", 0, 1), "b": ("human", 0, 1), "c": ("human", 1, 4)}


def test_retime_detects_waiting_on_each_other() -> None:
    with pytest.raises(ScheduleError, match="wait on each other"):
        retime(P, {"human": ["c", "b"], "robot": ["a"]})


def test_manual_plan_needs_a_human_for_every_task() -> None:
    with pytest.raises(ScheduleError, match="human cannot do it"):
        manual_plan(
            parse_product({"name": "m", "tasks": [{"id": "a", "base_cost": 1, "human": None}]})
        )
