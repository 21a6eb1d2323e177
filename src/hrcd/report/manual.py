"""Table 8 analogue: the manual-only plan (every task by the human) against HRC plans.

Rows, per plan (times in seconds via the product's ``step_seconds``):

- total time: the makespan;
- screw tasks, all: the working time spent on tasks with screws (the paper's "bolt loosening
  time (all)"), and per screw (its "single" row): that time over the number of screws;
- J: the objective;
- human share of work: the human's busy time over all busy time of both agents.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

from hrcd.basics.numbers import fmt_num
from hrcd.planning.plan import Plan, ScheduleError
from hrcd.planning.retime import manual_plan
from hrcd.product import Product

__all__ = ["PlanFigures", "manual_vs_hrc", "plan_figures"]


@dataclass(frozen=True)
class PlanFigures:
    label: str
    total_seconds: float
    screw_seconds: float
    screws: int
    objective: float
    human_share: float

    @property
    def seconds_per_screw(self) -> float:
        return self.screw_seconds / self.screws if self.screws else math.nan


def plan_figures(product: Product, plan: Plan, label: str) -> PlanFigures:
    s = product.step_seconds
    busy = {"human": 0, "robot": 0}
    screw_steps = 0
    for e in plan.schedule:
        busy[e.role] += e.end - e.start
        if product.task(e.task).screws:
            screw_steps += e.end - e.start
    total_busy = busy["human"] + busy["robot"]
    return PlanFigures(
        label,
        plan.makespan * s,
        screw_steps * s,
        sum(t.screws for t in product.tasks),
        plan.objective,
        busy["human"] / total_busy if total_busy else math.nan,
    )


def manual_vs_hrc(
    product: Product, plans: Sequence[tuple[str, Plan]]
) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the Table 8 analogue: a column for manual-only, then one per plan.

    The manual-only column is left out where some task cannot be done by the human.
    """
    cols: list[PlanFigures] = []
    with contextlib.suppress(ScheduleError):
        cols.append(plan_figures(product, manual_plan(product), "manual only"))
    cols += [plan_figures(product, p, label) for label, p in plans]
    header = ["", *(c.label for c in cols)]

    def pct(x: float) -> str:
        return "—" if math.isnan(x) else f"{x:.0%}"

    def per(c: PlanFigures) -> str:
        return "—" if not c.screws else f"{fmt_num(round(c.seconds_per_screw, 2))} s"

    rows = [
        ["total time", *(f"{fmt_num(c.total_seconds)} s" for c in cols)],
        [f"screw tasks, all ({cols[0].screws if cols else 0} screws)"]
        + [f"{fmt_num(c.screw_seconds)} s" for c in cols],
        ["screw tasks, per screw", *(per(c) for c in cols)],
        ["J (cost + time_cost × makespan)", *(fmt_num(c.objective) for c in cols)],
        ["human share of work", *(pct(c.human_share) for c in cols)],
    ]
    return header, rows
