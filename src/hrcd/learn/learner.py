"""The learner (PyMARL's ``QLearner``): the networks of one algorithm, their target copies,
the optimiser, and the TD loss they are trained on.

The algorithms differ only in the parts built here from :mod:`hrcd.basics.algorithms`: a recurrent
or feed-forward agent, and a QMIX mixer, a sum (VDN) or none (independent learners). Each
update regresses Q_tot(s_t, a_t) on

    y_t = r_t + γ · (1 − terminated_t) · [(1 − λ) · Q̄_tot(s_{t+1}, a*_{t+1}) + λ · y_{t+1}]
    a*_{t+1} = argmax over available a of Q(o_{t+1}, a)          (double Q)

(TD(λ) over the stored episode; Q̄ is the target network), the squared TD error masked to
the steps that happened. A time-out is not terminal, so the last step of a truncated
episode still bootstraps from the observation that followed it.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from hrcd.basics.algorithms import algorithm
from hrcd.learn.buffer import EpisodeBatch
from hrcd.learn.config import TrainConfig
from hrcd.learn.modules import AttentionMixer, MLPAgent, QMixer, RNNAgent, VDNMixer

__all__ = [
    "Agent",
    "QLearner",
    "build_agent",
    "build_mixer",
    "lambda_targets",
    "td_loss",
    "time_major",
    "unroll",
]

Agent = RNNAgent | MLPAgent


def build_agent(config: TrainConfig, n_obs: int, n_actions: int) -> Agent:
    """The agent network of ``config.algo`` (both agents share it; the id is in the input)."""
    algo = algorithm(config.algo)
    if algo.recurrent:
        return RNNAgent(n_obs, n_actions, config.hidden_dim, config.rnn, norm=algo.online)
    return MLPAgent(n_obs, n_actions, config.hidden_dim)


def build_mixer(
    config: TrainConfig,
    n_state: int,
    task_features: np.ndarray | None = None,
    n_agents: int = 2,
    members: np.ndarray | None = None,
) -> nn.Module | None:
    """The mixer of ``config.algo``: QMIX's (hypernetworks of the state, or attention over
    its entities, which needs the product's ``task_features``, and with
    ``obs="capabilities"`` the team's ``members`` features), the VDN sum, or None
    (independent learners)."""
    kind = algorithm(config.algo).mixer
    if kind == "qmix" and config.mixer == "attention":
        if task_features is None:
            raise ValueError("the attention mixer needs the product's task features")
        if config.by_capability and members is None:
            raise ValueError("a mixer for any team needs the team's member features")
        return AttentionMixer(
            n_agents,
            torch.from_numpy(task_features),
            config.mixing_embed_dim,
            torch.from_numpy(members) if config.by_capability and members is not None else None,
        )
    if kind == "qmix":
        return QMixer(
            n_agents,
            n_state,
            config.mixing_embed_dim,
            config.hypernet_layers,
            config.hypernet_embed,
        )
    return VDNMixer() if kind == "vdn" else None


def time_major(obs: Tensor) -> Tensor:
    """Episodes (B, T, N, obs) as time-major sequences (T, B·N, obs), one per (episode,
    agent)."""
    B, T, N = obs.shape[:3]
    return obs.transpose(0, 1).reshape(T, B * N, -1)


def unroll(agent: Agent, seqs: Tensor, n_agents: int = 2) -> Tensor:
    """Q-values (B, T, N, A) of an agent over ``time_major(obs)``, hidden state reset at 0."""
    q, _ = agent.forward_seq(seqs)
    T, BN, A = q.shape
    return q.view(T, BN // n_agents, n_agents, A).transpose(0, 1)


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
    a torch op per step costs far more in dispatch than its arithmetic (docs/learning.md).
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
    *,
    gamma: float,
    double_q: bool,
    masked: bool,
    lam: float = 0.0,
    hysteresis: float = 1.0,
    demonstrated: Tensor | None = None,
    margin: float = 0.0,
    advantage: float = 0.0,
) -> Tensor:
    """The masked TD(λ) loss of one batch (see the module docstring).

    ``hysteresis`` < 1 weighs the squared error of estimates above their target by that
    factor (hysteretic Q-learning, Matignon et al., 2007): a partner's exploratory misstep
    lowers a good joint action's value less than a good outcome raises it.

    ``margin`` > 0 adds, on the episodes ``demonstrated`` marks (B,) bool, DQfD's
    large-margin loss (Hester et al., 2018) for each agent: max over available a of
    [Q_i(a) + margin · (a ≠ a_E)] − Q_i(a_E), averaged over the demonstrated steps. TD
    learning alone values only the actions a demonstration took; this makes them the
    greedy ones, by the margin.

    ``advantage`` = α > 0 is advantage learning: each step's target is lowered by
    α · (Q̄(s, greedy) − Q̄(s, a)), the target network's values of the greedy and of the
    taken (joint) action at that step. The greedy joint action is each agent's own
    argmax, which is the mixer's too (it is monotonic in every agent's utility).
    """
    n = batch.actions.shape[-1]
    seqs = time_major(batch.obs)  # one copy for both networks
    q = unroll(agent, seqs, n)  # (B, T+1, N, A)
    with torch.no_grad():
        q_target_all = unroll(target_agent, seqs, n)
        q_next_target = q_target_all[:, 1:]
    chosen = q[:, :-1].gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)  # (B, T, N)
    filled = batch.filled.float()
    # padded steps have no mask stored: let every action through there (they are zeroed anyway)
    avail_next = _open_padding(batch.avail[:, 1:], batch.filled)
    if not masked:
        avail_next = torch.ones_like(avail_next)
    with torch.no_grad():
        if double_q:
            best = q[:, 1:].detach().masked_fill(~avail_next, -math.inf).argmax(-1, keepdim=True)
            target = q_next_target.gather(-1, best).squeeze(-1)
        else:
            target = q_next_target.masked_fill(~avail_next, -math.inf).max(-1).values
    extra: Tensor | float = 0.0
    if margin > 0 and demonstrated is not None and bool(demonstrated.any()):
        extra = _margin_loss(q[demonstrated, :-1], batch, demonstrated, masked, margin)
    if mixer is not None and target_mixer is not None:
        q_taken = mixer(chosen, batch.state[:, :-1])  # (B, T)
        with torch.no_grad():
            next_tot = target_mixer(target, batch.state[:, 1:])
            y = lambda_targets(batch.reward, batch.terminated, batch.filled, next_tot, gamma, lam)
            if advantage > 0:
                now, greedy = _taken_and_greedy(q_target_all[:, :-1], batch, masked)
                state = batch.state[:, :-1]
                y = y - advantage * (target_mixer(greedy, state) - target_mixer(now, state))
        td = (q_taken - y) * filled
        loss: Tensor = (_hysteretic(td, hysteresis) * td**2).sum() / filled.sum() + extra
        return loss
    # independent learners: each agent regresses its own Q on the shared team reward
    with torch.no_grad():
        y = torch.stack(
            [
                lambda_targets(
                    batch.reward, batch.terminated, batch.filled, target[..., a], gamma, lam
                )
                for a in range(n)
            ],
            dim=-1,
        )
        if advantage > 0:
            now, greedy = _taken_and_greedy(q_target_all[:, :-1], batch, masked)
            y = y - advantage * (greedy - now)
    td = (chosen - y) * filled[..., None]
    return (_hysteretic(td, hysteresis) * td**2).sum() / (n * filled.sum()) + extra


def _taken_and_greedy(q: Tensor, batch: EpisodeBatch, masked: bool) -> tuple[Tensor, Tensor]:
    """(B, T, N) each agent's value of the action it took and of its best available one."""
    now = q.gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)
    if masked:
        q = q.masked_fill(~_open_padding(batch.avail[:, :-1], batch.filled), -math.inf)
    return now, q.max(-1).values


