"""The resolved product: tasks with each role's cost and duration, precedence as direct
predecessors and layers. Everything downstream (solver, grid world, learner, station) reads
products only in this form; :mod:`hrcd.product.schema` makes it from a file."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Literal

__all__ = [
    "DEFAULT_LAYOUT",
    "DEFAULT_TEAM",
    "MAX_FAIL_PROB",
    "ROBOT_CANNOT",
    "ROLES",
    "Agent",
    "Layout",
    "Line",
    "Product",
    "ProductError",
    "Role",
    "RoleSpec",
    "Task",
    "refuse_line",
    "scale_failures",
]

Role = Literal["human", "robot"]
ROLES: tuple[Role, Role] = ("human", "robot")
ROBOT_CANNOT = 99.0
"""α = 99 marks a task the robot cannot complete on its own (paper, section 4.3)."""


class ProductError(ValueError):
    """A product file is unreadable or invalid; the message is one line for the user.

    ``task`` (or ``agent``), ``field`` and ``problem`` say the same in parts where the
    problem is one task's or one team member's, so that a reader of another format (a
    spreadsheet) can point at its own row and column instead.
    """

    def __init__(
        self,
        message: str,
        *,
        task: str | None = None,
        agent: str | None = None,
        field: str | None = None,
        problem: str | None = None,
    ) -> None:
        super().__init__(message)
        self.task, self.agent, self.field, self.problem = task, agent, field, problem


@dataclass(frozen=True)
class RoleSpec:
    """What one task costs and takes when one role does it."""

    cost: float
    duration: int
    multiplier: float
    fail_prob: float = 0.0
    """Robot only: the chance that one unit of the task fails (a screw; the whole attempt
    of a task without screws)."""
    verify: int = 0
    """Human only: extra steps to verify a task the robot failed on before completing it."""
    verify_cost: float = 0.0
    """Human only: the extra cost of that verification."""


@dataclass(frozen=True)
class Agent:
    """One member of the team that takes a product apart: an operator or a robot with the
    end-effectors it can mount."""

    id: str
    kind: Role
    tools: tuple[str, ...] = ()
    """End-effectors a robot can mount (none: it does only tasks that need no tool)."""
    start_tool: str | None = None
    """The end-effector mounted at time 0 (the first of ``tools`` unless given)."""
    tool_change: int = 0
    """Steps one change of end-effector takes."""
    tool_change_cost: float = 0.0
    """The cost of one change (charged also when ``tool_change`` is 0)."""

    @property
    def changes_tools(self) -> bool:
        """Whether this agent's schedule can hold a tool change that costs time or money."""
        return len(self.tools) > 1 and (self.tool_change > 0 or self.tool_change_cost > 0)


DEFAULT_TEAM: tuple[Agent, Agent] = (Agent("human", "human"), Agent("robot", "robot"))
"""The paper's pair: a product file without ``team`` means this one."""


@dataclass(frozen=True)
class Layout:
    """What a station of a line can be: its team, and what such a station costs on top of
    the line's ``station_cost``."""

    id: str
    team: tuple[Agent, ...]
    cost: float = 0.0
    limit: int | None = None
    """At most this many stations in use have this layout (None: no limit)."""


DEFAULT_LAYOUT = "station"
"""The id of a line's one layout when the file gives none."""


@dataclass(frozen=True)
class Line:
    """A line of stations: every task at one station, predecessors at the same or an
    earlier one, each station's schedule within the cycle time."""

    cycle_time: int | None
    """Steps; None: the cycle time is minimised (J charges the largest station makespan)."""
    stations: int
    """The most stations the line may use."""
    station_cost: float = 0.0
    layouts: tuple[Layout, ...] = ()
    given_layouts: bool = True
    """Whether the file listed the layouts (else the one layout is the file's team)."""

    def layout(self, layout_id: str) -> Layout:
        return next(lay for lay in self.layouts if lay.id == layout_id)


@dataclass(frozen=True)
class Task:
    """A disassembly task with its per-role specs (``None``: that role cannot do it)."""

    id: str
    name: str
    base_cost: float
    screws: int
    level: int
    """0-based execution layer: the ranked ``level`` (layered) or longest-path layer (DAG)."""
    after: tuple[str, ...]
    """Direct predecessors (layered mode: every task of the previous layer)."""
    human: RoleSpec | None
    robot: RoleSpec | None
    tool: str | None = None
    """The end-effector a robot needs for it (humans need none)."""
    zone: str | None = None
    """Tasks of one zone never run at the same time, whoever does them."""
    by: tuple[tuple[str, RoleSpec | None], ...] = ()
    """Per-agent specs that differ from the kind's: (agent id, spec; None: cannot)."""

    def spec(self, role: Role) -> RoleSpec | None:
        return self.human if role == "human" else self.robot

    @property
    def roles(self) -> tuple[Role, ...]:
        return tuple(r for r in ROLES if self.spec(r) is not None)

    @property
    def units(self) -> int:
        """The pieces a robot attempt can fail on: its screws, or the task as one unit."""
        return max(1, self.screws)

    @property
    def may_fail(self) -> bool:
        """Whether some robot's attempt on it can fail."""
        specs = [self.robot, *(s for _, s in self.by)]
        return any(s is not None and s.fail_prob > 0 for s in specs)


