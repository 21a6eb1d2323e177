"""The ``hrcd`` command line: a thin layer over the Python API.

Bad input never ends in a traceback: domain errors print one line on stderr and exit 2.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, NoReturn

import numpy as np
import typer
import yaml
from rich.console import Console

from hrcd.algorithms import ALGOS
from hrcd.env.replay import stall_report
from hrcd.files import atomic_path, write_atomic
from hrcd.generate import generate as generate_product
from hrcd.limits import (
    MAX_EPISODES,
    MAX_JOBS,
    MAX_SAMPLES,
    MAX_SECONDS,
    MAX_SEED,
    MAX_SEEDS,
    TooLargeError,
)
from hrcd.midstate import StateError, load_state
from hrcd.numbers import fmt_num
from hrcd.product import MAX_TASKS, Product, ProductError, load_product, scale_failures
from hrcd.recipes import DEFAULT_RECIPE
from hrcd.report.html import ReportError
from hrcd.report.manual import manual_vs_hrc
from hrcd.report.text import print_plan, product_table
from hrcd.runs import RunDir, RunError
from hrcd.schedule import Plan, ScheduleError, at_optimum, gap
from hrcd.solver import SolverError
from hrcd.solver import solve as solve_product
from hrcd.station.errors import StationError

if TYPE_CHECKING:  # the learner imports torch: only the commands that train load it
    from hrcd.learn.loop import TrainResult

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Plan human-robot collaborative disassembly of EV batteries.",
)
console = Console()
err_console = Console(stderr=True)

PAPER_MODULE = Path(__file__).resolve().parents[2] / "examples" / "ms372p5s_module.yaml"

ProductArg = Annotated[Path, typer.Argument(help="product file (YAML; see the README)")]


def _scale(value: float | None) -> float | None:
    """A failure scale as typed: finite and at least 0 (click's ranges let nan through)."""
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise typer.BadParameter(f"expected a finite number >= 0, got {value}")
    return value


FailScale = Annotated[
    float,
    typer.Option("--fail-scale", callback=_scale, help="multiply every fail_prob (capped at 0.99)"),
]


class UserError(Exception):
    """A problem with what the user asked for; printed as one line, exit status 2."""


@app.command()
def validate(product: ProductArg) -> None:
    """Check a product file and print a summary table."""
    p = load_product(product)
    console.print(product_table(p))
    who = {r: sum(1 for t in p.tasks if r in t.roles) for r in ("human", "robot")}
    console.print(
        f"{product}: valid ({p.mode} mode, {len(p.tasks)} tasks; the human can do {who['human']}, "
        f"the robot {who['robot']}; time_cost {fmt_num(p.time_cost)} per step of "
        f"{fmt_num(p.step_seconds)} s)"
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
) -> None:
    """Exact optimum with OR-Tools CP-SAT (proven optimal, or best found and its gap).

    With --from STATE.json: the optimal rest of a disassembly under way (no further
    failures assumed), J counted for the whole disassembly. With --expected: the minimum
    of the expected J over the robot's failures (exact dynamic programme up to about 12
    tasks, a failure-aware plan with a simulated E[J] above)."""
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit <= 1e6):
        raise UserError(f"--time-limit: expected seconds from 0 to 1e6, got {time_limit}")
    written = load_product(product)
    p = scale_failures(written, fail_scale)  # also checks the value
    if expected:
        if from_state is not None:
            raise UserError("--expected plans from the start; --from is not supported with it")
        from hrcd.report.uncertain import print_expected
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
        console.print(
            f"note: the robot may fail on {len(failing)} task(s) ({', '.join(failing[:4])}"
            f"{', ...' if len(failing) > 4 else ''}); this plan assumes nothing fails. "
            f"The expected J under failures: hrcd solve {product} --expected",
            highlight=False,
        )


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
        from hrcd.learn.uncertain import policy_runners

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
        _write_simulation(p, results, scales if sweep is not None else None, out)
    if json_out:
        docs = [r.to_json() for r in results]
        typer.echo(json.dumps(docs[0] if len(docs) == 1 else docs, indent=2))
        return
    from hrcd.report.uncertain import print_simulation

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
    p: Product, results: list[Any], scales: list[float] | None, out: Path
) -> None:
    from hrcd.report.plots import fail_sweep, objective_histogram
    from hrcd.runs.rundir import write_json
    from hrcd.runs.simulation import SIMULATION_FIGURE, SIMULATION_FILE, SWEEP_FIGURE, SWEEP_FILE
    from hrcd.schedule import manual_plan

    out.mkdir(parents=True, exist_ok=True)
    main = results[-1] if scales is None else max(results, key=lambda r: r.fail_scale)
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


