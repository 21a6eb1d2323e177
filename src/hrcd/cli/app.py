"""The command line's application object and what its commands share: the consoles, the
argument types, the one-line error, and the printing of plans and results."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn

import typer
from rich.console import Console

from hrcd.basics.numbers import fmt_num
from hrcd.env.replay import stall_report
from hrcd.planning.plan import Plan, at_optimum, gap
from hrcd.product import Product, load_product
from hrcd.product.yaml12 import printable
from hrcd.report.manual import manual_vs_hrc

if TYPE_CHECKING:  # the learner imports torch: only the commands that train load it
    from hrcd.learn.loop import TrainResult

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Plan human-robot collaborative disassembly of EV batteries.",
)

# no markup: names, ids and paths from the user print as they are ('[/x]' would not parse)
console = Console(markup=False)

err_console = Console(stderr=True, markup=False)

PAPER_MODULE = Path(__file__).resolve().parents[3] / "examples" / "ms372p5s_module.yaml"

ProductArg = Annotated[Path, typer.Argument(help="product file (YAML; docs/products.md)")]

SettingsOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="FIELD=VALUE of hrcd.learn.TrainConfig (repeatable)"),
]

RecipeOpt = Annotated[
    str,
    typer.Option(
        help="a named setting: pure-rl (the default), thorough (pure RL, 1.5 × the "
        "episodes and ε schedule, plans read from 16 rollouts), large (thorough with twice "
        "the step limit and a charged time-out, for 20-task products) or demonstrations "
        "(learns from the solver's optimal plan, not pure RL); --set overrides its fields",
    ),
]


def finite_scale(value: float | None) -> float | None:
    """A failure scale as typed: finite and at least 0 (click's ranges let nan through)."""
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise typer.BadParameter(f"expected a finite number >= 0, got {value}")
    return value


FailScale = Annotated[
    float,
    typer.Option(
        "--fail-scale", callback=finite_scale, help="multiply every fail_prob (capped at 0.99)"
    ),
]


class UserError(Exception):
    """A problem with what the user asked for; printed as one line, exit status 2."""


def print_result(result: TrainResult, run_dir: Path) -> None:
    """The result's gap (the best evaluated policy's plan), and the last policy's where it
    is worse; why a rollout stalls where none finished."""
    line = gap_line(result.plan, result.optimum)
    if result.plan is not None:
        line += f" (the policy of episode {result.best_episode})"
    console.print(line)
    if result.plan is None and result.rollout is not None and result.setup is not None:
        product = load_product(run_dir / "product.yaml")
        why = stall_report(product, result.rollout.actions, result.setup.step_limit)
        console.print(f"why: {why}", highlight=False)
    best, last = result.plan, result.last_plan
    if best is not None and (last is None or not at_optimum(last.objective, best.objective)):
        words = "its rollout does not finish" if last is None else gap_line(last, result.optimum)
        console.print(
            f"the last policy is worse: {words} (hrcd plan {run_dir} --last)", highlight=False
        )


def gap_line(learned: Plan | None, optimum: float) -> str:
    if learned is None:
        return f"no finished greedy plan; J* = {fmt_num(optimum)}"
    g = gap(learned.objective, optimum)
    return f"plan J = {fmt_num(learned.objective)}, J* = {fmt_num(optimum)}, gap {g:.2%}"


def print_manual(p: Product, plans: list[tuple[str, Plan]]) -> None:
    """The Table 8 analogue in the terminal: manual-only vs the given plans."""
    from rich.table import Table

    header, rows = manual_vs_hrc(p, plans)
    table = Table(title="Manual-only vs human-robot collaboration (Table 8 analogue)")
    for col in header:
        table.add_column(col)
    for row in rows:
        table.add_row(*row)
    console.print(table)


def fail(message: str) -> NoReturn:
    """One line on stderr and exit status 2: how every bad input ends."""
    # a control character from the input (a name with a newline) must not break the one line
    err_console.print(f"hrcd: error: {printable(message)}", highlight=False, soft_wrap=True)
    sys.exit(2)
