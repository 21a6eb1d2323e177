"""The resolved product: tasks with each role's cost and duration, precedence as direct
predecessors and layers. Everything downstream (solver, grid world, learner, station) reads
products only in this form; :mod:`hrcd.product.schema` makes it from a file."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Literal

__all__ = [
    "MAX_FAIL_PROB",
    "ROBOT_CANNOT",
    "ROLES",
    "Product",
    "ProductError",
    "Role",
    "RoleSpec",
    "Task",
    "scale_failures",
]

Role = Literal["human", "robot"]
ROLES: tuple[Role, Role] = ("human", "robot")
ROBOT_CANNOT = 99.0
"""α = 99 marks a task the robot cannot complete on its own (paper, section 4.3)."""


class ProductError(ValueError):
    """A product file is unreadable or invalid; the message is one line for the user."""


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
        return self.robot is not None and self.robot.fail_prob > 0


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

    @cached_property
    def index(self) -> dict[str, int]:
        return {t.id: i for i, t in enumerate(self.tasks)}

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

    def to_dict(self) -> dict[str, Any]:
        """The product as a file would write it (explicit costs and durations)."""
        tasks: list[dict[str, Any]] = []
        for t in self.tasks:
            d: dict[str, Any] = {"id": t.id, "name": t.name}
            if self.mode == "layered":
                d["level"] = t.level + 1
            else:
                d["after"] = list(t.after)
            d["base_cost"] = t.base_cost
            d["screws"] = t.screws
            for role in ROLES:
                s = t.spec(role)
                if s is None:
                    d[role] = None
                    continue
                key = "beta" if role == "human" else "alpha"
                rd: dict[str, Any] = {key: s.multiplier, "cost": s.cost, "duration": s.duration}
                if role == "robot":
                    rd["fail_prob"] = s.fail_prob
                elif s.verify or s.verify_cost:
                    rd["verify"], rd["verify_cost"] = s.verify, s.verify_cost
                d[role] = rd
            tasks.append(d)
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        out["time_cost"] = self.time_cost
        out["step_seconds"] = self.step_seconds
        out["tasks"] = tasks
        return out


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

    def scaled(t: Task) -> Task:
        if t.robot is None or t.robot.fail_prob == 0:
            return t
        p = min(MAX_FAIL_PROB, t.robot.fail_prob * factor)
        return replace(t, robot=replace(t.robot, fail_prob=p))

    return replace(product, tasks=tuple(scaled(t) for t in product.tasks))
