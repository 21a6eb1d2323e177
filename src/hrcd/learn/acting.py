"""Acting (PyMARL's controller and episode runner): the vectorized env a run acts in,
ε-greedy episode collection, the solver's plan walked as episodes (demonstrations), and the
greedy rollout a plan is read from."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor

from hrcd.basics.limits import TooLargeError, format_bytes, memory_limit
from hrcd.env.core import N_ACTIONS, STAY, Core
from hrcd.env.options import EnvOptions
from hrcd.env.replay import plan_of
from hrcd.env.vector import VecEnv
from hrcd.learn.buffer import EpisodeBatch, as_batch
from hrcd.learn.config import TrainConfig, obs_options
from hrcd.learn.learner import Agent
from hrcd.learn.modules import Hidden
from hrcd.learn.setup import TrainSetup
from hrcd.planning.plan import Plan
from hrcd.product import Product

__all__ = [
    "PLAN_TEMPERATURE",
    "GreedyRollout",
    "collect",
    "demonstration_batch",
    "greedy_rollout",
    "make_vec",
    "q_temperature",
    "rollout_memory",
    "scaled_rewards",
    "scripted_batch",
    "select_actions",
]

PLAN_TEMPERATURE = 0.001
"""The sampling temperature as a share of the product's J*: actions whose Q-values differ by
0.1 % of J* are drawn in the ratio e : 1. Near-greedy on purpose: the samples follow the
policy and deviate where it is nearly indifferent, which is where its greedy rollout stalls
or errs (docs/generalization.md has the measurements)."""


def select_actions(
    q: Tensor,
    avail: npt.NDArray[np.bool_],
    epsilon: float,
    rng: np.random.Generator,
    masked: bool,
    moves: bool = False,
) -> npt.NDArray[np.int64]:
    """ε-greedy over (B, agents, actions) Q-values; with ``masked`` only available actions
    are chosen; with ``moves`` a random action stands only where no move is allowed."""
    allowed = avail if masked else np.ones_like(avail)
    qv = q.detach().cpu().numpy()
    greedy = np.where(allowed, qv, -np.inf).argmax(axis=-1)
    explore = rng.random(greedy.shape) < epsilon
    drawn = allowed
    if moves:
        drawn = allowed.copy()
        drawn[..., STAY] &= ~allowed[..., :STAY].any(axis=-1)
    random = np.argmax(rng.random(drawn.shape) * drawn, axis=-1)  # uniform over drawn
    return np.asarray(np.where(explore, random, greedy), dtype=np.int64)


def collect(
    vec: VecEnv,
    agent: Agent,
    epsilon: float,
    rng: np.random.Generator,
    *,
    masked: bool,
    device: torch.device,
    shaping_gamma: float | None = None,
    timeout_charge: bool = False,
    explore_moves: bool = False,
    refund_walking: bool = False,
    scripted: Sequence[tuple[int, ...]] = (),
) -> tuple[EpisodeBatch, npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """One episode in each of the B envs; returns the batch, the returns and the lengths.

    With ``shaping_gamma`` the stored rewards are shaped with the env's potential Φ
    (Ng et al., 1999): r + γΦ(s') − Φ(s). It leaves the optimal policy unchanged and tells
    the agents at once that a task started is progress. The returns are the env's own.

    With ``timeout_charge`` (and shaping) a time-out is stored as terminal: no bootstrap
    from the cut-off state, whose shaped reward already carries γΦ(s_T), so the episode is
    charged the admissible bound of what is left instead of a learned estimate of it.

    With ``explore_moves`` the random actions stand only where no move is available.

    With ``refund_walking`` (a ``vec`` made with ``retime``) a finished episode's last stored
    reward gets back what its walking and waiting cost beyond its plan's retimed J, so that
    the stored return is −J of the plan, what the plan is judged by; the returns reported
    stay the env's own.

    With ``scripted`` joint actions every env takes those (a demonstration) instead of the
    agents' choice, for as many steps as there are.
    """
    B, T, N = vec.num_envs, vec.core.max_steps, vec.core.n_agents
    if refund_walking and not vec.retime:
        raise ValueError("refund_walking needs an env made with retime=True")
    obs, state, avail = vec.reset()
    OBS = np.zeros((T + 1, B, N, vec.obs_size), dtype=np.float32)
    S = np.zeros((T + 1, B, vec.state_size), dtype=np.float32)
    M = np.zeros((T + 1, B, N, N_ACTIONS), dtype=bool)
    A = np.zeros((T, B, N), dtype=np.int64)
    R = np.zeros((T, B))
    term = np.zeros((T, B), dtype=bool)
    filled = np.zeros((T, B), dtype=bool)
    active = np.ones(B, dtype=bool)
    hidden: Hidden = agent.init_hidden(B * N, device)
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
            q, hidden = agent(torch.from_numpy(obs).to(device).view(B * N, -1), hidden)
            actions = select_actions(q.view(B, N, -1), avail, epsilon, rng, masked, explore_moves)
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
            if refund_walking:  # what the episode cost so far beyond its plan's retimed J
                spent = -R[: t + 1].sum(axis=0)
                shaped = shaped + np.where(out.terminated & active, spent - out.plan_cost, 0.0)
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
    actions: tuple[tuple[int, ...], ...]
    """The joint actions it took (replayable with :func:`hrcd.env.replay.replay`)."""


def q_temperature(share: float, optimum: float, reward_scale: float | None) -> float:
    """A sampling temperature of ``share`` × J* in Q units: J* (``optimum``) itself for the
    env's own rewards, ``reward_scale`` where they were scaled; never 0 (J* = 0)."""
    optimum_in_q = optimum if reward_scale is None else reward_scale
    return share * max(abs(optimum_in_q), 1e-6)


ROLLOUT_OVERHEAD = 4096
"""Bytes per rollout besides its arrays: its generator and the bookkeeping around it."""


def rollout_memory(
    samples: int, obs_size: int, state_size: int, hidden_dim: int, steps: int
) -> int:
    """Bytes ``samples`` plan rollouts allocate at once: each one's env row (about as many
    integers as its state has floats), observations (NumPy and torch copies), Q-values and
    the recurrent state of both agents (``hidden_dim``: the agent's widest layer), and the
    joint action of each of up to ``steps`` steps."""
    per = 12 * state_size + 24 * obs_size + 32 * hidden_dim + 16 * steps + ROLLOUT_OVERHEAD
    return samples * per


def check_rollout_memory(product: Product, probe: Core, samples: int, agent: Agent) -> None:
    """Refuse ``samples`` plan rollouts that would not fit in memory (:class:`TooLargeError`
    naming the setting that drives it)."""
    hidden = max((p.shape[0] for p in agent.parameters() if p.dim() == 2), default=64)
    need = rollout_memory(samples, probe.obs_size, probe.state_size, hidden, probe.max_steps)
    limit = memory_limit()
    if need > limit:
        raise TooLargeError(
            f"{product.source}: reading a plan from {samples:,} rollouts would need about "
            f"{format_bytes(need)}; the limit here is {format_bytes(limit)}: lower the "
            "rollouts (plan_samples, hrcd plan --samples) or set HRCD_MEMORY_GIB"
        )


def greedy_rollout(
    product: Product,
    agent: Agent,
    device: torch.device,
    max_steps: int | None = None,
    *,
    options: EnvOptions | None = None,
    samples: int = 1,
    temperature: float = 1.0,
    seed: int = 0,
) -> GreedyRollout:
    """Greedy rollout in the deterministic env, retimed without walking.

    Only available actions are taken (the env's executor never runs an unavailable one).
    The plan is ``None`` when the rollout does not finish within the step limit.
    ``options`` are the grid world's observation options the agent was trained with
    (:func:`hrcd.learn.config.obs_options`; default: PyMARL's agent id and last action).

    With ``samples`` > 1 the greedy rollout runs beside ``samples`` − 1 others that draw
    each agent's action from softmax(Q / ``temperature``) over its available actions
    (sampling decoding, as learned routing and scheduling policies are read: Kool, van Hoof
    and Welling, ICLR 2019); the finished rollout with the least J wins, the greedy one on
    ties, so sampling never returns a worse plan than greedy. ``seed`` fixes the draws.
    """
    if samples < 1:
        raise ValueError(f"samples must be at least 1, got {samples}")
    if temperature <= 0:
        raise ValueError(f"temperature must be positive, got {temperature}")
    B = samples

    def make(envs: int) -> Core:
        given = options or obs_options(TrainConfig())
        return Core(product, envs, replace(given, deterministic=True, max_steps=max_steps))

    if B > 1:  # refused before the rollouts' arrays exist
        check_rollout_memory(product, make(1), B, agent)
    core = make(B)
    rng = np.random.default_rng(seed)
    core.reset(np.arange(B), [np.random.default_rng(0) for _ in range(B)])
    N = core.n_agents
    hidden: Hidden = agent.init_hidden(N * B, device)
    cost = np.zeros(B)
    actions: list[npt.NDArray[np.int64]] = []
    active = np.ones(B, dtype=bool)
    finished = np.zeros(B, dtype=bool)
    lengths = np.zeros(B, dtype=np.int64)
    with torch.no_grad():
        while active.any():
            ok = core.startable()
            avail = core.avail_actions(ok)
            q, hidden = agent(torch.from_numpy(core.observe(ok)).to(device).view(N * B, -1), hidden)
            qv = np.where(avail, q.view(B, N, -1).cpu().numpy(), -np.inf)
            joint = qv.argmax(-1)
            if B > 1:  # Gumbel-max: argmax of Q/τ plus Gumbel noise draws from softmax(Q/τ)
                noisy = qv / temperature + rng.gumbel(size=qv.shape)
                joint[1:] = noisy[1:].argmax(-1)
            joint = np.where(active[:, None], joint, STAY)
            actions.append(joint)
            out = core.step(joint, ok, avail)
            cost -= np.where(active, out.reward, 0.0)
            finished |= active & out.terminated
            ended = active & (out.terminated | out.truncated)
            lengths[ended] = len(actions)
            active &= ~ended
    plans = [plan_of(core, b) if finished[b] else None for b in range(B)]
    done = [(p.objective, b) for b, p in enumerate(plans) if p is not None]
    best = min(done)[1] if done else 0
    taken = tuple(tuple(int(x) for x in a[best]) for a in actions[: lengths[best]])
    return GreedyRollout(plans[best], float(cost[best]), taken)


def make_vec(
    product: Product,
    config: TrainConfig,
    setup: TrainSetup,
    num_envs: int,
    seed: int,
    deterministic: bool,
) -> VecEnv:
    """The vectorized env as a run's config and setup make it."""
    c = config
    return VecEnv(
        product,
        num_envs,
        replace(obs_options(c), deterministic=deterministic, max_steps=setup.step_limit),
        seed=seed,
        lag_weight=c.shaping_lag if c.shaping else None,
        walk_weight=c.shaping_walk if c.shaping else 0.0,
        backend=c.env_backend,
        retime=c.refund_walking,
    )


def scaled_rewards(batch: EpisodeBatch, scale: float | None, optimum: float) -> EpisodeBatch:
    """``batch`` with its rewards × ``scale`` / J* (``optimum``); unchanged for None."""
    if scale is None:
        return batch
    return batch._replace(reward=batch.reward * (scale / max(optimum, 1e-9)))


def demonstration_batch(
    product: Product,
    config: TrainConfig,
    setup: TrainSetup,
    agent: Agent,
    device: torch.device,
    copies: int,
) -> EpisodeBatch:
    """The solver's plan walked through the env, stored as a trainer stores its own
    episodes (same observations, shaping and termination), ``copies`` times."""
    if not setup.demonstration:
        raise ValueError("demonstrations asked for, but the setup carries none")
    return scripted_batch(product, config, setup, agent, device, setup.demonstration, copies)


def scripted_batch(
    product: Product,
    config: TrainConfig,
    setup: TrainSetup,
    agent: Agent,
    device: torch.device,
    actions: Sequence[tuple[int, ...]],
    copies: int,
) -> EpisodeBatch:
    """The joint ``actions`` taken in the deterministic env, stored as a trainer stores its
    own episodes (same observations, shaping and termination), ``copies`` times."""
    c = config
    batch, _, _ = collect(
        make_vec(product, c, setup, 1, 0, True),
        agent,
        0.0,
        np.random.default_rng(0),  # not the run's generator: it is not drawn from
        masked=c.masked,
        device=device,
        shaping_gamma=setup.gamma if c.shaping else None,
        timeout_charge=c.timeout_charge,
        refund_walking=c.refund_walking,
        scripted=actions,
    )
    return EpisodeBatch(*(x.repeat_interleave(copies, dim=0) for x in batch))
