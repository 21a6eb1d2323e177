"""Named settings of a training run, asked for by name (``hrcd train --recipe NAME``,
``hrcd.learn.train(product, recipe=NAME)``) instead of a line of ``--set`` overrides. A
recipe is a set of ``hrcd.learn.TrainConfig`` fields; ``--set`` still overrides any of them.
Torch-free, like :mod:`hrcd.basics.algorithms`: the command line checks a name without loading the
learner."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

__all__ = ["DEFAULT_RECIPE", "RECIPES", "recipe"]

DEFAULT_RECIPE = "pure-rl"

RECIPES: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {
        # QMIX-HRC as the paper trains it, with hrcd's defaults: nothing but the env's rewards
        DEFAULT_RECIPE: MappingProxyType({}),
        # Pure RL, searched longer and read better: ε over 1.5 × the usual episodes, so
        # that more seeds leave a worse plan before exploring ends, and each evaluation's
        # plan the best of 16 rollouts (the greedy one and 15 sampled: hrcd train says so).
        # Measured on generated 8–12-task products (docs/learning.md).
        "thorough": MappingProxyType({"budget_factor": 1.5, "plan_samples": 16}),
        # Pure RL for products of about 20 tasks: a step limit of 5 optimal makespans
        # instead of 2.5, since at the default limit random exploration almost never
        # finishes an episode on a 20-task DAG product and the agents never see what
        # finishing is worth; with it a charged time-out and a walk term, so that an episode
        # cut off pays for the work it left; twice the usual episodes and ε schedule, since
        # with thorough's 1.5 three of five DAG products kept a plan 4-8 % above J* with
        # every seed; thorough's 16 rollouts. Measured on generated 20-task products
        # (docs/learning.md).
        "large": MappingProxyType(
            {
                "budget_factor": 2.0,
                "plan_samples": 16,
                "episode_limit_makespans": 5.0,
                "timeout_charge": True,
                "shaping_walk": 1.0,
            }
        ),
        # Learning from the solver's demonstrations (not pure RL; hrcd train says so). One
        # setting measured from 8 to 40 tasks (docs/learning.md): the walked optimal plan
        # kept in the replay with DQfD's margin, which only outweighs the TD errors of long
        # episodes with rewards in units of J*; little exploration, since the margin shows
        # the way; a walk term and a charged time-out, so that stalling cannot beat
        # finishing; the plan read from 64 rollouts.
        "demonstrations": MappingProxyType(
            {
                "demonstrations": 64,
                "demonstration_margin": 2.0,
                "reward_scale": 100.0,
                "epsilon_start": 0.05,
                "shaping_walk": 1.0,
                "timeout_charge": True,
                "plan_samples": 64,
            }
        ),
    }
)
"""Each recipe's TrainConfig fields."""


def recipe(name: str) -> dict[str, Any]:
    """The TrainConfig fields of the recipe ``name``; a ``ValueError`` naming the choices
    for an unknown one."""
    if name not in RECIPES:
        raise ValueError(f"no recipe '{name}': expected one of {', '.join(RECIPES)}")
    return dict(RECIPES[name])
