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


def batch(value: int, k: int) -> EpisodeBatch:
    """k episodes of 3 steps, 2 agents, every action ``value``."""
    return EpisodeBatch(
        torch.zeros(k, 4, 2, 2),
        torch.zeros(k, 4, 1),
        torch.ones(k, 4, 2, 4, dtype=torch.bool),
        torch.full((k, 3, 2), value),
        torch.zeros(k, 3),
        torch.zeros(k, 3, dtype=torch.bool),
        torch.ones(k, 3, dtype=torch.bool),
    )


def test_pinned_slots_survive_the_ring() -> None:
    buf = EpisodeBuffer(5, 3, 2, 1, 4)

    buf.pin(batch(9, 2))
    for v in range(7):
        buf.add(batch(v, 1))
    assert buf.actions[:, 0, 0].tolist() == [9, 9, 6, 4, 5]
    with pytest.raises(ValueError, match="pin before adding"):
        buf.pin(batch(9, 1))


def test_reserved_slots_are_replaced_by_each_pin_and_sampled_once_filled() -> None:
    """reserve=2: the ring starts past the two reserved slots and never writes them; until
    something is pinned a sample draws from the ring alone; each pin replaces the pinned
    episodes, and a sample marks them."""
    buf = EpisodeBuffer(6, 3, 2, 1, 4, reserve=2)

    rng = np.random.default_rng(0)
    for v in range(3):
        buf.add(batch(v, 1))
    s, marked = buf.sample_marked(3, rng)
    assert buf.size == 3 and sorted(s.actions[:, 0, 0].tolist()) == [0, 1, 2]
    assert not marked.any()
    buf.pin(batch(20, 2))
    for v in range(3, 9):
        buf.add(batch(v, 1))
    assert buf.size == 6 and buf.actions[:, 0, 0].tolist() == [20, 20, 8, 5, 6, 7]
    buf.pin(batch(9, 1))  # a better one: it replaces them
    assert buf.pinned == 1 and buf.size == 5
    s, marked = buf.sample_marked(5, rng)
    values = s.actions[:, 0, 0]
    assert sorted(values.tolist()) == [5, 6, 7, 8, 9]  # the stale slot is not drawn
    assert torch.equal(marked, values == 9)
    with pytest.raises(ValueError, match="3 episodes to pin in 2 reserved slots"):
        buf.pin(batch(9, 3))
    with pytest.raises(ValueError, match="leave room for the ring"):
        EpisodeBuffer(2, 3, 2, 1, 4, reserve=2)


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
