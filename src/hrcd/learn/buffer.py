"""Episode replay (PyMARL's ``EpisodeBatch``): whole episodes, padded to a fixed length."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor

__all__ = ["EpisodeBatch", "EpisodeBuffer"]


class EpisodeBatch(NamedTuple):
    """B episodes of up to T steps. Index t of obs/state/avail is what was seen before step t;
    index T is what was seen after the last step (for the bootstrap)."""

    obs: Tensor  # (B, T+1, agents, obs) float
    state: Tensor  # (B, T+1, state) float
    avail: Tensor  # (B, T+1, agents, actions) bool
    actions: Tensor  # (B, T, agents) long
    reward: Tensor  # (B, T) float
    terminated: Tensor  # (B, T) bool: the episode ended for real at this step (no bootstrap)
    filled: Tensor  # (B, T) bool: the step happened (padding is False)

    def to(self, device: torch.device) -> EpisodeBatch:
        return EpisodeBatch(*(x.to(device) for x in self))


class EpisodeBuffer:
    """A ring buffer of ``capacity`` episodes of at most ``max_steps`` steps. Episodes
    :meth:`pin`-ned take the first slots and stay; the ring turns over the rest. With
    ``reserve`` slots the first ``reserve`` are kept for pinned episodes from the start, and
    :meth:`pin` may replace them at any time (a run that pins what it finds as it goes)."""

    def __init__(
        self,
        capacity: int,
        max_steps: int,
        n_obs: int,
        n_state: int,
        n_actions: int,
        *,
        one_hot_obs: bool = True,
        n_agents: int = 2,
        reserve: int = 0,
    ):
        c, t, n = capacity, max_steps, n_agents
        if not 0 <= reserve < capacity:
            raise ValueError(f"reserve {reserve} slots of {capacity}: leave room for the ring")
        self.capacity, self.max_steps = c, t
        # the paper's observations are one-hot: bytes keep 5000 episodes in a few hundred MB;
        # the blocks' features (obs="features") are fractions, kept exactly
        obs_type = torch.uint8 if one_hot_obs else torch.float32
        self.obs = torch.zeros((c, t + 1, n, n_obs), dtype=obs_type)
        self.state = torch.zeros((c, t + 1, n_state), dtype=torch.float32)
        self.avail = torch.zeros((c, t + 1, n, n_actions), dtype=torch.bool)
        self.actions = torch.zeros((c, t, n), dtype=torch.long)
        self.reward = torch.zeros((c, t), dtype=torch.float32)
        self.terminated = torch.zeros((c, t), dtype=torch.bool)
        self.filled = torch.zeros((c, t), dtype=torch.bool)
        self.length = torch.zeros(c, dtype=torch.long)
        self.reserve = reserve
        self.front = reserve  # the ring's first slot: the slots before it hold pinned episodes
        self.pinned = 0
        self.ring = 0  # episodes in the ring
        self.next = reserve

    @property
    def size(self) -> int:
        """Episodes held: the pinned ones and the ring's."""
        return self.pinned + self.ring

    def pin(self, batch: EpisodeBatch) -> None:
        """Keep ``batch``'s episodes for good: in the reserved slots, in place of those pinned
        before; without reserved slots, before any :meth:`add`."""
        k = batch.obs.shape[0]
        if self.reserve:
            if k > self.reserve:
                raise ValueError(f"{k} episodes to pin in {self.reserve} reserved slots")
            for i in range(k):
                self._write(i, batch, i)
            self.pinned = k
            return
        if self.ring or self.pinned or k >= self.capacity:
            raise ValueError("pin before adding, and leave room for the ring")
        for i in range(k):
            self._write(i, batch, i)
        self.pinned = self.front = self.next = k

    def add(self, batch: EpisodeBatch) -> None:
        for i in range(batch.obs.shape[0]):
            j = self.next
            self._write(j, batch, i)
            self.next = j + 1 if j + 1 < self.capacity else self.front
            self.ring = min(self.ring + 1, self.capacity - self.front)

    def _write(self, j: int, batch: EpisodeBatch, i: int) -> None:
        self.obs[j] = batch.obs[i].to(self.obs.dtype)
        self.state[j] = batch.state[i]
        self.avail[j] = batch.avail[i]
        self.actions[j] = batch.actions[i]
        self.reward[j] = batch.reward[i]
        self.terminated[j] = batch.terminated[i]
        self.filled[j] = batch.filled[i]
        self.length[j] = int(batch.filled[i].sum())

    def sample(self, n: int, rng: np.random.Generator) -> EpisodeBatch:
        """n distinct episodes, trimmed to the longest of them (PyMARL's max_t_filled)."""
        return self.sample_marked(n, rng)[0]

    def sample_marked(self, n: int, rng: np.random.Generator) -> tuple[EpisodeBatch, Tensor]:
        """:meth:`sample`, and which of the n episodes are pinned ones, (n,) bool."""
        drawn = rng.choice(self.size, size=n, replace=False)
        # the i-th held episode: the pinned ones first, then the ring past the reserved slots
        ring = drawn - self.pinned + self.front
        idx = torch.as_tensor(np.where(drawn < self.pinned, drawn, ring))
        t = int(self.length[idx].max())
        return EpisodeBatch(
            self.obs[idx, : t + 1].float(),
            self.state[idx, : t + 1],
            self.avail[idx, : t + 1],
            self.actions[idx, :t],
            self.reward[idx, :t],
            self.terminated[idx, :t],
            self.filled[idx, :t],
        ), idx < self.pinned


def as_batch(
    obs: npt.NDArray[np.float32],
    state: npt.NDArray[np.float32],
    avail: npt.NDArray[np.bool_],
    actions: npt.NDArray[np.int64],
    reward: npt.NDArray[np.float64],
    terminated: npt.NDArray[np.bool_],
    filled: npt.NDArray[np.bool_],
) -> EpisodeBatch:
    """Wrap time-major NumPy arrays (T, B, ...) from the runner as a batch-major batch."""

    def bt(x: npt.NDArray[np.generic]) -> Tensor:
        return torch.from_numpy(np.ascontiguousarray(np.swapaxes(x, 0, 1)))

    return EpisodeBatch(
        bt(obs), bt(state), bt(avail), bt(actions), bt(reward).float(), bt(terminated), bt(filled)
    )
