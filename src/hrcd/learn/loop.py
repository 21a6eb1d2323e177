"""The training loop (paper Fig. 8; EPyMARL's run loop): collect, update, evaluate, stop.

One loop (:class:`RunLoop`) serves a run on one product (:class:`Trainer`) and a run on
many (:class:`hrcd.learn.generalist.GeneralistTrainer`); each says where its episodes come
from, what an update samples and what an evaluation measures. Every iteration collects
``num_envs`` episodes with ε-greedy agents in a vectorized env and stores them whole; once
a replay holds a batch, the learner takes ``updates_per_iteration`` gradient steps on
sampled episodes; the target networks are copied every ``target_update_interval``
episodes. Every ``eval_interval`` episodes the policy is evaluated and the row of figures
goes to every sink; every ``checkpoint_interval`` episodes (and at the end) the run is
saved whole but for its replay, so that it resumes. The run stops at its episode or wall
budget, or when its evaluation says so.

On one product the evaluation rolls the greedy policy out in the deterministic env and
compares its plan's J with J*; the run stops once that plan has been at J* for
``stop_after_optimal`` evaluations in a row. The loop is given J*, γ and the step limit
(:class:`~hrcd.learn.setup.TrainSetup`): it never calls the solver.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hrcd.basics.files import atomic_path
from hrcd.env.vector import VecEnv
from hrcd.learn.acting import (
    GreedyRollout,
    collect,
    scaled_rewards,
)
from hrcd.learn.buffer import EpisodeBuffer
from hrcd.learn.config import TrainConfig, epsilon_at
from hrcd.learn.learner import QLearner
from hrcd.learn.online import OnlineLearner
from hrcd.learn.setup import TrainSetup
from hrcd.learn.sinks import Sink
from hrcd.planning.plan import Plan, gap

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "RunLoop", "TrainResult"]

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


class RunLoop:
    """The one run loop (see the module docstring). A subclass sets the budget and the
    learner and says how a round is collected (:meth:`collect_round`), whether an update
    can sample (:meth:`ready`), what one update is (:meth:`update`), what an evaluation
    measures (:meth:`evaluate_row`) and what of it a checkpoint keeps (:meth:`extra_state`)."""

    cfg: TrainConfig
    learner: QLearner | OnlineLearner

    def __init__(
        self, config: TrainConfig, *, sinks: Sequence[Sink] = (), checkpoint: Path | None = None
    ) -> None:
        self.cfg, self.sinks, self.checkpoint = config, list(sinks), checkpoint
        # --- seeding: one labelled block; every source of randomness derives from the seed
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.episode = self.env_steps = self.last_target_update = 0
        self.wall = 0.0
        self.metrics: list[dict[str, float]] = []

    # ------------------------------------------------------------------- the subclass's
    @property
    def episodes(self) -> int:
        """The episode budget."""
        raise NotImplementedError

    @property
    def anneal(self) -> int:
        """Episodes over which ε falls."""
        raise NotImplementedError

    @property
    def eval_interval(self) -> int:
        raise NotImplementedError

    def collect_round(self, eps: float) -> tuple[list[float], int]:
        """Collect episodes into replay (``self.episode`` counts them): their returns and
        environment steps."""
        raise NotImplementedError

    def ready(self) -> bool:
        raise NotImplementedError

    def update(self) -> float:
        raise NotImplementedError

    def evaluate_row(
        self, returns: list[float], losses: list[float], eps: float
    ) -> tuple[dict[str, float], bool]:
        """The evaluation's row, and whether the run stops here."""
        raise NotImplementedError

    def finish(self, evaluated: bool) -> None:
        """At the end of the budget (``evaluated``: the last row is of this episode)."""

    def extra_state(self) -> dict[str, Any]:
        return {}

    def load_extra_state(self, state: Mapping[str, Any]) -> None:
        pass

    # ------------------------------------------------------------------------ the loop
    def collect_into(
        self,
        vec: VecEnv,
        buffer: EpisodeBuffer | None,
        setup: TrainSetup,
        scale: float | None,
        eps: float,
    ) -> tuple[list[float], int]:
        """One round of ``num_envs`` ε-greedy episodes of ``vec`` into ``buffer`` (rewards ×
        ``scale`` / J*), or for the online learner (no ``buffer``) the round it learns from
        next: their returns and environment steps."""
        c = self.cfg
        batch, rets, lengths = collect(
            vec,
            self.learner.agent,
            eps,
            self.rng,
            masked=c.masked,
            device=self.learner.device,
            shaping_gamma=setup.gamma if c.shaping else None,
            timeout_charge=c.timeout_charge,
            explore_moves=c.explore_moves,
            refund_walking=c.refund_walking,
        )
        scaled = scaled_rewards(batch, scale, setup.optimum)
        if buffer is not None:
            buffer.add(scaled)
        else:
            assert isinstance(self.learner, OnlineLearner)
            self.learner.begin_round(scaled)
        self.episode += c.num_envs
        return rets.tolist(), int(lengths.sum())

    def epsilon(self) -> float:
        return epsilon_at(self.cfg, self.episode, self.anneal)

    def loop(self) -> None:
        c = self.cfg
        start = time.perf_counter() - self.wall
        returns: list[float] = []
        losses: list[float] = []
        every = self.eval_interval
        next_eval = (self.episode // every + 1) * every
        next_ckpt = self.episode + c.checkpoint_interval
        try:
            while self.episode < self.episodes:
                if c.seconds is not None and time.perf_counter() - start >= c.seconds:
                    break
                eps = self.epsilon()
                rets, steps = self.collect_round(eps)
                self.env_steps += steps
                returns += rets
                if self.ready():
                    losses += [self.update() for _ in range(c.updates_per_iteration)]
                if self.episode - self.last_target_update >= c.target_update_interval:
                    self.learner.update_targets()
                    self.last_target_update = self.episode
                if self.episode >= next_eval:
                    next_eval = (self.episode // every + 1) * every
                    self.wall = time.perf_counter() - start
                    row, stop = self.evaluate_row(returns, losses, eps)
                    returns, losses = [], []
                    self.metrics.append(row)
                    for sink in self.sinks:
                        sink.write(row)
                    if stop:
                        break
                if self.checkpoint is not None and self.episode >= next_ckpt:
                    next_ckpt = (self.episode // c.checkpoint_interval + 1) * c.checkpoint_interval
                    self.wall = time.perf_counter() - start
                    self.save_checkpoint()
            self.wall = time.perf_counter() - start
            self.finish(bool(self.metrics) and self.metrics[-1]["episode"] == self.episode)
            if self.checkpoint is not None:
                self.save_checkpoint()
        finally:
            for sink in self.sinks:
                sink.close()

    # -------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "config": self.cfg.to_dict(),
            **self.learner.state_dict(),
            "counters": {
                "episode": self.episode,
                "env_steps": self.env_steps,
                "updates": self.learner.updates,
                "wall": self.wall,
                "last_target_update": self.last_target_update,
                **self.extra_counters(),
            },
            "torch_rng": torch.get_rng_state(),
            "rng": json.dumps(self.rng.bit_generator.state),
            **self.extra_state(),
        }

    def extra_counters(self) -> dict[str, Any]:
        return {}

    def save_checkpoint(self) -> None:
        assert self.checkpoint is not None
        with atomic_path(self.checkpoint) as tmp:
            torch.save(self.state_dict(), tmp)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state)
        k = state["counters"]
        self.episode, self.env_steps = k["episode"], k["env_steps"]
        self.learner.updates = k["updates"]
        self.wall = k["wall"]
        self.last_target_update = k["last_target_update"]
        torch.set_rng_state(state["torch_rng"])
        self.rng.bit_generator.state = json.loads(state["rng"])
        self.load_extra_state(state)
