"""The ``demo`` command: the whole pipeline on the shipped paper module."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.text import Text

from hrcd.basics.limits import (
    MAX_SECONDS,
    PLAN_SAMPLES,
)
from hrcd.basics.numbers import fmt_num
from hrcd.cli.app import (
    PAPER_MODULE,
    UserError,
    app,
    console,
    gap_line,
    print_manual,
    print_result,
)
from hrcd.planning.plan import Plan
from hrcd.planning.solve import solve as solve_product
from hrcd.product import Product, load_product
from hrcd.report.text import print_plan, product_table


@app.command()
def demo(
    product: Annotated[Path, typer.Option(help="product file")] = PAPER_MODULE,
    out: Annotated[Path, typer.Option(help="run directory of the QMIX training")] = Path(
        "hrcd-demo"
    ),
    seconds: Annotated[
        float, typer.Option(min=0.0, max=MAX_SECONDS, help="training budget (wall seconds)")
    ] = 180,
    train_qmix: Annotated[bool, typer.Option("--train/--no-train", help="train QMIX-HRC")] = True,
) -> None:
    """The pipeline on the shipped paper module: validate, solve, search, train QMIX, plan."""
    if not product.exists():
        raise UserError(f"{product}: not found (the demo runs from a checkout of hrcd)")
    p = load_product(product)
    console.rule(Text(f"hrcd demo — {p.name}", style="bold"))
    console.print(product_table(p))
    plan = solve_product(p)
    print_plan(console, p, plan, title="Exact optimum (CP-SAT)")
    print_manual(p, [("HRC optimum", plan)])
    from hrcd.env import env_optimum

    best = env_optimum(p)
    console.print(
        f"grid world (deterministic): best episode return {fmt_num(best.best_return)} "
        f"(= −J* − walking; −J* = {fmt_num(-plan.objective)}), exact search in "
        f"{best.seconds:.2f} s over {best.expanded} states"
    )
    if any(t.may_fail for t in p.tasks):
        from hrcd.report.failures import print_simulation
        from hrcd.uncertain.simulate import simulate as run_simulation

        console.rule(Text("Under robot failures (every fail_prob × 4)", style="bold"))
        sim = run_simulation(p, episodes=20_000, fail_scale=4.0, plan=plan)
        print_simulation(console, sim)
        console.print(
            "static: the plan above as planned, a faulty rest to the human first; replan: "
            "CP-SAT from the state after each failure; optimal: the exact expected-cost "
            "policy; clairvoyant: each draw solved knowing its failures (a lower bound). "
            f"More: hrcd simulate {product} --help",
            highlight=False,
        )
    _demo_generalist(p, plan)
    _demo_team(product.parent / "ms372p5s_team.yaml", plan)
    if not train_qmix:
        _demo_desk(p, plan, out)
        return
    from hrcd.learn.training import run_training

    console.rule(Text("QMIX-HRC training", style="bold"))
    result = run_training(
        p, product, out, algo="qmix", seed=0, seconds=seconds, console=console, overwrite=True
    )
    last = result.metrics[-1] if result.metrics else None
    if last is not None:
        console.print(
            f"{int(last['episode'])} episodes, {int(last['env_steps'])} env steps, "
            f"{last['wall_seconds']:.0f} s"
        )
    if result.plan is not None:
        print_plan(console, p, result.plan, title="Learned plan (QMIX-HRC, greedy, retimed)")
    print_result(result, out)
    if result.converged_episode is not None:
        console.print(
            f"the greedy plan reached J* at episode {result.converged_episode} and stayed there"
        )
    if result.plan is not None:
        print_manual(p, [("HRC optimum", plan), ("learned (QMIX-HRC)", result.plan)])
    console.print(f"run directory (config, metrics.csv, checkpoint, plan.json, curve.png): {out}")
    from hrcd.report.html import write_report

    console.print(f"report: {write_report(out)}")
    _demo_desk(p, plan, out)


def _demo_desk(p: Product, optimum: Plan, out: Path) -> None:
    """The product as the engineer's spreadsheet, and its precedence graph with the plan."""
    from hrcd.report.graph import precedence_graph
    from hrcd.sheets import write_table

    console.rule(Text("For the engineer's desk", style="bold"))
    out.mkdir(parents=True, exist_ok=True)
    sheet, picture = out / "tasks.xlsx", out / "graph.svg"
    write_table(p, sheet)
    precedence_graph(p, picture, optimum)
    console.print(
        f"{sheet}: the product as a workbook (hrcd import {sheet} --out PRODUCT.yaml reads "
        f"it back); {picture}: the precedence graph coloured by the optimum (hrcd graph)",
        highlight=False,
    )


def _demo_generalist(p: Product, optimum: Plan) -> None:
    """The shipped generalist planning the product zero-shot (it never trained on it)."""
    from hrcd.learn.policy import generalist_path, load_policy_file

    console.rule(
        Text("The pretrained generalist, zero-shot (no training on this product)", style="bold")
    )
    policy = load_policy_file(generalist_path())
    _, rollout = policy.plan(p, PLAN_SAMPLES)
    if rollout.plan is None:
        console.print(
            f"none of its {PLAN_SAMPLES} rollouts finishes {p.name} "
            f"(J* = {fmt_num(optimum.objective)}): "
            "the generalist does not plan every product yet (docs/generalization.md)"
        )
        return
    title = f"Planned zero-shot by the generalist (best of {PLAN_SAMPLES} rollouts)"
    print_plan(console, p, rollout.plan, title=title)
    console.print(gap_line(rollout.plan, optimum.objective))


def _demo_team(path: Path, pair: Plan) -> None:
    """The same module in a cell of an operator and two robots, planned exactly."""
    if not path.exists():
        return
    team = load_product(path)
    console.rule(Text("A cell of three: an operator, a nutrunner arm, a gripper arm", style="bold"))
    plan = solve_product(team)
    print_plan(console, team, plan, title=f"Exact optimum with the team — {path.name}")
    console.print(
        f"J* with the team {fmt_num(plan.objective)} against the pair's "
        f"{fmt_num(pair.objective)}; J for every team size: hrcd solve {path} --compare-teams",
        highlight=False,
    )
    from hrcd.uncertain.expected import expected_optimum

    result = expected_optimum(team)
    console.print(
        f"under the robots' failures: E[J]* = {result.expected_objective:.2f} (exact, "
        f"{result.states:,} states), the plan above run as planned "
        f"{result.static_expected:.2f}; simulated: hrcd simulate {path}",
        highlight=False,
    )
    from hrcd.learn.policy import generalist_path, load_policy_file

    # the generalist across teams never trained on this product, nor on this exact team
    _, rollout = load_policy_file(generalist_path(team=True)).plan(team, PLAN_SAMPLES)
    shown = "does not finish" if rollout.plan is None else gap_line(rollout.plan, plan.objective)
    console.print(
        f"the pretrained team generalist, zero-shot (best of {PLAN_SAMPLES} rollouts): "
        f"{shown}; hrcd plan --generalist --product {path}",
        highlight=False,
    )
