"""Terminal tables: the product summary and the Fig. 10-style step table of a plan."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from hrcd.numbers import fmt_num
from hrcd.product import ROLES, Product
from hrcd.schedule import Plan

__all__ = [
    "plan_summary",
    "plan_table",
    "print_plan",
    "product_rows",
    "product_table",
    "product_title",
    "step_rows",
]


def product_rows(product: Product) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the product summary: one row per task."""
    precedence = "level" if product.mode == "layered" else "after"
    header = ["id", precedence, "screws", "human cost/steps", "robot cost/steps/fail", "who"]
    rows = []
    for t in product.tasks:
        prec = str(t.level + 1) if product.mode == "layered" else (", ".join(t.after) or "—")
        h, r = t.human, t.robot
        hs = f"{fmt_num(h.cost)} / {h.duration}" if h else "—"
        if h and (h.verify or h.verify_cost):
            hs += f" (verify +{fmt_num(h.verify_cost)} / +{h.verify})"
        rs = f"{fmt_num(r.cost)} / {r.duration} / {fmt_num(r.fail_prob)}" if r else "—"
        rows.append([t.id, prec, str(t.screws), hs, rs, " + ".join(t.roles)])
    return header, rows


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
    for col in ("step", "time (s)", "human", "robot"):
        table.add_column(col)
    for k, s, e, h, r in step_rows(product, plan):
        table.add_row(str(k), f"{fmt_num(s)}–{fmt_num(e)}", h, r)
    return table


def plan_summary(product: Product, plan: Plan) -> str:
    seconds = plan.makespan * product.step_seconds
    line = (
        f"J = {fmt_num(plan.objective)}  (total cost {fmt_num(plan.total_cost)} + "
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
