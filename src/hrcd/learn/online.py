"""The online learner: Q(λ) from each round of parallel episodes, no replay, no target network.

The anchor is PQN (Gallici et al., "Simplifying Deep Temporal Difference Learning", ICLR
2025): many environments collect a round with ε-greedy agents; the round is learned from
as soon as it is collected and then dropped. Its Q(λ) targets are computed from the round
itself, once, with the online networks as the round left them (max over the next step's
available actions, mixed by the mixer: the return that PQN's λ-returns bootstrap on), and
``updates_per_iteration`` passes over the round follow, each a shuffle of its episodes cut
into minibatches of ``batch_size`` episodes, one gradient step each, against those fixed
targets. Without a target network the agents' LayerNorm (after the input layer and after
the recurrent layer) is what keeps the bootstrapped values from running away, as PQN's
analysis has it. The mixer is QMIX's monotonic one (hypernetworks or attention) or VDN's
sum, as the algorithm says.

The recurrent state: the grid world's episodes are tens of steps, so a round holds whole
episodes and each starts from a zero hidden state, in acting and in learning alike (the
replay learner does the same); no state crosses from one round to the next, and the
sequences the loss unrolls are the ones the agents acted on.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from hrcd.learn.buffer import EpisodeBatch
from hrcd.learn.config import TrainConfig
from hrcd.learn.learner import Agent, lambda_targets, time_major, unroll

__all__ = ["OnlineLearner"]


class OnlineLearner:
    """The online networks, the optimiser, and the passes over one round (module docstring).
    It has the replay learner's interface where the run loop uses it; its target network
    is the online one (:meth:`update_targets` does nothing)."""

    def __init__(
        self, config: TrainConfig, agent: Agent, mixer: nn.Module | None, gamma: float
    ) -> None:
        """``agent`` and ``mixer`` as :func:`~hrcd.learn.learner.build_agent` and
        :func:`~hrcd.learn.learner.build_mixer` make them for ``config``."""
        if mixer is None:
            raise ValueError(f"{config.algo}: the online learner mixes the agents' values")
        self.cfg, self.gamma = config, gamma
        self.device = torch.device(config.device)
        self.agent: Agent = agent.to(self.device)
        self.mixer: nn.Module = mixer.to(self.device)
        self.params = list(self.agent.parameters()) + list(self.mixer.parameters())
        self.optimizer = torch.optim.Adam(self.params, lr=config.lr)
        self.updates = 0
        self._round: EpisodeBatch | None = None
        self._targets: Tensor | None = None

    def begin_round(self, batch: EpisodeBatch) -> None:
        """The round to learn from next (its targets are computed at its first pass)."""
        self._round, self._targets = batch.to(self.device), None

    @property
    def has_round(self) -> bool:
        return self._round is not None

    def targets(self, batch: EpisodeBatch) -> Tensor:
        """Q(λ) targets (B, T) of ``batch`` from the online networks, without gradient."""
        n = batch.actions.shape[-1]
        with torch.no_grad():
            q = unroll(self.agent, time_major(batch.obs), n)  # (B, T+1, N, A)
            avail = batch.avail[:, 1:]
            if not self.cfg.masked:
                avail = torch.ones_like(avail)
            # a padded step has no mask stored: any action there (its target is zeroed)
            avail = avail | ~batch.filled[..., None, None]
            best = q[:, 1:].masked_fill(~avail, -math.inf).max(-1).values  # (B, T, N)
            best = torch.nan_to_num(best, neginf=0.0)
            next_tot = self.mixer(best, batch.state[:, 1:])
            lam = self.cfg.td_lambda
            return lambda_targets(
                batch.reward, batch.terminated, batch.filled, next_tot, self.gamma, lam
            )

    def update(self, rng: np.random.Generator) -> float:
        """One pass over the round: its episodes shuffled into minibatches, a gradient step
        on each against the round's targets; the mean loss."""
        if self._round is None:
            raise RuntimeError("no round to learn from: begin_round first")
        batch = self._round
        if self._targets is None:
            self._targets = self.targets(batch)
        size = batch.obs.shape[0]
        order = rng.permutation(size)
        step = max(1, min(self.cfg.batch_size, size))
        losses = []
        for at in range(0, size, step):
            idx = torch.as_tensor(order[at : at + step], device=self.device)
            losses.append(self._step(_take(batch, idx), self._targets[idx]))
        return float(np.mean(losses))

    def _step(self, batch: EpisodeBatch, y: Tensor) -> float:
        n = batch.actions.shape[-1]
        t = int(batch.filled.sum(1).max())  # the longest episode of the minibatch
        obs = batch.obs[:, : t + 1]
        q = unroll(self.agent, time_major(obs), n)[:, :t]
        chosen = q.gather(-1, batch.actions[:, :t].unsqueeze(-1)).squeeze(-1)  # (B, t, N)
        q_tot = self.mixer(chosen, batch.state[:, :t])
        filled = batch.filled[:, :t].float()
        td = (q_tot - y[:, :t]) * filled
        loss = (td**2).sum() / filled.sum()
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.params, self.cfg.grad_clip)
        self.optimizer.step()
        self.updates += 1
        return float(loss.item())

    def start_from(self, agent: dict[str, Any], mixer: dict[str, Any]) -> None:
        """The networks from another run's weights (the optimiser afresh)."""
        self.agent.load_state_dict(agent)
        if mixer:
            self.mixer.load_state_dict(mixer)

    def update_targets(self) -> None:
        """No target network: the targets are the online networks'."""

    def state_dict(self) -> dict[str, Any]:
        return {
            "agent": self.agent.state_dict(),
            "mixer": self.mixer.state_dict(),
            "optimizer": self.optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.agent.load_state_dict(state["agent"])
        if state["mixer"]:
            self.mixer.load_state_dict(state["mixer"])
        self.optimizer.load_state_dict(state["optimizer"])


def _take(batch: EpisodeBatch, idx: Tensor) -> EpisodeBatch:
    return EpisodeBatch(*(x[idx] for x in batch))
