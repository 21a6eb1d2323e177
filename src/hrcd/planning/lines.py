"""The exact optimum of a line of stations: which method plans it.

A line whose one layout is one worker (no tool changes that cost time or money) is the
simple assembly line balancing problem with a constant task cost: J = the task costs +
(station_cost + the layout's cost) × stations + time_cost × C. There the dedicated search
of :mod:`hrcd.planning.salbp` proves far more than a CP-SAT model (docs/lines.md); every
other line goes to the CP-SAT model of :mod:`hrcd.planning.linemodel`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

from hrcd.planning.line import LinePlan, StationEntries, line_of, make_line_plan
from hrcd.planning.linebounds import cycle_bound
from hrcd.planning.linemodel import solve_line_model
from hrcd.planning.plan import ScheduledTask
from hrcd.planning.salbp import Balance, SalbpInstance, min_cycle, min_stations
from hrcd.product import Product

__all__ = ["RobotRow", "no_line_words", "one_worker", "robots_compared", "solve_line"]

COMPARED_ROBOTS = (0, 1, 2, 3)
"""The robots owned that ``hrcd solve --compare-layouts`` plans a line for."""


def one_worker(product: Product) -> bool:
    """Whether the line is SALBP: one layout of one agent whose tool changes are free."""
    line = line_of(product)
    if len(line.layouts) != 1 or len(line.layouts[0].team) != 1:
        return False
    return not line.layouts[0].team[0].changes_tools


def no_line_words(product: Product) -> str:
    """What to tell a user whose line has no plan."""
    line = line_of(product)
    limit = min([line.stations, *(lay.limit or line.stations for lay in line.layouts)])
    most = line.stations if len(line.layouts) > 1 else limit
    at = f" at cycle time {line.cycle_time}" if line.cycle_time is not None else ""
    return f"{product.source}: no line of at most {most} stations holds these tasks{at}"


def solve_line(
    product: Product,
    time_limit: float | None = None,
    *,
    workers: int | None = None,
    seed: int = 0,
) -> LinePlan | None:
    """The optimal plan of a line (``optimal`` when proven; else the best found with a
    proven lower bound); None when no line exists (proven)."""
    if one_worker(product):
        return _solve_one_worker(product, time_limit, workers)
    return solve_line_model(product, time_limit, workers, seed)


@dataclass(frozen=True)
class RobotRow:
    """The optimum of a line when the plant owns ``robots`` robots (``plan`` None: no line
    with so few), and the robots of each station that has some."""

    robots: int
    plan: LinePlan | None
    robots_at: dict[int, tuple[str, ...]]

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {"robots": self.robots}
        if self.plan is None:
            return out | {"plan": None}
        at = {str(k): list(v) for k, v in self.robots_at.items()}
        return out | {"robots_at": at, "plan": self.plan.to_json()}


def robots_compared(product: Product, time_limit: float | None = None) -> list[RobotRow]:
    """The line's optimum for each of :data:`COMPARED_ROBOTS` robots owned: what a first,
    a second, a third robot buys. ``time_limit`` is for each plan."""
    line = line_of(product)
    rows = []
    for k in COMPARED_ROBOTS:
        plan = solve_line_model(product, time_limit, None, 0, robots=k)
        at: dict[int, tuple[str, ...]] = {}
        for s in plan.stations if plan is not None else ():
            mine = tuple(a.id for a in line.layout(s.layout).team if a.kind == "robot")
            if mine:
                at[s.station] = mine
        rows.append(RobotRow(k, plan, at))
    return rows


def _solve_one_worker(
    product: Product, time_limit: float | None, workers: int | None
) -> LinePlan | None:
    line = line_of(product)
    layout = line.layouts[0]
    worker = layout.team[0]
    specs = [product.spec_of(t, worker) for t in product.tasks]
    durations = [s.duration for s in specs if s is not None]
    if len(durations) < len(specs):
        return None  # refused by the file's rules; kept for the type checker
    fixed = sum(s.cost for s in specs if s is not None)
    per_station = line.station_cost + layout.cost
    most = min(line.stations, layout.limit or line.stations, len(product.tasks))
    inst = SalbpInstance(durations, product.predecessors)
    deadline = None if time_limit is None else time.monotonic() + time_limit
    w = product.time_cost
    if line.cycle_time is not None:
        found = min_stations(inst, line.cycle_time, most, deadline, workers)
        if found is None:
            return None
        low = fixed + per_station * found.lower + w * line.cycle_time
        return _plan(product, found.loads, low)

    # a free cycle: J = fixed + per_station × m + w × C*(m), the least over m stations
    def floor(m: int) -> float:
        return per_station * m + w * cycle_bound(durations, m)

    best: tuple[float, Balance] | None = None
    lows: list[float] = []
    candidates = [most] if per_station == 0 else sorted(range(1, most + 1), key=floor)
    for m in candidates:
        out_of_time = deadline is not None and time.monotonic() > deadline
        if best is not None and (floor(m) >= best[0] or out_of_time):
            lows.append(floor(m))  # every later m's floor is at least this one's
            break
        found = min_cycle(inst, m, deadline, workers)
        lows.append(per_station * m + w * found.lower_cycle)
        cost = per_station * found.stations + w * found.cycle
        if best is None or cost < best[0]:
            best = (cost, found)
    assert best is not None
    return _plan(product, best[1].loads, fixed + min(lows))


def _plan(product: Product, loads: Sequence[Sequence[int]], low: float) -> LinePlan:
    """The line plan of a balance: each station's tasks one after another, predecessors
    first; optimal when J meets the lower bound ``low``."""
    line = line_of(product)
    layout = line.layouts[0]
    worker = layout.team[0]
    stations: list[StationEntries] = []
    for members in loads:
        clock = 0
        schedule = []
        for i in sorted(members, key=lambda i: (product.tasks[i].level, i)):
            t = product.tasks[i]
            spec = product.spec_of(t, worker)
            assert spec is not None
            end = clock + spec.duration
            schedule.append(ScheduledTask(t.id, worker.kind, clock, end, worker.id))
            clock = end
        stations.append((layout.id, schedule, None))
    plan = make_line_plan(product, stations, bound=low)
    proven = plan.objective <= low + 1e-9 * max(1.0, abs(low))
    return replace(plan, optimal=proven, bound=plan.objective if proven else plan.bound)
