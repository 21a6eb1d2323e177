"""The mid-disassembly state: what is done, what is running, what failed, at a moment.

    {"time": 7, "cost": 34.0,
     "done": ["remove_upper_cover", "loosen_m6_screws"],
     "active": [{"task": "remove_m6_screws", "role": "human", "left": 1}],
     "faulty": [{"task": "loosen_m4_screws", "screws_left": 4}]}

A team product's state (docs/products.md, "Teams") names each active task's ``agent`` and may say
which end-effector each robot has mounted, ``"tools": {"arm_a": "gripper"}`` (a robot not
listed: its start tool, or the tool of the task it is doing); a faulty task is completed
by one human of the team, the plan choosing which.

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
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hrcd.basics.files import read_bounded
from hrcd.planning.plan import entry_agent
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
    agent: str = ""
    """The team member doing it (empty for the human-robot pair, whose agents are its
    roles)."""

    @property
    def who(self) -> str:
        return self.agent or self.role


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
    tools: tuple[tuple[str, str], ...] = ()
    """(robot, mounted end-effector) of a team's robots, where the state says."""

    def to_json(self) -> dict[str, Any]:
        out = {
            "time": self.time,
            "cost": self.cost,
            "done": list(self.done),
            "active": [
                {"task": a.task, "role": a.role}
                | ({"agent": a.agent} if a.agent else {})
                | {"left": a.left}
                for a in self.active
            ],
            "faulty": [{"task": f.task, "screws_left": f.screws_left} for f in self.faulty],
        }
        if self.tools:
            out["tools"] = dict(self.tools)
        return out


def takeover(
    product: Product, task_id: str, screws_left: int, human: RoleSpec | None = None
) -> RoleSpec:
    """What completing a faulty task costs and takes a human (the module docstring): the
    one whose spec is ``human``, by default the task's human spec."""
    t = product.task(task_id)
    h = human or t.human
    assert h is not None
    share = screws_left / t.units
    duration = h.verify + max(1, -(-screws_left * h.duration // t.units))
    return RoleSpec(h.verify_cost + share * h.cost, duration, h.multiplier)


# ------------------------------------------------------------------------------ parsing
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class _ActiveIn(_Strict):
    task: str
    role: Role | None = None
    agent: str | None = None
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
    tools: dict[str, str] = Field(default_factory=dict)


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
    team = {a.id: a for a in product.team}
    busy: dict[str, str] = {}
    active: list[ActiveTask] = []
    mounted: dict[str, str] = {}
    for a in raw.active:
        t = product.task(a.task)
        who = _agent_of(product, a, fail)
        agent = team[who]
        spec = product.spec_of(t, agent)
        if spec is None:
            raise fail(a.task, f"active for the {who}, who cannot do it")
        if who in busy:
            raise fail(a.task, f"the {who} is already doing '{busy[who]}'")
        busy[who] = a.task
        # a human may be completing a faulty task: its verification comes first
        longest = spec.duration + spec.verify
        if a.left > longest:
            raise fail(a.task, f"{a.left} steps left, but it takes the {who} {longest}")
        if agent.kind == "robot" and t.tool is not None:
            mounted[who] = t.tool
        active.append(ActiveTask(a.task, agent.kind, a.left, entry_agent(product, who)))
    for f in raw.faulty:
        t = product.task(f.task)
        if not any(product.spec_of(t, a) for a in product.team if a.kind == "human"):
            raise fail(f.task, "faulty, but no human of the team can do it")
        if f.screws_left > t.units:
            what = f"of {t.screws}" if t.screws else "(a task without screws is one unit: 1)"
            raise fail(f.task, f"{f.screws_left} screws left {what}")
    for who, tool in raw.tools.items():
        robot = team.get(who)
        where = f"{source}: field 'tools.{printable(who)}'"
        if robot is None or robot.kind != "robot":
            raise StateError(f"{where}: no robot of the team is called so")
        if tool not in robot.tools:
            have = ", ".join(robot.tools) or "none"
            raise StateError(f"{where}: '{printable(tool)}' is not one of its tools ({have})")
        if mounted.get(who, tool) != tool:
            raise StateError(f"{where}: it is doing '{busy[who]}', which needs the {mounted[who]}")
        mounted[who] = tool
    for tid in seen:  # started tasks: their predecessors were finished
        missing = [p for p in product.task(tid).after if p not in done]
        if missing:
            raise fail(tid, f"{seen[tid]}, but its predecessor '{missing[0]}' is not done")
    if not math.isfinite(raw.cost):
        raise StateError(f"{source}: field 'cost': must be finite")
    tools = tuple(
        (a.id, mounted.get(a.id, a.start_tool or ""))
        for a in product.team
        if a.kind == "robot" and a.start_tool is not None
    )
    return DisassemblyState(
        raw.time,
        raw.cost,
        tuple(raw.done),
        tuple(active),
        tuple(FaultyTask(f.task, f.screws_left) for f in raw.faulty),
        tools,
    )


def _agent_of(product: Product, a: _ActiveIn, fail: Callable[[str, str], StateError]) -> str:
    """The team member an active entry names: its ``agent``, else the only one of its
    ``role`` (the pair's agents are its roles)."""
    if a.agent is not None:
        agent = next((x for x in product.team if x.id == a.agent), None)
        if agent is None:
            raise fail(a.task, f"unknown agent '{a.agent}'")
        if a.role is not None and a.role != agent.kind:
            raise fail(a.task, f"'{a.agent}' is a {agent.kind}, not a {a.role}")
        return agent.id
    if a.role is None:
        raise fail(a.task, "active, but for whom: give its 'agent' (or 'role')")
    of_kind = [x.id for x in product.team if x.kind == a.role]
    if len(of_kind) != 1:
        count = f"{len(of_kind)} {a.role}s" if of_kind else f"no {a.role}"
        raise fail(a.task, f"active for a {a.role}, but the team has {count}: give its 'agent'")
    return of_kind[0]
