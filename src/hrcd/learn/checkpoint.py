"""A run directory read back: its checkpoint (checked before use), the trained agent
network (the best evaluated policy's or the last one's) and the plan it rolls out, for
``hrcd plan``, ``hrcd simulate`` and resuming a run."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hrcd.basics.limits import MAX_SAMPLES
from hrcd.env.core import N_ACTIONS, Core
from hrcd.learn.acting import GreedyRollout
from hrcd.learn.config import (
    TrainConfig,
    obs_options,
)
from hrcd.learn.learner import Agent, build_agent
from hrcd.learn.loop import CHECKPOINT_FORMAT, CHECKPOINT_VERSION
from hrcd.learn.policy import (
    POLICY_FILE,
    Policy,
    load_policy_file,
    load_weights,
)
from hrcd.learn.setup import TrainSetup
from hrcd.planning.plan import Plan
from hrcd.product import Product
from hrcd.runs import RunDir, RunError

__all__ = [
    "checkpoint_config",
    "load_checkpoint",
    "load_policy",
    "load_rollout",
    "load_run",
    "mismatch",
    "run_plan_samples",
]


def load_checkpoint(run: RunDir) -> dict[str, Any]:
    """The checkpoint's contents, loaded with ``weights_only`` (it never executes code)."""
    path = run.require_checkpoint()
    state = load_weights(path, "hrcd checkpoint")
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise RunError(f"{path}: not an hrcd checkpoint (no format: {CHECKPOINT_FORMAT})")
    if state.get("version") != CHECKPOINT_VERSION:
        raise RunError(
            f"{path}: checkpoint version {state.get('version')}, expected {CHECKPOINT_VERSION}"
        )
    if not {"config", "setup", "agent", "counters"} <= state.keys():
        raise RunError(f"{path}: not an hrcd checkpoint (no config, setup, agent or counters)")
    return state


def load_policy(
    run_dir: Path, last: bool = False
) -> tuple[Product, TrainConfig, TrainSetup, Agent]:
    """The product, config, setup and trained agent network of a run: the best evaluated
    policy's weights (the run's result), or with ``last`` the last policy's; no optimiser,
    replay buffer or vectorized env. A run whose evaluations never finished a plan has no
    best policy: its last one is used."""
    run = RunDir(run_dir)
    state = load_checkpoint(run)
    product = run.read_product()
    cfg = checkpoint_config(state, run)
    obs_size = Core(product, 1, obs_options(cfg)).obs_size
    agent = build_agent(cfg, obs_size, N_ACTIONS)
    weights = state["agent"] if last or not state.get("best_agent") else state["best_agent"]
    try:
        agent.load_state_dict(weights)
        setup = TrainSetup.from_dict(state["setup"])
    except (RuntimeError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise mismatch(run, exc) from None
    return product, cfg, setup, agent


def checkpoint_config(state: Mapping[str, Any], run: RunDir) -> TrainConfig:
    try:
        return TrainConfig.from_dict(dict(state["config"]))
    except (TypeError, ValueError, KeyError) as exc:
        raise RunError(f"{run.checkpoint_path}: its config is damaged ({exc})") from None


def mismatch(run: RunDir, exc: Exception) -> RunError:
    reason = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
    return RunError(f"{run.checkpoint_path}: does not fit {run.product_path} ({reason})")


def load_rollout(
    run_dir: Path, product: Product | None = None, samples: int = 1, last: bool = False
) -> tuple[Product, GreedyRollout, TrainSetup]:
    """The product, the run's policy's plan rollout and the run's setup (J*, step limit):
    the best evaluated policy's (``last``: the last policy's; see :func:`load_policy`).

    With ``product``, the run's policy plans that product instead of its own, without
    training (:class:`hrcd.learn.policy.Policy`). A generalist run (``hrcd train
    --products``) has no product of its own and needs one. ``samples`` > 1 reads the plan
    from the best of that many rollouts (:func:`hrcd.learn.acting.greedy_rollout`).
    """
    run = RunDir(run_dir)
    if run.is_generalist():
        if product is None:
            raise RunError(f"{run_dir}: a run on many products: give the one to plan (--product)")
        setup, rollout = load_policy_file(run.path / POLICY_FILE).plan(product, samples)
        return product, rollout, setup
    trained_on, cfg, setup, agent = load_policy(run_dir, last)
    policy = Policy(cfg, agent, {}, run.path, reward_scale=cfg.reward_scale)
    if product is not None:
        setup, rollout = policy.plan(product, samples)
        return product, rollout, setup
    _, rollout = policy.plan(trained_on, samples, setup=setup)
    return trained_on, rollout, setup


def run_plan_samples(run_dir: Path) -> int:
    """How many rollouts the run read its plans from (its ``plan_samples``; 1 where its
    config does not say: the greedy plan)."""
    try:
        value = RunDir(run_dir).read_config().get("plan_samples", 1)
    except RunError:
        return 1
    return value if isinstance(value, int) and 1 <= value <= MAX_SAMPLES else 1


def load_run(run_dir: Path, last: bool = False) -> tuple[Product, Plan | None, float]:
    """The product, the greedy plan of the run's best (or ``last``) policy and J* of a run
    directory."""
    product, rollout, setup = load_rollout(run_dir, last=last)
    return product, rollout.plan, setup.optimum
