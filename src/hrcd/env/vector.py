"""B environments stepped at once, with auto-reset (the same :class:`Core` as the single env).

Environment ``i`` of ``VecEnv(product, B, seed=s)`` draws its failures from a generator
seeded ``s + i``, exactly as ``make_env(product, seed=s + i)`` followed by ``reset()`` calls
without a seed would; the equivalence test steps both side by side.

With ``retime=True`` each step also reports, for the environments whose episode just
finished, the J of that episode's plan retimed without walking (:func:`hrcd.env.replay.plan_of`,
what a plan is judged by), read before the auto-reset clears it.

``backend="numba"`` steps the environments with the compiled kernels of
:mod:`hrcd.env.compiled` (the ``fast`` extra) instead of the NumPy core; the results are
identical (tested). ``"auto"`` (the default) takes numba where it is installed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from hrcd.env.compiled import available
from hrcd.env.core import N_ACTIONS, Core
from hrcd.env.options import DEFAULT_OPTIONS, EnvOptions
from hrcd.env.replay import plan_of
from hrcd.product import Product

__all__ = ["Backend", "VecEnv", "VecStep", "resolve_backend"]

Backend = Literal["auto", "numpy", "numba"]


def resolve_backend(backend: Backend) -> Literal["numpy", "numba"]:
    """``auto`` → numba where it is installed, else numpy; numba without it is an error."""
    has_numba = available()
    if backend == "numba" and not has_numba:
        raise RuntimeError("backend 'numba' needs the fast extra: pip install -e '.[fast]'")
    if backend == "auto":
        return "numba" if has_numba else "numpy"
    return backend


FloatArray = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]


@dataclass
class VecStep:
    obs: FloatArray
    """(B, A, obs_size); for envs that just finished, the first obs of their next episode."""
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
    with ``lag_weight`` (for reward shaping; ``walk_weight`` adds its walk term); zeros
    otherwise."""
    final_potential: npt.NDArray[np.float64]
    plan_cost: npt.NDArray[np.float64]
    """(B,) with ``retime``: the retimed J of the plan of each episode that finished
    (terminated) at this step; NaN elsewhere, and everywhere without ``retime``."""


class VecEnv:
    """Batched HRC grid world: ``reset()`` then ``step(actions)`` with actions of shape (B, A)
    (A: the team's agents, two for the pair)."""

    def __init__(
        self,
        product: Product,
        num_envs: int,
        options: EnvOptions = DEFAULT_OPTIONS,
        *,
        seed: int = 0,
        lag_weight: float | None = None,
        walk_weight: float = 0.0,
        backend: Backend = "auto",
        retime: bool = False,
    ) -> None:
        self.lag_weight, self.walk_weight = lag_weight, walk_weight
        self.retime = retime
        self.core = Core(
            product,
            num_envs,
            options,
        )
        self.num_envs = num_envs
        self.rngs = [np.random.default_rng(seed + i) for i in range(num_envs)]
        self.obs_size, self.state_size = self.core.obs_size, self.core.state_size
        self.backend = resolve_backend(backend)
        self._compiled = _CompiledSteps(self) if self.backend == "numba" else None

    def _observe(self) -> tuple[FloatArray, FloatArray, BoolArray]:
        # kept for the next step(), which would otherwise compute them again
        self._startable = self.core.startable()
        self._avail = self.core.avail_actions(self._startable)
        return self.core.observe(self._startable), self.core.global_state(), self._avail

    def _potential(self) -> npt.NDArray[np.float64]:
        # only shaping needs it, and it loops over the tasks: keep it off the plain hot path
        if self.lag_weight is None:
            return np.zeros(self.num_envs)
        return self.core.potential(self.lag_weight, self.walk_weight)

    def _plan_costs(self, terminated: BoolArray) -> npt.NDArray[np.float64]:
        # before the auto-reset: the finished episodes' task records are still in the core
        costs = np.full(self.num_envs, np.nan)
        if self.retime:
            for b in np.nonzero(terminated)[0]:
                plan = plan_of(self.core, int(b))
                if plan is not None:
                    costs[b] = plan.objective
        return costs

    def reset(self) -> tuple[FloatArray, FloatArray, BoolArray]:
        self.core.reset(np.arange(self.num_envs), self.rngs)
        if self._compiled is not None:
            return self._compiled.reset()
        return self._observe()

    def step(self, actions: npt.NDArray[np.int64]) -> VecStep:
        if self._compiled is not None:
            return self._compiled.step(actions)
        out = self.core.step(actions, self._startable, self._avail)
        obs, state, avail = self._observe()
        done = out.terminated | out.truncated
        plan_cost = self._plan_costs(out.terminated)
        # every observation below is a fresh array: the reset's does not overwrite these
        final_obs, final_state, final_avail = obs, state, avail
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
            plan_cost,
        )