@app.command()
def station(
    product: Annotated[Path | None, typer.Argument(help="product file (YAML)")] = None,
    db: Annotated[
        Path | None, typer.Option(help="SQLite file (default PRODUCT.station.db)")
    ] = None,
    host: Annotated[str, typer.Option(help="address to listen on")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=0, max=65535, help="port")] = 8000,
    token_file: Annotated[
        Path | None, typer.Option(help="the token: read if it exists, else written (0600)")
    ] = None,
    replay: Annotated[
        Path | None, typer.Option(help="print a station file's event log and its J, and stop")
    ] = None,
) -> None:
    """Serve a live disassembly: operator page, robot/PLC API, replanning, SQLite ledger.

    The operator page is at /, the JSON API for the robot or PLC under /api (OpenAPI at
    /docs); the rest is re-planned after every event, and every event is kept in SQLite."""
    _needs_station_extra()
    from hrcd.station.ledger import Ledger

    if replay is not None:
        if not replay.exists():
            raise UserError(f"--replay: {replay}: no such station file")
        from hrcd.station.replay import print_replay

        print_replay(console, Ledger(replay))
        return
    if product is None:
        raise UserError("give a PRODUCT file (or --replay DB)")
    import uvicorn

    from hrcd.station.app import create_app
    from hrcd.station.service import Service
    from hrcd.station.token import load_or_create_token

    p = load_product(product)
    db_path = db or product.with_suffix(".station.db")
    token_path = token_file or db_path.with_name(db_path.name + ".token")
    token = load_or_create_token(token_path)
    _check_port(host, port)
    from hrcd.files import LockedError, hold_lock

    try:
        with hold_lock(db_path.with_name(db_path.name + ".lock")):
            service = Service(p, db_path)
            url = f"http://{host}:{port}/"
            console.print(
                f"hrcd station — {p.name}: {url} (operator page; API docs {url}docs)\n"
                f"token: {token_path}   station file: {db_path} (pack {service.pack}, "
                f"{service.version} events so far)",
                highlight=False,
            )
            uvicorn.run(create_app(service, token), host=host, port=port, log_level="warning")
    except LockedError as exc:
        raise UserError(f"{db_path}: served by another station (process {exc.owner})") from None


@app.command(name="robot-sim")
def robot_sim(
    url: Annotated[str, typer.Argument(help="the station, e.g. http://127.0.0.1:8000")],
    token_file: Annotated[Path, typer.Option(help="the station's token file")],
    seconds_per_step: Annotated[
        float, typer.Option(min=0.0, max=3600.0, help="real seconds per step (0: flat out)")
    ] = 0.0,
    seed: Annotated[
        int, typer.Option(min=0, max=MAX_SEED, help="seed of the robot's failure draws")
    ] = 0,
    human_sim: Annotated[
        bool, typer.Option("--human-sim", help="simulate the operator too")
    ] = False,
    fail_scale: FailScale = 1.0,
    packs: Annotated[
        int, typer.Option(min=1, max=100_000, help="packs to work, one after another")
    ] = 1,
) -> None:
    """Work a station's plan as the simulated robot (and operator) through its API.

    The robot (and the operator with --human-sim) follow /api/next with the product's
    durations and failure model."""
    _needs_station_extra()
    from hrcd.station.sim import SimError, run_sim
    from hrcd.station.token import read_token

    try:
        r = run_sim(
            url,
            read_token(token_file),
            human=human_sim,
            seconds_per_step=seconds_per_step,
            seed=seed,
            fail_scale=fail_scale,
            packs=packs,
        )
    except SimError as exc:
        raise UserError(str(exc)) from None
    console.print(
        f"finished at step {r.time}: J = {r.objective:.2f}; {r.events} events, "
        f"{r.failures} robot failure(s)",
        highlight=False,
    )


