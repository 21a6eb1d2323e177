"""The commands on a product file: ``validate``, ``solve`` (exact, from a state, under
failures) and ``simulate``."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from hrcd.basics.files import write_atomic
from hrcd.basics.limits import (
    MAX_SECONDS,
    MAX_SEED,
)
from hrcd.basics.numbers import fmt_num
from hrcd.cli.app import (
    FailScale,
    ProductArg,
    UserError,
    app,
    console,
    err_console,
)
from hrcd.planning.midstate import load_state
from hrcd.planning.plan import names_agents
from hrcd.planning.solve import solve as solve_product
from hrcd.product import Product, load_product, scale_failures
from hrcd.report.text import print_plan, product_table, rows_table, team_table
from hrcd.runs import RunDir


@app.command()
def validate(product: ProductArg) -> None:
    """Check a product file and print a summary table."""
    p = load_product(product)
    console.print(product_table(p))
    if p.line is not None:
        from hrcd.report.line import layouts_table, who_can_table

        console.print(layouts_table(p))
        console.print(who_can_table(p))
        line = p.line
        cycle = "free" if line.cycle_time is None else str(line.cycle_time)
        console.print(
            f"{product}: valid line ({p.mode} mode, {len(p.tasks)} tasks; "
            f"{len(line.layouts)} layout(s), at most {line.stations} stations, cycle time "
            f"{cycle}; time_cost {fmt_num(p.time_cost)} per step of {fmt_num(p.step_seconds)} s)"
        )
        return
    if not names_agents(p):
        who = {r: sum(1 for t in p.tasks if r in t.roles) for r in ("human", "robot")}
        able = f"the human can do {who['human']}, the robot {who['robot']}"
    else:
        console.print(team_table(p))
        counts = [sum(p.spec_of(t, a) is not None for t in p.tasks) for a in p.team]
        able = f"a team of {len(p.team)}: " + ", ".join(
            f"{a.id} can do {c}" for a, c in zip(p.team, counts, strict=True)
        )
    console.print(
        f"{product}: valid ({p.mode} mode, {len(p.tasks)} tasks; {able}; time_cost "
        f"{fmt_num(p.time_cost)} per step of {fmt_num(p.step_seconds)} s)"
    )


@app.command()
def solve(
    product: ProductArg,
    json_out: Annotated[bool, typer.Option("--json", help="print the plan JSON")] = False,
    time_limit: Annotated[
        float | None,
        typer.Option("--time-limit", min=0.0, max=MAX_SECONDS, help="seconds; then best found"),
    ] = None,
    from_state: Annotated[
        Path | None,
        typer.Option("--from", help="a mid-disassembly state (JSON): plan the rest from it"),
    ] = None,
    expected: Annotated[
        bool, typer.Option("--expected", help="minimise E[J] under the robot's failures")
    ] = False,
    fail_scale: FailScale = 1.0,
    compare_teams: Annotated[
        bool,
        typer.Option(
            "--compare-teams",
            help="the optimum with 1, 2 ... humans and robots of the product's team (J, "
            "makespan, what each agent does)",
        ),
    ] = False,
    compare_layouts: Annotated[
        bool,
        typer.Option(
            "--compare-layouts",
            help="a line: the optimum with 0, 1, 2 ... robots owned (J, stations, cycle, "
            "where the robots go)",
        ),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="a line: write DIR/product.yaml and DIR/line_plan.json (hrcd report DIR)"
        ),
    ] = None,
) -> None:
    """Exact optimum with OR-Tools CP-SAT (proven optimal, or best found and its gap).

    With --from STATE.json: the optimal rest of a disassembly under way (no further
    failures assumed), J counted for the whole disassembly. With --expected: the minimum
    of the expected J over the robots' failures (exact dynamic programme up to about 12
    tasks, a failure-aware plan with a simulated E[J] above)."""
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit <= 1e6):
        raise UserError(f"--time-limit: expected seconds from 0 to 1e6, got {time_limit}")
    written = load_product(product)
    p = scale_failures(written, fail_scale)  # also checks the value
    if p.line is not None:
        given = {"--expected": expected, "--from": from_state is not None}
        given["--compare-teams"] = compare_teams
        refused = next((k for k, v in given.items() if v), None)
        if refused is not None:
            raise UserError(
                f"{product}: {refused} plans one station; a line's J is deterministic "
                "(plan one station's product for it)"
            )
        _solve_line(p, time_limit, json_out, compare_layouts, out, product)
        return
    if out is not None:
        raise UserError(f"{product}: --out writes a line's plan (no 'line' in the file)")
    if compare_layouts:
        raise UserError(f"{product}: --compare-layouts compares the layouts of a line (no 'line')")
    if compare_teams:
        if expected or from_state is not None:
            raise UserError("--compare-teams plans whole products: no --expected or --from")
        _compare_teams(p, time_limit, json_out)
        return
    if expected:
        if from_state is not None:
            raise UserError("--expected plans from the start; --from is not supported with it")
        from hrcd.report.failures import print_expected
        from hrcd.uncertain.expected import expected_optimum

        result = expected_optimum(written, fail_scale, time_limit=time_limit)
        if json_out:
            typer.echo(json.dumps(result.to_json(), indent=2))
        else:
            print_expected(console, result)
        return
    state = load_state(p, from_state) if from_state is not None else None
    plan = solve_product(p, time_limit=time_limit, state=state)
    if json_out:
        typer.echo(json.dumps(plan.to_json(), indent=2))
        return
    title = f"Optimal plan — {p.name}" if plan.optimal else p.name
    if state is not None:
        title = f"Rest of the plan from the state at step {state.time} — {p.name}"
    print_plan(console, p, plan, title=title)
    failing = [t.id for t in p.tasks if t.may_fail]
    if failing:
        who = "robots" if names_agents(p) else "robot"
        console.print(
            f"note: the {who} may fail on {len(failing)} task(s) ({', '.join(failing[:4])}"
            f"{', ...' if len(failing) > 4 else ''}); this plan assumes nothing fails. "
            f"The expected J under failures: hrcd solve {product} --expected",
            highlight=False,
        )


def _solve_line(
    p: Product,
    time_limit: float | None,
    json_out: bool,
    compare: bool,
    out: Path | None,
    source: Path,
) -> None:
    from hrcd.planning.line import LINE_PLAN_FILE
    from hrcd.planning.lines import no_line_words, robots_compared, solve_line
    from hrcd.report.line import print_line_plan, robot_rows

    if compare and out is not None:
        raise UserError("--out writes one line plan: not with --compare-layouts")
    if out is not None and out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: not a directory")
    if compare:
        rows = robots_compared(p, time_limit)
        if json_out:
            typer.echo(json.dumps([r.to_json() for r in rows], indent=2))
            return
        console.print(rows_table(f"What each robot buys — {p.name}", *robot_rows(rows)))
        return
    plan = solve_line(p, time_limit)
    if plan is None:
        raise UserError(no_line_words(p))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / "product.yaml", source.read_text(encoding="utf-8"))
        write_atomic(out / LINE_PLAN_FILE, json.dumps(plan.to_json(), indent=2) + "\n")
        err_console.print(f"wrote {out / LINE_PLAN_FILE} (hrcd report {out})")
    if json_out:
        typer.echo(json.dumps(plan.to_json(), indent=2))
        return
    print_line_plan(console, p, plan)


@app.command()
def simulate(
    product: ProductArg,
    strategies: Annotated[
        str,
        typer.Option(help="comma-separated: static, replan, optimal, and trained run directories"),
    ] = "static,replan,optimal",
    episodes: Annotated[int, typer.Option(min=1, max=10_000_000, help="failure draws")] = 10_000,
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="seed of the draws")] = 0,
    fail_scale: FailScale = 1.0,
    sweep: Annotated[
        str | None,
        typer.Option("--sweep-fail-scale", help="e.g. 0,1,2,4,6: E[J] against the scale"),
    ] = None,
    out: Annotated[Path | None, typer.Option(help="write simulation.json and figures here")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="print the simulation JSON")] = False,
) -> None:
    """Compare strategies on the same robot-failure draws (E[J] and its spread).

    Each strategy's E[J] with its 95 % CI, p50/p95, makespan and the share of episodes with
    a takeover; clairvoyant (each draw solved knowing its failures) is always added as the
    lower bound."""
    from hrcd.uncertain.simulate import BUILT_IN
    from hrcd.uncertain.simulate import simulate as run_simulation

    p = load_product(product)
    scales = _scales(sweep) if sweep is not None else [fail_scale]
    for k in scales:
        scale_failures(p, k)  # checks the value
    names = [x.strip() for x in strategies.split(",") if x.strip()]
    built = [x for x in names if x in BUILT_IN]
    runners = {}
    for x in names:
        if x in BUILT_IN:
            continue
        run = Path(x)
        if not RunDir(run).has_run():
            raise UserError(
                f"--strategies: '{x}' is neither {', '.join(BUILT_IN)} nor a run directory"
            )
        from hrcd.learn.strategy import policy_runners

        walk, retimed = policy_runners(run)
        name = run.name if run.name not in runners and run.name not in BUILT_IN else str(run)
        runners[name] = walk
        runners[f"{name} (retimed)"] = retimed
    plan = solve_product(p)
    results = []
    with _simulation_progress() as progress:
        for k in scales:
            results.append(
                run_simulation(
                    p,
                    built,
                    episodes=episodes,
                    seed=seed,
                    fail_scale=k,
                    runners=runners,
                    plan=plan,
                    progress=progress,
                )
            )
    if out is not None:
        _write_simulation(p, product, results, scales if sweep is not None else None, out)
    if json_out:
        docs = [r.to_json() for r in results]
        typer.echo(json.dumps(docs[0] if len(docs) == 1 else docs, indent=2))
        return
    from hrcd.report.failures import print_simulation

    for r in results:
        print_simulation(console, r)
    if out is not None:
        console.print(f"wrote {out}/simulation.json and its figures; hrcd report {out}")


def _scales(text: str) -> list[float]:
    try:
        scales = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UserError(
            f"--sweep-fail-scale: expected numbers such as 0,1,2,4, got '{text}'"
        ) from None
    if not scales:
        raise UserError("--sweep-fail-scale: no scale given")
    return scales


@contextmanager
def _simulation_progress() -> Iterator[Callable[[str, int, int], None] | None]:
    """A progress bar per strategy on a terminal; nothing otherwise."""
    if not err_console.is_terminal:
        yield None
        return
    from rich.progress import Progress, TaskID

    with Progress(console=err_console, transient=True) as prog:
        tasks: dict[str, TaskID] = {}

        def update(name: str, done: int, total: int) -> None:
            if name not in tasks:
                tasks[name] = prog.add_task(name, total=total)
            prog.update(tasks[name], completed=done, total=total)

        yield update


def _write_simulation(
    p: Product, source: Path, results: list[Any], scales: list[float] | None, out: Path
) -> None:
    from hrcd.basics.files import write_atomic
    from hrcd.planning.retime import manual_plan
    from hrcd.report.plots import fail_sweep, objective_histogram
    from hrcd.runs.rundir import write_json
    from hrcd.runs.simulation_dir import (
        SIMULATION_FIGURE,
        SIMULATION_FILE,
        SIMULATION_PRODUCT,
        SWEEP_FIGURE,
        SWEEP_FILE,
    )

    out.mkdir(parents=True, exist_ok=True)
    main = results[-1] if scales is None else max(results, key=lambda r: r.fail_scale)
    write_atomic(out / SIMULATION_PRODUCT, source.read_bytes())  # the report plans it again
    write_json(out / SIMULATION_FILE, main.to_json())
    objective_histogram(
        {k: v.objectives for k, v in main.strategies.items()},
        out / SIMULATION_FIGURE,
        title=f"{p.name}: J of {main.episodes:,} episodes, failures ×{fmt_num(main.fail_scale)}",
    )
    if scales is not None:
        means = {name: [r.strategies[name].mean for r in results] for name in main.strategies}
        manual = manual_plan(p).objective
        write_json(out / SWEEP_FILE, {"fail_scales": scales, "means": means, "manual": manual})
        fail_sweep(
            scales, means, manual, out / SWEEP_FIGURE, title=f"{p.name}: E[J] against failures"
        )


def _compare_teams(p: Product, time_limit: float | None, json_out: bool) -> None:

    from hrcd.planning.teamsizes import compare_teams

    rows = compare_teams(p, time_limit)
    if json_out:
        out = [
            {
                "team": r.label,
                "agents": list(r.agents),
                "plan": None if r.plan is None else r.plan.to_json(),
                **({"why": r.why} if r.why else {}),
            }
            for r in rows
        ]
        typer.echo(json.dumps(out, indent=2))
        return
    from hrcd.report.text import team_size_rows

    console.print(rows_table(f"Team sizes — {p.name}", *team_size_rows(p, rows)))
