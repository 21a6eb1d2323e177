"""Acting (PyMARL's controller and episode runner): ε-greedy episode collection in the
vectorized env, and the greedy rollout a plan is read from."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor

from hrcd.env.core import Core
from hrcd.env.replay import plan_of
from hrcd.env.vector import VecEnv
from hrcd.learn.buffer import EpisodeBatch, as_batch
from hrcd.learn.learner import Agent
from hrcd.learn.modules import Hidden
from hrcd.product import Product
from hrcd.schedule import Plan

__all__ = ["GreedyRollout", "collect", "greedy_rollout", "select_actions"]


def select_actions(
    q: Tensor,
    avail: npt.NDArray[np.bool_],
    epsilon: float,
    rng: np.random.Generator,
    masked: bool,
) -> npt.NDArray[np.int64]:
    """ε-greedy over (B, 2, A) Q-values; with ``masked`` only available actions are chosen."""
    allowed = avail if masked else np.ones_like(avail)
    qv = q.detach().cpu().numpy()
    greedy = np.where(allowed, qv, -np.inf).argmax(axis=-1)
    explore = rng.random(greedy.shape) < epsilon
    random = np.argmax(rng.random(allowed.shape) * allowed, axis=-1)  # uniform over allowed
    return np.asarray(np.where(explore, random, greedy), dtype=np.int64)


def collect(
    vec: VecEnv,
    agent: Agent,
    epsilon: float,
    rng: np.random.Generator,
    masked: bool,
    device: torch.device,
    shaping_gamma: float | None = None,
    timeout_charge: bool = False,
    scripted: Sequence[tuple[int, int]] = (),
) -> tuple[EpisodeBatch, npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """One episode in each of the B envs; returns the batch, the returns and the lengths.

    With ``shaping_gamma`` the stored rewards are shaped with the env's potential Φ
    (Ng et al., 1999): r + γΦ(s') − Φ(s). It leaves the optimal policy unchanged and tells
    the agents at once that a task started is progress. The returns are the env's own.

    With ``timeout_charge`` (and shaping) a time-out is stored as terminal: no bootstrap
    from the cut-off state, whose shaped reward already carries γΦ(s_T), so the episode is
    charged the admissible bound of what is left instead of a learned estimate of it.

    With ``scripted`` joint actions every env takes those (a demonstration) instead of the
    agents' choice, for as many steps as there are.
    """
    B, T = vec.num_envs, vec.core.max_steps
    obs, state, avail = vec.reset()
    OBS = np.zeros((T + 1, B, 2, vec.obs_size), dtype=np.float32)
    S = np.zeros((T + 1, B, vec.state_size), dtype=np.float32)
    M = np.zeros((T + 1, B, 2, 4), dtype=bool)
    A = np.zeros((T, B, 2), dtype=np.int64)
    R = np.zeros((T, B))
    term = np.zeros((T, B), dtype=bool)
    filled = np.zeros((T, B), dtype=bool)
    active = np.ones(B, dtype=bool)
    hidden: Hidden = agent.init_hidden(B * 2, device)
    OBS[0], S[0], M[0] = obs, state, avail
    phi = (
        vec.core.potential(vec.lag_weight or 0.0, vec.walk_weight)
        if shaping_gamma is not None
        else 0.0
    )
    stored = np.zeros((T, B))
    lengths = np.full(B, T, dtype=np.int64)
    with torch.no_grad():
        for t in range(T):
            q, hidden = agent(torch.from_numpy(obs).to(device).view(B * 2, -1), hidden)
            actions = select_actions(q.view(B, 2, -1), avail, epsilon, rng, masked)
            if t < len(scripted):
                actions = np.tile(np.asarray(scripted[t], dtype=np.int64), (B, 1))
            out = vec.step(actions)
            A[t], R[t], filled[t] = actions, np.where(active, out.reward, 0.0), active
            term[t] = (out.terminated | (out.truncated & timeout_charge)) & active
            done = (out.terminated | out.truncated) & active
            phi_next = np.where(done, out.final_potential, out.potential)
            shaped = (
                out.reward
                if shaping_gamma is None
                else (out.reward + shaping_gamma * phi_next - phi)
            )
            stored[t] = np.where(active, shaped, 0.0)
            phi = out.potential
            # what follows step t: the next obs, or the episode's final obs if it ended
            OBS[t + 1] = np.where(done[:, None, None], out.final_obs, out.obs)
            S[t + 1] = np.where(done[:, None], out.final_state, out.state)
            M[t + 1] = np.where(done[:, None, None], out.final_avail, out.avail)
            lengths[done] = t + 1
            active &= ~done
            obs, state, avail = out.obs, out.state, out.avail  # the next step starts here
            if not active.any():
                break
    return as_batch(OBS, S, M, A, stored, term, filled), R.sum(axis=0), lengths


@dataclass(frozen=True)
class GreedyRollout:
    """The greedy policy's episode in the deterministic env."""

    plan: Plan | None
    """Its task orders retimed without walking; None if it did not finish."""
    cost: float
    """−return of the episode: the plan's J plus what walking and waiting added."""
    actions: tuple[tuple[int, int], ...]
    """The joint actions it took (replayable with :func:`hrcd.env.replay.replay`)."""


def greedy_rollout(
    product: Product,
    agent: Agent,
    device: torch.device,
    max_steps: int | None = None,
    *,
    task_view: bool = False,
) -> GreedyRollout:
    """Greedy rollout in the deterministic env, retimed without walking.

    Only available actions are taken (the env's executor never runs an unavailable one).
    The plan is ``None`` when the rollout does not finish within the step limit.
    """
    core = Core(
        product,
        1,
        deterministic=True,
        max_steps=max_steps,
        agent_id=True,
        last_action=True,
        task_view=task_view,
    )
    core.reset(np.array([0]), [np.random.default_rng(0)])
    hidden: Hidden = agent.init_hidden(2, device)
    cost = 0.0
    actions: list[tuple[int, int]] = []
    with torch.no_grad():
        while True:
            ok = core.startable()
            avail = core.avail_actions(ok)
            q, hidden = agent(torch.from_numpy(core.observe(ok)).to(device).view(2, -1), hidden)
            qv = np.where(avail[0], q.cpu().numpy(), -np.inf)
            joint = qv.argmax(axis=-1)
            actions.append((int(joint[0]), int(joint[1])))
            out = core.step(joint[None, :], ok, avail)
            cost -= float(out.reward[0])
            if out.terminated[0] or out.truncated[0]:
                break
    plan = plan_of(core) if out.terminated[0] else None
    return GreedyRollout(plan, cost, tuple(actions))
