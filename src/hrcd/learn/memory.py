"""What a run's episodes take in memory, checked before anything is allocated."""

from __future__ import annotations

from hrcd.basics.limits import TooLargeError, format_bytes, memory_limit
from hrcd.learn.acting import rollout_memory
from hrcd.learn.config import TrainConfig
from hrcd.learn.setup import TrainSetup
from hrcd.product import Product

__all__ = ["check_memory", "memory_estimate"]


def memory_estimate(
    config: TrainConfig, step_limit: int, capacity: int, obs_size: int, state_size: int
) -> int:
    """Bytes a run allocates for its episodes: the replay buffer, one iteration's collection,
    a sampled batch (three copies: the batch, its float observations, the unroll) and the
    rollouts each evaluation reads its plan from (``plan_samples``)."""
    T = step_limit
    obs_bytes = 1 if config.obs == "paper" else 4  # as EpisodeBuffer stores them
    per_step = 2 * obs_bytes * obs_size + 4 * state_size + 8 + 24  # obs, state, masks, the rest
    replay = capacity * (T + 1) * per_step
    collect = config.num_envs * (T + 1) * (8 * obs_size + 4 * state_size + 48)
    batch = (
        3 * config.batch_size * (T + 1) * (8 * obs_size + 4 * state_size + 8 * config.hidden_dim)
    )
    hidden = 4 * config.hidden_dim  # an LSTM's gates
    plans = rollout_memory(config.plan_samples, obs_size, state_size, hidden, step_limit)
    return replay + collect + batch + plans


def check_memory(
    product: Product,
    config: TrainConfig,
    setup: TrainSetup,
    capacity: int,
    obs_size: int,
    state_size: int,
) -> None:
    """Refuse a run whose episode arrays would not fit in memory, before allocating them."""
    need = memory_estimate(config, setup.step_limit, capacity, obs_size, state_size)
    limit = memory_limit()
    if need > limit:
        raise TooLargeError(
            f"{product.source}: training would need about {format_bytes(need)} for its "
            f"episodes (up to {setup.step_limit:,} steps each, a replay of {capacity} "
            f"episodes, {len(product.tasks)} tasks in the state); the limit here is "
            f"{format_bytes(limit)}: lower TrainConfig.buffer_size, episode_limit or "
            "plan_samples, or set HRCD_MEMORY_GIB"
        )