def _needs_station_extra() -> None:
    if importlib.util.find_spec("fastapi") is None or importlib.util.find_spec("httpx") is None:
        raise UserError("the station needs its extra: pip install -e '.[station]'")


def _check_port(host: str, port: int) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise UserError(
                f"--host {host} --port {port}: cannot listen there ({exc.strerror})"
            ) from None


@app.command()
def generate(
    n_tasks: Annotated[int, typer.Argument(min=1, max=MAX_TASKS, help="number of tasks")],
    mode: Annotated[str, typer.Option(help="layered or dag")] = "layered",
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="random seed")] = 0,
    fail_prob: Annotated[float, typer.Option(min=0.0, max=0.99, help="robot per-screw")] = 0.0,
    out: Annotated[Path | None, typer.Option(help="write the YAML here")] = None,
) -> None:
    """Write a seeded random product file (for tests, benchmarks, training)."""
    if mode not in ("layered", "dag"):
        raise UserError(f"--mode: expected 'layered' or 'dag', got '{mode}'")
    m: Literal["layered", "dag"] = "layered" if mode == "layered" else "dag"
    p = generate_product(n_tasks, m, seed, fail_prob=fail_prob)
    text = yaml.safe_dump(p.to_dict(), sort_keys=False)
    if out is None:
        typer.echo(text, nl=False)
    else:
        write_atomic(out, text)
        err_console.print(f"wrote {out}")


@app.command()
def render(
    product: ProductArg,
    out: Annotated[Path | None, typer.Option(help="write a PNG picture here")] = None,
) -> None:
    """Show the grid world of a product: text, or a labelled PNG with --out."""
    from hrcd.env import Core
    from hrcd.env.render import render_ansi, save_figure

    p = load_product(product)
    core = Core(p, 1, deterministic=True)
    core.reset(np.array([0]), [np.random.default_rng(0)])
    if out is None:
        typer.echo(render_ansi(core))
        return
    if out.suffix.lower() != ".png":
        raise UserError(f"--out {out}: the picture is written as PNG (name it .png)")
    with atomic_path(out) as tmp:
        save_figure(core, str(tmp))
    err_console.print(f"wrote {out}")


