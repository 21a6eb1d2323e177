"""Networks: recurrent and feed-forward agents, the QMIX and VDN mixers (PyMARL's roles)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from hrcd.env.state import AGENT_FEATURES, ENV_FEATURES, TASK_STATES, GlobalLayout

__all__ = ["AttentionMixer", "MLPAgent", "QMixer", "RNNAgent", "VDNMixer"]

Hidden = tuple[Tensor, Tensor] | Tensor | None


class RNNAgent(nn.Module):
    """DRQN agent: fc → LSTM/GRU → fc, shared by both agents (agent id in the input).

    ``forward`` takes one step (acting); ``forward_seq`` whole episodes in one fused call
    (training), both from the same recurrent layer. Sequences are time-major, the layout
    PyTorch's fused recurrent kernels use: batch-first input costs them two transposed copies.
    """

    def __init__(
        self, obs_dim: int, n_actions: int, hidden: int, cell: str = "lstm", norm: bool = False
    ) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, hidden)
        self.rnn: nn.LSTM | nn.GRU = (
            nn.LSTM(hidden, hidden) if cell == "lstm" else nn.GRU(hidden, hidden)
        )
        self.fc2 = nn.Linear(hidden, n_actions)
        self.hidden = hidden
        # LayerNorm after the input layer and after the recurrent one (the online learner's,
        # which has no target network); identity otherwise, adding no weights
        self.norm_in: nn.Module = nn.LayerNorm(hidden) if norm else nn.Identity()
        self.norm_out: nn.Module = nn.LayerNorm(hidden) if norm else nn.Identity()

    def init_hidden(self, batch: int, device: torch.device) -> Hidden:
        h = torch.zeros(1, batch, self.hidden, device=device)
        return (h, h.clone()) if isinstance(self.rnn, nn.LSTM) else h

    def forward(self, obs: Tensor, hidden: Hidden) -> tuple[Tensor, Hidden]:
        q, hidden = self.forward_seq(obs.unsqueeze(0), hidden)
        return q.squeeze(0), hidden

    def forward_seq(self, obs: Tensor, hidden: Hidden = None) -> tuple[Tensor, Hidden]:
        """obs (T, N, obs_dim) → Q (T, N, A), hidden state reset when ``hidden`` is None."""
        x = torch.relu(self.norm_in(self.fc1(obs)))
        if hidden is None:
            hidden = self.init_hidden(obs.shape[1], obs.device)
        y, hidden = self.rnn(x, hidden)
        return self.fc2(self.norm_out(y)), hidden


class MLPAgent(nn.Module):
    """Feed-forward Q network on the local observation (the paper's DQN baseline)."""

    def __init__(self, obs_dim: int, n_actions: int, hidden: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(obs_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, n_actions),
        )

    def init_hidden(self, batch: int, device: torch.device) -> Hidden:
        return None

    def forward(self, obs: Tensor, hidden: Hidden) -> tuple[Tensor, Hidden]:
        return self.net(obs), None

    def forward_seq(self, obs: Tensor, hidden: Hidden = None) -> tuple[Tensor, Hidden]:
        return self.net(obs), None


class QMixer(nn.Module):
    """Monotonic mixing network; its weights come from hypernetworks of the global state.

    ``abs`` on the hypernetwork outputs keeps ∂Q_tot/∂Q_a ≥ 0 (Rashid et al., 2018).
    """

    def __init__(
        self,
        n_agents: int,
        state_dim: int,
        embed: int,
        hyper_layers: int = 1,
        hyper_embed: int = 64,
    ) -> None:
        super().__init__()
        self.n_agents, self.embed = n_agents, embed

        def hyper(out: int) -> nn.Module:
            if hyper_layers == 1:
                return nn.Linear(state_dim, out)
            return nn.Sequential(
                nn.Linear(state_dim, hyper_embed), nn.ReLU(), nn.Linear(hyper_embed, out)
            )

        self.hyper_w1 = hyper(embed * n_agents)
        self.hyper_wf = hyper(embed)
        self.hyper_b1 = nn.Linear(state_dim, embed)
        self.v = nn.Sequential(nn.Linear(state_dim, embed), nn.ReLU(), nn.Linear(embed, 1))

    def forward(self, qs: Tensor, states: Tensor) -> Tensor:
        """qs (..., n_agents), states (..., state_dim) → Q_tot (...)."""
        lead = qs.shape[:-1]
        s = states.reshape(-1, states.shape[-1])
        q = qs.reshape(-1, self.n_agents, 1)
        w1 = torch.abs(self.hyper_w1(s)).view(-1, self.n_agents, self.embed)
        # the per-sample products as broadcasts: bmm over thousands of 1×2 by 2×32 matrices
        # is much slower on CPU (docs/results.md, "Where the time goes")
        hidden = nn.functional.elu((q * w1).sum(dim=1) + self.hyper_b1(s))
        wf = torch.abs(self.hyper_wf(s))
        y = (hidden * wf).sum(dim=-1) + self.v(s).squeeze(-1)
        out: Tensor = y.view(*lead)
        return out


class AttentionMixer(nn.Module):
    """A monotonic mixer for any number of tasks: the global state read as a set of entities.

    Each task is an entity of its status in the state and its product-scaled features
    (:func:`hrcd.env.features.task_features`); each agent one of its position and timer
    with the layer and time. Every entity is embedded on its own; each agent attends over
    the task embeddings (one dot-product attention, no positions: the tasks are a set), and
    hypernetworks of what it found give its first-layer mixing weights; the mean task
    embedding and the agents' give the bias, the final weights and V(s). ``abs`` on the
    weights keeps ∂Q_tot/∂Q_a ≥ 0, as in QMIX. No weight depends on the number of tasks,
    so a trained mixer takes another product's features (:meth:`set_tasks`); built with the
    members' features, it takes another team too.

    Attention pooling rather than a full self-attention layer: the mixer runs on every
    step of every sampled episode, and a transformer layer over all tokens made training
    many times slower on CPU (docs/generalization.md).
    """

    tasks: Tensor
    members: Tensor
    # the global state's parts (hrcd.env.state.GlobalLayout)
    STATUS, AGENT, ENV = len(TASK_STATES), len(AGENT_FEATURES), len(ENV_FEATURES)

    def __init__(
        self,
        n_agents: int,
        task_features: Tensor,
        embed: int,
        members: Tensor | None = None,
    ) -> None:
        super().__init__()
        self.embed = embed
        self.register_buffer("tasks", task_features.float(), persistent=False)
        self.task_status = nn.Linear(self.STATUS, embed)
        self.task_kind = nn.Linear(task_features.shape[1], embed, bias=False)
        self.agent_in = nn.Linear(self.AGENT + self.ENV, embed)
        # who each agent is: a learned embedding per place in a fixed team, or, given the
        # members' features (hrcd.env.features.member_features), one of what each agent is,
        # which any team has (then no weight depends on the number of agents either)
        self.by_capability = members is not None
        if members is None:
            self.agent_id = nn.Parameter(torch.zeros(n_agents, embed))
        else:
            self.register_buffer("members", members.float(), persistent=False)
            self.member_kind = nn.Linear(members.shape[1], embed, bias=False)
        self.query = nn.Linear(embed, embed, bias=False)
        self.w1 = nn.Linear(2 * embed, embed)
        self.b1 = nn.Linear(2 * embed, embed)
        self.wf = nn.Linear(2 * embed, embed)
        self.v = nn.Sequential(nn.Linear(2 * embed, embed), nn.ReLU(), nn.Linear(embed, 1))

    def set_tasks(self, task_features: Tensor, members: Tensor | None = None) -> None:
        """Mix for another product (its features, the same columns), and with
        ``members`` (a mixer built with them) for its team."""
        self.tasks = task_features.float().to(self.tasks.device)
        if members is not None:
            if not self.by_capability:
                raise ValueError("this mixer knows its agents by place, not by capability")
            self.members = members.float().to(self.tasks.device)

    def _identity(self) -> Tensor:
        return self.member_kind(self.members) if self.by_capability else self.agent_id

    def forward(self, qs: Tensor, states: Tensor) -> Tensor:
        """qs (..., n_agents), states (..., state_dim) → Q_tot (...)."""
        lead = qs.shape[:-1]
        n, k = self.tasks.shape[0], qs.shape[-1]
        s = states.reshape(-1, states.shape[-1])
        g = GlobalLayout(n, k)
        status = s[:, : g.status_width].view(-1, n, self.STATUS)
        # the features are the same at every step: embedded once, added to each status
        tasks = torch.relu(self.task_status(status) + self.task_kind(self.tasks))  # (N, n, E)
        first, env_at = g.agent_at(AGENT_FEATURES[0]), g.env_at(ENV_FEATURES[0])
        per_agent = s[:, first:env_at].view(-1, self.AGENT, k).transpose(1, 2)
        env = s[:, env_at : g.size].unsqueeze(1).expand(-1, k, -1)
        agents = torch.relu(self.agent_in(torch.cat([per_agent, env], dim=-1)) + self._identity())
        scores = (self.query(agents) @ tasks.transpose(1, 2)) / self.embed**0.5  # (N, k, n)
        found = torch.softmax(scores, dim=-1) @ tasks  # (N, k, E)
        w1 = torch.abs(self.w1(torch.cat([agents, found], dim=-1)))  # (N, k, embed)
        pooled = torch.cat([tasks.mean(dim=1), agents.mean(dim=1)], dim=-1)
        q = qs.reshape(-1, k, 1)
        hidden = nn.functional.elu((q * w1).sum(dim=1) + self.b1(pooled))
        y = (hidden * torch.abs(self.wf(pooled))).sum(dim=-1) + self.v(pooled).squeeze(-1)
        out: Tensor = y.view(*lead)
        return out


class VDNMixer(nn.Module):
    """Q_tot = Σ_a Q_a (Sunehag et al., 2018)."""

    def forward(self, qs: Tensor, states: Tensor) -> Tensor:
        return qs.sum(dim=-1)
