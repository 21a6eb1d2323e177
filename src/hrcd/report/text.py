"""Terminal tables: the product summary and the Fig. 10-style step table of a plan."""

from __future__ import annotations

from collections.abc import Sequence

from rich.console import Console
from rich.table import Table

from hrcd.basics.numbers import fmt_num
from hrcd.planning.plan import Plan, names_agents
from hrcd.planning.teamsizes import TeamRow
from hrcd.product import ROLES, Product, Task

__all__ = [
    "can_do",
    "plan_summary",
    "plan_table",
    "print_plan",
    "product_rows",
    "product_table",
    "product_title",
    "rows_table",
    "step_rows",
    "team_table",
]


def can_do(product: Product, task: Task) -> list[str]:
    """The agents of the team that can do ``task``, in team order."""
    return [a.id for a in product.team if product.spec_of(task, a) is not None]


def product_rows(product: Product) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the product summary: one row per task (with a team: its tool, zone
    and the agents that can do it)."""
    precedence = "level" if product.mode == "layered" else "after"
    header = ["id", precedence, "screws", "human cost/steps", "robot cost/steps/fail", "who"]
    if names_agents(product):
        header[-1:] = ["tool", "zone", "who can"]
    rows = []
    for t in product.tasks:
        prec = str(t.level + 1) if product.mode == "layered" else (", ".join(t.after) or "—")
        h, r = t.human, t.robot
        hs = f"{fmt_num(h.cost)} / {h.duration}" if h else "—"
        if h and (h.verify or h.verify_cost):
            hs += f" (verify +{fmt_num(h.verify_cost)} / +{h.verify})"
        rs = f"{fmt_num(r.cost)} / {r.duration} / {fmt_num(r.fail_prob)}" if r else "—"
        if not names_agents(product):
            rows.append([t.id, prec, str(t.screws), hs, rs, " + ".join(t.roles)])
            continue
        who = ", ".join(can_do(product, t))
        if t.by:
            who += " (own: " + ", ".join(a for a, _ in t.by) + ")"
        rows.append([t.id, prec, str(t.screws), hs, rs, t.tool or "—", t.zone or "—", who])
    return header, rows


def team_table(product: Product) -> Table:
    """The team: each agent's kind, end-effectors (the mounted one first) and tool change."""
    table = Table(title=f"Team of {len(product.team)}")
    for col in ("agent", "kind", "tools", "tool change (steps / cost)", "can do"):
        table.add_column(col)
    for a in product.team:
        tools = ", ".join(
            f"{x} (mounted)" if x == a.start_tool else x
            for x in sorted(a.tools, key=lambda x: x != a.start_tool)
        )
        change = f"{a.tool_change} / {fmt_num(a.tool_change_cost)}" if len(a.tools) > 1 else "—"
        able = sum(product.spec_of(t, a) is not None for t in product.tasks)
        table.add_row(a.id, a.kind, tools or "—", change, f"{able} tasks")
    return table


def rows_table(title: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> Table:
    """A titled table of (header, rows) as the ``*_rows`` functions give them."""
    table = Table(title=title)
    for col in header:
        table.add_column(col)
    for row in rows:
        table.add_row(*row)
    return table


def product_title(product: Product) -> str:
    layers = "levels" if product.mode == "layered" else "DAG layers"
    return f"{product.name} — {len(product.tasks)} tasks, {product.n_levels} {layers}"


def product_table(product: Product) -> Table:
    table = Table(title=product_title(product))
    header, rows = product_rows(product)
    for col in header:
        table.add_column(col)
    for row in rows:
        table.add_row(*row)
    return table


def team_step_rows(product: Product, plan: Plan) -> list[list[str]]:
    """Rows of a team plan: step, time, then one cell per agent (its task, and a change of
    end-effector before it)."""
    changes = {(c.agent, c.end): c.tool for c in plan.tool_changes or ()}
    starts = sorted({e.start for e in plan.schedule})
    rows = []
    for k, s in enumerate(starts, 1):
        at = {e.who: e for e in plan.schedule if e.start == s}
        end = max(e.end for e in at.values())
        cells = []
        for a in product.team:
            e = at.get(a.id)
            cell = "" if e is None else product.task(e.task).name
            if e is not None and (a.id, e.start) in changes:
                cell = f"[{changes[a.id, e.start]}] " + cell
            cells.append(cell)
        span = f"{fmt_num(s * product.step_seconds)}–{fmt_num(end * product.step_seconds)}"
        rows.append([str(k), span, *cells])
    return rows


def step_rows(product: Product, plan: Plan) -> list[tuple[int, float, float, str, str]]:
    """(step, start s, end s, human task, robot task): one row per distinct start time."""
    starts = sorted({e.start for e in plan.schedule})
    rows = []
    for k, s in enumerate(starts, 1):
        at = {e.role: e for e in plan.schedule if e.start == s}
        end = max(e.end for e in at.values())
        cells = [product.task(at[r].task).name if r in at else "" for r in ROLES]
        rows.append((k, s * product.step_seconds, end * product.step_seconds, cells[0], cells[1]))
    return rows


def plan_table(product: Product, plan: Plan, title: str = "Plan") -> Table:
    table = Table(title=title)
    if plan.tool_changes is not None:  # a team plan: one column per agent
        for col in ("step", "time (s)", *(a.id for a in product.team)):
            table.add_column(col)
        for row in team_step_rows(product, plan):
            table.add_row(*row)
        return table
    for col in ("step", "time (s)", "human", "robot"):
        table.add_column(col)
    for k, s, e, h, r in step_rows(product, plan):
        table.add_row(str(k), f"{fmt_num(s)}–{fmt_num(e)}", h, r)
    return table


def plan_summary(product: Product, plan: Plan) -> str:
    seconds = plan.makespan * product.step_seconds
    changes = ""
    if plan.tool_changes:
        changes = f", {len(plan.tool_changes)} tool change(s) in it"
    line = (
        f"J = {fmt_num(plan.objective)}  (total cost {fmt_num(plan.total_cost)}{changes} + "
        f"{fmt_num(product.time_cost)} × makespan {plan.makespan} steps = {fmt_num(seconds)} s)"
    )
    if plan.optimal:
        line += "  — proven optimal"
    elif plan.bound is not None and plan.gap is not None:  # the solver ran out of time
        line += f"  — not proven optimal, bound {fmt_num(plan.bound)}, gap {plan.gap:.2%}"
    return line


def print_plan(console: Console, product: Product, plan: Plan, title: str = "Plan") -> None:
    console.print(plan_table(product, plan, title))
    console.print(plan_summary(product, plan))


def team_size_rows(product: Product, rows: Sequence[TeamRow]) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the team sizes comparison (``hrcd solve --compare-teams``)."""
    header = ["team", "agents", "J", "makespan (s)", "tasks each", "proven"]
    out = []
    for r in rows:
        if r.plan is None:
            out.append([r.label, ", ".join(r.agents), "—", "—", r.why, ""])
            continue
        each = ", ".join(f"{a}: {sum(e.who == a for e in r.plan.schedule)}" for a in r.agents)
        out.append(
            [
                r.label,
                ", ".join(r.agents),
                fmt_num(r.plan.objective),
                fmt_num(r.plan.makespan * product.step_seconds),
                each,
                "yes" if r.plan.optimal else f"gap {r.plan.gap or 0:.1%}",
            ]
        )
    return header, out