@app.command()
def train(
    product: Annotated[Path | None, typer.Argument(help="product file (YAML)")] = None,
    algo: Annotated[str, typer.Option(help="qmix, vdn, iql or dqn")] = "qmix",
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="random seed")] = 0,
    out: Annotated[Path | None, typer.Option(help="run directory")] = None,
    episodes: Annotated[
        int | None, typer.Option(min=1, max=MAX_EPISODES, help="episode budget")
    ] = None,
    seconds: Annotated[
        float | None, typer.Option(min=0.0, max=MAX_SECONDS, help="wall-clock budget")
    ] = None,
    device: Annotated[str, typer.Option(help="cpu, or cuda when present")] = "cpu",
    checkpoint_interval: Annotated[
        int, typer.Option(min=1, max=MAX_EPISODES, help="episodes")
    ] = 200,
    resume: Annotated[Path | None, typer.Option(help="continue the run in this dir")] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="replace a run already in --out")
    ] = False,
    tensorboard: Annotated[bool, typer.Option(help="log scalars to DIR/tb")] = False,
    settings: Annotated[
        list[str] | None,
        typer.Option("--set", help="FIELD=VALUE of hrcd.learn.TrainConfig (repeatable)"),
    ] = None,
    recipe: Annotated[
        str,
        typer.Option(
            help="a named setting: pure-rl (the default) or demonstrations (learns from "
            "the solver's optimal plan, not pure RL); --set overrides its fields",
        ),
    ] = DEFAULT_RECIPE,
    fail_scale: Annotated[
        float | None,
        typer.Option(
            "--fail-scale",
            callback=_scale,
            help="train with the robot's failures on, every fail_prob × K (default: twice "
            "the budget and ε schedule of a run without failures)",
        ),
    ] = None,
    products: Annotated[
        str | None,
        typer.Option(
            "--products",
            help="train one policy on many products: a directory of product files, or a "
            "generator range such as tasks=9-12,modes=dag+layered,count=32 (see the README)",
        ),
    ] = None,
    held_out: Annotated[
        str | None,
        typer.Option(
            "--held-out",
            help="with --products: the products it is evaluated on zero-shot (default: ten "
            "of the pool's generator range that the pool does not hold)",
        ),
    ] = None,
    init: Annotated[
        Path | None,
        typer.Option(
            "--init",
            help="start from this policy's weights (a run directory or a policy.pt; "
            "'generalist' for the shipped one) instead of random ones",
        ),
    ] = None,
) -> None:
    """Train in the grid world; DIR gets config, metrics.csv, checkpoint, plan.json, curve.png."""
    from hrcd.learn.training import resume_training, run_training

    if products is not None:
        if product is not None or resume is not None or init is not None:
            raise UserError("--products trains on many products: give no PRODUCT, --resume, --init")
        if recipe != DEFAULT_RECIPE:
            raise UserError("--recipe is for a run on one product (--products has its own)")
        _train_many(products, held_out, algo, seed, out, episodes, seconds, settings, overwrite)
        return
    if held_out is not None:
        raise UserError("--held-out goes with --products")
    if resume is not None:
        if settings or recipe != DEFAULT_RECIPE:
            raise UserError("--resume continues a run as it was set up: give no --set or --recipe")
        result = resume_training(resume, console=console)
        p = load_product(resume / "product.yaml")
        if result.plan is not None:
            print_plan(console, p, result.plan, title=f"Learned plan ({result.config.algo})")
        _print_result(result, resume)
        return
    if product is None:
        raise UserError("give a PRODUCT file (or --resume DIR)")
    if tensorboard and importlib.util.find_spec("tensorboard") is None:
        raise UserError("--tensorboard needs the extra: pip install -e '.[tensorboard]'")
    if algo not in ALGOS:
        raise UserError(f"--algo: expected one of {', '.join(ALGOS)}, got '{algo}'")
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise UserError("--device cuda: no CUDA device is available here")
    from hrcd.learn.config import parse_overrides
    from hrcd.learn.policy import load_policy_file, policy_path
    from hrcd.learn.training import failure_product, run_config

    try:
        overrides = parse_overrides(settings or [])
    except ValueError as exc:
        raise UserError(f"--set {exc}") from None
    for key, value in (
        ("algo", algo),
        ("seed", seed),
        ("episodes", episodes),
        ("seconds", seconds),
        ("device", device),
        ("checkpoint_interval", checkpoint_interval),
        ("tensorboard", tensorboard),
    ):
        overrides.setdefault(key, value)
    start = policy_path(init) if init is not None else None
    policy = load_policy_file(start) if start is not None else None
    # checked before the product is read or anything written
    for flag, given in (("--recipe", {}), ("--set", overrides)):
        try:
            run_config(recipe, given, policy)
        except ValueError as exc:
            raise UserError(f"{flag}: {exc}") from None
    p = load_product(product)
    run_dir = out or Path("runs") / f"{product.stem}-{algo}-seed{seed}"
    result = run_training(
        p,
        product,
        run_dir,
        console=console,
        overwrite=overwrite,
        init=start,
        recipe=recipe,
        fail_scale=fail_scale,
        **overrides,
    )
    p = failure_product(p, fail_scale)[0]  # the product trained on
    if result.plan is not None:
        print_plan(console, p, result.plan, title=f"Learned plan ({result.config.algo})")
    _print_result(result, run_dir)
    console.print(f"run directory: {run_dir}  (hrcd report {run_dir} for the HTML page)")


