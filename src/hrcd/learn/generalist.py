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

Every ``eval_interval`` episodes the greedy policy plans a fixed held-out set of products it
never trains on, zero-shot, and the row (finished plans, median and worst gap to J*) goes to
``DIR/zero_shot.csv``. The policy at the end (not the best on the held-out set, which would
make that set part of training) is written to ``DIR/policy.pt`` (:mod:`hrcd.learn.policy`).

The pools (a directory, or a generator range that streams) are :mod:`hrcd.learn.pool`'s.
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.console import Console

from hrcd.env.core import N_ACTIONS, Core
from hrcd.env.features import task_features
from hrcd.env.vector import VecEnv
from hrcd.env.walk import WalkError
from hrcd.files import append_csv_row, write_atomic
from hrcd.learn.acting import collect, demonstration_batch, greedy_rollout, make_vec, scaled_rewards
from hrcd.learn.buffer import EpisodeBatch, EpisodeBuffer
from hrcd.learn.config import TrainConfig, epsilon_at, obs_options
from hrcd.learn.learner import QLearner
from hrcd.learn.memory import memory_estimate
from hrcd.learn.modules import AttentionMixer
from hrcd.learn.policy import POLICY_FILE, POOL_FILE, REWARD_SCALE, save_policy
from hrcd.learn.pool import held_out_products, products_of
from hrcd.learn.setup import TrainSetup, planning_config, solve_setup
from hrcd.limits import TooLargeError, format_bytes, memory_limit
from hrcd.product import Product
from hrcd.runs import RunDir, RunError
from hrcd.schedule import gap

__all__ = ["GENERALIST_EPISODES", "ZERO_SHOT_FILE", "GeneralistTrainer", "train_generalist"]

GENERALIST_EPISODES = 20_000
"""The default episode budget of a run on many products (5 × the paper module's)."""
GENERALIST_EVAL_INTERVAL = 512
ZERO_SHOT_FILE = "zero_shot.csv"
ZERO_SHOT = ("episode", "wall_seconds", "epsilon", "loss", "finished", "median_gap", "worst_gap")


@dataclass
class _Member:
    """One product of the pool or the held-out set, with what training it needs."""

    product: Product
    setup: TrainSetup
    features: torch.Tensor
    vec: VecEnv | None = None
    buffer: EpisodeBuffer | None = None


