"""Terminal tables of a line of stations: its layouts, and a line plan station by station."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from hrcd.basics.numbers import fmt_num
from hrcd.planning.line import LinePlan, line_of, station_product
from hrcd.planning.lines import RobotRow
from hrcd.product import Product
from hrcd.report.text import plan_table

__all__ = [
    "layouts_table",
    "line_summary",
    "print_line_plan",
    "robot_rows",
    "station_rows",
    "who_can_table",
]

STEP_TABLES_UP_TO = 12
"""A plan of at most this many stations also prints each station's step table."""


def layouts_table(product: Product) -> Table:
    """The layouts: team, costs, limit, and how many tasks its agents can do."""
    line = line_of(product)
    cycle = "free" if line.cycle_time is None else str(line.cycle_time)
    table = Table(
        title=f"Line: at most {line.stations} stations, cycle time {cycle}, "
        f"station cost {fmt_num(line.station_cost)}"
    )
    for col in ("layout", "team", "cost", "limit", "can do"):
        table.add_column(col)
    for lay in line.layouts:
        able = sum(any(product.spec_of(t, a) for a in lay.team) for t in product.tasks)
        team = ", ".join(
            f"{a.id} ({a.kind}{': ' + '/'.join(a.tools) if a.tools else ''})" for a in lay.team
        )
        table.add_row(
            lay.id,
            team,
            fmt_num(lay.cost),
            str(lay.limit or "—"),
            f"{able} of {len(product.tasks)}",
        )
    return table


def who_can_table(product: Product) -> Table:
    """Each task, and for each layout the agents of it that can do the task."""
    line = line_of(product)
    table = Table(title="Who can do each task, by layout")
    table.add_column("task")
    for lay in line.layouts:
        table.add_column(lay.id)
    for t in product.tasks:
        cells = [
            ", ".join(a.id for a in lay.team if product.spec_of(t, a) is not None) or "—"
            for lay in line.layouts
        ]
        table.add_row(t.id, *cells)
    return table


def station_rows(product: Product, plan: LinePlan) -> list[list[str]]:
    """One row per station: station, layout, load against the cycle, cost, who does what."""
    rows = []
    for s in plan.stations:
        each: dict[str, list[str]] = {}
        for e in sorted(s.plan.schedule, key=lambda e: (e.start, e.task)):
            each.setdefault(e.who, []).append(e.task)
        who = "; ".join(f"{a}: {', '.join(ids)}" for a, ids in each.items())
        load = f"{s.makespan} / {plan.cycle_time}"
        rows.append([str(s.station), s.layout, load, fmt_num(s.cost), who])
    return rows


def line_summary(product: Product, plan: LinePlan) -> str:
    line = line_of(product)
    fixed = sum(line.station_cost + line.layout(s.layout).cost for s in plan.stations)
    out = (
        f"J = {fmt_num(plan.objective)}  ({len(plan.stations)} stations; task and tool-change "
        f"costs {fmt_num(plan.total_cost - fixed)} + station costs {fmt_num(fixed)} + "
        f"{fmt_num(product.time_cost)} × cycle time {plan.cycle_time})"
    )
    if plan.optimal:
        return out + "  — proven optimal"
    return out + f"  — not proven optimal, bound {fmt_num(plan.bound)}, gap {plan.gap:.2%}"


def print_line_plan(console: Console, product: Product, plan: LinePlan) -> None:
    """The balance (one row per station) and, for a short line of teams, each station's
    step table."""
    title = f"{'Optimal line' if plan.optimal else 'Line'} — {product.name}"
    table = Table(title=title)
    for col in ("station", "layout", "load / cycle", "cost", "who does what"):
        table.add_column(col)
    for row in station_rows(product, plan):
        table.add_row(*row)
    console.print(table)
    line = line_of(product)
    teams = any(len(lay.team) > 1 for lay in line.layouts)
    if teams and len(plan.stations) <= STEP_TABLES_UP_TO:
        for s in plan.stations:
            sub = station_product(product, [e.task for e in s.plan.schedule], line.layout(s.layout))
            console.print(plan_table(sub, s.plan, f"Station {s.station} ({s.layout})"))
    console.print(line_summary(product, plan))


def robot_rows(rows: list[RobotRow]) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of ``hrcd solve --compare-layouts``: J, stations, cycle and where the
    robots go, for each number of robots owned."""
    header = ["robots owned", "J", "stations", "cycle time", "layouts", "robots at", "proven"]
    out = []
    for r in rows:
        if r.plan is None:
            out.append([str(r.robots), "—", "—", "—", "no line", "", ""])
            continue
        p = r.plan
        layouts = " ".join(s.layout for s in p.stations)
        at = "; ".join(f"{k}: {', '.join(v)}" for k, v in r.robots_at.items()) or "—"
        proven = "yes" if p.optimal else f"gap {p.gap:.1%}"
        out.append(
            [
                str(r.robots),
                fmt_num(p.objective),
                str(len(p.stations)),
                str(p.cycle_time),
                layouts,
                at,
                proven,
            ]
        )
    return header, out