def _train_many(
    products: str,
    held_out: str | None,
    algo: str,
    seed: int,
    out: Path | None,
    episodes: int | None,
    seconds: float | None,
    settings: list[str] | None,
    overwrite: bool,
) -> None:
    from hrcd.learn.config import parse_overrides
    from hrcd.learn.general import train_generalist

    try:
        overrides = parse_overrides(settings or [])
    except ValueError as exc:
        raise UserError(f"--set {exc}") from None
    if overrides.get("obs", "features") != "features":
        raise UserError("--products: a policy for many products needs obs=features")
    overrides |= {"algo": algo, "seed": seed, "seconds": seconds, "episodes": episodes}
    run_dir = out or Path("runs") / f"generalist-{algo}-seed{seed}"
    try:
        trainer = train_generalist(
            products, run_dir, held_out=held_out, console=console, overwrite=overwrite, **overrides
        )
    except ValueError as exc:
        if isinstance(exc, (ProductError, RunError)):
            raise
        raise UserError(f"--products: {exc}") from None
    last = trainer.rows[-1]
    console.print(
        f"{trainer.episode:,} episodes on {len(trainer.names)} products "
        f"({len(trainer.members)} at a time); zero-shot on "
        f"{len(trainer.held_out)} held-out products: {int(last['finished'])} finish, median gap "
        + _pct_or_none(last["median_gap"])
    )
    if trainer.skipped:
        console.print(
            f"{trainer.skipped} products of the stream were passed over: their optimal plan "
            "does not walk through the grid world, so they have no demonstration"
        )
    console.print(f"run directory: {run_dir}  (hrcd plan {run_dir} --product FILE plans a product)")


def _pct_or_none(x: float) -> str:
    return "none (half or more do not finish)" if math.isinf(x) else f"{x:.2%}"


PLAN_SAMPLES = 64
"""Rollouts ``hrcd plan --product`` reads a plan from: the greedy one and 63 sampled (a
policy planning a product it never saw stalls or errs where it is nearly indifferent, and a
near-greedy sample steps past that; docs/generalization.md)."""


@app.command()
def plan(
    run_dir: Annotated[
        Path | None, typer.Argument(help="a directory written by hrcd train")
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="print the plan JSON")] = False,
    best: Annotated[
        bool, typer.Option("--best", help="the best plan of any evaluation (best_plan.json)")
    ] = False,
    product: Annotated[
        Path | None,
        typer.Option(
            "--product",
            help="plan this product instead of the run's own, without training "
            "(a policy trained with --set obs=features)",
        ),
    ] = None,
    generalist: Annotated[
        bool,
        typer.Option("--generalist", help="plan --product with the pretrained generalist"),
    ] = False,
    samples: Annotated[
        int | None,
        typer.Option(
            min=1,
            max=MAX_SAMPLES,
            help=f"read the plan from the best of N rollouts, the greedy one and N − 1 "
            f"sampled near-greedily (default {PLAN_SAMPLES} with --product, else 1: the "
            "greedy plan)",
        ),
    ] = None,
) -> None:
    """The plan a trained policy gives: its run's product, or another (--product).

    The greedy plan of a trained checkpoint as a Fig. 10-style table, or JSON; with
    --product, a product the policy never saw, planned without training."""
    n = samples or (PLAN_SAMPLES if product is not None else 1)
    if generalist or (run_dir is not None and run_dir.suffix == ".pt"):
        if product is None or best or (generalist and run_dir is not None):
            raise UserError("a policy file plans a product: give --product FILE (and no RUN_DIR)")
        _plan_with_policy(run_dir, product, json_out, n)
        return
    if run_dir is None:
        raise UserError("give a RUN_DIR (or --generalist --product FILE)")
    if best and (product is not None or samples is not None):
        raise UserError("--best is the run's own best plan; it cannot plan --product or sample")
    if best:
        run = RunDir(run_dir)
        p = run.read_product()
        optimum = float(run.read_result()["optimum"])
        learned = run.read_plan(p, best=True)
    else:
        from hrcd.learn.training import load_rollout

        other = load_product(product) if product is not None else None
        p, rollout, setup = load_rollout(run_dir, other, n)
        learned, optimum = rollout.plan, setup.optimum
        if learned is None:
            why = stall_report(p, rollout.actions, setup.step_limit)
            raise UserError(f"{run_dir}: {_unfinished(n)}; no plan yet: {why}")
    if learned is None:
        raise UserError(f"{run_dir}: no evaluation's greedy rollout finished; no plan yet")
    if json_out:
        typer.echo(json.dumps(learned.to_json(), indent=2))
        return
    print_plan(console, p, learned, title=f"Learned plan — {p.name}")
    console.print(_gap_line(learned, optimum))


