"""The grid world's state: which fields an environment's integer row holds, and where.

All mutable state of environment ``b`` is one int64 row ``S[b]``, so a snapshot is a copy
and B environments are one array. The fields are declared here once; the core reads them
as named column views, the search keys states by the dynamics part, and the compiled step
reads the same row through the offsets.

    field        per    part         meaning
    status       task   dynamics     PENDING, ACTIVE, FAULTY or DONE
    worker       task   dynamics     the agent working it (−1: none)
    fail_at      task   dynamics     the unit (0-based screw; a screwless task is one) the robot
                                     would fail on; units = never
    remaining    task   dynamics     units left for the human after a failure
    row, col     agent  dynamics     position in the grid
    busy         agent  dynamics     steps of work left on the current job
    job          agent  dynamics     the task being worked (−1: none)
    job_fails    agent  dynamics     1: the current job ends in a failure
    last_action  agent  bookkeeping  the previous action (the ``last_action`` observation)
    started_by   task   bookkeeping  the agent that started the task first (the plan's roles)
    start_t      task   bookkeeping  when it did (the plan's order)
    t            env    bookkeeping  time steps since the reset

Dynamics fields come first: they alone decide what can happen next, so the prefix
``S[b, :key_width]`` is the env optimum's search key (bookkeeping and time are not in it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = ["FIELDS", "Field", "StateLayout"]


@dataclass(frozen=True)
class Field:
    name: str
    per: Literal["task", "agent", "env"]
    dynamics: bool


FIELDS = (
    Field("status", "task", True),
    Field("worker", "task", True),
    Field("fail_at", "task", True),
    Field("remaining", "task", True),
    Field("row", "agent", True),
    Field("col", "agent", True),
    Field("busy", "agent", True),
    Field("job", "agent", True),
    Field("job_fails", "agent", True),
    Field("last_action", "agent", False),
    Field("started_by", "task", False),
    Field("start_t", "task", False),
    Field("t", "env", False),
)


class StateLayout:
    """Offsets of every field in the state row of a product with ``n_tasks`` tasks."""

    def __init__(self, n_tasks: int) -> None:
        widths = {"task": n_tasks, "agent": 2, "env": 1}
        self.offset: dict[str, int] = {}
        self.width: dict[str, int] = {}
        at = 0
        for f in FIELDS:
            self.offset[f.name], self.width[f.name] = at, widths[f.per]
            at += widths[f.per]
        self.row_width = at
        """Length of the whole row."""
        self.key_width = sum(widths[f.per] for f in FIELDS if f.dynamics)
        """Length of the dynamics prefix: the search key."""

    def views(self, S: npt.NDArray[np.int64]) -> dict[str, npt.NDArray[np.int64]]:
        """(B, width) column views of each field into ``S`` (B, row_width)."""
        return {name: S[:, at : at + self.width[name]] for name, at in self.offset.items()}


# the key is a prefix: every dynamics field must come before the bookkeeping ones
assert [f.dynamics for f in FIELDS] == sorted((f.dynamics for f in FIELDS), reverse=True)