def _open_padding(avail: Tensor, filled: Tensor) -> Tensor:
    """``avail`` (B, T, N, A) with every action let through at the padded steps (``filled``
    False, (B, T)), which have no mask stored: they are zeroed in the loss anyway."""
    return avail | ~filled[..., None, None]


def _margin_loss(
    q: Tensor, batch: EpisodeBatch, demonstrated: Tensor, masked: bool, margin: float
) -> Tensor:
    """DQfD's large-margin loss of the demonstrated episodes' Q-values ``q`` (D, T, N, A)."""
    actions = batch.actions[demonstrated].unsqueeze(-1)  # (D, T, N, 1)
    valid = batch.filled[demonstrated]
    filled = valid.float()
    bonus = torch.full_like(q, margin).scatter(-1, actions, 0.0)
    scored = q + bonus
    if masked:
        # a demonstration shorter than the batch's longest episode is padded, and padded
        # steps have no mask stored: all -inf there would make the zeroed term −inf · 0
        avail = _open_padding(batch.avail[demonstrated, :-1], valid)
        scored = scored.masked_fill(~avail, -math.inf)
    gap = (scored.max(-1).values - q.gather(-1, actions).squeeze(-1)) * filled[..., None]
    return gap.sum() / (actions.shape[2] * filled.sum())