def _unfinished(samples: int) -> str:
    """What did not finish, for the one-line error (the stall shown is the greedy one's)."""
    if samples == 1:
        return "the greedy rollout does not finish"
    return f"none of its {samples} rollouts finishes; the greedy one"


def _plan_with_policy(path: Path | None, product: Path, json_out: bool, samples: int) -> None:
    from hrcd.learn.policy import generalist_path, load_policy_file

    p = load_product(product)
    policy = load_policy_file(path or generalist_path())
    setup, rollout = policy.plan(p, samples)
    if rollout.plan is None:
        why = stall_report(p, rollout.actions, setup.step_limit)
        raise UserError(f"{policy.source}: on {product} {_unfinished(samples)}: {why}")
    if json_out:
        typer.echo(json.dumps(rollout.plan.to_json(), indent=2))
        return
    print_plan(console, p, rollout.plan, title=f"Planned zero-shot — {p.name}")
    console.print(_gap_line(rollout.plan, setup.optimum))


@app.command()
def compare(
    product: ProductArg,
    algos: Annotated[str, typer.Option(help="comma-separated: qmix, dqn, vdn, iql")] = "qmix,dqn",
    seeds: Annotated[
        int, typer.Option(min=1, max=MAX_SEEDS, help="seeds 0..N-1 per algorithm")
    ] = 10,
    out: Annotated[Path | None, typer.Option(help="comparison directory")] = None,
    episodes: Annotated[
        int | None, typer.Option(min=1, max=MAX_EPISODES, help="episode budget per run")
    ] = None,
    seconds: Annotated[
        float | None, typer.Option(min=0.0, max=MAX_SECONDS, help="wall budget per run")
    ] = None,
    jobs: Annotated[
        int | None, typer.Option(min=1, max=MAX_JOBS, help="parallel runs (default: cores)")
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="start afresh in an existing --out")
    ] = False,
    engine: Annotated[
        str, typer.Option(help="local (process pool) or ray (the ray extra)")
    ] = "local",
    address: Annotated[
        str | None, typer.Option(help="with --engine ray: a running cluster ('auto')")
    ] = None,
) -> None:
    """Table 7 analogue over seeds (CSV + markdown) and Fig. 9 curves with IQR bands.

    Into an existing comparison directory, finished runs are kept and interrupted ones
    resumed (same product and budget), unless --overwrite."""
    names = [a.strip() for a in algos.split(",") if a.strip()]
    bad = [a for a in names if a not in ALGOS]
    if bad or not names:
        raise UserError(f"--algos: expected some of {', '.join(ALGOS)}, got '{algos}'")
    if len(set(names)) != len(names):
        raise UserError(f"--algos: '{algos}' names an algorithm twice")
    if engine not in ("local", "ray"):
        raise UserError(f"--engine: expected 'local' or 'ray', got '{engine}'")
    if address is not None and engine != "ray":
        raise UserError("--address: only with --engine ray")
    if engine == "ray" and importlib.util.find_spec("ray") is None:
        raise UserError("--engine ray needs the extra: pip install -e '.[ray]'")
    load_product(product)  # a bad file fails here, before any process starts
    from hrcd.learn.compare import run_comparison

    out_dir = out or Path("runs") / f"{product.stem}-compare"
    comp = run_comparison(
        product,
        out_dir,
        names,
        seeds,
        episodes=episodes,
        seconds=seconds,
        jobs=jobs,
        console=console,
        overwrite=overwrite,
        engine=engine,
        address=address,
    )
    typer.echo((out_dir / "table7.md").read_text(), nl=False)  # markdown: never re-wrapped
    console.print(f"J* = {fmt_num(comp.optimum)}; wrote table7.csv, table7.md, curves.png")
    console.print(f"comparison directory: {out_dir}  (hrcd report {out_dir} for the HTML page)")


