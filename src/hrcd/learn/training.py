"""Training into a run directory (``hrcd train``, ``--resume``), on one product or on many
(``--products``), and loading a trained policy back (``hrcd plan``). The directory's files
are :mod:`hrcd.runs`' format; a run on many products adds ``products.json`` and
``zero_shot.csv`` (:mod:`hrcd.learn.generalist`)."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml
from rich.console import Console

from hrcd.basics.algorithms import algorithm
from hrcd.basics.files import write_atomic, write_csv_rows
from hrcd.basics.numbers import fmt_num
from hrcd.basics.recipes import DEFAULT_RECIPE
from hrcd.basics.recipes import recipe as recipe_of
from hrcd.learn.checkpoint import checkpoint_config, load_checkpoint, mismatch
from hrcd.learn.config import (
    FAILURE_BUDGET,
    REFERENCE_TASKS,
    TEAM_PLAN_SAMPLES,
    TrainConfig,
    run_budget,
    with_recipe,
)
from hrcd.learn.generalist import GeneralistTrainer, check_config
from hrcd.learn.loop import TrainResult
from hrcd.learn.policy import (
    POLICY_FILE,
    Policy,
    fine_tune_config,
    load_policy_file,
    load_weights,
)
from hrcd.learn.pool import PoolSpec, held_out_products, products_of
from hrcd.learn.setup import TrainSetup, describe_setup, grid_walk, solve_setup
from hrcd.learn.sinks import CallbackSink, CSVSink, ProgressSink, Sink, TensorBoardSink
from hrcd.learn.trainer import Trainer
from hrcd.product import Product, scale_failures
from hrcd.report.plots import learning_curve
from hrcd.runs import Rollout, RunDir, RunError
from hrcd.runs.rundir import POOL_FILE, ZERO_SHOT, ZERO_SHOT_FILE, read_metrics_csv

__all__ = [
    "failure_product",
    "read_pool_file",
    "resume_generalist",
    "resume_training",
    "run_config",
    "run_training",
    "solve_setup",
    "train_generalist",
]


def run_config(
    recipe: str = DEFAULT_RECIPE,
    overrides: Mapping[str, Any] | None = None,
    start: Policy | None = None,
    fail_scale: float | None = None,
    tasks: int = REFERENCE_TASKS,
    agents: int = 2,
) -> TrainConfig:
    """The config of a run on a product of ``tasks`` tasks and ``agents`` agents: the
    recipe's fields (:mod:`hrcd.basics.recipes`), then ``overrides``. With more than two agents
    the plans are read from :data:`~hrcd.learn.config.TEAM_PLAN_SAMPLES` rollouts unless
    the recipe or the overrides set ``plan_samples``.

    An algorithm with its own defaults (the online ones,
    :attr:`hrcd.basics.algorithms.Algorithm.defaults`) starts from them instead of
    TrainConfig's. Starting from a policy's weights (``start``), the base is
    :func:`~hrcd.learn.policy.fine_tune_config` (its architecture and return, ε from 0.2).
    With ``fail_scale`` the run trains with failures on, and its budget and ε schedule
    default to :data:`~hrcd.learn.config.FAILURE_BUDGET` times the usual (a given
    ``episodes`` or ``epsilon_anneal_episodes`` stays as given). ``hrcd train``,
    :func:`hrcd.learn.train`, ``hrcd compare`` and sweeps decide their config here."""
    chosen = dict(overrides or {})
    algo = algorithm(str(chosen.get("algo", TrainConfig.algo)))
    base = replace(TrainConfig(), **dict(algo.defaults))  # an online algorithm's own start
    if start is not None:
        base = fine_tune_config(base, start)
    if chosen.get("policy_average"):  # a setting the run would otherwise ignore
        raise ValueError(
            "policy_average averages the weights a run on many products writes (--products); "
            "a run on one product keeps its best evaluated policy instead"
        )
    cfg = with_recipe(base, recipe, chosen, fine_tuning=start is not None)
    if agents > 2 and "plan_samples" not in chosen and "plan_samples" not in recipe_of(recipe):
        cfg = replace(cfg, plan_samples=TEAM_PLAN_SAMPLES)
    if fail_scale is None:
        return cfg
    usual = run_budget(cfg, tasks, agents)
    return replace(
        cfg,
        train_failures=True,
        episodes=cfg.episodes or FAILURE_BUDGET * usual["episodes"],
        epsilon_anneal_episodes=(
            cfg.epsilon_anneal_episodes or FAILURE_BUDGET * usual["epsilon_anneal_episodes"]
        ),
    )


def failure_product(product: Product, fail_scale: float | None) -> tuple[Product, str | None]:
    """The product a run with ``fail_scale`` trains on (every fail_prob × the scale) and the
    text its run directory keeps of it (None: the file as given)."""
    if fail_scale is None:
        return product, None
    scaled = scale_failures(product, fail_scale)
    text = f"# {product.source} with every fail_prob × {fmt_num(fail_scale)}\n" + yaml.safe_dump(
        scaled.to_dict(), sort_keys=False
    )
    return scaled, text


def run_training(
    product: Product,
    product_path: Path,
    run_dir: Path,
    *,
    console: Console | None = None,
    on_row: Callable[[Mapping[str, float]], None] | None = None,
    overwrite: bool = False,
    product_text: str | None = None,
    init: Path | None = None,
    recipe: str = DEFAULT_RECIPE,
    fail_scale: float | None = None,
    **overrides: Any,
) -> TrainResult:
    """Train ``product`` into ``run_dir``; ``on_row`` sees every evaluation row as it comes.
    The config is :func:`run_config`'s for ``recipe``, ``overrides`` (any TrainConfig
    field), ``init`` and ``fail_scale``.

    With ``init`` (a policy file, :mod:`hrcd.learn.policy`) the networks start from its
    weights: fine-tuning a generalist on one product. With ``fail_scale`` the run trains on
    the product with every fail_prob × the scale, failures on.

    The run directory keeps a copy of ``product_path``, or ``product_text`` where the
    product trained on is not the file (failures scaled: then it is written here).

    A directory that already holds a run is refused unless ``overwrite`` (continue one with
    :func:`resume_training`); one that another process is writing is refused in any case.
    """
    start = load_policy_file(init) if init is not None else None
    cfg = run_config(recipe, overrides, start, fail_scale, len(product.tasks), len(product.team))
    product, scaled_text = failure_product(product, fail_scale)
    product_text = scaled_text or product_text
    run = RunDir(run_dir)
    with run.lock():
        if run.has_run() and not overwrite:
            raise RunError(
                f"{run_dir}: already holds a training run; continue it with --resume "
                f"{run_dir}, or replace it with --overwrite"
            )
        setup, optimum = solve_setup(product, cfg)
        if console is not None:
            console.print(
                describe_setup(
                    cfg,
                    setup,
                    optimum.makespan,
                    grid_walk(product),
                    len(product.tasks),
                    len(product.team),
                )
            )
        # built before anything is written: a run refused here (memory) leaves no files
        trainer = Trainer(product, cfg, setup, checkpoint=run.checkpoint_path)
        if start is not None:
            try:
                trainer.learner.start_from(start.agent.state_dict(), start.mixer)
            except (RuntimeError, KeyError) as exc:
                raise RunError(f"{init}: its networks do not fit this run's ({exc})") from None
            if console is not None:
                console.print(f"starting from the weights of {init}")
        run.clear_outputs()
        run.checkpoint_path.unlink(missing_ok=True)
        run.write_product(product_path, product_text)
        run.write_config(product_path, cfg.to_dict())
        run.write_optimum(optimum)
        return _train(trainer, run, console, on_row)


def resume_training(
    run_dir: Path,
    *,
    console: Console | None = None,
    on_row: Callable[[Mapping[str, float]], None] | None = None,
) -> TrainResult:
    """Continue an interrupted run from its last checkpoint.

    What came after the checkpoint is lost (at most one checkpoint interval) and its rows
    are dropped from metrics.csv, so the CSV stays continuous. The replay buffer is not in
    the checkpoint: it refills from the resumed policy.
    """
    run = RunDir(run_dir)
    state = load_checkpoint(run)
    product = run.read_product()
    cfg = checkpoint_config(state, run)
    with run.lock():
        try:
            setup = _setup(state)
        except (TypeError, ValueError, KeyError) as exc:
            raise mismatch(run, exc) from None
        trainer = Trainer(product, cfg, setup, checkpoint=run.checkpoint_path)
        _load(trainer, state, run)
        trainer.metrics = [r for r in run.read_metrics() if r["episode"] <= trainer.episode]
        run.write_metrics(trainer.metrics)
        return _train(trainer, run, console, on_row)


def _train(
    trainer: Trainer,
    run: RunDir,
    console: Console | None,
    on_row: Callable[[Mapping[str, float]], None] | None = None,
) -> TrainResult:
    cfg, product = trainer.cfg, trainer.product
    sinks: list[Sink] = [CSVSink(run)]
    if cfg.tensorboard:
        sinks.append(TensorBoardSink(run.tensorboard_dir))
    if on_row is not None:
        sinks.append(CallbackSink(on_row))
    sinks.append(
        ProgressSink(console, cfg.algo, trainer.setup.episodes, trainer.episode, trainer.optimum)
    )
    trainer.sinks = sinks
    result = trainer.run()
    if result.plan is not None:
        run.write_plan(result.plan)
    if result.last_plan is not None:
        run.write_plan(result.last_plan, last=True)
    if result.rollout is not None:
        r = result.rollout
        run.write_rollout(Rollout(r.actions, r.cost, trainer.setup.step_limit))
    run.write_result(
        {
            "algo": cfg.algo,
            "seed": cfg.seed,
            "optimum": result.optimum,
            "converged_episode": result.converged_episode,
            "plan_objective": None if result.plan is None else result.plan.objective,
            "gap": result.gap,
            "best_episode": result.best_episode,
            "last_plan_objective": None if result.last_plan is None else result.last_plan.objective,
            "last_gap": result.last_gap,
            "episodes": trainer.episode,
            "env_steps": trainer.env_steps,
            "updates": result.updates,
            "wall_seconds": round(trainer.wall, 3),
        }
    )
    if result.metrics:
        learning_curve(
            result.metrics,
            result.optimum,
            run.curve_path,
            title=f"{product.name} — {cfg.algo}, seed {cfg.seed}",
        )
    return result


# ------------------------------------------------------------------------ loading back
def _setup(state: Mapping[str, Any]) -> TrainSetup:
    return TrainSetup.from_dict(state["setup"])


def _load(trainer: Trainer, state: dict[str, Any], run: RunDir) -> None:
    try:
        trainer.load_state_dict(state)
    except (RuntimeError, KeyError, ValueError, TypeError, AttributeError) as exc:
        raise mismatch(run, exc) from None


# ------------------------------------------------------------ runs on many products
def train_generalist(
    spec: str,
    run_dir: Path,
    *,
    held_out: str | None = None,
    console: Console | None = None,
    overwrite: bool = False,
    **overrides: Any,
) -> GeneralistTrainer:
    """Train one policy on the products of ``spec`` into ``run_dir`` (see the module
    docstring); ``held_out`` as :func:`hrcd.learn.pool.held_out_products` reads it.
    ``run_dir`` gets ``products.json`` (what it trains and evaluates on), ``zero_shot.csv``,
    ``policy.pt`` and ``checkpoint.pt``."""
    pool, gen = products_of(spec)
    # agents told apart by what they are where the pool has teams: one network for any team
    overrides.setdefault("obs", "capabilities" if gen.teams else "features")
    overrides.setdefault("mixer", "attention")
    config = TrainConfig.from_dict(overrides)
    check_config(config)  # before the directory is made
    run = RunDir(run_dir)
    with run.lock():
        outputs = [run.path / f for f in (POOL_FILE, ZERO_SHOT_FILE, POLICY_FILE)]
        if not overwrite and any(f.exists() for f in outputs):
            raise RunError(
                f"{run_dir}: already holds a run on many products; continue it with --resume "
                f"{run_dir}, or replace it with --overwrite"
            )
        if not overwrite and run.has_run():
            raise RunError(f"{run_dir}: already holds a training run; --overwrite it")
        # built before anything is written: a run refused here (memory) leaves no files
        trainer = _trainer(pool, gen, held_out, config, run, console)
        for f in [*outputs, run.checkpoint_path]:
            f.unlink(missing_ok=True)
        if console is not None:
            console.print(trainer.describe())
        return _run(trainer, spec, held_out, run)


def resume_generalist(run_dir: Path, *, console: Console | None = None) -> GeneralistTrainer:
    """Continue an interrupted run on many products from its last checkpoint: the pool it
    held then, its networks, counters and generators; its replays refill. Rows after the
    checkpoint are dropped from zero_shot.csv, so that it stays continuous."""
    run = RunDir(run_dir)
    info = read_pool_file(run)
    path = run.checkpoint_path
    if not path.exists():
        raise RunError(f"{run_dir}: no checkpoint.pt to resume from")
    state = load_weights(path, "hrcd checkpoint")
    if not isinstance(state, dict) or "pool" not in state:
        raise RunError(f"{path}: not the checkpoint of a run on many products")
    with run.lock():
        try:
            config = TrainConfig.from_dict(state["config"])
            members = [int(k) for k in json.loads(state["pool"])["members"]]
            pool, gen = products_of(info["spec"])
            trainer = _trainer(pool, gen, info["held_out_spec"], config, run, console, members)
            trainer.load_state_dict(state)
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            raise RunError(f"{path}: does not fit the run in {run_dir} ({exc})") from None
        table = run.path / ZERO_SHOT_FILE
        rows = [r for r in read_metrics_csv(table, ZERO_SHOT) if r["episode"] <= trainer.episode]
        trainer.metrics = rows
        write_csv_rows(table, ZERO_SHOT, rows)
        if console is not None:
            console.print(f"resuming at episode {trainer.episode:,} of {trainer.episodes:,}")
        return _run(trainer, info["spec"], info["held_out_spec"], run)


def read_pool_file(run: RunDir) -> dict[str, Any]:
    """``products.json`` of a run on many products (:class:`RunError` where it is missing or
    damaged)."""
    path = run.path / POOL_FILE
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RunError(f"{run.path}: no {POOL_FILE} (not a run on many products)") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise RunError(f"{path}: unreadable ({exc})") from None
    if not isinstance(info, dict) or not isinstance(info.get("spec"), str):
        raise RunError(f"{path}: not a run's products file (no 'spec')")
    return info


def _trainer(
    pool: list[Product],
    gen: PoolSpec,
    held_out: str | None,
    config: TrainConfig,
    run: RunDir,
    console: Console | None,
    members: list[int] | None = None,
) -> GeneralistTrainer:
    return GeneralistTrainer(
        pool,
        held_out_products(held_out, gen),
        config,
        source=gen.product if gen.new else None,
        new_every=gen.new,
        run_dir=run.path,
        console=console,
        members=members,
    )


def _run(
    trainer: GeneralistTrainer, spec: str, held_out: str | None, run: RunDir
) -> GeneralistTrainer:
    def pool_file() -> None:
        info = {
            "spec": spec,
            "held_out_spec": held_out,
            "config": trainer.cfg.to_dict(),
            "products": trainer.names,
            "held_out": [m.product.name for m in trainer.held_out],
        }
        write_atomic(run.path / POOL_FILE, json.dumps(info, indent=2))

    pool_file()  # before training: the directory says what it is while the run goes
    trainer.run()
    pool_file()  # every product the run drew
    return trainer
