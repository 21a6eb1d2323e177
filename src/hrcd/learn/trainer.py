"""A run of one algorithm on one product: :class:`~hrcd.learn.loop.RunLoop`'s loop with
the product's own vectorized env, a replay of whole episodes (or the online learner, which
keeps none), the greedy evaluation against J* and the best evaluated policy kept as the
run's result.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hrcd.basics.algorithms import algorithm
from hrcd.env.core import N_ACTIONS
from hrcd.env.features import member_features, task_features
from hrcd.learn.acting import (
    PLAN_TEMPERATURE,
    GreedyRollout,
    demonstration_batch,
    greedy_rollout,
    make_vec,
    q_temperature,
    scaled_rewards,
    scripted_batch,
)
from hrcd.learn.buffer import EpisodeBuffer
from hrcd.learn.config import TrainConfig, obs_options
from hrcd.learn.learner import Agent, QLearner, build_agent, build_mixer
from hrcd.learn.loop import RunLoop, TrainResult
from hrcd.learn.memory import check_memory
from hrcd.learn.online import OnlineLearner
from hrcd.learn.setup import TrainSetup
from hrcd.learn.sinks import Sink
from hrcd.planning.plan import Plan, at_optimum, gap, plan_from_json
from hrcd.product import Product
from hrcd.runs import converged_episode

__all__ = ["Trainer"]


class Trainer(RunLoop):
    """A run of one algorithm on one product (see the module docstring)."""

    def __init__(
        self,
        product: Product,
        config: TrainConfig,
        setup: TrainSetup,
        *,
        sinks: Sequence[Sink] = (),
        checkpoint: Path | None = None,
    ) -> None:
        super().__init__(config, sinks=sinks, checkpoint=checkpoint)
        self.product, self.setup = product, setup
        self.vec = make_vec(
            product, config, setup, config.num_envs, config.seed * 1000, not config.train_failures
        )
        # a short run needs no larger replay than its episodes, beside the pinned demonstrations
        pinned = config.demonstrations + config.self_imitation
        capacity = min(config.buffer_size, setup.episodes + config.num_envs + pinned)
        online = algorithm(config.algo).online
        if online:  # no replay: one round is held at a time
            capacity = config.num_envs
        check_memory(product, config, setup, capacity, self.vec.obs_size, self.vec.state_size)
        shape = (self.vec.obs_size, self.vec.state_size, N_ACTIONS)
        team = (task_features(product), self.vec.core.n_agents, member_features(product))
        if online:
            agent = build_agent(config, shape[0], N_ACTIONS)
            mixer = build_mixer(config, shape[1], *team)
            self.learner = OnlineLearner(config, agent, mixer, setup.gamma)
        else:
            self.learner = QLearner(config, *shape, setup.gamma, *team)
        self.buffer: EpisodeBuffer | None = (
            None
            if online
            else EpisodeBuffer(
                capacity,
                self.vec.core.max_steps,
                self.vec.obs_size,
                self.vec.state_size,
                N_ACTIONS,
                one_hot_obs=config.obs == "paper",
                n_agents=self.vec.core.n_agents,
                reserve=config.self_imitation,
            )
        )
        if config.demonstrations and self.buffer is not None:  # an online run keeps none
            demo = demonstration_batch(
                product, config, setup, self.agent, self.learner.device, config.demonstrations
            )
            self.buffer.pin(scaled_rewards(demo, config.reward_scale, setup.optimum))
        self.optimal_streak = 0
        self.last_rollout: GreedyRollout | None = None
        # the best policy evaluated so far: its episode, its rollout and its agent's weights
        # (TrainResult says why)
        self.best: tuple[int, GreedyRollout] | None = None
        self.best_agent: dict[str, torch.Tensor] | None = None

    @property
    def episodes(self) -> int:
        return self.setup.episodes

    @property
    def anneal(self) -> int:
        return self.setup.epsilon_anneal_episodes

    @property
    def eval_interval(self) -> int:
        return self.setup.eval_interval

    @property
    def agent(self) -> Agent:
        return self.learner.agent

    @property
    def optimum(self) -> float:
        return self.setup.optimum

    def evaluate(self) -> GreedyRollout:
        return greedy_rollout(
            self.product,
            self.agent,
            self.learner.device,
            self.setup.step_limit,
            options=obs_options(self.cfg),
            samples=self.cfg.plan_samples,
            temperature=q_temperature(PLAN_TEMPERATURE, self.optimum, self.cfg.reward_scale),
        )

    def collect_round(self, eps: float) -> tuple[list[float], int]:
        return self.collect_into(self.vec, self.buffer, self.setup, self.cfg.reward_scale, eps)

    def ready(self) -> bool:
        if isinstance(self.learner, OnlineLearner):
            return self.learner.has_round
        assert self.buffer is not None
        return self.buffer.size >= self.cfg.batch_size

    def update(self) -> float:
        """A replay learner's gradient step on a sampled batch, or the online learner's
        pass over its round."""
        if isinstance(self.learner, OnlineLearner):
            return self.learner.update(self.rng)
        assert self.buffer is not None
        return self.learner.update(*self.buffer.sample_marked(self.cfg.batch_size, self.rng))

    def evaluate_row(
        self, returns: list[float], losses: list[float], eps: float
    ) -> tuple[dict[str, float], bool]:
        rollout = self.last_rollout = self.evaluate()
        self._keep_best(rollout)
        row = self._row(rollout.plan, returns, losses, eps)
        optimal = rollout.plan is not None and at_optimum(rollout.plan.objective, self.optimum)
        self.optimal_streak = self.optimal_streak + 1 if optimal else 0
        c = self.cfg
        return row, c.stops_early and self.optimal_streak >= c.stop_after_optimal

    def finish(self, evaluated: bool) -> None:
        if self.last_rollout is None or not evaluated:
            self.last_rollout = self.evaluate()
            self._keep_best(self.last_rollout)

    def run(self) -> TrainResult:
        self.last_rollout = None
        self.loop()
        rollout = self.last_rollout
        assert rollout is not None
        result = self.best[1] if self.best is not None else rollout
        return TrainResult(
            self.cfg,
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
            self._imitate(rollout)

    def _imitate(self, rollout: GreedyRollout) -> None:
        """With ``self_imitation``: the best plan found so far, walked, in the replay's
        reserved slots in place of the one before (TrainConfig.self_imitation)."""
        c = self.cfg
        if not c.self_imitation or self.buffer is None:
            return
        walked = scripted_batch(
            self.product,
            c,
            self.setup,
            self.agent,
            self.learner.device,
            rollout.actions,
            c.self_imitation,
        )
        self.buffer.pin(scaled_rewards(walked, c.reward_scale, self.setup.optimum))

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
    def extra_counters(self) -> dict[str, Any]:
        return {"optimal_streak": self.optimal_streak}

    def extra_state(self) -> dict[str, Any]:
        return {
            "setup": self.setup.to_dict(),
            "env_rngs": json.dumps([r.bit_generator.state for r in self.vec.rngs]),
            "best": "" if self.best is None else json.dumps(_best_json(*self.best)),
            "best_agent": self.best_agent or {},
        }

    def load_extra_state(self, state: Mapping[str, Any]) -> None:
        self.optimal_streak = state["counters"]["optimal_streak"]
        for r, s in zip(self.vec.rngs, json.loads(state["env_rngs"]), strict=True):
            r.bit_generator.state = s
        if state["best"]:  # empty before any evaluation finished a plan
            best = json.loads(state["best"])
            plan = plan_from_json(self.product, best["plan"])
            actions = tuple((int(h), int(r)) for h, r in best["actions"])
            self.best = (int(best["episode"]), GreedyRollout(plan, float(best["cost"]), actions))
            self.best_agent = dict(state["best_agent"])
            self._imitate(self.best[1])  # the replay is not checkpointed: pin it again


def _best_json(episode: int, rollout: GreedyRollout) -> dict[str, Any]:
    assert rollout.plan is not None
    return {
        "episode": episode,
        "plan": rollout.plan.to_json(),
        "cost": rollout.cost,
        "actions": [list(a) for a in rollout.actions],
    }