def _hysteretic(td: Tensor, weight: float) -> Tensor | float:
    return 1.0 if weight == 1.0 else torch.where(td > 0, weight, 1.0)


class QLearner:
    """Online and target networks, the optimiser, and one gradient step on a batch."""

    def __init__(
        self,
        config: TrainConfig,
        n_obs: int,
        n_state: int,
        n_actions: int,
        gamma: float,
        task_features: np.ndarray | None = None,
        n_agents: int = 2,
        members: np.ndarray | None = None,
    ) -> None:
        self.cfg, self.gamma = config, gamma
        self.device = torch.device(config.device)
        self.agent: Agent = build_agent(config, n_obs, n_actions).to(self.device)
        mixer = build_mixer(config, n_state, task_features, n_agents, members)
        self.mixer = mixer.to(self.device) if mixer is not None else None
        self.target_agent = copy.deepcopy(self.agent)
        self.target_mixer = copy.deepcopy(self.mixer)
        self.params = list(self.agent.parameters())
        if self.mixer is not None:
            self.params += list(self.mixer.parameters())
        self.optimizer = torch.optim.Adam(self.params, lr=config.lr)
        self.updates = 0

    def update(self, batch: EpisodeBatch, demonstrated: Tensor | None = None) -> float:
        """One gradient step on ``batch`` (``demonstrated`` marks its demonstration
        episodes, for the margin loss); returns the loss."""
        c = self.cfg
        loss = td_loss(
            batch.to(self.device),
            self.agent,
            self.target_agent,
            self.mixer,
            self.target_mixer,
            gamma=self.gamma,
            double_q=c.double_q,
            masked=c.masked,
            lam=c.td_lambda,
            hysteresis=c.hysteresis,
            advantage=c.advantage_learning,
            demonstrated=None if demonstrated is None else demonstrated.to(self.device),
            margin=c.demonstration_margin,
        )
        self.optimizer.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        nn.utils.clip_grad_norm_(self.params, c.grad_clip)
        self.optimizer.step()
        self.updates += 1
        return float(loss.item())

    def start_from(self, agent: dict[str, Any], mixer: dict[str, Any]) -> None:
        """Online and target networks from another run's weights (the optimiser afresh);
        the mixer only where both have one (a policy file may carry none)."""
        self.agent.load_state_dict(agent)
        if self.mixer is not None and mixer:
            self.mixer.load_state_dict(mixer)
        self.update_targets()

    def update_targets(self) -> None:
        self.target_agent.load_state_dict(self.agent.state_dict())
        if self.mixer is not None and self.target_mixer is not None:
            self.target_mixer.load_state_dict(self.mixer.state_dict())

    def state_dict(self) -> dict[str, Any]:
        return {
            "agent": self.agent.state_dict(),
            "mixer": self.mixer.state_dict() if self.mixer is not None else {},
            "target_agent": self.target_agent.state_dict(),
            "target_mixer": self.target_mixer.state_dict() if self.target_mixer else {},
            "optimizer": self.optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.agent.load_state_dict(state["agent"])
        self.target_agent.load_state_dict(state["target_agent"])
        if self.mixer is not None and self.target_mixer is not None and state["mixer"]:
            self.mixer.load_state_dict(state["mixer"])
            self.target_mixer.load_state_dict(state["target_mixer"])
        self.optimizer.load_state_dict(state["optimizer"])
