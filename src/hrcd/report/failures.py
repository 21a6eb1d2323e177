"""Terminal output of the expected-cost optimum and of a simulation."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table
from rich.text import Text

from hrcd.basics.numbers import fmt_num
from hrcd.report.text import rows_table
from hrcd.uncertain.expected import ExpectedResult
from hrcd.uncertain.simulate import Simulation

__all__ = ["print_expected", "print_simulation", "simulation_rows"]


def print_expected(console: Console, r: ExpectedResult) -> None:
    how = (
        f"exact: dynamic programme over {r.states:,} states"
        if r.method == "dp"
        else f"a-priori plan, simulated: ± {fmt_num(round(r.ci95 or 0, 2))} (95 % CI)"
    )
    console.print(
        Text.assemble((r.product, "bold"), f" — robot failures × {fmt_num(r.fail_scale)}")
    )
    label = "E[J]*" if r.method == "dp" else "E[J] of the failure-aware plan"
    console.print(f"{label} = {r.expected_objective:.2f}  ({how})", highlight=False)
    rests = "the human" if list(r.first_decisions) == ["human", "robot"] else "a free human"
    saves = r.static_expected - r.expected_objective
    share = saves / r.static_expected if r.static_expected else 0.0
    console.print(
        f"J* = {fmt_num(r.deterministic_objective)} if nothing fails; the deterministic plan "
        f"run as planned (faulty rests to {rests} first): E[J] = {r.static_expected:.2f}; "
        f"adapting saves {saves:.2f} ({100 * share:.2f} %)",
        highlight=False,
    )
    first = ", ".join(
        f"the {role} {'starts ' + task if task else 'waits'}"
        for role, task in r.first_decisions.items()
    )
    console.print(f"first decisions: {first}", highlight=False)
    if not r.departures:
        console.print(
            "when nothing fails the policy does exactly what the deterministic plan does",
            highlight=False,
        )
    else:
        table = Table(title="Where the policy departs from the deterministic plan (no failures)")
        for col in ("task", "plan", "policy"):
            table.add_column(col)
        for d in r.departures:
            table.add_row(
                d.task,
                f"{d.plan.who} at {d.plan.start}",
                f"{d.policy.who} at {d.policy.start}",
            )
        console.print(table)
    if r.note:
        console.print(f"note: {r.note}", highlight=False)


def simulation_rows(sim: Simulation) -> tuple[list[str], list[list[str]]]:
    header = ["strategy", "E[J]", "± 95 %", "p50", "p95", "makespan", "takeover share"]
    stalls = any(s.finished_share < 1 for s in sim.strategies.values())
    if stalls:
        header.append("finished")
    rows = []
    for name, s in sim.strategies.items():
        row = [
            name,
            f"{s.mean:.2f}",
            f"{s.ci95:.2f}",
            fmt_num(round(s.p50, 2)),
            fmt_num(round(s.p95, 2)),
            f"{s.makespan_mean:.2f}",
            f"{100 * s.takeover_share:.1f} %",
        ]
        if stalls:
            row.append(f"{100 * s.finished_share:.1f} %")
        rows.append(row)
    return header, rows


def print_simulation(console: Console, sim: Simulation) -> None:
    header, rows = simulation_rows(sim)
    title = (
        f"{sim.product} — {sim.episodes:,} episodes, failures × {fmt_num(sim.fail_scale)}, "
        f"seed {sim.seed} (common draws)"
    )
    console.print(rows_table(title, header, rows))
    extra = f"J* = {fmt_num(sim.deterministic_objective)} if nothing fails"
    if sim.expected_optimum is not None:
        extra += f"; E[J]* = {sim.expected_optimum:.2f} (exact)"
    console.print(extra, highlight=False)
    for note in sim.notes:
        console.print(f"note: {note}", highlight=False)