@app.command()
def sweep(
    sweep_file: Annotated[
        Path | None, typer.Argument(help="a sweep file (YAML); none with --resume")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="sweep directory")] = None,
    address: Annotated[
        str | None, typer.Option(help="a running Ray cluster ('auto'); default a local Ray")
    ] = None,
    jobs: Annotated[
        int | None, typer.Option(min=1, max=MAX_JOBS, help="trials at once (default: CPUs)")
    ] = None,
    resume: Annotated[
        Path | None, typer.Option(help="finish the interrupted sweep in this directory")
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="start afresh in an existing --out")
    ] = False,
    check: Annotated[
        bool,
        typer.Option("--check", help="check the sweep file, say what it would run, start nothing"),
    ] = False,
) -> None:
    """Products × settings × algorithms × seeds on Ray Tune: a table per configuration.

    Every trial is an ordinary run directory under DIR/runs; DIR/table.md holds the Table 7
    columns per product, configuration and algorithm and the best configuration of each."""
    if importlib.util.find_spec("ray") is None:
        raise UserError("hrcd sweep needs the extra: pip install -e '.[ray]'")
    if (sweep_file is None) == (resume is None):
        raise UserError("give a sweep file, or --resume DIR (not both)")
    if resume is not None and (out is not None or overwrite or check):
        raise UserError("--resume DIR: the sweep's own directory; no --out, --overwrite or --check")
    from hrcd.learn.on_tune import run_sweep
    from hrcd.learn.sweep_spec import describe, load_sweep

    if sweep_file is not None:
        spec = load_sweep(sweep_file)  # a bad file fails here, before Ray starts
        console.print(f"{sweep_file}: {describe(spec)}")
        if check:
            return
        out_dir = out or Path("runs") / f"{sweep_file.stem}-sweep"
    else:
        assert resume is not None
        out_dir = resume
    data = run_sweep(
        sweep_file,
        out_dir,
        address=address,
        jobs=jobs,
        console=console,
        resume=resume is not None,
        overwrite=overwrite,
    )
    typer.echo((data.out / "table.md").read_text(), nl=False)
    console.print(f"sweep directory: {out_dir}  (hrcd report {out_dir} for the HTML page)")


@app.command()
def report(
    directory: Annotated[Path, typer.Argument(help="a run (hrcd train) or comparison directory")],
    out: Annotated[Path | None, typer.Option(help="HTML file (default DIR/report.html)")] = None,
) -> None:
    """One self-contained HTML report of a run or a comparison (figures embedded)."""
    from hrcd.report.html import write_report

    if not directory.is_dir():
        raise UserError(f"{directory}: not a directory")
    console.print(f"wrote {write_report(directory, out)}")


