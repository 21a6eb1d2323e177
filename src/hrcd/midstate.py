"""The mid-disassembly state: what is done, what is running, what failed, at a moment.

    {"time": 7, "cost": 34.0,
     "done": ["remove_upper_cover", "loosen_m6_screws"],
     "active": [{"task": "remove_m6_screws", "role": "human", "left": 1}],
     "faulty": [{"task": "loosen_m4_screws", "screws_left": 4}]}

``time`` is in steps since the start; ``cost`` what has been charged so far (a task's cost
is charged when it starts, so the active tasks are in it); ``left`` an active task's
remaining steps; a *faulty* task is one the robot failed on, waiting for the human to
complete its ``screws_left`` screws. A plan from a state (``hrcd.solve(product,
state=...)``, ``hrcd solve PRODUCT --from STATE.json``) keeps the active tasks where they
are, schedules everything else at or after ``time`` and reports J of the whole disassembly:
``cost`` + the cost of every task started from now + time_cost × makespan (from 0).

A faulty task costs the human ``verify_cost + share × human cost`` and takes ``verify +
max(1, ceil(share × human duration))`` steps, ``share`` being screws_left / screws (a task
without screws is one unit: ``screws_left`` 1, share 1). Every part of hrcd that deals with
failures uses this rule: the grid world, the solvers, the simulator.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hrcd.files import read_bounded
from hrcd.product import MAX_DURATION, Product, Role, RoleSpec
from hrcd.product.yaml12 import printable

__all__ = [
    "ActiveTask",
    "DisassemblyState",
    "FaultyTask",
    "StateError",
    "load_state",
    "parse_state",
    "takeover",
]

MAX_STATE_BYTES = 1024 * 1024


class StateError(ValueError):
    """A state file is unreadable or does not fit the product (one line for the user)."""


@dataclass(frozen=True)
class ActiveTask:
    task: str
    role: Role
    left: int


@dataclass(frozen=True)
class FaultyTask:
    task: str
    screws_left: int


@dataclass(frozen=True)
class DisassemblyState:
    time: int = 0
    cost: float = 0.0
    done: tuple[str, ...] = ()
    active: tuple[ActiveTask, ...] = ()
    faulty: tuple[FaultyTask, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "time": self.time,
            "cost": self.cost,
            "done": list(self.done),
            "active": [{"task": a.task, "role": a.role, "left": a.left} for a in self.active],
            "faulty": [{"task": f.task, "screws_left": f.screws_left} for f in self.faulty],
        }


def takeover(product: Product, task_id: str, screws_left: int) -> RoleSpec:
    """What completing a faulty task costs and takes the human (the module docstring)."""
    t = product.task(task_id)
    h = t.human
    assert h is not None
    share = screws_left / t.units
    duration = h.verify + max(1, -(-screws_left * h.duration // t.units))
    return RoleSpec(h.verify_cost + share * h.cost, duration, h.multiplier)


# ------------------------------------------------------------------------------ parsing
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class _ActiveIn(_Strict):
    task: str
    role: Role
    left: int = Field(ge=1, le=MAX_DURATION)


class _FaultyIn(_Strict):
    task: str
    screws_left: int = Field(ge=1)


class _StateIn(_Strict):
    time: int = Field(0, ge=0, le=10**7)
    cost: float = Field(0.0, ge=0.0, le=1e13)
    done: list[str] = Field(default_factory=list)
    active: list[_ActiveIn] = Field(default_factory=list)
    faulty: list[_FaultyIn] = Field(default_factory=list)


def load_state(product: Product, path: str | Path) -> DisassemblyState:
    """Read and check a state file against ``product``; :class:`StateError` otherwise."""
    p = Path(path)
    try:
        raw = read_bounded(p, MAX_STATE_BYTES, "a state file")
    except ValueError as exc:
        raise StateError(str(exc)) from None
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise StateError(f"{p}: not a JSON state ({str(exc).splitlines()[0]})") from None
    return parse_state(product, data, source=str(p))


def parse_state(product: Product, data: object, source: str = "<state>") -> DisassemblyState:
    """Check a parsed state against ``product``: ids, roles, precedence, screws."""
    if not isinstance(data, Mapping):
        raise StateError(f"{source}: expected a JSON object with time, cost, done, active, faulty")
    try:
        raw = _StateIn.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = printable(".".join(str(x) for x in err["loc"]))
        raise StateError(f"{source}: field '{where}': {printable(str(err['msg']))}") from None
    except RecursionError:
        raise StateError(f"{source}: nested too deeply") from None

    def fail(task: str, msg: str) -> StateError:
        return StateError(f"{source}: task '{printable(task)}': {printable(msg)}")

    seen: dict[str, str] = {}
    for kind, ids in (
        ("done", raw.done),
        ("active", [a.task for a in raw.active]),
        ("faulty", [f.task for f in raw.faulty]),
    ):
        for tid in ids:
            if tid not in product.index:
                raise fail(tid, f"unknown task (in '{kind}')")
            if tid in seen:
                raise fail(tid, f"listed as {seen[tid]} and as {kind}")
            seen[tid] = kind
    done = set(raw.done)
    busy: dict[str, str] = {}
    for a in raw.active:
        t = product.task(a.task)
        spec = t.spec(a.role)
        if spec is None:
            raise fail(a.task, f"active for the {a.role}, who cannot do it")
        if a.role in busy:
            raise fail(a.task, f"the {a.role} is already doing '{busy[a.role]}'")
        busy[a.role] = a.task
        # the human may be completing a faulty task: its verification comes first
        longest = spec.duration + spec.verify
        if a.left > longest:
            raise fail(a.task, f"{a.left} steps left, but it takes the {a.role} {longest}")
    for f in raw.faulty:
        t = product.task(f.task)
        if t.human is None:
            raise fail(f.task, "faulty, but the human cannot do it")
        if f.screws_left > t.units:
            what = f"of {t.screws}" if t.screws else "(a task without screws is one unit: 1)"
            raise fail(f.task, f"{f.screws_left} screws left {what}")
    for tid in seen:  # started tasks: their predecessors were finished
        missing = [p for p in product.task(tid).after if p not in done]
        if missing:
            raise fail(tid, f"{seen[tid]}, but its predecessor '{missing[0]}' is not done")
    if not math.isfinite(raw.cost):
        raise StateError(f"{source}: field 'cost': must be finite")
    return DisassemblyState(
        raw.time,
        raw.cost,
        tuple(raw.done),
        tuple(ActiveTask(a.task, a.role, a.left) for a in raw.active),
        tuple(FaultyTask(f.task, f.screws_left) for f in raw.faulty),
    )
