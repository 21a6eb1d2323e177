"""The report of a line plan (``hrcd solve LINE --out DIR``, then ``hrcd report DIR``): the
line's J and balance, the stations with their layouts and loads against the cycle time,
the precedence graph coloured by station, and each station's Gantt chart."""

from __future__ import annotations

import functools
from pathlib import Path

from hrcd.basics.numbers import fmt_num
from hrcd.planning.line import (
    LINE_PLAN_FILE,
    LinePlan,
    line_of,
    line_plan_from_json,
    station_product,
)
from hrcd.planning.plan import Plan, ScheduleError
from hrcd.product import Product, ProductError, load_product
from hrcd.report.graph import precedence_graph
from hrcd.report.line import station_rows
from hrcd.report.parts import card, esc, figure, table
from hrcd.report.plots import gantt_chart, station_loads
from hrcd.runs.rundir import RunError, read_json

__all__ = ["line_report", "read_line_dir"]


def read_line_dir(directory: Path) -> tuple[Product, LinePlan]:
    """The line product and its plan, checked again (a damaged file is a :class:`RunError`)."""
    try:
        product = load_product(directory / "product.yaml")
    except ProductError as exc:
        raise RunError(str(exc)) from None
    try:
        plan = line_plan_from_json(product, read_json(directory / LINE_PLAN_FILE))
    except ScheduleError as exc:
        raise RunError(f"{directory / LINE_PLAN_FILE}: {exc}") from None
    return product, plan


def line_report(directory: Path) -> tuple[str, str]:
    """(title, body) of a line plan's report page."""
    product, plan = read_line_dir(directory)
    line = line_of(product)
    cycle = "free" if line.cycle_time is None else str(line.cycle_time)
    proof = "proven optimal" if plan.optimal else f"bound {fmt_num(plan.bound)}, gap {plan.gap:.2%}"
    body = f"<h1>{esc(product.name)}</h1>"
    body += (
        f"<p class='sub'>A line of stations: {len(product.tasks)} tasks, "
        f"{len(line.layouts)} layout(s), at most {line.stations} stations, cycle time "
        f"{esc(cycle)}.</p>"
    )
    body += (
        "<div class='cards'>"
        + "".join(
            [
                card(fmt_num(plan.objective), f"J ({proof})"),
                card(str(len(plan.stations)), "stations"),
                card(
                    f"{plan.cycle_time}", f"cycle time (steps of {fmt_num(product.step_seconds)} s)"
                ),
                card(" ".join(s.layout for s in plan.stations), "layouts along the line"),
            ]
        )
        + "</div>"
    )
    body += "<h2>Balance</h2>"
    body += figure(lambda p: station_loads(product, plan, p), "station loads against the cycle")
    body += table(
        ["station", "layout", "load / cycle", "cost", "who does what"], station_rows(product, plan)
    )
    used = {lay.id: sum(s.layout == lay.id for s in plan.stations) for lay in line.layouts}
    body += "<h2>Layouts</h2>" + table(
        ["layout", "team", "cost", "limit", "stations with it"],
        [
            [
                lay.id,
                ", ".join(f"{a.id} ({a.kind})" for a in lay.team),
                fmt_num(lay.cost),
                lay.limit or "—",
                used[lay.id],
            ]
            for lay in line.layouts
        ],
    )
    body += "<h2>Precedence, by station</h2>"
    body += figure(
        lambda p: precedence_graph(product, p, line_plan=plan), "precedence graph by station"
    )
    body += "<h2>Each station</h2>"
    for s in plan.stations:
        sub = station_product(product, [e.task for e in s.plan.schedule], line.layout(s.layout))
        title = (
            f"Station {s.station} ({s.layout}): {s.makespan} of {plan.cycle_time} steps, "
            f"cost {fmt_num(s.cost)}"
        )
        body += f"<h3>{esc(title)}</h3>"
        body += figure(functools.partial(_gantt, sub, s.plan, title), title)
    return f"Line plan — {product.name}", body


def _gantt(product: Product, plan: Plan, title: str, path: Path) -> None:
    gantt_chart(product, plan, path, title)