def _print_result(result: TrainResult, run_dir: Path) -> None:
    """The final plan's gap, and the best evaluated plan where it beats the final one."""
    console.print(_gap_line(result.plan, result.optimum))
    if result.plan is None and result.rollout is not None and result.setup is not None:
        product = load_product(run_dir / "product.yaml")
        why = stall_report(product, result.rollout.actions, result.setup.step_limit)
        console.print(f"why: {why}", highlight=False)
    best, final = result.best_plan, result.plan
    if best is not None and (final is None or not at_optimum(final.objective, best.objective)):
        console.print(
            f"a better plan was evaluated at episode {result.best_episode}: "
            f"{_gap_line(best, result.optimum)} (hrcd plan {run_dir} --best)"
        )


def _gap_line(learned: Plan | None, optimum: float) -> str:
    if learned is None:
        return f"no finished greedy plan; J* = {fmt_num(optimum)}"
    g = gap(learned.objective, optimum)
    return f"plan J = {fmt_num(learned.objective)}, J* = {fmt_num(optimum)}, gap {g:.2%}"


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
    console.rule(f"[bold]hrcd demo — {p.name}")
    console.print(product_table(p))
    plan = solve_product(p)
    print_plan(console, p, plan, title="Exact optimum (CP-SAT)")
    _print_manual(p, [("HRC optimum", plan)])
    from hrcd.env import env_optimum

    best = env_optimum(p)
    console.print(
        f"grid world (deterministic): best episode return {fmt_num(best.best_return)} "
        f"(= −J* − walking; −J* = {fmt_num(-plan.objective)}), exact search in "
        f"{best.seconds:.2f} s over {best.expanded} states"
    )
    if any(t.may_fail for t in p.tasks):
        from hrcd.report.uncertain import print_simulation
        from hrcd.uncertain.simulate import simulate as run_simulation

        console.rule("[bold]Under robot failures (every fail_prob × 4)")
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
    if not train_qmix:
        return
    from hrcd.learn.training import run_training

    console.rule("[bold]QMIX-HRC training")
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
    _print_result(result, out)
    if result.converged_episode is not None:
        console.print(
            f"the greedy plan reached J* at episode {result.converged_episode} and stayed there"
        )
    if result.plan is not None:
        _print_manual(p, [("HRC optimum", plan), ("learned (QMIX-HRC)", result.plan)])
    console.print(f"run directory (config, metrics.csv, checkpoint, plan.json, curve.png): {out}")
    from hrcd.report.html import write_report

    console.print(f"report: {write_report(out)}")


def _demo_generalist(p: Product, optimum: Plan) -> None:
    """The shipped generalist planning the product zero-shot (it never trained on it)."""
    from hrcd.learn.policy import generalist_path, load_policy_file

    console.rule("[bold]The pretrained generalist, zero-shot (no training on this product)")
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
    console.print(_gap_line(rollout.plan, optimum.objective))


def _print_manual(p: Product, plans: list[tuple[str, Plan]]) -> None:
    """The Table 8 analogue in the terminal: manual-only vs the given plans."""
    from rich.table import Table

    header, rows = manual_vs_hrc(p, plans)
    table = Table(title="Manual-only vs human-robot collaboration (Table 8 analogue)")
    for col in header:
        table.add_column(col)
    for row in rows:
        table.add_row(*row)
    console.print(table)


def _fail(message: str) -> NoReturn:
    """One line on stderr and exit status 2: how every bad input ends."""
    err_console.print(f"hrcd: error: {message}", highlight=False, soft_wrap=True)
    sys.exit(2)


def main() -> None:
    try:
        code = app(standalone_mode=False)
    except typer.Abort:  # Ctrl-C
        _fail("interrupted")
    except typer.TyperException as exc:  # click's usage errors, as typer re-exports them
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            typer.echo(ctx.get_help())  # plain `hrcd`: the help, as the user asked for
            sys.exit(0)
        # a bad option value or command: one line, not click's usage box
        where = f"hrcd {ctx.info_name}: " if ctx is not None and ctx.parent is not None else ""
        text = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        _fail(f"{where}{text}".replace("\n", " "))
    except (
        ProductError,
        ScheduleError,
        SolverError,
        UserError,
        ReportError,
        RunError,
        TooLargeError,
        StateError,
        StationError,
    ) as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(str(exc))
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
