"""The commands that train and plan with a policy: ``train`` and ``plan``."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hrcd.basics.algorithms import ALGORITHMS, ALGOS
from hrcd.basics.limits import (
    MAX_EPISODES,
    MAX_SAMPLES,
    MAX_SECONDS,
    MAX_SEED,
    PLAN_SAMPLES,
)
from hrcd.basics.recipes import DEFAULT_RECIPE
from hrcd.cli.app import (
    RecipeOpt,
    SettingsOpt,
    UserError,
    app,
    console,
    finite_scale,
    gap_line,
    print_result,
)
from hrcd.env.replay import stall_report
from hrcd.product import ProductError, load_product, refuse_line
from hrcd.report.text import print_plan
from hrcd.runs import RunDir, RunError

if TYPE_CHECKING:
    from hrcd.learn.generalist import GeneralistTrainer


@app.command()
def train(
    product: Annotated[Path | None, typer.Argument(help="product file (YAML)")] = None,
    algo: Annotated[
        str, typer.Option(help="qmix, vdn, iql, dqn, or the online pqn-qmix or pqn-vdn")
    ] = "qmix",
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
    settings: SettingsOpt = None,
    recipe: RecipeOpt = DEFAULT_RECIPE,
    fail_scale: Annotated[
        float | None,
        typer.Option(
            "--fail-scale",
            callback=finite_scale,
            help="train with the robot's failures on, every fail_prob × K (default: twice "
            "the budget and ε schedule of a run without failures)",
        ),
    ] = None,
    products: Annotated[
        str | None,
        typer.Option(
            "--products",
            help="train one policy on many products: a directory of product files, or a "
            "generator range such as tasks=9-12,modes=dag+layered,count=32 "
            "(docs/generalization.md)",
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
            "'generalist' or 'team-generalist' for the shipped ones) instead of random ones",
        ),
    ] = None,
) -> None:
    """Train in the grid world; DIR gets config, metrics.csv, checkpoint, plan.json, curve.png."""
    if products is not None:
        if product is not None or resume is not None or init is not None:
            raise UserError("--products trains on many products: give no PRODUCT, --resume, --init")
        if recipe != DEFAULT_RECIPE:
            raise UserError("--recipe is for a run on one product (--products has its own)")
        if algo in ALGORITHMS and ALGORITHMS[algo].online:
            raise UserError(
                f"--products learns with a replay: give qmix or vdn ({algo} trains on one product)"
            )
        _train_many(products, held_out, algo, seed, out, episodes, seconds, settings, overwrite)
        return
    if held_out is not None:
        raise UserError("--held-out goes with --products")
    if resume is not None:
        if settings or recipe != DEFAULT_RECIPE:
            raise UserError("--resume continues a run as it was set up: give no --set or --recipe")
        if RunDir(resume).is_generalist():
            from hrcd.learn.training import resume_generalist

            _print_many(resume_generalist(resume, console=console), resume)
            return
        from hrcd.learn.training import resume_training

        result = resume_training(resume, console=console)
        p = load_product(resume / "product.yaml")
        if result.plan is not None:
            print_plan(console, p, result.plan, title=f"Learned plan ({result.config.algo})")
        print_result(result, resume)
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
    from hrcd.learn.training import failure_product, run_config, run_training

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
    refuse_line(p, "a trained policy")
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
    print_result(result, run_dir)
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
    from hrcd.learn.training import train_generalist

    try:
        overrides = parse_overrides(settings or [])
    except ValueError as exc:
        raise UserError(f"--set {exc}") from None
    if overrides.get("obs") == "paper":
        raise UserError("--products: a policy for many products needs obs=features or capabilities")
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
    _print_many(trainer, run_dir)


def _print_many(trainer: GeneralistTrainer, run_dir: Path) -> None:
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


@app.command()
def plan(
    run_dir: Annotated[
        Path | None, typer.Argument(help="a directory written by hrcd train")
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="print the plan JSON")] = False,
    last: Annotated[
        bool,
        typer.Option(
            "--last", help="the last policy's plan (default: the best evaluated policy's)"
        ),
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
        typer.Option(
            "--generalist",
            help="plan --product with a pretrained generalist (the pair's, or for a team "
            "product the one trained across team compositions)",
        ),
    ] = False,
    samples: Annotated[
        int | None,
        typer.Option(
            min=1,
            max=MAX_SAMPLES,
            help=f"read the plan from the best of N rollouts, the greedy one and N − 1 "
            f"sampled near-greedily (default {PLAN_SAMPLES} with --product, else the "
            "run's plan_samples: 1, the greedy plan, unless it was trained with more)",
        ),
    ] = None,
) -> None:
    """The plan a trained policy gives: its run's product, or another (--product).

    The greedy plan of a run's best evaluated policy (--last: its last one) as a Fig.
    10-style table, or JSON; with --product, a product the policy never saw, planned
    without training."""
    n = samples or (PLAN_SAMPLES if product is not None else 1)
    if generalist or (run_dir is not None and run_dir.suffix == ".pt"):
        if product is None or last or (generalist and run_dir is not None):
            raise UserError("a policy file plans a product: give --product FILE (and no RUN_DIR)")
        _plan_with_policy(run_dir, product, json_out, n)
        return
    if run_dir is None:
        raise UserError("give a RUN_DIR (or --generalist --product FILE)")
    run = RunDir(run_dir)
    if not run.is_generalist():
        run.require_checkpoint()  # a wrong directory is refused before torch loads
    from hrcd.learn.checkpoint import load_rollout, run_plan_samples

    other = load_product(product) if product is not None else None
    if other is not None:
        refuse_line(other, "a trained policy")
    if samples is None and other is None:
        n = run_plan_samples(run_dir)  # as the run read its own plans
    p, rollout, setup = load_rollout(run_dir, other, n, last=last)
    learned, optimum = rollout.plan, setup.optimum
    if learned is None:
        why = stall_report(p, rollout.actions, setup.step_limit)
        raise UserError(f"{run_dir}: {_unfinished(n)}; no plan yet: {why}")
    if json_out:
        typer.echo(json.dumps(learned.to_json(), indent=2))
        return
    print_plan(console, p, learned, title=f"Learned plan — {p.name}")
    console.print(gap_line(learned, optimum))


def _unfinished(samples: int) -> str:
    """What did not finish, for the one-line error (the stall shown is the greedy one's)."""
    if samples == 1:
        return "the greedy rollout does not finish"
    return f"none of its {samples} rollouts finishes; the greedy one"


def _plan_with_policy(path: Path | None, product: Path, json_out: bool, samples: int) -> None:
    from hrcd.learn.policy import generalist_path, load_policy_file

    p = load_product(product)
    refuse_line(p, "a trained policy")
    # the shipped generalist for this product: the pair's, or the one for any team
    policy = load_policy_file(path or generalist_path(team=not p.is_pair))
    setup, rollout = policy.plan(p, samples)
    if rollout.plan is None:
        why = stall_report(p, rollout.actions, setup.step_limit)
        raise UserError(f"{policy.source}: on {product} {_unfinished(samples)}: {why}")
    if json_out:
        typer.echo(json.dumps(rollout.plan.to_json(), indent=2))
        return
    print_plan(console, p, rollout.plan, title=f"Planned zero-shot — {p.name}")
    console.print(gap_line(rollout.plan, setup.optimum))
