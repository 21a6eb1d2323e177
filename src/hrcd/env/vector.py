"""B environments stepped at once, with auto-reset (the same :class:`Core` as the single env).

Environment ``i`` of ``VecEnv(product, B, seed=s)`` draws its failures from a generator
seeded ``s + i``, exactly as ``make_env(product, seed=s + i)`` followed by ``reset()`` calls
without a seed would; the equivalence test steps both side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.env.core import Core
from hrcd.product import Product

__all__ = ["VecEnv", "VecStep"]

FloatArray = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]


@dataclass
class VecStep:
    obs: FloatArray
    """(B, 2, obs_size); for envs that just finished, the first obs of their next episode."""
    state: FloatArray
    avail: BoolArray
    reward: npt.NDArray[np.float64]
    terminated: BoolArray
    truncated: BoolArray
    final_obs: FloatArray
    """The last obs of the episode that ended (rows where terminated | truncated)."""
    final_state: FloatArray
    final_avail: BoolArray
    potential: npt.NDArray[np.float64]
    """(B,) :meth:`Core.potential` of the state ``obs`` belongs to, when the env was made
    with ``lag_weight`` (for reward shaping); zeros otherwise."""
    final_potential: npt.NDArray[np.float64]


class VecEnv:
    """Batched HRC grid world: ``reset()`` then ``step(actions)`` with actions of shape (B, 2)."""

    def __init__(
        self,
        product: Product,
        num_envs: int,
        *,
        seed: int = 0,
        deterministic: bool = False,
        max_steps: int | None = None,
        invalid_penalty: float = 1.0,
        agent_id: bool = False,
        last_action: bool = False,
        lag_weight: float | None = None,
    ) -> None:
        self.lag_weight = lag_weight
        self.core = Core(
            product,
            num_envs,
            deterministic=deterministic,
            max_steps=max_steps,
            invalid_penalty=invalid_penalty,
            agent_id=agent_id,
            last_action=last_action,
        )
        self.num_envs = num_envs
        self.rngs = [np.random.default_rng(seed + i) for i in range(num_envs)]
        self.obs_size, self.state_size = self.core.obs_size, self.core.state_size

    def _observe(self) -> tuple[FloatArray, FloatArray, BoolArray]:
        # kept for the next step(), which would otherwise compute them again
        self._startable = self.core.startable()
        self._avail = self.core.avail_actions(self._startable)
        return self.core.observe(self._startable), self.core.global_state(), self._avail

    def _potential(self) -> npt.NDArray[np.float64]:
        # only shaping needs it, and it loops over the tasks: keep it off the plain hot path
        if self.lag_weight is None:
            return np.zeros(self.num_envs)
        return self.core.potential(self.lag_weight)

    def reset(self) -> tuple[FloatArray, FloatArray, BoolArray]:
        self.core.reset(np.arange(self.num_envs), self.rngs)
        return self._observe()

    def step(self, actions: npt.NDArray[np.int64]) -> VecStep:
        out = self.core.step(actions, self._startable, self._avail)
        obs, state, avail = self._observe()
        done = out.terminated | out.truncated
        final_obs, final_state, final_avail = obs.copy(), state.copy(), avail.copy()
        final_phi = self._potential()
        phi = final_phi
        if done.any():
            envs = np.nonzero(done)[0]
            self.core.reset(envs, [self.rngs[i] for i in envs])
            obs, state, avail = self._observe()
            phi = self._potential()
        return VecStep(
            obs,
            state,
            avail,
            out.reward,
            out.terminated,
            out.truncated,
            final_obs,
            final_state,
            final_avail,
            phi,
            final_phi,
        )
