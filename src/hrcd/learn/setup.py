"""A run's setup on its product: what the trainer needs of the optimum (J*, γ, the step
limit, the budget, the walked demonstration), solved once by the caller and stored in the
checkpoint, and the line that says where each number came from."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from typing import Any

from hrcd.env.layout import Layout
from hrcd.env.walk import demonstration_walk
from hrcd.learn.config import (
    BUDGET_FIELDS,
    DEMONSTRATION_REACH,
    EPISODES,
    EPSILON_ANNEAL_EPISODES,
    EVAL_INTERVAL,
    REFERENCE_TASKS,
    TrainConfig,
    budget_scale,
    run_budget,
)
from hrcd.planning.plan import Plan
from hrcd.planning.solve import MACHINE_FREE_WORKERS, solve
from hrcd.product import Product

__all__ = [
    "TrainSetup",
    "describe_setup",
    "grid_walk",
    "planning_config",
    "solve_setup",
]


@dataclass(frozen=True)
class TrainSetup:
    """What a run needs to know of its product's optimum: the trainer is given these and
    never calls the solver (the caller solves once, and a checkpoint stores them)."""

    optimum: float
    """J* of the product: every gap and the stability are measured against it."""
    gamma: float
    """The discount actually used (``TrainConfig.gamma`` or the product-derived default)."""
    step_limit: int
    """Step limit of training episodes and greedy rollouts."""
    episodes: int = EPISODES
    """The episode budget (``TrainConfig.episodes`` or the product-derived default)."""
    epsilon_anneal_episodes: int = EPSILON_ANNEAL_EPISODES
    """Episodes over which ε falls (the config's or the product-derived default)."""
    eval_interval: int = EVAL_INTERVAL
    """Episodes between greedy evaluations (the config's or the product-derived default)."""
    demonstration: tuple[tuple[int, ...], ...] = ()
    """The joint actions of the solver's plan walked through the grid world, when the
    config asks for demonstrations (empty otherwise)."""

    @classmethod
    def derive(
        cls,
        product: Product,
        config: TrainConfig,
        optimum: Plan,
        grid: int,
    ) -> TrainSetup:
        """The defaults of ``config`` made concrete for a product whose optimal plan is
        ``optimum``; ``grid`` is the grid's height + width (the walk)."""
        makespan = optimum.makespan
        gamma = (
            config.gamma
            if config.gamma is not None
            else max(0.99, 1.0 - product.time_cost / (2.0 * max(optimum.objective, 1e-9)))
        )
        limit = config.episode_limit or int(config.episode_limit_makespans * makespan + grid)
        demo: tuple[tuple[int, ...], ...] = ()
        if config.demonstrations:
            # a default limit gives way to the walk (which may wait and detour), a given one not
            reach = limit if config.episode_limit else DEMONSTRATION_REACH * limit
            demo = demonstration_walk(product, optimum, max_steps=reach).actions
            limit = max(limit, len(demo))
        return cls(
            optimum.objective,
            gamma,
            limit,
            **run_budget(config, len(product.tasks), len(product.team)),
            demonstration=demo,
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainSetup:
        """The setup a checkpoint stored."""
        demo = tuple(tuple(int(a) for a in joint) for joint in data["demonstration"])
        budget = {key: int(data[key]) for key in BUDGET_FIELDS}
        return cls(data["optimum"], data["gamma"], data["step_limit"], **budget, demonstration=demo)


def solve_setup(product: Product, config: TrainConfig) -> tuple[TrainSetup, Plan]:
    """Solve ``product`` once: the run's J*, γ and step limit, and the optimal plan (the same
    plan on every machine, so that a seed fixes the run there too)."""
    best = solve(product, workers=MACHINE_FREE_WORKERS)
    return TrainSetup.derive(product, config, best, grid_walk(product)), best


def planning_config(config: TrainConfig) -> TrainConfig:
    """``config`` for planning a product with a trained policy: no demonstrations (nothing
    is learned, and the walk they need can fail on a product training never met)."""
    return replace(config, demonstrations=0, demonstration_margin=0.0)


def grid_walk(product: Product) -> int:
    """The grid's height + width: the longest walk, which the step limit leaves room for."""
    lay = Layout.of(product)
    return lay.height + lay.width


def describe_setup(
    config: TrainConfig, setup: TrainSetup, makespan: int, grid: int, tasks: int, agents: int = 2
) -> str:
    """One line saying what a run will do and where each number came from."""
    if config.episode_limit:
        limit = f"step limit {setup.step_limit} (episode_limit)"
    elif setup.step_limit > int(config.episode_limit_makespans * makespan + grid):
        limit = f"step limit {setup.step_limit}, the walked demonstration's length"
    else:
        limit = (
            f"step limit {setup.step_limit} = {config.episode_limit_makespans:g} × the optimal "
            f"makespan {makespan} + the grid's {grid}"
        )
    gamma = "γ" if config.gamma is not None else "γ (finishing must beat stalling)"
    reasons = []
    # why the budget is what it is, where the product or the budget factor chose it
    if config.episodes is None and budget_scale(tasks, agents) > budget_scale(REFERENCE_TASKS):
        size, of = f"{tasks} tasks", "a 10-task product"
        if agents > 2:
            size, of = f"{size}, {agents} agents", f"{of} with two agents"
        reasons.append(f"{size}: {budget_scale(tasks, agents):g} × the budget of {of}")
    if config.episodes is None and config.budget_factor != 1.0:
        reasons.append(f"× {config.budget_factor:g}: budget_factor")
    why = f" ({'; '.join(reasons)})" if reasons else ""
    budget = (
        f"{setup.episodes:,} episodes"
        + (f" or {config.seconds:g} s" if config.seconds is not None else "")
        + why
    )
    margin = (
        f", with DQfD's margin loss (margin {config.demonstration_margin:g})"
        if config.demonstration_margin
        else ""
    )
    return (
        f"{config.algo}: J* = {setup.optimum:g}; {limit}; {gamma} {setup.gamma:.4g}; budget "
        f"{budget}; ε {config.epsilon_start:g} → {config.epsilon_finish:g} over "
        f"{setup.epsilon_anneal_episodes:,} episodes; evaluated every {setup.eval_interval} "
        "episodes"
        + (
            f" (the best plan of {config.plan_samples} rollouts: the greedy one and "
            f"{config.plan_samples - 1} sampled)"
            if config.plan_samples > 1
            else ""
        )
        + (
            f"; rewards × {config.reward_scale:g} / J* in the replay"
            if config.reward_scale is not None
            else ""
        )
        + "; "
        + (
            f"stops after {config.stop_after_optimal} optimal evaluations in a row"
            if config.stops_early
            else "runs the whole budget"
            + (
                " (failures on: the plan is evaluated without them)"
                if config.train_failures
                else ""
            )
        )
        + (
            f"; learns from demonstrations, not pure RL: {config.demonstrations} copies of "
            f"the solver's plan walked through the grid world ({len(setup.demonstration)} "
            "steps) stay in the replay" + margin
            if config.demonstrations
            else ""
        )
        + (
            f"; self-imitation (pure RL): {config.self_imitation} copies of the best plan "
            "its evaluations have read so far stay in the replay" + margin
            if config.self_imitation
            else ""
        )
    )
