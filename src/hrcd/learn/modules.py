"""Networks: recurrent and feed-forward agents, the QMIX and VDN mixers (PyMARL's roles)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["MLPAgent", "QMixer", "RNNAgent", "VDNMixer"]

Hidden = tuple[Tensor, Tensor] | Tensor | None


class RNNAgent(nn.Module):
    """DRQN agent: fc → LSTM/GRU → fc, shared by both agents (agent id in the input).

    ``forward`` takes one step (acting); ``forward_seq`` whole episodes in one fused call
    (training), both from the same recurrent layer. Sequences are time-major, the layout
    PyTorch's fused recurrent kernels use: batch-first input costs them two transposed copies.
    """

    def __init__(self, obs_dim: int, n_actions: int, hidden: int, cell: str = "lstm") -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, hidden)
        self.rnn: nn.LSTM | nn.GRU = (
            nn.LSTM(hidden, hidden) if cell == "lstm" else nn.GRU(hidden, hidden)
        )
        self.fc2 = nn.Linear(hidden, n_actions)
        self.hidden = hidden

    def init_hidden(self, batch: int, device: torch.device) -> Hidden:
        h = torch.zeros(1, batch, self.hidden, device=device)
        return (h, h.clone()) if isinstance(self.rnn, nn.LSTM) else h

    def forward(self, obs: Tensor, hidden: Hidden) -> tuple[Tensor, Hidden]:
        q, hidden = self.forward_seq(obs.unsqueeze(0), hidden)
        return q.squeeze(0), hidden

    def forward_seq(self, obs: Tensor, hidden: Hidden = None) -> tuple[Tensor, Hidden]:
        """obs (T, N, obs_dim) → Q (T, N, A), hidden state reset when ``hidden`` is None."""
        x = torch.relu(self.fc1(obs))
        if hidden is None:
            hidden = self.init_hidden(obs.shape[1], obs.device)
        y, hidden = self.rnn(x, hidden)
        return self.fc2(y), hidden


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
        # is much slower on CPU (docs/learning.md, "Where the time goes")
        hidden = nn.functional.elu((q * w1).sum(dim=1) + self.hyper_b1(s))
        wf = torch.abs(self.hyper_wf(s))
        y = (hidden * wf).sum(dim=-1) + self.v(s).squeeze(-1)
        out: Tensor = y.view(*lead)
        return out


class VDNMixer(nn.Module):
    """Q_tot = Σ_a Q_a (Sunehag et al., 2018)."""

    def forward(self, qs: Tensor, states: Tensor) -> Tensor:
        return qs.sum(dim=-1)
