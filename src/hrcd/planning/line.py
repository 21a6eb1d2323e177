"""Plans of a line of stations and their checker.

    J = sum over stations of (its task and tool-change costs + station_cost + its layout's
        cost) + time_cost * C

where C is the line's cycle time, or, when the file leaves it free, the largest station
makespan. A station's schedule is a plan of its own product (:func:`station_product`: the
station's tasks, its layout's team, no time cost), checked by
:func:`hrcd.planning.plan.make_plan`; :func:`make_line_plan` checks what only the whole line
can say, knowing nothing of the solver.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from hrcd.planning.plan import (
    Plan,
    ScheduledTask,
    ScheduleError,
    ToolChange,
    make_plan,
    plan_from_json,
)
from hrcd.product import Layout, Line, Product, ProductError
from hrcd.product.yaml12 import printable

__all__ = [
    "LINE_PLAN_FILE",
    "LinePlan",
    "StationPlan",
    "line_of",
    "line_plan_from_json",
    "line_station",
    "make_line_plan",
    "station_product",
]


LINE_PLAN_FILE = "line_plan.json"
"""The line plan in a directory written by ``hrcd solve LINE --out DIR``."""


def line_of(product: Product) -> Line:
    """The product's line; a product without one is refused in one line."""
    if product.line is None:
        raise ProductError(f"{product.source}: not a line of stations (no 'line' in the file)")
    return product.line


def station_product(product: Product, task_ids: Iterable[str], layout: Layout) -> Product:
    """The product one station of a line works on: its tasks (in file order, each after
    its predecessors at the same station; the others are done at earlier stations), its
    layout's team, and no time cost (the line charges the cycle time, not a station's
    makespan)."""
    here = set(task_ids)
    tasks = [t for t in product.tasks if t.id in here]
    level: dict[str, int] = {}
    kept = []
    for t in sorted(tasks, key=lambda t: t.level):  # predecessors sit on lower levels
        after = tuple(p for p in t.after if p in here)
        level[t.id] = 1 + max((level[p] for p in after), default=-1)
        kept.append(replace(t, after=after, level=level[t.id]))
    order = {t.id: k for k, t in enumerate(tasks)}
    return replace(
        product,
        name=f"{product.name} ({layout.id})",
        tasks=tuple(sorted(kept, key=lambda t: order[t.id])),
        mode="dag",
        time_cost=0.0,
        team=layout.team,
        line=None,
    )


def line_station(product: Product, plan: LinePlan, k: int) -> tuple[Product, dict[str, int]]:
    """Station ``k`` (1-based) of a line plan served on its own: its station product with
    the line's time cost, and the station of every task done elsewhere on the line."""
    if not 1 <= k <= len(plan.stations):
        raise ProductError(
            f"{product.source}: --station {k}: the line plan has stations 1..{len(plan.stations)}"
        )
    s = plan.stations[k - 1]
    line = line_of(product)
    sub = station_product(product, [e.task for e in s.plan.schedule], line.layout(s.layout))
    sub = replace(
        sub, name=f"{product.name} — station {k} ({s.layout})", time_cost=product.time_cost
    )
    at = plan.station_of()
    return sub, {task: where for task, where in at.items() if where != k}


@dataclass(frozen=True)
class StationPlan:
    """One station of a line plan: its layout and its schedule (a plan of its
    :func:`station_product`, whose J is the station's task and tool-change costs)."""

    station: int
    layout: str
    plan: Plan

    @property
    def makespan(self) -> int:
        return self.plan.makespan

    @property
    def cost(self) -> float:
        return self.plan.total_cost

    def to_json(self) -> dict[str, Any]:
        plan = self.plan
        return {
            "station": self.station,
            "layout": self.layout,
            "makespan": plan.makespan,
            "cost": plan.total_cost,
            "schedule": [
                {"task": e.task, "role": e.role, "agent": e.who, "start": e.start, "end": e.end}
                for e in sorted(plan.schedule, key=lambda e: (e.start, e.who, e.task))
            ],
            "tool_changes": [
                {"agent": c.agent, "tool": c.tool, "start": c.start, "end": c.end}
                for c in sorted(plan.tool_changes or (), key=lambda c: (c.start, c.agent))
            ],
        }


@dataclass(frozen=True)
class LinePlan:
    """A checked plan of a line: its stations in order, the cycle time charged and J."""

    product: str
    stations: tuple[StationPlan, ...]
    cycle_time: int
    objective: float
    total_cost: float
    optimal: bool
    bound: float

    @property
    def gap(self) -> float:
        """Relative optimality gap (J − bound) / J."""
        return 0.0 if self.objective == 0 else (self.objective - self.bound) / abs(self.objective)

    def station_of(self) -> dict[str, int]:
        """Each task's station (1-based)."""
        return {e.task: s.station for s in self.stations for e in s.plan.schedule}

    def to_json(self) -> dict[str, Any]:
        """The line plan JSON (docs/lines.md)."""
        return {
            "product": self.product,
            "objective": self.objective,
            "optimal": self.optimal,
            "bound": self.bound,
            "cycle_time": self.cycle_time,
            "stations_used": len(self.stations),
            "total_cost": self.total_cost,
            "stations": [s.to_json() for s in self.stations],
        }


