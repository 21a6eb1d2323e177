"""The columns of a product's tables: what each holds and means, and the limits of a
table read."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from hrcd.product import (
    MAX_TASKS,
    Role,
)

__all__ = [
    "MAX_COLUMNS",
    "MAX_ROWS",
    "MAX_UNPACKED",
    "PRODUCT_KEYS",
    "SHEETS",
    "SPEC_FIELDS",
    "SPLIT",
    "TASK_COLUMNS",
    "TEAM_COLUMNS",
    "Column",
    "Kind",
]


Kind = Literal["id", "text", "ids", "int", "number", "no"]


@dataclass(frozen=True)
class Column:
    """A column of a sheet: its header, what its cells hold, what it means."""

    name: str
    kind: Kind
    meaning: str


TASK_COLUMNS: tuple[Column, ...] = (
    Column("id", "id", "required: unique task id (letters, digits, _ . -)"),
    Column("name", "text", "what the operator reads (default: the id)"),
    Column("level", "int", "layered mode: every task of a level after every task of the one below"),
    Column("after", "ids", "DAG mode: ids of the tasks finished first, separated by spaces or ,"),
    Column("base_cost", "number", "required: the cost that beta and alpha scale"),
    Column("screws", "int", "screws to remove: the default duration (at least 1 step)"),
    Column("human", "no", "'no' where no human can do the task"),
    Column("human.beta", "number", "human cost multiplier, 1 to 5 (default 1)"),
    Column("human.cost", "number", "explicit human cost instead of beta x base_cost"),
    Column("human.duration", "int", "human time steps (default: screws)"),
    Column("human.verify", "int", "steps to verify a task the robot failed on"),
    Column("human.verify_cost", "number", "cost of that verification"),
    Column("robot", "no", "'no' where no robot can do the task"),
    Column("robot.alpha", "number", "robot cost multiplier, 1 to 99 (99: cannot; default 1)"),
    Column("robot.cost", "number", "explicit robot cost instead of alpha x base_cost"),
    Column("robot.duration", "int", "robot time steps (default: screws)"),
    Column("robot.fail_prob", "number", "chance that one screw fails for the robot, 0 to <1"),
    Column("tool", "id", "the end-effector a robot needs for the task"),
    Column("zone", "id", "tasks of one zone never run at the same time"),
)
"""The task sheet's fixed columns. Per team member there are also ``by.AGENT`` ('no' where
that agent cannot do the task) and ``by.AGENT.FIELD`` for the fields of its kind (``beta``,
``cost``, ``duration``, ``verify``, ``verify_cost`` for a human; ``alpha``, ``cost``,
``duration``, ``fail_prob`` for a robot): what differs for that agent."""

TEAM_COLUMNS: tuple[Column, ...] = (
    Column("id", "id", "required: unique agent id"),
    Column("kind", "text", "required: human or robot"),
    Column("tools", "ids", "robots: the end-effectors it can mount, separated by spaces or ,"),
    Column("start_tool", "id", "robots: the end-effector mounted at the start (default: first)"),
    Column("tool_change", "int", "robots: time steps of one change of end-effector"),
    Column("tool_change_cost", "number", "robots: cost of one change of end-effector"),
)

PRODUCT_KEYS: tuple[Column, ...] = (
    Column("name", "text", "the product's name (default: the file's name)"),
    Column("description", "text", "free text"),
    Column("time_cost", "number", "cost of one time step of makespan (default 1)"),
    Column("step_seconds", "number", "seconds of one time step (default 1)"),
)

SPEC_FIELDS: dict[Role, tuple[tuple[str, Kind], ...]] = {
    "human": (
        ("beta", "number"),
        ("cost", "number"),
        ("duration", "int"),
        ("verify", "int"),
        ("verify_cost", "number"),
    ),
    "robot": (
        ("alpha", "number"),
        ("cost", "number"),
        ("duration", "int"),
        ("fail_prob", "number"),
    ),
}

MAX_ROWS = MAX_TASKS + 1000
"""Rows read from one sheet (tasks, comments and blank rows); more is refused."""
MAX_COLUMNS = 200
MAX_UNPACKED = 64 * 1024 * 1024
"""Bytes a workbook may unpack to: a small file that inflates to gigabytes is refused."""
SHEETS = ("tasks", "team", "product")
SPLIT = re.compile(r"[\s,;]+")
