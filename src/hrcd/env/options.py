"""What a grid world is asked to be, beyond its product: one frozen object that every env
class (the core, the vectorized env, PettingZoo's and PyMARL's) and the compiled kernels
take whole."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DEFAULT_OPTIONS", "EnvOptions"]


@dataclass(frozen=True)
class EnvOptions:
    deterministic: bool = False
    """No robot failures (every attempt succeeds)."""
    max_steps: int | None = None
    """The step limit; None: twice the worst total work plus the grid's height and width."""
    invalid_penalty: float = 1.0
    """Charged for each invalid action (the masks make them impossible for the learners)."""
    agent_id: bool = False
    """PyMARL's one-hot agent id in each observation."""
    last_action: bool = False
    """PyMARL's one-hot last action in each observation."""
    task_view: bool = False
    """Each viewed block's task features (costs, durations, roles, …) in the observation."""
    capabilities: bool = False
    """What each agent is (kind, what it can do, tools) in its observation and the state."""


DEFAULT_OPTIONS = EnvOptions()
"""The paper's grid world with failures on, PyMARL's extras off."""