StationEntries = tuple[str, Sequence[ScheduledTask], Sequence[ToolChange] | None]
"""One station as a solver or a file gives it: layout id, schedule, tool changes (None:
each change right before its task)."""


def make_line_plan(
    product: Product,
    stations: Sequence[StationEntries],
    *,
    optimal: bool = False,
    bound: float | None = None,
) -> LinePlan:
    """Check a line plan and compute its J: at most the line's stations, each holding a
    task, each of a layout of the line and within that layout's limit; every task at
    exactly one station, its predecessors at the same or an earlier one; each station's
    schedule a valid plan of its station product (:func:`make_plan`), ending within the
    cycle time. ``bound`` None: the plan's own J (a bound only a solver can do better on)."""
    line = line_of(product)
    if not stations:
        raise ScheduleError("a line plan needs at least one station")
    if len(stations) > line.stations:
        raise ScheduleError(f"{len(stations)} stations, the line has at most {line.stations}")
    layouts = {lay.id: lay for lay in line.layouts}
    at: dict[str, int] = {}
    used: dict[str, int] = {}
    plans: list[StationPlan] = []
    for k, (layout_id, schedule, changes) in enumerate(stations, start=1):
        layout = layouts.get(layout_id)
        if layout is None:
            raise ScheduleError(f"station {k}: unknown layout '{printable(layout_id)}'")
        used[layout_id] = used.get(layout_id, 0) + 1
        if layout.limit is not None and used[layout_id] > layout.limit:
            raise ScheduleError(f"station {k}: more than {layout.limit} stations of '{layout_id}'")
        if not schedule:
            raise ScheduleError(f"station {k} holds no task")
        for e in schedule:
            if e.task not in product.index:
                raise ScheduleError(f"station {k}: unknown task '{printable(e.task)}'")
            if e.task in at and at[e.task] != k:
                raise ScheduleError(f"task '{e.task}' is at stations {at[e.task]} and {k}")
            at[e.task] = k
        sub = station_product(product, {e.task for e in schedule}, layout)
        try:
            plan = make_plan(sub, schedule, changes)
        except ScheduleError as exc:
            raise ScheduleError(f"station {k}: {exc}") from None
        if line.cycle_time is not None and plan.makespan > line.cycle_time:
            raise ScheduleError(
                f"station {k} ends at {plan.makespan}, after the cycle time {line.cycle_time}"
            )
        plans.append(StationPlan(k, layout_id, plan))
    missing = next((t.id for t in product.tasks if t.id not in at), None)
    if missing is not None:
        raise ScheduleError(f"task '{missing}' is at no station")
    for t in product.tasks:
        for p in t.after:
            if at[p] > at[t.id]:
                raise ScheduleError(
                    f"task '{t.id}' at station {at[t.id]} comes after '{p}' at station {at[p]}"
                )
    cycle = line.cycle_time if line.cycle_time is not None else max(s.makespan for s in plans)
    total = sum(s.cost + line.station_cost + layouts[s.layout].cost for s in plans)
    objective = total + product.time_cost * cycle
    low = objective if bound is None or optimal else min(objective, bound)
    return LinePlan(product.name, tuple(plans), cycle, objective, total, optimal, low)


def line_plan_from_json(product: Product, data: Mapping[str, Any]) -> LinePlan:
    """A line plan read back from its JSON (:meth:`LinePlan.to_json`), checked again."""
    stations = data.get("stations")
    if not isinstance(stations, list) or not all(isinstance(s, Mapping) for s in stations):
        raise ScheduleError("not a line plan JSON (no list of 'stations')")
    line = line_of(product)
    made: list[StationEntries] = []
    for k, s in enumerate(stations, start=1):
        layout = s.get("layout")
        if not isinstance(layout, str) or layout not in {lay.id for lay in line.layouts}:
            raise ScheduleError(f"station {k}: unknown layout '{printable(repr(layout))[:40]}'")
        ids = {e.get("task") for e in s.get("schedule") or [] if isinstance(e, Mapping)}
        sub = station_product(product, {i for i in ids if isinstance(i, str)}, line.layout(layout))
        try:
            plan = plan_from_json(sub, {"schedule": s.get("schedule"), **_changes(s)})
        except ScheduleError as exc:
            raise ScheduleError(f"station {k}: {exc}") from None
        made.append((layout, plan.schedule, plan.tool_changes))
    bound = data.get("bound")
    if isinstance(bound, bool) or not isinstance(bound, (int, float)) or not math.isfinite(bound):
        bound = None
    return make_line_plan(
        product,
        made,
        optimal=bool(data.get("optimal", False)),
        bound=None if bound is None else float(bound),
    )


def _changes(station: Mapping[str, Any]) -> dict[str, Any]:
    changes = station.get("tool_changes")
    return {} if changes is None else {"tool_changes": changes}