@dataclass(frozen=True)
class Product:
    """A validated product: tasks in file order, precedence resolved to direct predecessors."""

    name: str
    tasks: tuple[Task, ...]
    mode: Literal["layered", "dag"]
    time_cost: float = 1.0
    step_seconds: float = 1.0
    description: str = ""
    source: str = field(default="<memory>", compare=False)
    team: tuple[Agent, ...] = DEFAULT_TEAM
    """The team; of a line with layouts, every agent of every layout (first as listed)."""
    line: Line | None = None
    """A line of stations (None: one station, the team above)."""

    @cached_property
    def index(self) -> dict[str, int]:
        return {t.id: i for i, t in enumerate(self.tasks)}

    @cached_property
    def is_pair(self) -> bool:
        """The paper's problem: the default pair, no tools, zones or per-agent specs (where
        the pair still differs from other teams: docs/architecture.md)."""
        return self.team == DEFAULT_TEAM and not any(t.tool or t.zone or t.by for t in self.tasks)

    def agent(self, agent_id: str) -> Agent:
        return next(a for a in self.team if a.id == agent_id)

    def spec_of(self, task: Task, agent: Agent) -> RoleSpec | None:
        """What ``task`` costs and takes when ``agent`` does it (None: it cannot): a robot
        needs the task's tool among its own; then its per-agent spec where the file gives
        one, else its kind's."""
        if agent.kind == "robot" and task.tool is not None and task.tool not in agent.tools:
            return None
        for who, spec in task.by:
            if who == agent.id:
                return spec
        return task.spec(agent.kind)

    def interchangeable(self, a: Agent, b: Agent) -> bool:
        """Whether two agents can swap every task: the same kind, tools and changes, and
        no task naming either in its ``by``."""
        named = {who for t in self.tasks for who, _ in t.by}
        return a.id not in named and b.id not in named and replace(a, id="") == replace(b, id="")

    def team_words(self) -> str:
        if self.team == DEFAULT_TEAM:
            return "tools, zones or per-agent specs"
        humans = sum(a.kind == "human" for a in self.team)
        return f"a team of {humans} human(s) and {len(self.team) - humans} robot(s)"

    def task(self, task_id: str) -> Task:
        return self.tasks[self.index[task_id]]

    @property
    def n_levels(self) -> int:
        return 1 + max(t.level for t in self.tasks)

    @cached_property
    def predecessors(self) -> tuple[tuple[int, ...], ...]:
        """Direct predecessors of each task, as task indices."""
        return tuple(tuple(self.index[p] for p in t.after) for t in self.tasks)

    @cached_property
    def levels(self) -> tuple[tuple[int, ...], ...]:
        """Task indices of each layer, top to bottom."""
        return tuple(
            tuple(i for i, t in enumerate(self.tasks) if t.level == k) for k in range(self.n_levels)
        )

    def to_dict(self, minimal: bool = False) -> dict[str, Any]:
        """The product as a file would write it: every cost and duration explicit, or with
        ``minimal`` only what differs from the defaults (a cost that is β × base_cost is
        left to the formula; what ``hrcd export`` writes). Both parse back to this product."""
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        if not minimal or self.time_cost != 1.0:
            out["time_cost"] = self.time_cost
        if not minimal or self.step_seconds != 1.0:
            out["step_seconds"] = self.step_seconds
        if self.team != DEFAULT_TEAM and not (self.line and self.line.given_layouts):
            out["team"] = [_agent_dict(a, minimal) for a in self.team]
        if self.line is not None:
            out["line"] = _line_dict(self.line, minimal)
        out["tasks"] = [self._task_dict(t, minimal) for t in self.tasks]
        return out

    def _task_dict(self, t: Task, minimal: bool) -> dict[str, Any]:
        d: dict[str, Any] = {"id": t.id}
        if not minimal or t.name != t.id:
            d["name"] = t.name
        if self.mode == "layered":
            d["level"] = t.level + 1
        elif not minimal or t.after:
            d["after"] = list(t.after)
        d["base_cost"] = t.base_cost
        if not minimal or t.screws:
            d["screws"] = t.screws
        for role in ROLES:
            d[role] = _spec_dict(t, t.spec(role), role, {} if minimal else None)
        if t.tool is not None:
            d["tool"] = t.tool
        if t.zone is not None:
            d["zone"] = t.zone
        if t.by:
            kinds = {a.id: a.kind for a in self.team}
            d["by"] = {
                who: _spec_dict(t, spec, kinds[who], d[kinds[who]] if minimal else None)
                for who, spec in t.by
            }
        return d