class _Frame:
    """One set of the arrays a compiled step hands out (and the masks the next step uses)."""

    def __init__(self, B: int, A: int, n: int, obs_size: int, state_size: int) -> None:
        self.startable = np.zeros((B, A, n), dtype=bool)
        self.avail = np.zeros((B, A, N_ACTIONS), dtype=bool)
        self.obs = np.zeros((B, A, obs_size), dtype=np.float32)
        self.state = np.zeros((B, state_size), dtype=np.float32)
        self.potential = np.zeros(B)

    def copy_from(self, other: _Frame) -> None:
        for name in ("startable", "avail", "obs", "state", "potential"):
            np.copyto(getattr(self, name), getattr(other, name))


class _CompiledSteps:
    """VecEnv's step with the compiled kernels. The arrays of a step live in a ring of two
    frames, so no page of them is allocated again: a step's arrays stay valid through the
    next step (what a collector needs: the potential before and after a step) and are
    overwritten by the one after it."""

    def __init__(self, vec: VecEnv) -> None:
        from hrcd.env.compiled import Kernels

        self.vec, self.kernels = vec, Kernels(vec.core)
        B, A, n = vec.num_envs, vec.core.n_agents, vec.core.n
        self.all = np.arange(B, dtype=np.int64)
        # ring[slot] = (final, post): before and after the auto-reset
        self.ring = [
            tuple(_Frame(B, A, n, vec.obs_size, vec.state_size) for _ in range(2)) for _ in range(2)
        ]
        self.slot = 0
        self.current = self.ring[0][1]

    def _fill(self, frame: _Frame, envs: npt.NDArray[np.int64]) -> None:
        f = frame
        self.kernels.fill(
            envs,
            self.vec.lag_weight,
            self.vec.walk_weight,
            f.startable,
            f.avail,
            f.obs,
            f.state,
            f.potential,
        )

    def reset(self) -> tuple[FloatArray, FloatArray, BoolArray]:
        self.current = self.ring[self.slot][1]
        self._fill(self.current, self.all)
        return self.current.obs, self.current.state, self.current.avail

    def step(self, actions: npt.NDArray[np.int64]) -> VecStep:
        vec, B, prev = self.vec, self.vec.num_envs, self.current
        reward, terminated = np.empty(B), np.empty(B, dtype=bool)
        truncated = np.empty(B, dtype=bool)
        invalid = np.empty((B, vec.core.n_agents), dtype=bool)
        acts = np.ascontiguousarray(actions, dtype=np.int64)
        self.kernels.step(acts, prev.startable, prev.avail, reward, terminated, truncated, invalid)
        self.slot ^= 1
        final, post = self.ring[self.slot]
        self._fill(final, self.all)
        done = terminated | truncated
        plan_cost = vec._plan_costs(terminated)
        if done.any():
            envs = np.nonzero(done)[0]
            vec.core.reset(envs, [vec.rngs[i] for i in envs])
            post.copy_from(final)
            self._fill(post, envs.astype(np.int64))
        else:
            post = final
        self.current = post
        return VecStep(
            post.obs,
            post.state,
            post.avail,
            reward,
            terminated,
            truncated,
            final.obs,
            final.state,
            final.avail,
            post.potential,
            final.potential,
            plan_cost,
        )