class GeneralistTrainer:
    """The run loop on many products (see the module docstring). ``source`` gives product
    k of the stream (k counting on from the first pool), every ``new_every`` episodes."""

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
    ) -> None:
        if config.obs != "features":
            raise ValueError("a policy for many products needs obs=features")
        if config.algo == "qmix" and config.mixer != "attention":
            raise ValueError(
                "the hypernetwork mixer reads one product's fixed-length state: "
                "use mixer=attention (or algo vdn or iql)"
            )
        self.cfg, self.run_dir, self.console = config, run_dir, console
        self.source, self.new_every = source, new_every if source is not None else 0
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.episodes = config.episodes or GENERALIST_EPISODES
        self.anneal = config.epsilon_anneal_episodes or self.episodes // 2
        self.eval_interval = config.eval_interval or GENERALIST_EVAL_INTERVAL
        # each product's own replay: pinned demonstrations, then at least two batches
        self.capacity = max(2 * config.batch_size, config.buffer_size // len(pool))
        self.held_out = [self._member(p, demonstration=False) for p in held_out]
        self.next_k, self.skipped = len(pool), 0  # the stream's next product; unwalkable ones
        solved = [self._solved_or_next(p) for p in pool]
        self._check_memory(solved)
        first = solved[0]
        vec = make_vec(first.product, config, first.setup, 1, 0, True)
        self.learner = QLearner(
            config,
            vec.obs_size,
            vec.state_size,
            N_ACTIONS,
            first.setup.gamma,
            first.features.numpy(),
        )
        # the policy evaluated and written: the latest agent, or a moving average of it
        self.policy = (
            copy.deepcopy(self.learner.agent) if config.policy_average else self.learner.agent
        )
        self.drawn = 0  # products that entered the pool
        self.names: list[str] = []
        self.members = [self._enter(m) for m in solved]
        self.episode = 0
        self.rows: list[dict[str, float]] = []

    def _member(self, product: Product, *, demonstration: bool = True) -> _Member:
        """The product solved (J*, γ, step limit; and the walked demonstration when the
        config asks for one and ``demonstration``: a held-out product needs none)."""
        cfg = self.cfg if demonstration else planning_config(self.cfg)
        setup, _ = solve_setup(product, cfg)
        return _Member(product, setup, torch.from_numpy(task_features(product)))

    def _solved_or_next(self, product: Product) -> _Member:
        """``product`` solved; where its optimal plan cannot be walked through the grid
        world for a demonstration (the walker gives up on some DAG products), the stream's
        next product instead (without a stream, the error names the product)."""
        while True:
            try:
                return self._member(product)
            except WalkError:
                if self.source is None:
                    raise
                self.skipped += 1
                product, self.next_k = self.source(self.next_k), self.next_k + 1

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
        core = Core(max(pool, key=lambda m: len(m.product.tasks)).product, 1, **obs_options(c))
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

    def epsilon(self) -> float:
        return epsilon_at(self.cfg, self.episode, self.anneal)

    def _update(self, m: _Member) -> float:
        assert m.buffer is not None
        learner = self.learner
        learner.gamma = m.setup.gamma
        for mixer in (learner.mixer, learner.target_mixer):
            if isinstance(mixer, AttentionMixer):
                mixer.set_tasks(m.features)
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
                task_view=True,
            )
            gaps.append(math.inf if r.plan is None else gap(r.plan.objective, m.setup.optimum))
        return gaps

    def _collect(self, m: _Member) -> float:
        """One round of ``num_envs`` episodes on ``m``; returns ε."""
        c, eps = self.cfg, self.epsilon()
        assert m.vec is not None and m.buffer is not None
        batch, _, _ = collect(
            m.vec,
            self.learner.agent,
            eps,
            self.rng,
            masked=c.masked,
            device=self.learner.device,
            shaping_gamma=m.setup.gamma if c.shaping else None,
            timeout_charge=c.timeout_charge,
        )
        m.buffer.add(self._scaled(m, batch))
        self.episode += c.num_envs
        return eps

    def _renew(self) -> None:
        """The oldest product leaves; the stream's next one comes in and is collected on
        until it holds a batch."""
        assert self.source is not None
        i = self.drawn % len(self.members)
        product, self.next_k = self.source(self.next_k), self.next_k + 1
        m = self.members[i] = self._enter(self._solved_or_next(product))
        assert m.buffer is not None
        while m.buffer.size < self.cfg.batch_size:
            self._collect(m)

    def run(self) -> list[dict[str, float]]:
        c = self.cfg
        start = time.perf_counter()
        losses: list[float] = []
        next_eval, next_new = self.eval_interval, self.new_every
        last_target = 0
        while self.episode < self.episodes:
            if c.seconds is not None and time.perf_counter() - start >= c.seconds:
                break
            if self.new_every and self.episode >= next_new:
                next_new += self.new_every
                self._renew()
            eps = self._collect(self.members[int(self.rng.integers(len(self.members)))])
            ready = [
                x for x in self.members if x.buffer is not None and x.buffer.size >= c.batch_size
            ]
            for _ in range(c.updates_per_iteration if ready else 0):
                losses.append(self._update(ready[int(self.rng.integers(len(ready)))]))
            if self.episode - last_target >= c.target_update_interval:
                self.learner.update_targets()
                last_target = self.episode
            if self.episode >= next_eval:
                next_eval += self.eval_interval
                self._evaluate_row(time.perf_counter() - start, eps, losses)
                losses = []
        if not self.rows or self.rows[-1]["episode"] != self.episode:
            self._evaluate_row(time.perf_counter() - start, self.epsilon(), losses)
        return self.rows

    def _evaluate_row(self, wall: float, eps: float, losses: list[float]) -> None:
        gaps = self.evaluate()
        finished = [g for g in gaps if math.isfinite(g)]
        row = {
            "episode": self.episode,
            "wall_seconds": round(wall, 3),
            "epsilon": round(eps, 6),
            "loss": float(np.mean(losses)) if losses else math.nan,
            "finished": len(finished),
            "median_gap": float(np.median(gaps)),
            "worst_gap": max(finished) if finished else math.nan,
        }
        self.rows.append(row)
        if self.run_dir is not None:
            append_csv_row(self.run_dir / ZERO_SHOT_FILE, ZERO_SHOT, row)
            save_policy(self.run_dir / POLICY_FILE, self.cfg, self.policy, self.learner.mixer)
        if self.console is not None:
            self.console.print(
                f"episode {self.episode:,}: zero-shot on {len(gaps)} held-out products, "
                f"{len(finished)} finish, median gap {_pct(row['median_gap'])}, "
                f"worst finished {_pct(row['worst_gap'])}  ({wall:.0f} s)"
            )


def _pct(x: float) -> str:
    return "—" if math.isnan(x) else ("none" if math.isinf(x) else f"{x:.2%}")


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
    ``run_dir`` gets ``products.json`` (what it trains and evaluates on), ``zero_shot.csv``
    and ``policy.pt``."""
    pool, gen = products_of(spec)
    tests = held_out_products(held_out, gen)
    overrides.setdefault("obs", "features")
    overrides.setdefault("mixer", "attention")
    config = TrainConfig.from_dict(overrides)
    run = RunDir(run_dir)
    with run.lock():
        outputs = [run.path / f for f in (POOL_FILE, ZERO_SHOT_FILE, POLICY_FILE)]
        if not overwrite and any(f.exists() for f in outputs):
            raise RunError(f"{run_dir}: already holds a run on many products; --overwrite it")
        if not overwrite and run.has_run():
            raise RunError(f"{run_dir}: already holds a training run; --overwrite it")
        # built before anything is written: a run refused here (memory) leaves no files
        trainer = GeneralistTrainer(
            pool,
            tests,
            config,
            source=gen.product if gen.new else None,
            new_every=gen.new,
            run_dir=run.path,
            console=console,
        )
        for f in outputs:
            f.unlink(missing_ok=True)
        if console is not None:
            console.print(trainer.describe())

        def pool_file() -> None:
            info = {
                "spec": spec,
                "held_out_spec": held_out,
                "config": config.to_dict(),
                "products": trainer.names,
                "held_out": [m.product.name for m in trainer.held_out],
            }
            write_atomic(run.path / POOL_FILE, json.dumps(info, indent=2))

        pool_file()  # before training: the directory says what it is while the run goes
        trainer.run()
        pool_file()  # every product the run drew
    return trainer