def _spec_dict(
    t: Task, s: RoleSpec | None, role: Role, base: dict[str, Any] | None
) -> dict[str, Any] | None:
    """A role's spec as a file gives it: every field (``base`` None), or the fields that
    differ from what a file with ``base`` given would resolve to (a ``by`` entry inherits
    its kind's given fields; a kind's own spec has ``base`` {})."""
    if s is None:
        return None
    key = "beta" if role == "human" else "alpha"
    if base is None:
        rd: dict[str, Any] = {key: s.multiplier, "cost": s.cost, "duration": s.duration}
        if role == "robot":
            rd["fail_prob"] = s.fail_prob
        elif s.verify or s.verify_cost:
            rd["verify"], rd["verify_cost"] = s.verify, s.verify_cost
        return rd
    out: dict[str, Any] = {}
    multiplier = base.get(key, 1.0)
    if s.multiplier != multiplier:
        out[key] = multiplier = s.multiplier
    if s.cost != base.get("cost", multiplier * t.base_cost):
        out["cost"] = s.cost
    if s.duration != base.get("duration", max(1, t.screws)):
        out["duration"] = s.duration
    extra = (
        {"fail_prob": s.fail_prob}
        if role == "robot"
        else {"verify": s.verify, "verify_cost": s.verify_cost}
    )
    for name, value in extra.items():
        if value != base.get(name, 0):
            out[name] = value
    return out


def _agent_dict(a: Agent, minimal: bool) -> dict[str, Any]:
    d: dict[str, Any] = {"id": a.id, "kind": a.kind}
    if a.kind == "robot" and a.tools:
        d["tools"] = list(a.tools)
        if not minimal or a.start_tool != a.tools[0]:
            d["start_tool"] = a.start_tool
    if minimal:
        d |= {"tool_change": a.tool_change} if a.tool_change else {}
        d |= {"tool_change_cost": a.tool_change_cost} if a.tool_change_cost else {}
    elif a.tool_change or a.tool_change_cost:
        d |= {"tool_change": a.tool_change, "tool_change_cost": a.tool_change_cost}
    return d


def _line_dict(line: Line, minimal: bool) -> dict[str, Any]:
    d: dict[str, Any] = {}
    if line.cycle_time is not None:
        d["cycle_time"] = line.cycle_time
    d["stations"] = line.stations
    if not minimal or line.station_cost:
        d["station_cost"] = line.station_cost
    if line.given_layouts:
        d["layouts"] = []
        for lay in line.layouts:
            ld: dict[str, Any] = {"id": lay.id, "team": [_agent_dict(a, minimal) for a in lay.team]}
            if not minimal or lay.cost:
                ld["cost"] = lay.cost
            if lay.limit is not None:
                ld["limit"] = lay.limit
            d["layouts"].append(ld)
    return d


def refuse_line(product: Product, what: str) -> None:
    """A line file where one station's product is needed: refused in one line (``what``
    says what plans one station)."""
    if product.line is not None:
        raise ProductError(
            f"{product.source}: a line of stations; {what} is for one station's product "
            "(hrcd solve plans the line)"
        )


MAX_FAIL_PROB = 0.99
"""A scaled failure probability is capped here: the robot always has a chance to succeed."""


def scale_failures(product: Product, factor: float) -> Product:
    """``product`` with every robot ``fail_prob`` multiplied by ``factor`` (capped at 0.99).

    ``factor`` 0 gives the deterministic product, 1 the product as written.
    """
    if not (math.isfinite(factor) and factor >= 0):
        raise ProductError(
            f"{product.source}: the failure scale must be a finite number >= 0, got {factor}"
        )
    if factor == 1:
        return product

    def spec(s: RoleSpec | None) -> RoleSpec | None:
        if s is None or s.fail_prob == 0:
            return s
        return replace(s, fail_prob=min(MAX_FAIL_PROB, s.fail_prob * factor))

    def scaled(t: Task) -> Task:
        by = tuple((who, spec(s)) for who, s in t.by)
        return replace(t, robot=spec(t.robot), by=by)

    return replace(product, tasks=tuple(scaled(t) for t in product.tasks))
