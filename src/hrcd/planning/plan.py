"""Plans, the objective J and the plan checker.

    J = sum over tasks of cost(task, agent) + sum of tool-change costs + time_cost * makespan

Every part of hrcd (solver, environment, learned plans) reports and is compared on J. A
plan says which agent does each task (a pair's, which role) and lists the robots' tool
changes; :func:`make_plan` checks every rule of a schedule, knowing nothing of the solver.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hrcd.product import ROLES, Product, Role, RoleSpec
from hrcd.product.yaml12 import printable

__all__ = [
    "OPTIMUM_TOLERANCE",
    "Plan",
    "ScheduleError",
    "ScheduledTask",
    "ToolChange",
    "at_optimum",
    "entry_agent",
    "gap",
    "make_plan",
    "names_agents",
    "plan_from_json",
    "required_changes",
    "rest_plan",
]


OPTIMUM_TOLERANCE = 1e-6
"""Relative tolerance under which an objective counts as equal to J* (float sums of costs
such as 7.2 differ from the solver's in the last bits)."""


def at_optimum(objective: float, optimum: float) -> bool:
    """``objective`` is J* (within :data:`OPTIMUM_TOLERANCE`); NaN (no plan) never is."""
    return objective <= optimum + OPTIMUM_TOLERANCE * max(1.0, abs(optimum))


def gap(objective: float, optimum: float) -> float:
    """The relative gap (J − J*) / J* of a plan; where J* = 0, 0 at it and inf above it.
    NaN (no plan) stays NaN."""
    if optimum == 0:
        return (
            objective if math.isnan(objective) else (0.0 if at_optimum(objective, 0) else math.inf)
        )
    return (objective - optimum) / optimum


class ScheduleError(ValueError):
    """A schedule violates the problem's rules; the message says which rule and task."""


@dataclass(frozen=True)
class ScheduledTask:
    task: str
    role: Role
    start: int
    end: int
    agent: str = ""
    """The agent of a team product's plan (empty in a plan of the human-robot pair, whose
    agents are its roles)."""

    @property
    def who(self) -> str:
        return self.agent or self.role


@dataclass(frozen=True)
class ToolChange:
    """A robot changing its end-effector to ``tool`` in the steps ``start``..``end``."""

    agent: str
    tool: str
    start: int
    end: int


@dataclass(frozen=True)
class Plan:
    """A feasible schedule of a product with its objective J and how it was proven."""

    product: str
    schedule: tuple[ScheduledTask, ...]
    objective: float
    total_cost: float
    makespan: int
    optimal: bool
    bound: float | None = None
    """Best lower bound on J known when the plan was made (solver only)."""
    tool_changes: tuple[ToolChange, ...] | None = None
    """A team product's tool changes (None in a plan of the human-robot pair)."""

    @property
    def gap(self) -> float | None:
        """Relative optimality gap (J − bound) / J, when a bound is known."""
        if self.bound is None:
            return None
        return 0.0 if self.objective == 0 else (self.objective - self.bound) / abs(self.objective)

    def task_orders(self) -> dict[Role, list[str]]:
        """Each role's tasks in start order."""
        out: dict[Role, list[str]] = {r: [] for r in ROLES}
        for e in sorted(self.schedule, key=lambda e: (e.start, e.task)):
            out[e.role].append(e.task)
        return out

    def agent_orders(self) -> dict[str, list[str]]:
        """Each agent's tasks in start order, by agent id (the pair's: ``human``,
        ``robot``)."""
        out: dict[str, list[str]] = {}
        for e in sorted(self.schedule, key=lambda e: (e.start, e.task)):
            out.setdefault(e.who, []).append(e.task)
        return out

    def allocation(self) -> dict[str, Role]:
        return {e.task: e.role for e in self.schedule}

    def to_json(self) -> dict[str, Any]:
        """The plan JSON (docs/commands.md, "Plan JSON")."""
        out: dict[str, Any] = {
            "product": self.product,
            "objective": self.objective,
            "total_cost": self.total_cost,
            "makespan": self.makespan,
            "optimal": self.optimal,
        }
        if self.bound is not None:
            out["bound"] = self.bound
        out["schedule"] = [
            {"task": e.task, "role": e.role, **({"agent": e.agent} if e.agent else {})}
            | {"start": e.start, "end": e.end}
            for e in sorted(self.schedule, key=lambda e: (e.start, e.role, e.who, e.task))
        ]
        if self.tool_changes is not None:
            out["tool_changes"] = [
                {"agent": c.agent, "tool": c.tool, "start": c.start, "end": c.end}
                for c in sorted(self.tool_changes, key=lambda c: (c.start, c.agent))
            ]
        return out


def _by_task(
    product: Product, entries: Sequence[ScheduledTask], duration: Callable[[ScheduledTask], int]
) -> dict[str, ScheduledTask]:
    """Each task's entry, checking what every plan must: known tasks, each once, each for
    its ``duration`` (which raises where the entry's worker cannot do the task), and
    precedence."""
    by_task: dict[str, ScheduledTask] = {}
    for e in entries:
        if e.task not in product.index:
            raise ScheduleError(f"unknown task '{e.task}'")
        if e.task in by_task:
            raise ScheduleError(f"task '{e.task}' is scheduled twice")
        by_task[e.task] = e
        steps = duration(e)
        if e.start < 0 or e.end - e.start != steps:
            raise ScheduleError(
                f"task '{e.task}': runs {e.start}..{e.end}, the {e.who} needs {steps} steps"
            )
    missing = [t.id for t in product.tasks if t.id not in by_task]
    if missing:
        raise ScheduleError(f"task '{missing[0]}' is not scheduled")
    for t in product.tasks:
        for p in t.after:
            if by_task[p].end > by_task[t.id].start:
                raise ScheduleError(f"task '{t.id}' starts before its predecessor '{p}' ends")
    return by_task


def _one_at_a_time(groups: Mapping[str, Iterable[ScheduledTask]]) -> None:
    """No two entries of one group overlap; a group is named by how its error starts
    ("the human does", "zone 'top' has")."""
    for said, group in groups.items():
        mine = sorted(group, key=lambda e: e.start)
        for a, b in itertools.pairwise(mine):
            if b.start < a.end:
                raise ScheduleError(f"{said} '{a.task}' and '{b.task}' at once")


def names_agents(product: Product) -> bool:
    """Whether the product's plans name their agents. A pair's plan names roles only: its
    agents are its roles, and its plan JSON has neither ``agent`` nor ``tool_changes``."""
    return not product.is_pair


def entry_agent(product: Product, agent_id: str) -> str:
    """What a schedule entry of ``agent_id``'s names as its agent."""
    return agent_id if names_agents(product) else ""


def make_plan(
    product: Product,
    schedule: Iterable[ScheduledTask],
    changes: Iterable[ToolChange] | None = None,
    *,
    optimal: bool = False,
    bound: float | None = None,
) -> Plan:
    """Check a schedule and its tool changes (None: each change placed right before its
    task) and compute the plan's total cost, makespan and J: task costs plus tool-change
    costs plus time_cost × makespan. Every rule is checked here, independently of the
    solver: who can do what, durations, precedence, one task at a time per agent and per
    zone, and exactly the tool changes the robots' sequences need, each in its gap."""
    entries = tuple(schedule)
    team = {a.id: a for a in product.team}
    named = names_agents(product)

    def said(e: ScheduledTask) -> str:  # a team's agent by name, the pair's by its role
        return e.who if named else f"the {e.who}"

    def spec(e: ScheduledTask) -> RoleSpec:
        agent = team.get(e.who)
        if agent is None or agent.kind != e.role or (named and not e.agent):
            raise ScheduleError(f"task '{e.task}': '{e.agent}' is no {e.role} of the team")
        found = product.spec_of(product.task(e.task), agent)
        if found is None:
            raise ScheduleError(f"task '{e.task}': {said(e)} cannot do it")
        return found

    specs: list[RoleSpec] = []  # each entry's, as _by_task checks them in order

    def duration(e: ScheduledTask) -> int:
        specs.append(spec(e))
        return specs[-1].duration

    _by_task(product, entries, duration)
    total = sum(s.cost for s in specs)
    groups: dict[str, list[ScheduledTask]] = {}
    for e in entries:
        groups.setdefault(f"{said(e)} does", []).append(e)
        zone = product.task(e.task).zone
        if zone is not None:
            groups.setdefault(f"zone '{zone}' has", []).append(e)
    _one_at_a_time(groups)
    needed = required_changes(product, entries)
    if changes is None:
        changes = [
            ToolChange(e.who, tool, e.start - team[e.who].tool_change, e.start)
            for e, tool, _ in needed
        ]
    given = sorted(changes, key=lambda c: (c.agent, c.start))
    want = sorted(needed, key=lambda n: (n[0].who, n[0].start))
    if len(given) != len(want):
        raise ScheduleError(f"{len(given)} tool changes given, the sequences need {len(want)}")
    for c, (e, tool, free) in zip(given, want, strict=True):
        agent = team[e.who]
        if (c.agent, c.tool) != (e.who, tool):
            raise ScheduleError(f"{e.who} needs the {tool} for '{e.task}': no such change")
        if c.end - c.start != agent.tool_change or c.start < free or c.end > e.start:
            raise ScheduleError(
                f"{e.who}'s change to the {tool} at {c.start}..{c.end} does not fit "
                f"between {free} and '{e.task}' at {e.start} ({agent.tool_change} steps)"
            )
        total += agent.tool_change_cost
    return _plan(product, entries, total, optimal, bound, tuple(given) if named else None)


def _plan(
    product: Product,
    entries: tuple[ScheduledTask, ...],
    total: float,
    optimal: bool,
    bound: float | None,
    tool_changes: tuple[ToolChange, ...] | None = None,
) -> Plan:
    """A checked schedule with its total cost as a plan: makespan and J."""
    makespan = max((e.end for e in entries), default=0)
    return Plan(
        product=product.name,
        schedule=entries,
        objective=total + product.time_cost * makespan,
        total_cost=total,
        makespan=makespan,
        optimal=optimal,
        bound=bound,
        tool_changes=tool_changes,
    )


def required_changes(
    product: Product, schedule: Iterable[ScheduledTask]
) -> list[tuple[ScheduledTask, str, int]]:
    """The tool changes a team schedule needs, from each robot's tasks in start order:
    (the task, the tool mounted for it, the end of the robot's previous task or 0)."""
    out = []
    for agent in product.team:
        mounted, free = agent.start_tool, 0
        for e in sorted((e for e in schedule if e.who == agent.id), key=lambda e: e.start):
            tool = product.task(e.task).tool
            if agent.kind == "robot" and tool is not None and tool != mounted:
                out.append((e, tool, free))
                mounted = tool
            free = e.end
    return out


def rest_plan(
    product: Product,
    schedule: Iterable[ScheduledTask],
    time: int,
    total: float,
    optimal: bool,
    tool_changes: tuple[ToolChange, ...] | None = None,
) -> Plan:
    """The plan of the rest of a disassembly from step ``time`` (its active tasks included in
    ``schedule``), with J of the whole one: ``total`` (what was charged and will be) plus
    time_cost × the makespan from 0. Not re-checked: its takeovers and running tasks do not
    take a whole task's duration."""
    entries = tuple(schedule)
    span = max([time, *(e.end for e in entries)])
    return Plan(
        product.name,
        entries,
        total + product.time_cost * span,
        total,
        span,
        optimal,
        tool_changes=tool_changes,
    )


def plan_from_json(product: Product, data: Mapping[str, Any]) -> Plan:
    """A plan read back from its JSON (:meth:`Plan.to_json`), checked again against the product."""
    try:
        entries = [
            ScheduledTask(
                str(e["task"]), e["role"], int(e["start"]), int(e["end"]), str(e.get("agent", ""))
            )
            for e in data["schedule"]
        ]
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        raise ScheduleError(f"not a plan JSON ({printable(repr(exc))} in 'schedule')") from None
    bad = next((e.role for e in entries if e.role not in ROLES), None)
    if bad is not None:
        raise ScheduleError(f"unknown role '{printable(str(bad))}' in 'schedule'")
    bound = data.get("bound")
    if bound is not None and (
        isinstance(bound, bool) or not isinstance(bound, (int, float)) or not math.isfinite(bound)
    ):
        raise ScheduleError(f"not a plan JSON ('bound' is {printable(repr(bound))[:40]})")
    try:
        changes = [
            ToolChange(str(c["agent"]), str(c["tool"]), int(c["start"]), int(c["end"]))
            for c in data.get("tool_changes", [])
        ]
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        what = printable(repr(exc))
        raise ScheduleError(f"not a plan JSON ({what} in 'tool_changes')") from None
    return make_plan(
        product,
        entries,
        changes,
        optimal=bool(data.get("optimal", False)),
        bound=None if bound is None else float(bound),
    )
