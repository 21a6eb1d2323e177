"""The episode replay: its ring, its pinned slots and the units its rewards are stored in."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from helpers.batches import episode_batch
from hrcd import generate
from hrcd.learn import TrainConfig, Trainer
from hrcd.learn.buffer import EpisodeBatch, EpisodeBuffer
from hrcd.learn.training import solve_setup

SMALL = generate(4, "layered", 2)


def test_buffer_ring_and_trim() -> None:
    buf = EpisodeBuffer(2, 6, 5, 4, 4)
    b = episode_batch()
    buf.add(b)
    assert buf.size == 2 and buf.next == 1  # the third episode overwrote the first
    assert buf.length.tolist() == [1, 3]
    s = buf.sample(2, np.random.default_rng(0))
    assert s.actions.shape[1] == 3 and s.obs.shape[1] == 4


def test_pinned_slots_survive_the_ring() -> None:
    buf = EpisodeBuffer(5, 3, 2, 1, 4)

    def batch(value: int, k: int) -> EpisodeBatch:
        return EpisodeBatch(
            torch.zeros(k, 4, 2, 2),
            torch.zeros(k, 4, 1),
            torch.ones(k, 4, 2, 4, dtype=torch.bool),
            torch.full((k, 3, 2), value),
            torch.zeros(k, 3),
            torch.zeros(k, 3, dtype=torch.bool),
            torch.ones(k, 3, dtype=torch.bool),
        )

    buf.pin(batch(9, 2))
    for v in range(7):
        buf.add(batch(v, 1))
    assert buf.actions[:, 0, 0].tolist() == [9, 9, 6, 4, 5]
    with pytest.raises(ValueError, match="pin before adding"):
        buf.pin(batch(9, 1))


def test_a_reward_scale_stores_the_rewards_in_its_units() -> None:
    """reward_scale=100: the replay holds each reward × 100 / J* (the demonstrations' too),
    the episodes themselves unchanged."""
    cfg = TrainConfig(episodes=16, num_envs=16, batch_size=32, demonstrations=2, seed=3)
    setup, _ = solve_setup(SMALL, cfg)
    plain = Trainer(SMALL, cfg, setup)
    plain.run()
    scaled = Trainer(SMALL, replace(cfg, reward_scale=100.0), setup)
    scaled.run()
    n = plain.buffer.size
    assert n == scaled.buffer.size == 18 and plain.learner.updates == 0  # no step taken
    ratio = 100.0 / setup.optimum
    assert torch.allclose(scaled.buffer.reward[:n], plain.buffer.reward[:n] * ratio)
    assert torch.equal(scaled.buffer.actions[:n], plain.buffer.actions[:n])
    assert plain.buffer.reward[:n].abs().sum() > 0
    with pytest.raises(ValueError, match="reward_scale"):
        TrainConfig(reward_scale=0.0)
