"""The grid world's state: which fields an environment's integer row holds, and where; and
the float global state the mixer reads (:class:`GlobalLayout`).

All mutable state of environment ``b`` is one int64 row ``S[b]``, so a snapshot is a copy
and B environments are one array. The fields are declared here once; the core reads them
as named column views, the search keys states by the dynamics part, and the compiled step
reads the same row through the offsets.

    field        per           part         meaning
    status       task          dynamics     PENDING, ACTIVE, FAULTY or DONE
    worker       task          dynamics     the agent working it (−1: none)
    fail_at      robot × task  dynamics     the unit (0-based screw; a screwless task is one)
                                            that robot would fail on; units = never
    remaining    task          dynamics     units left for a human after a failure
    row, col     agent         dynamics     position in the grid
    busy         agent         dynamics     steps of work left on the current job
    job          agent         dynamics     the task being worked (−1: none)
    job_fails    agent         dynamics     1: the current job ends in a failure
    tool         tooled agent  dynamics     the end-effector mounted (index into the product's
                                            tools; −1: none); no columns without tools
    last_action  agent         bookkeeping  the previous action (the ``last_action`` observation)
    started_by   task          bookkeeping  the agent that started the task first (the plan)
    start_t      task          bookkeeping  when its work began, after any tool change
    t            env           bookkeeping  time steps since the reset

Robots are numbered among themselves for ``fail_at`` (robot r's block of columns is
``r * tasks`` on); the pair has one robot, so its row is what it always was.

Dynamics fields come first: they alone decide what can happen next, so the prefix
``S[b, :key_width]`` is the env optimum's search key (bookkeeping and time are not in it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "ACTIVE",
    "AGENT_FEATURES",
    "DONE",
    "ENV_FEATURES",
    "FAULTY",
    "FIELDS",
    "PENDING",
    "TASK_STATES",
    "Field",
    "GlobalLayout",
    "StateLayout",
]


PENDING, ACTIVE, FAULTY, DONE = 0, 1, 2, 3
"""A task's status (the ``status`` field)."""


@dataclass(frozen=True)
class Field:
    name: str
    per: Literal["task", "agent", "env", "robot_task", "tooled"]
    dynamics: bool


FIELDS = (
    Field("status", "task", True),
    Field("worker", "task", True),
    Field("fail_at", "robot_task", True),
    Field("remaining", "task", True),
    Field("row", "agent", True),
    Field("col", "agent", True),
    Field("busy", "agent", True),
    Field("job", "agent", True),
    Field("job_fails", "agent", True),
    Field("tool", "tooled", True),
    Field("last_action", "agent", False),
    Field("started_by", "task", False),
    Field("start_t", "task", False),
    Field("t", "env", False),
)


class StateLayout:
    """Offsets of every field in the state row of a product with ``n_tasks`` tasks, worked
    by ``n_agents`` agents of which ``n_robots`` robots (``tooled``: some mount tools)."""

    def __init__(
        self, n_tasks: int, n_agents: int = 2, n_robots: int = 1, tooled: bool = False
    ) -> None:
        widths = {
            "task": n_tasks,
            "agent": n_agents,
            "env": 1,
            "robot_task": n_robots * n_tasks,
            "tooled": n_agents if tooled else 0,
        }
        self.offset: dict[str, int] = {}
        self.width: dict[str, int] = {}
        at = 0
        for f in FIELDS:
            self.offset[f.name], self.width[f.name] = at, widths[f.per]
            at += widths[f.per]
        self.widths = widths
        self.row_width = at
        """Length of the whole row."""
        self.key_width = sum(widths[f.per] for f in FIELDS if f.dynamics)
        """Length of the dynamics prefix: the search key."""

    def views(self, S: npt.NDArray[np.int64]) -> dict[str, npt.NDArray[np.int64]]:
        """(B, width) column views of each field into ``S`` (B, row_width)."""
        return {name: S[:, at : at + self.width[name]] for name, at in self.offset.items()}


# the key is a prefix: every dynamics field must come before the bookkeeping ones
assert [f.dynamics for f in FIELDS] == sorted((f.dynamics for f in FIELDS), reverse=True)


TASK_STATES = ("pending", "active_human", "active_robot", "faulty", "done")
"""The global state's one-hot of each task's status, in this order (in progress by a human
or by a robot, whichever one)."""
AGENT_FEATURES = ("row", "col", "busy")
"""Per agent, scaled to [0, 1]: its grid row and column, and the steps left of its job."""
ENV_FEATURES = ("level", "time")
"""The lowest unfinished layer and the time, scaled to [0, 1]."""


@dataclass(frozen=True)
class GlobalLayout:
    """Where each part of the float global state (the mixer's input) sits: every task's
    status one-hot, task after task; then each agent feature as a block of one column per
    agent; then the environment's features. The NumPy core, the compiled kernels and the
    attention mixer all read this declaration."""

    n_tasks: int
    n_agents: int = 2

    @property
    def status_width(self) -> int:
        return len(TASK_STATES) * self.n_tasks

    def agent_at(self, feature: str) -> int:
        """The first column of ``feature``'s block (agent 0's; agent a's is at + a)."""
        return self.status_width + AGENT_FEATURES.index(feature) * self.n_agents

    def env_at(self, feature: str) -> int:
        return self.status_width + len(AGENT_FEATURES) * self.n_agents + ENV_FEATURES.index(feature)

    @property
    def size(self) -> int:
        return self.env_at(ENV_FEATURES[-1]) + 1
