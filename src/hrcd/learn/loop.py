"""The training loop (paper Fig. 8; EPyMARL's run loop): collect, update, evaluate, stop.

Every iteration collects ``num_envs`` episodes with ε-greedy agents in the vectorized env
and stores them whole; once the buffer holds a batch, the learner takes
``updates_per_iteration`` gradient steps on sampled episodes; the target networks are copied
every ``target_update_interval`` episodes. Every ``eval_interval`` episodes the greedy
policy is rolled out in the deterministic env and its plan's J compared with J*; the row of
figures goes to every sink. The run stops at its episode or wall budget, or once the greedy
plan has been at J* for ``stop_after_optimal`` evaluations in a row.

The loop is given J*, γ and the step limit (:class:`~hrcd.learn.config.TrainSetup`): it
never calls the solver.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hrcd.env.core import N_ACTIONS
from hrcd.env.features import task_features
from hrcd.env.vector import VecEnv
from hrcd.files import atomic_path
from hrcd.learn.acting import (
    PLAN_TEMPERATURE,
    GreedyRollout,
    collect,
    greedy_rollout,
    q_temperature,
    rollout_memory,
)
from hrcd.learn.buffer import EpisodeBatch, EpisodeBuffer
from hrcd.learn.config import TrainConfig, epsilon_at, obs_options
from hrcd.learn.learner import Agent, QLearner
from hrcd.learn.setup import TrainSetup
from hrcd.learn.sinks import Sink
from hrcd.limits import TooLargeError, format_bytes, memory_limit
from hrcd.product import Product
from hrcd.runs import converged_episode
from hrcd.schedule import Plan, at_optimum, gap, plan_from_json

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "TrainResult",
    "Trainer",
    "demonstration_batch",
    "make_vec",
]

CHECKPOINT_FORMAT, CHECKPOINT_VERSION = "hrcd-checkpoint", 2
"""What ``checkpoint.pt`` says it is: a loader refuses another format or version in one
line rather than misread it."""


@dataclass
class TrainResult:
    """What a run hands over. Its result is the best policy it evaluated (the least J of any
    evaluation's plan, the earliest on ties), as stable-baselines' ``EvalCallback`` keeps
    ``best_model``: a run can end on a worse policy than one it had, and the plan is what
    the user came for. The last policy's plan is kept beside it."""

    config: TrainConfig
    plan: Plan | None
    """The best evaluated policy's plan (None if no evaluation's rollout finished)."""
    optimum: float
    """J* of the product (CP-SAT)."""
    metrics: list[dict[str, float]]
    converged_episode: int | None
    """First evaluation episode from which the greedy plan stayed at J* to the end."""
    run_dir: Path | None = None
    updates: int = 0
    episode_cost: float | None = None
    """−return of the result's greedy episode in the grid world (J plus walking, waiting)."""
    best_episode: int | None = None
    """The training episode of the evaluation that gave ``plan``."""
    rollout: GreedyRollout | None = None
    """The result's rollout, its joint actions included (the last one where none finished)."""
    setup: TrainSetup | None = None
    last_plan: Plan | None = None
    """The plan of the policy at the end of training (None: its rollout did not finish)."""
    last_rollout: GreedyRollout | None = None

    @property
    def gap(self) -> float | None:
        return None if self.plan is None else gap(self.plan.objective, self.optimum)

    @property
    def last_gap(self) -> float | None:
        return None if self.last_plan is None else gap(self.last_plan.objective, self.optimum)


def memory_estimate(
    config: TrainConfig, step_limit: int, capacity: int, obs_size: int, state_size: int
) -> int:
    """Bytes a run allocates for its episodes: the replay buffer, one iteration's collection,
    a sampled batch (three copies: the batch, its float observations, the unroll) and the
    rollouts each evaluation reads its plan from (``plan_samples``)."""
    T = step_limit
    obs_bytes = 1 if config.obs == "paper" else 4  # as EpisodeBuffer stores them
    per_step = 2 * obs_bytes * obs_size + 4 * state_size + 8 + 24  # obs, state, masks, the rest
    replay = capacity * (T + 1) * per_step
    collect = config.num_envs * (T + 1) * (8 * obs_size + 4 * state_size + 48)
    batch = (
        3 * config.batch_size * (T + 1) * (8 * obs_size + 4 * state_size + 8 * config.hidden_dim)
    )
    hidden = 4 * config.hidden_dim  # an LSTM's gates
    plans = rollout_memory(config.plan_samples, obs_size, state_size, hidden, step_limit)
    return replay + collect + batch + plans


def check_memory(
    product: Product,
    config: TrainConfig,
    setup: TrainSetup,
    capacity: int,
    obs_size: int,
    state_size: int,
) -> None:
    """Refuse a run whose episode arrays would not fit in memory, before allocating them."""
    need = memory_estimate(config, setup.step_limit, capacity, obs_size, state_size)
    limit = memory_limit()
    if need > limit:
        raise TooLargeError(
            f"{product.source}: training would need about {format_bytes(need)} for its "
            f"episodes (up to {setup.step_limit:,} steps each, a replay of {capacity} "
            f"episodes, {len(product.tasks)} tasks in the state); the limit here is "
            f"{format_bytes(limit)}: lower TrainConfig.buffer_size, episode_limit or "
            "plan_samples, or set HRCD_MEMORY_GIB"
        )


def make_vec(
    product: Product,
    config: TrainConfig,
    setup: TrainSetup,
    num_envs: int,
    seed: int,
    deterministic: bool,
) -> VecEnv:
    """The vectorized env as a run's config and setup make it."""
    c = config
    return VecEnv(
        product,
        num_envs,
        seed=seed,
        deterministic=deterministic,
        max_steps=setup.step_limit,
        **obs_options(c),
        lag_weight=c.shaping_lag if c.shaping else None,
        walk_weight=c.shaping_walk if c.shaping else 0.0,
        backend=c.env_backend,
    )


def scaled_rewards(batch: EpisodeBatch, scale: float | None, optimum: float) -> EpisodeBatch:
    """``batch`` with its rewards × ``scale`` / J* (``optimum``); unchanged for None."""
    if scale is None:
        return batch
    return batch._replace(reward=batch.reward * (scale / max(optimum, 1e-9)))


def demonstration_batch(
    product: Product,
    config: TrainConfig,
    setup: TrainSetup,
    agent: Agent,
    device: torch.device,
    copies: int,
) -> EpisodeBatch:
    """The solver's plan walked through the env, stored as a trainer stores its own
    episodes (same observations, shaping and termination), ``copies`` times."""
    c, demo = config, setup.demonstration
    if not demo:
        raise ValueError("demonstrations asked for, but the setup carries none")
    batch, _, _ = collect(
        make_vec(product, c, setup, 1, 0, True),
        agent,
        0.0,
        np.random.default_rng(0),  # not the run's generator: it is not drawn from
        masked=c.masked,
        device=device,
        shaping_gamma=setup.gamma if c.shaping else None,
        timeout_charge=c.timeout_charge,
        scripted=demo,
    )
    return EpisodeBatch(*(x.repeat_interleave(copies, dim=0) for x in batch))


class Trainer:
    """The run loop of one algorithm on one product (see the module docstring)."""

    def __init__(
        self,
        product: Product,
        config: TrainConfig,
        setup: TrainSetup,
        *,
        sinks: Sequence[Sink] = (),
        checkpoint: Path | None = None,
    ) -> None:
        self.product, self.cfg, self.setup = product, config, setup
        self.sinks, self.checkpoint = list(sinks), checkpoint
        # --- seeding: one labelled block; every source of randomness derives from the seed
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.vec = self._env(
            config.num_envs, seed=config.seed * 1000, deterministic=not config.train_failures
        )
        # a short run needs no larger replay than its episodes, beside the pinned demonstrations
        capacity = min(config.buffer_size, setup.episodes + config.num_envs + config.demonstrations)
        check_memory(product, config, setup, capacity, self.vec.obs_size, self.vec.state_size)
        self.learner = QLearner(
            config,
            self.vec.obs_size,
            self.vec.state_size,
            N_ACTIONS,
            setup.gamma,
            task_features(product),
        )
        self.buffer = EpisodeBuffer(
            capacity,
            self.vec.core.max_steps,
            self.vec.obs_size,
            self.vec.state_size,
            N_ACTIONS,
            one_hot_obs=config.obs == "paper",
        )
        if config.demonstrations:
            demo = self._demonstration(config.demonstrations)
            self.buffer.pin(scaled_rewards(demo, config.reward_scale, setup.optimum))
        self.episode = self.env_steps = self.last_target_update = 0
        self.wall = 0.0
        self.metrics: list[dict[str, float]] = []
        self.optimal_streak = 0
        # the best policy evaluated so far: its episode, its rollout and its agent's weights
        # (TrainResult says why)
        self.best: tuple[int, GreedyRollout] | None = None
        self.best_agent: dict[str, torch.Tensor] | None = None

    def _env(self, num_envs: int, *, seed: int, deterministic: bool) -> VecEnv:
        return make_vec(self.product, self.cfg, self.setup, num_envs, seed, deterministic)

    def _demonstration(self, copies: int) -> EpisodeBatch:
        return demonstration_batch(
            self.product, self.cfg, self.setup, self.agent, self.learner.device, copies
        )

    @property
    def agent(self) -> Agent:
        return self.learner.agent

    @property
    def optimum(self) -> float:
        return self.setup.optimum

    def epsilon(self) -> float:
        return epsilon_at(self.cfg, self.episode, self.setup.epsilon_anneal_episodes)

    def evaluate(self) -> GreedyRollout:
        return greedy_rollout(
            self.product,
            self.agent,
            self.learner.device,
            self.setup.step_limit,
            task_view=self.cfg.obs == "features",
            samples=self.cfg.plan_samples,
            temperature=q_temperature(PLAN_TEMPERATURE, self.optimum, self.cfg.reward_scale),
        )

    def run(self) -> TrainResult:
        c = self.cfg
        start = time.perf_counter() - self.wall
        returns: list[float] = []
        losses: list[float] = []
        every = self.setup.eval_interval
        next_eval = self.episode + every
        next_ckpt = self.episode + c.checkpoint_interval
        rollout: GreedyRollout | None = None
        try:
            while self.episode < self.setup.episodes:
                if c.seconds is not None and time.perf_counter() - start >= c.seconds:
                    break
                eps = self.epsilon()
                batch, rets, lengths = collect(
                    self.vec,
                    self.agent,
                    eps,
                    self.rng,
                    masked=c.masked,
                    device=self.learner.device,
                    shaping_gamma=self.setup.gamma if c.shaping else None,
                    timeout_charge=c.timeout_charge,
                )
                self.buffer.add(scaled_rewards(batch, c.reward_scale, self.optimum))
                self.episode += c.num_envs
                self.env_steps += int(lengths.sum())
                returns += rets.tolist()
                if self.buffer.size >= c.batch_size:
                    losses += [
                        self.learner.update(*self.buffer.sample_marked(c.batch_size, self.rng))
                        for _ in range(c.updates_per_iteration)
                    ]
                if self.episode - self.last_target_update >= c.target_update_interval:
                    self.learner.update_targets()
                    self.last_target_update = self.episode
                if self.episode >= next_eval:
                    next_eval = (self.episode // every + 1) * every
                    self.wall = time.perf_counter() - start
                    rollout = self.evaluate()
                    self._keep_best(rollout)
                    row = self._row(rollout.plan, returns, losses, eps)
                    returns, losses = [], []
                    self.metrics.append(row)
                    for sink in self.sinks:
                        sink.write(row)
                    optimal = rollout.plan is not None and at_optimum(
                        rollout.plan.objective, self.optimum
                    )
                    self.optimal_streak = self.optimal_streak + 1 if optimal else 0
                    if c.stops_early and self.optimal_streak >= c.stop_after_optimal:
                        break
                if self.checkpoint is not None and self.episode >= next_ckpt:
                    next_ckpt = (self.episode // c.checkpoint_interval + 1) * c.checkpoint_interval
                    self.wall = time.perf_counter() - start
                    self.save_checkpoint()
            self.wall = time.perf_counter() - start
            if rollout is None or not self.metrics or self.metrics[-1]["episode"] != self.episode:
                rollout = self.evaluate()
                self._keep_best(rollout)
            if self.checkpoint is not None:
                self.save_checkpoint()
        finally:
            for sink in self.sinks:
                sink.close()
        result = self.best[1] if self.best is not None else rollout
        return TrainResult(
            c,
            result.plan,
            self.optimum,
            self.metrics,
            converged_episode(self.metrics, self.optimum),
            self.checkpoint.parent if self.checkpoint is not None else None,
            self.learner.updates,
            result.cost,
            best_episode=self.best[0] if self.best else None,
            rollout=result,
            setup=self.setup,
            last_plan=rollout.plan,
            last_rollout=rollout,
        )

    def _keep_best(self, rollout: GreedyRollout) -> None:
        plan = rollout.plan
        if plan is None:
            return
        held = self.best[1].plan if self.best is not None else None
        if held is None or plan.objective < held.objective:
            self.best = (self.episode, rollout)
            weights = self.agent.state_dict()
            self.best_agent = {k: v.detach().cpu().clone() for k, v in weights.items()}

    def _row(
        self, plan: Plan | None, returns: list[float], losses: list[float], eps: float
    ) -> dict[str, float]:
        j = plan.objective if plan is not None else math.nan
        return {
            "episode": self.episode,
            "env_steps": self.env_steps,
            "wall_seconds": round(self.wall, 3),
            "train_return": float(np.mean(returns)) if returns else math.nan,
            # mean |J_episode − J*| of the same episodes (Table 7's stability, per window)
            "train_deviation": (
                float(np.mean(np.abs(-np.asarray(returns) - self.optimum))) if returns else math.nan
            ),
            "plan_objective": j,
            "gap": gap(j, self.optimum),
            "epsilon": round(eps, 6),
            "loss": float(np.mean(losses)) if losses else math.nan,
        }

    # -------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "config": self.cfg.to_dict(),
            "setup": self.setup.to_dict(),
            **self.learner.state_dict(),
            "counters": {
                "episode": self.episode,
                "env_steps": self.env_steps,
                "updates": self.learner.updates,
                "wall": self.wall,
                "last_target_update": self.last_target_update,
                "optimal_streak": self.optimal_streak,
            },
            "torch_rng": torch.get_rng_state(),
            "rng": json.dumps(self.rng.bit_generator.state),
            "env_rngs": json.dumps([r.bit_generator.state for r in self.vec.rngs]),
            "best": "" if self.best is None else json.dumps(_best_json(*self.best)),
            "best_agent": self.best_agent or {},
        }

    def save_checkpoint(self) -> None:
        assert self.checkpoint is not None
        with atomic_path(self.checkpoint) as tmp:
            torch.save(self.state_dict(), tmp)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state)
        k = state["counters"]
        self.episode, self.env_steps = k["episode"], k["env_steps"]
        self.learner.updates = k["updates"]
        self.wall, self.optimal_streak = k["wall"], k["optimal_streak"]
        self.last_target_update = k["last_target_update"]
        torch.set_rng_state(state["torch_rng"])
        self.rng.bit_generator.state = json.loads(state["rng"])
        for r, s in zip(self.vec.rngs, json.loads(state["env_rngs"]), strict=True):
            r.bit_generator.state = s
        if state["best"]:  # empty before any evaluation finished a plan
            best = json.loads(state["best"])
            plan = plan_from_json(self.product, best["plan"])
            actions = tuple((int(h), int(r)) for h, r in best["actions"])
            self.best = (int(best["episode"]), GreedyRollout(plan, float(best["cost"]), actions))
            self.best_agent = dict(state["best_agent"])


def _best_json(episode: int, rollout: GreedyRollout) -> dict[str, Any]:
    assert rollout.plan is not None
    return {
        "episode": episode,
        "plan": rollout.plan.to_json(),
        "cost": rollout.cost,
        "actions": [list(a) for a in rollout.actions],
    }
