"""One trainer for QMIX-HRC, VDN, IQL and DQN: they differ only in the agent and the mixer.

    algo   agent            mixer    acts / targets on
    qmix   DRQN (LSTM/GRU)  QMixer   available actions
    vdn    DRQN             sum      available actions
    iql    DRQN             none     available actions
    dqn    feed-forward     none     all actions (the paper's baseline; invalid = no-op + penalty)

The loop (paper Fig. 8, PyMARL's episode runner + QLearner): collect ``num_envs`` episodes
with ε-greedy agents in the vectorized env, store them whole, sample ``batch_size`` episodes,
unroll the agents over time, and regress Q_tot(s_t, a_t) on

    y_t = r_t + γ · (1 − terminated_t) · [(1 − λ) · Q̄_tot(s_{t+1}, a*_{t+1}) + λ · y_{t+1}]
    a*_{t+1} = argmax over available a of Q(o_{t+1}, a)          (double Q)

(TD(λ) over the stored episode; Q̄ is the target network, copied every
``target_update_interval`` episodes), the squared TD error masked to the steps that
happened. A time-out is not terminal, so the last step of a truncated episode still
bootstraps from the observation that followed it. Rewards are shaped with the env's
potential (``TrainConfig.shaping``), which leaves optimal policies unchanged.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from hrcd.env.layout import Layout
from hrcd.env.vector import VecEnv
from hrcd.learn.buffer import EpisodeBatch, EpisodeBuffer
from hrcd.learn.config import TrainConfig
from hrcd.learn.modules import MLPAgent, QMixer, RNNAgent, VDNMixer
from hrcd.learn.runner import Agent, Rollout, collect, greedy_rollout
from hrcd.product import Product
from hrcd.report.convergence import converged_episode
from hrcd.schedule import Plan, plan_from_json
from hrcd.solver import solve

__all__ = ["METRICS", "TrainResult", "Trainer", "td_loss"]

METRICS = (
    "episode",
    "env_steps",
    "wall_seconds",
    "train_return",
    "train_deviation",
    "plan_objective",
    "gap",
    "epsilon",
    "loss",
)


@dataclass
class TrainResult:
    config: TrainConfig
    plan: Plan | None
    """The greedy plan at the end of training (None if the greedy rollout did not finish)."""
    optimum: float
    """J* of the product (CP-SAT)."""
    metrics: list[dict[str, float]]
    converged_episode: int | None
    """First evaluation episode from which the greedy plan stayed at J* to the end."""
    run_dir: Path | None = None
    updates: int = 0
    episode_cost: float | None = None
    """−return of the final greedy episode in the grid world (J plus walking and waiting)."""
    best_plan: Plan | None = None
    """The best greedy plan of any evaluation (the final one, or one seen before it)."""
    best_episode: int | None = None
    """The training episode of the evaluation that gave ``best_plan``."""

    @property
    def gap(self) -> float | None:
        return None if self.plan is None else (self.plan.objective - self.optimum) / self.optimum

    @property
    def best_gap(self) -> float | None:
        if self.best_plan is None:
            return None
        return (self.best_plan.objective - self.optimum) / self.optimum


def sequences(obs: Tensor) -> Tensor:
    """Episodes (B, T, 2, obs) as time-major sequences (T, B·2, obs), one per (episode, agent)."""
    B, T = obs.shape[:2]
    return obs.transpose(0, 1).reshape(T, B * 2, -1)


def unroll(agent: Agent, seqs: Tensor) -> Tensor:
    """Q-values (B, T, 2, A) of an agent over ``sequences(obs)``, hidden state reset at 0."""
    q, _ = agent.forward_seq(seqs)
    T, N, A = q.shape
    return q.view(T, N // 2, 2, A).transpose(0, 1)


def lambda_targets(
    reward: Tensor,
    terminated: Tensor,
    filled: Tensor,
    next_value: Tensor,
    gamma: float,
    lam: float,
) -> Tensor:
    """TD(λ) targets over whole episodes, computed backwards (no gradient flows through them).

    ``next_value[t]`` is the target network's value of the state after step t. Where step
    t + 1 did not happen (the episode ended at t), the target is the one-step one, which
    bootstraps after a time-out and not after termination. λ = 0 is one-step Q-learning.

    The recursion g_t = a_t + c_t · g_{t+1}, with a_t = r_t + γ(1 − term_t)(1 − λ·more_t)·V_t
    and c_t = γ(1 − term_t)·λ·more_t (more_t: step t + 1 happened), runs over NumPy rows:
    a torch op per step cost ~20× more in dispatch than the arithmetic (8 % of a run).
    """
    not_done = 1.0 - terminated.cpu().numpy().astype(np.float32)
    more = np.zeros_like(not_done)
    more[:, :-1] = filled[:, 1:].cpu().numpy()
    value = next_value.detach().cpu().numpy()
    a = (reward.cpu().numpy() + gamma * not_done * (1.0 - lam * more) * value).T.copy()
    c = (gamma * lam * not_done * more).T.copy()
    g = np.zeros_like(a[0])
    for t in range(a.shape[0] - 1, -1, -1):
        g = a[t] + c[t] * g
        a[t] = g
    return torch.from_numpy(a.T.copy()).to(reward.device)


def td_loss(
    batch: EpisodeBatch,
    agent: Agent,
    target_agent: Agent,
    mixer: nn.Module | None,
    target_mixer: nn.Module | None,
    gamma: float,
    double_q: bool,
    masked: bool,
    lam: float = 0.0,
    hysteresis: float = 1.0,
) -> Tensor:
    """The masked TD(λ) loss of one batch (see the module docstring).

    ``hysteresis`` < 1 weighs the squared error of estimates above their target by that
    factor (hysteretic Q-learning, Matignon et al., 2007): a partner's exploratory misstep
    lowers a good joint action's value less than a good outcome raises it.
    """
    seqs = sequences(batch.obs)  # one copy for both networks
    q = unroll(agent, seqs)  # (B, T+1, 2, A)
    with torch.no_grad():
        q_next_target = unroll(target_agent, seqs)[:, 1:]
    chosen = q[:, :-1].gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)  # (B, T, 2)
    filled = batch.filled.float()
    # padded steps have no mask stored: let every action through there (they are zeroed anyway)
    avail_next = batch.avail[:, 1:] | ~batch.filled[..., None, None]
    if not masked:
        avail_next = torch.ones_like(avail_next)
    with torch.no_grad():
        if double_q:
            best = q[:, 1:].detach().masked_fill(~avail_next, -math.inf).argmax(-1, keepdim=True)
            target = q_next_target.gather(-1, best).squeeze(-1)
        else:
            target = q_next_target.masked_fill(~avail_next, -math.inf).max(-1).values
    if mixer is not None and target_mixer is not None:
        q_taken = mixer(chosen, batch.state[:, :-1])  # (B, T)
        with torch.no_grad():
            next_tot = target_mixer(target, batch.state[:, 1:])
            y = lambda_targets(batch.reward, batch.terminated, batch.filled, next_tot, gamma, lam)
        td = (q_taken - y) * filled
        loss: Tensor = (_hysteretic(td, hysteresis) * td**2).sum() / filled.sum()
        return loss
    # independent learners: each agent regresses its own Q on the shared team reward
    with torch.no_grad():
        y = torch.stack(
            [
                lambda_targets(
                    batch.reward, batch.terminated, batch.filled, target[..., a], gamma, lam
                )
                for a in range(2)
            ],
            dim=-1,
        )
    td = (chosen - y) * filled[..., None]
    return (_hysteretic(td, hysteresis) * td**2).sum() / (2 * filled.sum())


def _hysteretic(td: Tensor, weight: float) -> Tensor | float:
    return 1.0 if weight == 1.0 else torch.where(td > 0, weight, 1.0)


class Trainer:
    """Builds the parts for ``config.algo`` and runs the training loop."""

    def __init__(self, product: Product, config: TrainConfig, run_dir: Path | None = None) -> None:
        self.product, self.cfg, self.run_dir = product, config, run_dir
        # --- seeding: one labelled block; every source of randomness derives from the seed
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.device = torch.device(config.device)
        best = solve(product)
        self.optimum = best.objective
        self.gamma = (
            config.gamma
            if config.gamma is not None
            else max(0.99, 1.0 - product.time_cost / (2.0 * max(self.optimum, 1e-9)))
        )
        layout = Layout.of(product)
        limit = config.episode_limit or int(
            config.episode_limit_makespans * best.makespan + layout.height + layout.width
        )
        self.vec = VecEnv(
            product,
            config.num_envs,
            seed=config.seed * 1000,
            deterministic=not config.train_failures,
            max_steps=limit,
            agent_id=True,
            last_action=True,
            lag_weight=config.shaping_lag if config.shaping else None,
        )
        n_obs, n_state, n_act = self.vec.obs_size, self.vec.state_size, 4
        self.agent: Agent = (
            RNNAgent(n_obs, n_act, config.hidden_dim, config.rnn)
            if config.recurrent
            else MLPAgent(n_obs, n_act, config.hidden_dim)
        ).to(self.device)
        self.mixer: nn.Module | None = None
        if config.algo == "qmix":
            self.mixer = QMixer(
                2, n_state, config.mixing_embed_dim, config.hypernet_layers, config.hypernet_embed
            ).to(self.device)
        elif config.algo == "vdn":
            self.mixer = VDNMixer()
        self.target_agent = copy.deepcopy(self.agent)
        self.target_mixer = copy.deepcopy(self.mixer)
        params = list(self.agent.parameters())
        if self.mixer is not None:
            params += list(self.mixer.parameters())
        self.params = params
        self.optimizer = torch.optim.Adam(params, lr=config.lr)
        capacity = min(config.buffer_size, config.episodes + config.num_envs)
        self.buffer = EpisodeBuffer(capacity, self.vec.core.max_steps, n_obs, n_state, n_act)
        self.episode = self.env_steps = self.updates = self.last_target_update = 0
        self.wall = 0.0
        self.metrics: list[dict[str, float]] = []
        self.optimal_streak = 0
        # the best greedy plan evaluated so far, and its episode: a run can end on a worse
        # policy than one it had, and the plan is what the user came for
        self.best: tuple[int, Plan] | None = None

    def epsilon(self) -> float:
        c = self.cfg
        frac = min(1.0, self.episode / max(1, c.epsilon_anneal_episodes))
        return c.epsilon_start + frac * (c.epsilon_finish - c.epsilon_start)

    def update(self) -> float:
        batch = self.buffer.sample(self.cfg.batch_size, self.rng).to(self.device)
        loss = td_loss(
            batch,
            self.agent,
            self.target_agent,
            self.mixer,
            self.target_mixer,
            self.gamma,
            self.cfg.double_q,
            self.cfg.masked,
            self.cfg.td_lambda,
            self.cfg.hysteresis,
        )
        self.optimizer.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        nn.utils.clip_grad_norm_(self.params, self.cfg.grad_clip)
        self.optimizer.step()
        self.updates += 1
        return float(loss.item())

    def update_targets(self) -> None:
        self.target_agent.load_state_dict(self.agent.state_dict())
        if self.mixer is not None and self.target_mixer is not None:
            self.target_mixer.load_state_dict(self.mixer.state_dict())
        self.last_target_update = self.episode

    def evaluate(self) -> Rollout:
        return greedy_rollout(self.product, self.agent, self.device, self.vec.core.max_steps)

    def run(self, progress: Callable[[dict[str, float]], None] | None = None) -> TrainResult:
        c = self.cfg
        start = time.perf_counter() - self.wall
        returns: list[float] = []
        losses: list[float] = []
        next_eval = self.episode + c.eval_interval
        next_ckpt = self.episode + c.checkpoint_interval
        writer = self._tensorboard()
        rollout: Rollout | None = None
        while self.episode < c.episodes:
            if c.seconds is not None and time.perf_counter() - start >= c.seconds:
                break
            eps = self.epsilon()
            batch, rets, lengths = collect(
                self.vec,
                self.agent,
                eps,
                self.rng,
                c.masked,
                self.device,
                self.gamma if c.shaping else None,
            )
            self.buffer.add(batch)
            self.episode += c.num_envs
            self.env_steps += int(lengths.sum())
            returns += rets.tolist()
            if self.buffer.size >= c.batch_size:
                losses += [self.update() for _ in range(c.updates_per_iteration)]
            if self.episode - self.last_target_update >= c.target_update_interval:
                self.update_targets()
            if self.episode >= next_eval:
                next_eval = (self.episode // c.eval_interval + 1) * c.eval_interval
                self.wall = time.perf_counter() - start
                rollout = self.evaluate()
                plan = rollout.plan
                self._keep_best(plan)
                row = self._row(plan, returns, losses, eps)
                returns, losses = [], []
                self.metrics.append(row)
                if self.run_dir is not None:
                    self._append_csv(row)
                if writer is not None:
                    for key in METRICS[1:]:
                        writer.add_scalar(key, row[key], int(row["episode"]))
                if progress is not None:
                    progress(row)
                optimal = plan is not None and plan.objective <= self.optimum + 1e-6
                self.optimal_streak = self.optimal_streak + 1 if optimal else 0
                if c.stop_after_optimal and self.optimal_streak >= c.stop_after_optimal:
                    break
            if self.run_dir is not None and self.episode >= next_ckpt:
                next_ckpt = (self.episode // c.checkpoint_interval + 1) * c.checkpoint_interval
                self.wall = time.perf_counter() - start
                self.save_checkpoint()
        self.wall = time.perf_counter() - start
        if rollout is None or not self.metrics or self.metrics[-1]["episode"] != self.episode:
            rollout = self.evaluate()
            self._keep_best(rollout.plan)
        if self.run_dir is not None:
            self.save_checkpoint()
        if writer is not None:
            writer.close()
        return TrainResult(
            c,
            rollout.plan,
            self.optimum,
            self.metrics,
            converged_episode(self.metrics, self.optimum),
            self.run_dir,
            self.updates,
            rollout.cost,
            best_plan=self.best[1] if self.best else None,
            best_episode=self.best[0] if self.best else None,
        )

    def _keep_best(self, plan: Plan | None) -> None:
        if plan is not None and (self.best is None or plan.objective < self.best[1].objective):
            self.best = (self.episode, plan)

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
            "gap": (j - self.optimum) / self.optimum,
            "epsilon": round(eps, 6),
            "loss": float(np.mean(losses)) if losses else math.nan,
        }

    def _tensorboard(self) -> Any:
        if not self.cfg.tensorboard or self.run_dir is None:
            return None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # torch's writer needs the tensorboard package
            raise RuntimeError(
                "tensorboard logging needs the extra: pip install -e '.[tensorboard]'"
            ) from None
        return SummaryWriter(log_dir=str(self.run_dir / "tb"))

    # ------------------------------------------------------------------ run directory
    def _append_csv(self, row: dict[str, float]) -> None:
        assert self.run_dir is not None
        path = self.run_dir / "metrics.csv"
        new = not path.exists()
        with path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=METRICS)
            if new:
                w.writeheader()
            w.writerow({k: row[k] for k in METRICS})

    def state_dict(self) -> dict[str, Any]:
        return {
            "config": self.cfg.to_dict(),
            "agent": self.agent.state_dict(),
            "mixer": self.mixer.state_dict() if self.mixer is not None else {},
            "target_agent": self.target_agent.state_dict(),
            "target_mixer": self.target_mixer.state_dict() if self.target_mixer else {},
            "optimizer": self.optimizer.state_dict(),
            "counters": {
                "episode": self.episode,
                "env_steps": self.env_steps,
                "updates": self.updates,
                "wall": self.wall,
                "last_target_update": self.last_target_update,
                "optimal_streak": self.optimal_streak,
            },
            "torch_rng": torch.get_rng_state(),
            "rng": json.dumps(self.rng.bit_generator.state),
            "env_rngs": json.dumps([r.bit_generator.state for r in self.vec.rngs]),
            "best": (
                ""
                if self.best is None
                else json.dumps({"episode": self.best[0], "plan": self.best[1].to_json()})
            ),
        }

    def save_checkpoint(self) -> None:
        assert self.run_dir is not None
        tmp = self.run_dir / "checkpoint.pt.tmp"
        torch.save(self.state_dict(), tmp)
        tmp.replace(self.run_dir / "checkpoint.pt")

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.agent.load_state_dict(state["agent"])
        self.target_agent.load_state_dict(state["target_agent"])
        if self.mixer is not None and self.target_mixer is not None and state["mixer"]:
            self.mixer.load_state_dict(state["mixer"])
            self.target_mixer.load_state_dict(state["target_mixer"])
        self.optimizer.load_state_dict(state["optimizer"])
        k = state["counters"]
        self.episode, self.env_steps, self.updates = k["episode"], k["env_steps"], k["updates"]
        self.wall, self.optimal_streak = k["wall"], k["optimal_streak"]
        self.last_target_update = k["last_target_update"]
        torch.set_rng_state(state["torch_rng"])
        self.rng.bit_generator.state = json.loads(state["rng"])
        for r, s in zip(self.vec.rngs, json.loads(state["env_rngs"]), strict=True):
            r.bit_generator.state = s
        if state.get("best"):  # checkpoints from before the best plan was kept have none
            best = json.loads(state["best"])
            self.best = (int(best["episode"]), plan_from_json(self.product, best["plan"]))
