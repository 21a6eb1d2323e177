"""The PyMARL ``MultiAgentEnv`` interface over the same env, for PyMARL/EPyMARL-style trainers.

As in PyMARL, ``step`` returns ``(reward, terminated, info)`` and a time-out ends the episode
with ``terminated = True`` and ``info["episode_limit"] = True`` (so the learner bootstraps).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from hrcd.env.core import ACTIONS, Core
from hrcd.env.options import DEFAULT_OPTIONS, EnvOptions
from hrcd.env.render import render_ansi
from hrcd.product import Product

__all__ = ["PyMARLEnv"]


class PyMARLEnv:
    def __init__(
        self,
        product: Product,
        options: EnvOptions = DEFAULT_OPTIONS,
        *,
        seed: int | None = None,
    ) -> None:
        self.core = Core(product, 1, options)
        self.n_agents = self.core.n_agents
        self.n_actions = len(ACTIONS)
        self.episode_limit = self.core.max_steps
        self._rng = np.random.default_rng(seed)

    def seed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self) -> tuple[list[npt.NDArray[np.float32]], npt.NDArray[np.float32]]:
        self.core.reset(np.array([0]), [self._rng])
        return self.get_obs(), self.get_state()

    def step(self, actions: Any) -> tuple[float, bool, dict[str, Any]]:
        out = self.core.step(np.asarray(actions, dtype=np.int64).reshape(1, self.n_agents))
        info: dict[str, Any] = {"invalid_actions": int(out.invalid.sum())}
        if out.truncated[0]:
            info["episode_limit"] = True
        return float(out.reward[0]), bool(out.terminated[0] or out.truncated[0]), info

    def get_obs(self) -> list[npt.NDArray[np.float32]]:
        obs = self.core.observe()[0]
        return list(obs)

    def get_obs_agent(self, agent_id: int) -> npt.NDArray[np.float32]:
        return self.get_obs()[agent_id]

    def get_obs_size(self) -> int:
        return self.core.obs_size

    def get_state(self) -> npt.NDArray[np.float32]:
        return np.asarray(self.core.global_state()[0], dtype=np.float32)

    def get_state_size(self) -> int:
        return self.core.state_size

    def get_avail_actions(self) -> list[list[int]]:
        mask = self.core.avail_actions()[0].astype(int)
        return [row.tolist() for row in mask]

    def get_avail_agent_actions(self, agent_id: int) -> list[int]:
        return self.get_avail_actions()[agent_id]

    def get_total_actions(self) -> int:
        return self.n_actions

    def get_env_info(self) -> dict[str, int]:
        return {
            "state_shape": self.get_state_size(),
            "obs_shape": self.get_obs_size(),
            "n_actions": self.n_actions,
            "n_agents": self.n_agents,
            "episode_limit": self.episode_limit,
        }

    def render(self) -> str:
        return render_ansi(self.core)

    def close(self) -> None:
        pass
