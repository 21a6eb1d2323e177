"""Learning: QMIX-HRC and its baselines (VDN, IQL, DQN) in one trainer.

config.py      the training settings (TrainConfig, checked), recipes and --set overrides
setup.py       what a run derives from its product's optimum (TrainSetup), in words too
modules.py     agent networks and mixers
buffer.py      episode replay
learner.py     the networks of one algorithm, targets, optimiser, TD(λ) loss
acting.py      the env a run acts in, ε-greedy collection, demonstrations, the greedy rollout
memory.py      what a run's episodes take in memory, checked before allocating them
loop.py        the one run loop (collect, update, evaluate, stop, checkpoint); one product
sinks.py       where evaluation rows go: metrics.csv, TensorBoard, progress, callbacks
training.py    a run's config, training into a run directory (one product or many),
               resuming, loading back
policy.py      policy files: saving, loading, planning a product with one
generalist.py  the run on many products (``hrcd train --products``) on that loop
pool.py        the product pools such a run trains on
strategy.py    a trained policy as a strategy under failures

Comparisons and sweeps of many runs are in :mod:`hrcd.experiments`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hrcd.basics.algorithms import ALGOS
from hrcd.basics.recipes import DEFAULT_RECIPE, RECIPES
from hrcd.learn.config import TrainConfig, with_recipe
from hrcd.learn.loop import TrainResult
from hrcd.learn.policy import load_policy_file
from hrcd.learn.setup import TrainSetup
from hrcd.learn.sinks import CSVSink, Sink, TensorBoardSink
from hrcd.learn.trainer import Trainer
from hrcd.learn.training import failure_product, run_config, solve_setup
from hrcd.product import Product
from hrcd.runs import RunDir

__all__ = [
    "ALGOS",
    "RECIPES",
    "TrainConfig",
    "TrainResult",
    "TrainSetup",
    "Trainer",
    "train",
    "with_recipe",
]


def train(
    product: Product,
    algo: str = "qmix",
    seed: int = 0,
    episodes: int | None = None,
    seconds: float | None = None,
    out: str | Path | None = None,
    init: str | Path | None = None,
    recipe: str = DEFAULT_RECIPE,
    fail_scale: float | None = None,
    **overrides: Any,
) -> TrainResult:
    """Train ``algo`` on ``product``; ``out`` gets metrics.csv and the checkpoint as the run
    goes (``hrcd train`` writes the whole run directory). ``init`` (a policy file) gives the
    starting weights, the architecture and a lower starting ε, as ``hrcd train --init``;
    ``recipe`` names a setting of :data:`RECIPES`, which ``overrides`` (any TrainConfig
    field) override in turn; ``fail_scale`` trains with the robot's failures on, every
    fail_prob × the scale, as ``hrcd train --fail-scale``. The config is
    :func:`hrcd.learn.training.run_config`'s, as for every run."""
    start = load_policy_file(Path(init)) if init is not None else None
    given = {"algo": algo, "seed": seed, "seconds": seconds, "episodes": episodes}
    cfg = run_config(
        recipe, given | overrides, start, fail_scale, len(product.tasks), len(product.team)
    )
    product, _ = failure_product(product, fail_scale)
    setup, _ = solve_setup(product, cfg)
    sinks: list[Sink] = []
    checkpoint = None
    if out is not None:
        run = RunDir(Path(out))
        run.path.mkdir(parents=True, exist_ok=True)
        sinks.append(CSVSink(run))
        if cfg.tensorboard:
            sinks.append(TensorBoardSink(run.tensorboard_dir))
        checkpoint = run.checkpoint_path
    trainer = Trainer(product, cfg, setup, sinks=sinks, checkpoint=checkpoint)
    if start is not None:
        trainer.learner.start_from(start.agent.state_dict(), start.mixer)
    return trainer.run()
