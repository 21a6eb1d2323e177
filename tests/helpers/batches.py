"""Small seeded episode batches for the learner's and the replay's tests."""

from __future__ import annotations

import torch

from hrcd.learn.buffer import EpisodeBatch

__all__ = ["episode_batch"]


def episode_batch(T: int = 6, B: int = 3, obs: int = 5, state: int = 4) -> EpisodeBatch:
    """A seeded batch of three episodes of 6, 3 and 1 steps (the second terminal at its
    last step): padding, masks and termination to test the loss and the replay on."""
    g = torch.Generator().manual_seed(0)
    filled = torch.zeros(B, T, dtype=torch.bool)
    lengths = [6, 3, 1]
    for i, n in enumerate(lengths):
        filled[i, :n] = True
    term = torch.zeros(B, T, dtype=torch.bool)
    term[1, 2] = True
    return EpisodeBatch(
        torch.randint(0, 2, (B, T + 1, 2, obs), generator=g).float(),
        torch.randn(B, T + 1, state, generator=g),
        torch.rand(B, T + 1, 2, 4, generator=g) > 0.3,
        torch.randint(0, 4, (B, T, 2), generator=g),
        torch.randn(B, T, generator=g) * filled,
        term,
        filled,
    )
