"""One policy for many products (``hrcd train --products SPEC``): a generalist.

The agents see each viewed block's features (``obs="features"``, scaled within its product)
and QMIX mixes with the attention mixer, whose weights do not depend on the number of tasks,
so one set of weights acts on any product. Training holds a pool of products; each
collection round (``num_envs`` parallel episodes) draws one of them. Each product keeps its
episodes in a replay of its own (a product's states have its own length), and each gradient
step takes a batch of one product, the mixer given that product's task features and γ.
Rewards are divided by the product's J* (× 100), so that a product with large costs does
not outweigh the others; a product's greedy policy is unchanged by that.

A generated pool streams: every ``new`` episodes the oldest product leaves (with its
episodes) and the generator's next one comes in, with two collection rounds of its own, so a
run sees hundreds of products while holding ``count``. Measured (docs/generalization.md): a
fixed pool of 32 is learned (every pool product planned within a few percent) but not
generalized from.

The run is :class:`~hrcd.learn.loop.RunLoop`'s, as a run on one product is. Every
``eval_interval`` episodes the greedy policy plans a fixed held-out set of products it never
trains on, zero-shot, and the row (finished plans, median and worst gap to J*) goes to
``DIR/zero_shot.csv``. The policy at the end (not the best on the held-out set, which would
make that set part of training) is written to ``DIR/policy.pt`` (:mod:`hrcd.learn.policy`).
Every ``checkpoint_interval`` episodes the run is saved to ``DIR/checkpoint.pt`` (the
networks, optimiser, counters, generators, and which products the pool holds; not the
replays, which refill), and :func:`hrcd.learn.training.resume_generalist` continues it
from there.

The pools (a directory, or a generator range that streams) are :mod:`hrcd.learn.pool`'s.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.console import Console

from hrcd.basics.algorithms import algorithm
from hrcd.basics.limits import TooLargeError, format_bytes, memory_limit
from hrcd.env.core import N_ACTIONS, Core
from hrcd.env.features import member_features, task_features
from hrcd.env.vector import VecEnv
from hrcd.env.walk import WalkError
from hrcd.learn.acting import demonstration_batch, greedy_rollout, make_vec, scaled_rewards
from hrcd.learn.buffer import EpisodeBatch, EpisodeBuffer
from hrcd.learn.config import TrainConfig, obs_options
from hrcd.learn.learner import QLearner
from hrcd.learn.loop import RunLoop
from hrcd.learn.memory import memory_estimate
from hrcd.learn.modules import AttentionMixer
from hrcd.learn.policy import POLICY_FILE, REWARD_SCALE, save_policy
from hrcd.learn.setup import TrainSetup, planning_config, solve_setup
from hrcd.learn.sinks import RowsSink
from hrcd.planning.plan import gap
from hrcd.product import Product
from hrcd.runs import RunDir
from hrcd.runs.rundir import ZERO_SHOT, ZERO_SHOT_FILE

__all__ = [
    "GENERALIST_EPISODES",
    "GeneralistTrainer",
    "check_config",
]

GENERALIST_EPISODES = 20_000
"""The default episode budget of a run on many products (5 × the paper module's)."""
GENERALIST_EVAL_INTERVAL = 512


@dataclass
class _Member:
    """One product of the pool or the held-out set, with what training it needs."""

    product: Product
    setup: TrainSetup
    features: torch.Tensor
    members: torch.Tensor
    """Its team's member features (hrcd.env.features.member_features)."""
    k: int = -1
    """Its index in the stream (a directory pool's: in the pool), to rebuild it on resume."""
    vec: VecEnv | None = None
    buffer: EpisodeBuffer | None = None


def check_config(config: TrainConfig) -> None:
    """Refuse (``ValueError``) a config a run on many products cannot train, or one with a
    setting it would ignore."""
    if not config.task_view:
        raise ValueError("a policy for many products needs obs=features (or capabilities)")
    if config.reward_scale is not None:  # a setting the run would otherwise ignore
        raise ValueError(
            "a run on many products scales each product's rewards by its own J* "
            f"(× {REWARD_SCALE:g}); reward_scale is for a run on one product"
        )
    if config.self_imitation:  # each product's best plan would need its own reserved slots
        raise ValueError("self_imitation is for a run on one product")
    if config.algo == "qmix" and config.mixer != "attention":
        raise ValueError(
            "the hypernetwork mixer reads one product's fixed-length state: "
            "use mixer=attention (or algo vdn or iql)"
        )


class GeneralistTrainer(RunLoop):
    """A run on many products (see the module docstring). ``source`` gives product k of
    the stream (k counting on from the first pool), every ``new_every`` episodes;
    ``members`` rebuilds a resumed run's pool from the products' indices (its checkpoint's)."""

    def __init__(
        self,
        pool: list[Product],
        held_out: list[Product],
        config: TrainConfig,
        *,
        source: Callable[[int], Product] | None = None,
        new_every: int = 0,
        run_dir: Path | None = None,
        console: Console | None = None,
        members: list[int] | None = None,
    ) -> None:
        check_config(config)
        sizes = {len(p.team) for p in [*pool, *held_out]}
        if len(sizes) > 1 and not config.by_capability:
            raise ValueError(
                "products with teams of different sizes need obs=capabilities (the agent "
                "id's one-hot has the team's size)"
            )
        checkpoint = RunDir(run_dir).checkpoint_path if run_dir is not None else None
        sinks = [RowsSink(run_dir / ZERO_SHOT_FILE, ZERO_SHOT)] if run_dir is not None else []
        super().__init__(config, sinks=sinks, checkpoint=checkpoint)
        self.run_dir, self.console = run_dir, console
        self.source, self.new_every = source, new_every if source is not None else 0
        self._episodes = config.episodes or GENERALIST_EPISODES
        self._anneal = config.epsilon_anneal_episodes or self._episodes // 2
        self._eval_interval = config.eval_interval or GENERALIST_EVAL_INTERVAL
        self.next_new = self.new_every
        # each product's own replay: pinned demonstrations, then at least two batches
        self.capacity = max(2 * config.batch_size, config.buffer_size // len(pool))
        self.held_out = [self._member(p, demonstration=False) for p in held_out]
        self.next_k, self.skipped = len(pool), 0  # the stream's next product; unwalkable ones
        if members is None:
            solved = [self._solved_or_next(p, k) for k, p in enumerate(pool)]
        else:
            solved = [self._member(self._product_at(k, pool), k=k) for k in members]
        self._check_memory(solved)
        first = solved[0]
        vec = make_vec(first.product, config, first.setup, 1, 0, True)
        if algorithm(config.algo).online:
            raise ValueError(
                f"{config.algo}: a run on many products (--products) learns with a replay; "
                "give qmix or vdn (the online learner trains on one product)"
            )
        self.learner: QLearner = QLearner(
            config,
            vec.obs_size,
            vec.state_size,
            N_ACTIONS,
            first.setup.gamma,
            first.features.numpy(),
            vec.core.n_agents,
            first.members.numpy(),
        )
        # the policy evaluated and written: the latest agent, or a moving average of it
        self.policy = (
            copy.deepcopy(self.learner.agent) if config.policy_average else self.learner.agent
        )
        self.drawn = 0  # products that entered the pool
        self.names: list[str] = []
        self.members = [self._enter(m) for m in solved]

    @property
    def episodes(self) -> int:
        return self._episodes

    @property
    def anneal(self) -> int:
        return self._anneal

    @property
    def eval_interval(self) -> int:
        return self._eval_interval

    @property
    def rows(self) -> list[dict[str, float]]:
        """The zero-shot rows so far (as zero_shot.csv holds them)."""
        return self.metrics

    def _product_at(self, k: int, pool: list[Product]) -> Product:
        return self.source(k) if self.source is not None else pool[k]

    def _member(self, product: Product, *, demonstration: bool = True, k: int = -1) -> _Member:
        """The product solved (J*, γ, step limit; and the walked demonstration when the
        config asks for one and ``demonstration``: a held-out product needs none)."""
        cfg = self.cfg if demonstration else planning_config(self.cfg)
        setup, _ = solve_setup(product, cfg)
        return _Member(
            product,
            setup,
            torch.from_numpy(task_features(product)),
            torch.from_numpy(member_features(product)),
            k,
        )

    def _solved_or_next(self, product: Product, k: int) -> _Member:
        """``product`` (index ``k``) solved; where its optimal plan cannot be walked through
        the grid world for a demonstration (the walker gives up on some DAG products), the
        stream's next product instead (without a stream, the error names the product)."""
        while True:
            try:
                return self._member(product, k=k)
            except WalkError:
                if self.source is None:
                    raise
                self.skipped += 1
                k, self.next_k = self.next_k, self.next_k + 1
                product = self.source(k)

    def describe(self) -> str:
        """One line saying what the run will do."""
        c, n = self.cfg, len(self.members)
        pool = (
            f"{n} products at a time, a new one every {self.new_every:,} episodes"
            if self.new_every
            else f"a fixed pool of {n} products"
        )
        demo = (
            f"; learns from demonstrations ({c.demonstrations} of the solver's plan per "
            "product), not pure RL"
            if c.demonstrations
            else ""
        )
        return (
            f"{c.algo} on many products: {pool}; zero-shot on {len(self.held_out)} held-out "
            f"products every {self.eval_interval:,} episodes; budget {self.episodes:,} "
            f"episodes, ε {c.epsilon_start:g} → {c.epsilon_finish:g} over {self.anneal:,}{demo}"
        )

    def _check_memory(self, pool: list[_Member]) -> None:
        """Refuse a pool whose replays would not fit, before allocating them: ``count``
        products as large as the largest of the first pool (streamed ones are drawn from the
        same range)."""
        c = self.cfg
        core = Core(max(pool, key=lambda m: len(m.product.tasks)).product, 1, obs_options(c))
        limit = max(m.setup.step_limit for m in pool)
        each = memory_estimate(
            c, limit, self.capacity + c.demonstrations, core.obs_size, core.state_size
        )
        if len(pool) * each > memory_limit():
            raise TooLargeError(
                f"a pool of {len(pool)} products would need about "
                f"{format_bytes(len(pool) * each)} for their episodes; the limit here is "
                f"{format_bytes(memory_limit())}: a smaller count, buffer_size or "
                "episode_limit, or set HRCD_MEMORY_GIB"
            )

    def _enter(self, m: _Member) -> _Member:
        """A product joins the pool: its env (seeded by its place in the stream), its replay
        and, with demonstrations, its walked optimal plan pinned there."""
        c, product = self.cfg, m.product
        m.vec = make_vec(product, c, m.setup, c.num_envs, c.seed * 1000 + self.drawn, True)
        m.buffer = EpisodeBuffer(
            self.capacity + c.demonstrations,
            m.setup.step_limit,
            m.vec.obs_size,
            m.vec.state_size,
            N_ACTIONS,
            n_agents=m.vec.core.n_agents,
            one_hot_obs=False,
        )
        if c.demonstrations:
            m.buffer.pin(self._scaled(m, self._demonstration(m)))
        self.drawn += 1
        self.names.append(product.name)
        return m

    def _demonstration(self, m: _Member) -> EpisodeBatch:
        return demonstration_batch(
            m.product,
            self.cfg,
            m.setup,
            self.learner.agent,
            self.learner.device,
            self.cfg.demonstrations,
        )

    @staticmethod
    def _scaled(m: _Member, batch: EpisodeBatch) -> EpisodeBatch:
        return scaled_rewards(batch, REWARD_SCALE, m.setup.optimum)

    def _update(self, m: _Member) -> float:
        assert m.buffer is not None
        learner = self.learner
        learner.gamma = m.setup.gamma
        for mixer in (learner.mixer, learner.target_mixer):
            if isinstance(mixer, AttentionMixer):
                mixer.set_tasks(m.features, m.members if mixer.by_capability else None)
        loss = learner.update(*m.buffer.sample_marked(self.cfg.batch_size, self.rng))
        if self.policy is not learner.agent:
            decay = self.cfg.policy_average
            with torch.no_grad():
                for avg, p in zip(
                    self.policy.parameters(), learner.agent.parameters(), strict=True
                ):
                    avg.mul_(decay).add_(p, alpha=1.0 - decay)
        return loss

    def evaluate(self) -> list[float]:
        """The held-out set's gaps to J*, zero-shot (inf where the rollout does not finish)."""
        gaps = []
        for m in self.held_out:
            r = greedy_rollout(
                m.product,
                self.policy,
                self.learner.device,
                m.setup.step_limit,
                options=obs_options(self.cfg),
            )
            gaps.append(math.inf if r.plan is None else gap(r.plan.objective, m.setup.optimum))
        return gaps

    def _collect(self, m: _Member) -> int:
        """One round of ``num_envs`` episodes on ``m``: its environment steps."""
        assert m.vec is not None and m.buffer is not None
        return self.collect_into(m.vec, m.buffer, m.setup, REWARD_SCALE, self.epsilon())[1]

    def _renew(self) -> int:
        """The oldest product leaves; the stream's next one comes in and is collected on
        until it holds a batch (the steps of those rounds)."""
        assert self.source is not None
        i = self.drawn % len(self.members)
        k, self.next_k = self.next_k, self.next_k + 1
        m = self.members[i] = self._enter(self._solved_or_next(self.source(k), k))
        assert m.buffer is not None
        steps = 0
        while m.buffer.size < self.cfg.batch_size:
            steps += self._collect(m)
        return steps

    # ------------------------------------------------------------- the run loop's parts
    def collect_round(self, eps: float) -> tuple[list[float], int]:
        steps = 0
        if self.new_every and self.episode >= self.next_new:
            self.next_new += self.new_every
            steps += self._renew()
        steps += self._collect(self.members[int(self.rng.integers(len(self.members)))])
        return [], steps

    def ready(self) -> bool:
        return any(
            m.buffer is not None and m.buffer.size >= self.cfg.batch_size for m in self.members
        )

    def update(self) -> float:
        ready = [
            x for x in self.members if x.buffer is not None and x.buffer.size >= self.cfg.batch_size
        ]
        return self._update(ready[int(self.rng.integers(len(ready)))])

    def evaluate_row(
        self, returns: list[float], losses: list[float], eps: float
    ) -> tuple[dict[str, float], bool]:
        return self._zero_shot_row(eps, losses), False

    def finish(self, evaluated: bool) -> None:
        if not evaluated:
            row = self._zero_shot_row(self.epsilon(), [])
            self.metrics.append(row)
            for sink in self.sinks:
                sink.write(row)

    def run(self) -> list[dict[str, float]]:
        self.loop()
        return self.rows

    def _zero_shot_row(self, eps: float, losses: list[float]) -> dict[str, float]:
        gaps = self.evaluate()
        finished = [g for g in gaps if math.isfinite(g)]
        row = {
            "episode": self.episode,
            "wall_seconds": round(self.wall, 3),
            "epsilon": round(eps, 6),
            "loss": float(np.mean(losses)) if losses else math.nan,
            "finished": len(finished),
            "median_gap": float(np.median(gaps)),
            "worst_gap": max(finished) if finished else math.nan,
        }
        if self.run_dir is not None:
            save_policy(self.run_dir / POLICY_FILE, self.cfg, self.policy, self.learner.mixer)
        if self.console is not None:
            self.console.print(
                f"episode {self.episode:,}: zero-shot on {len(gaps)} held-out products, "
                f"{len(finished)} finish, median gap {_pct(row['median_gap'])}, "
                f"worst finished {_pct(row['worst_gap'])}  ({self.wall:.0f} s)"
            )
        return row

    # -------------------------------------------------------------------- checkpoints
    def extra_counters(self) -> dict[str, Any]:
        return {"next_new": self.next_new, "next_k": self.next_k, "drawn": self.drawn}

    def extra_state(self) -> dict[str, Any]:
        pool = {
            "members": [m.k for m in self.members],
            "names": self.names,
            "skipped": self.skipped,
            "env_rngs": [
                [r.bit_generator.state for r in m.vec.rngs] for m in self.members if m.vec
            ],
        }
        average = self.policy.state_dict() if self.policy is not self.learner.agent else {}
        return {"setup": None, "pool": json.dumps(pool), "policy_average": average}

    def load_extra_state(self, state: Mapping[str, Any]) -> None:
        k = state["counters"]
        self.next_new, self.next_k, self.drawn = k["next_new"], k["next_k"], k["drawn"]
        pool = json.loads(state["pool"])
        self.names, self.skipped = list(pool["names"]), int(pool["skipped"])
        for m, rngs in zip(self.members, pool["env_rngs"], strict=True):
            assert m.vec is not None
            for r, saved in zip(m.vec.rngs, rngs, strict=True):
                r.bit_generator.state = saved
        if state["policy_average"]:
            self.policy.load_state_dict(state["policy_average"])


def _pct(x: float) -> str:
    return "—" if math.isnan(x) else ("none" if math.isinf(x) else f"{x:.2%}")
