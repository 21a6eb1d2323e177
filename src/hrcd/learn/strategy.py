"""A trained run directory as a strategy under failures: its greedy policy in the grid world.

Each distinct failure draw is one env of a batch, its robot outcomes set from the draw (so
the policy meets the same failures as every other strategy; with several robots, each
robot's outcome from its own column of the draw); an episode the policy does not finish
within the env's step limit has no J (NaN: the simulation reports the share finished). Two
numbers per episode: the grid world's J (walking included: what the policy really takes),
and its *retimed* J: the jobs each agent started, in its order, run at their earliest start
without walking (the takeovers by the humans the policy sent to them, where it placed them).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch

from hrcd.env.core import FAULTY, PENDING, Core
from hrcd.env.options import EnvOptions
from hrcd.learn.checkpoint import load_policy
from hrcd.learn.config import obs_options
from hrcd.learn.modules import Hidden
from hrcd.runs import RunError
from hrcd.uncertain.process import Model
from hrcd.uncertain.simulate import Outcomes
from hrcd.uncertain.strategies import QueuePolicy, run_episode

__all__ = ["policy_runners"]

BATCH = 2048


def policy_runners(
    run_dir: Path,
) -> tuple[Callable[[Model, npt.NDArray[np.int64]], Outcomes], ...]:
    """(grid world J, retimed J) runners of the run's greedy policy."""
    product, cfg, _, agent = load_policy(run_dir)
    options = obs_options(cfg)
    # the two runners share one batch of episodes: the last (model, draws) and its result,
    # held (not keyed by id: a later array could reuse a freed one's address)
    last: list[tuple[Model, npt.NDArray[np.int64], tuple[Outcomes, Outcomes]]] = []

    def both(model: Model, draws: npt.NDArray[np.int64]) -> tuple[Outcomes, Outcomes]:
        if not last or last[0][0] is not model or last[0][1] is not draws:
            if [t.id for t in model.product.tasks] != [t.id for t in product.tasks]:
                raise RunError(f"{run_dir}: trained on '{product.name}', not on this product")
            if model.agent_ids != [a.id for a in product.team]:
                raise RunError(f"{run_dir}: trained with another team than this product's")
            last[:] = [(model, draws, _run(model, agent, draws, options))]
        return last[0][2]

    return (lambda m, d: both(m, d)[0], lambda m, d: both(m, d)[1])


def _run(
    model: Model,
    agent: torch.nn.Module,
    draws: npt.NDArray[np.int64],
    options: EnvOptions,
) -> tuple[Outcomes, Outcomes]:
    unique, inverse = np.unique(draws, axis=0, return_inverse=True)
    inv = inverse.reshape(-1)
    walk = np.zeros(len(unique))
    span = np.zeros(len(unique), dtype=np.int64)
    take = np.zeros(len(unique), dtype=np.int64)
    retimed = np.zeros(len(unique))
    retimed_span = np.zeros(len(unique), dtype=np.int64)
    for lo in range(0, len(unique), BATCH):
        rows = unique[lo : lo + BATCH]
        j, steps, failures, orders = _grid_episodes(model, agent, rows, options)
        walk[lo : lo + len(rows)], span[lo : lo + len(rows)] = j, steps
        take[lo : lo + len(rows)] = failures
        for b, row in enumerate(rows):
            if not np.isfinite(j[b]):
                retimed[lo + b] = np.nan  # unfinished: nothing to retime
                continue
            ep = run_episode(model, QueuePolicy(model, orders[b], faulty_first=False), row)
            retimed[lo + b], retimed_span[lo + b] = ep.objective, ep.makespan
    return (walk[inv], span[inv], take[inv]), (retimed[inv], retimed_span[inv], take[inv])


def _grid_episodes(
    model: Model,
    agent: torch.nn.Module,
    rows: npt.NDArray[np.int64],
    options: EnvOptions,
) -> tuple[
    npt.NDArray[np.float64],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    list[dict[str, list[str]]],
]:
    B = len(rows)
    core = Core(model.product, B, options)
    N = core.n_agents
    envs = np.arange(B)
    core.reset(envs, [np.random.default_rng(0)] * B)
    if len(core.robots):  # the common draws, not the env's own: (B, n) or (B, n, robots)
        core.fail_at[:] = rows.reshape(B, core.n, -1).transpose(0, 2, 1)
    cost = np.zeros(B)
    steps = np.full(B, core.max_steps, dtype=np.int64)
    finished = np.zeros(B, dtype=bool)
    orders: list[dict[str, list[str]]] = [{a: [] for a in model.agent_ids} for _ in range(B)]
    takeovers = np.zeros(B, dtype=np.int64)
    ids = model.ids
    hidden: Hidden = agent.init_hidden(B * N, torch.device("cpu"))  # type: ignore[operator]
    with torch.no_grad():
        for t in range(core.max_steps):
            ok = core.startable()
            avail = core.avail_actions(ok)
            q, hidden = agent(torch.from_numpy(core.observe(ok)).view(B * N, -1), hidden)
            qv = np.where(avail.reshape(B * N, -1), q.numpy(), -np.inf)
            joint = qv.argmax(axis=-1).reshape(B, N)
            before = core.status.copy()
            out = core.step(joint, ok, avail)
            live = ~finished
            cost += np.where(live, -out.reward, 0.0)
            # what started this step (a one-step job is over already), by whoever started
            # it: a pending task that is no longer pending, a faulty one taken over
            fresh = (before == PENDING) & (core.status != PENDING)
            taken = (before == FAULTY) & (core.status != FAULTY)
            for b, k in zip(*np.nonzero(fresh | taken), strict=True):
                orders[b][model.agent_ids[core.last_worker[b, k]]].append(ids[k])
            takeovers += taken.sum(axis=1)
            ended = live & out.terminated
            steps[ended] = t + 1
            finished |= ended
            if finished.all():
                break
    cost[~finished] = np.nan  # stalled at the step limit: no J to report
    return cost, steps, takeovers, orders
