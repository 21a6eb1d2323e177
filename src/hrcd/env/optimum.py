"""The best achievable episode return of the deterministic env, by A* over its own dynamics.

States are the core's state rows (time excluded: it does not change what can happen next);
transitions are every joint action the masks allow, stepped by :class:`~hrcd.env.core.Core`
itself, so the search and the env cannot disagree. The step cost is minus the reward, never
negative. The heuristic is admissible: the cheapest role's cost of every task not yet
started (the human's share for faulty ones), plus ``time_cost`` times a critical-path bound
on the time still needed; the search stops when no queued state's cost-so-far plus bound
can beat the best finished episode, so the answer is exact.

The result is ≤ −J* in return: walking between blocks can only add time. The best episode's
own plan (retimed, walking removed) is reported too; its J is ≥ J*.
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.env.core import Core
from hrcd.env.options import EnvOptions
from hrcd.env.replay import replay
from hrcd.planning.plan import Plan
from hrcd.product import Product

__all__ = ["EnvOptimum", "env_optimum"]


def joint_actions(n_agents: int) -> npt.NDArray[np.int64]:
    """(4^n_agents, n_agents): every joint action, the first agent's slowest-changing."""
    return np.array(list(itertools.product(range(4), repeat=n_agents)), dtype=np.int64)


JOINT = joint_actions(2)  # (16, 2): the pair's


@dataclass(frozen=True)
class EnvOptimum:
    best_return: float
    """The largest achievable return (−cost of the best episode)."""
    actions: tuple[tuple[int, ...], ...]
    """One optimal joint action sequence (one action per agent, in the team's order: human,
    robot for the pair), replayable from ``reset()``."""
    expanded: int
    seconds: float
    plan: Plan
    """That episode's task sequences retimed without walking. Its J can exceed J*: the
    episode with the least walking need not carry the best schedule."""


def env_optimum(
    product: Product, *, batch: int = 64, heuristic: bool = True, max_expansions: int = 2_000_000
) -> EnvOptimum:
    """Exact best return of ``make_env(product, deterministic=True)`` from its reset state.

    Up to ``batch`` of the most promising states are expanded in one batched core step
    (every joint action: 16 for the pair, 4^A for A agents, so a team of 3–4 is for small
    products). Popping several at once means a finished state is not final when first
    seen: the search stops once no queued state's bound can beat the best finish.
    ``heuristic=False`` makes it plain (batched) Dijkstra, a check on the bound.
    """
    t0 = time.perf_counter()
    root = Core(product, 1, EnvOptions(deterministic=True))
    root.reset(np.array([0]), [np.random.default_rng(0)])
    joint = joint_actions(root.n_agents)
    core = Core(product, batch * len(joint), EnvOptions(deterministic=True, max_steps=10**9))
    start = root.snapshot(0)
    start_key = root.key(0)
    rows: dict[bytes, npt.NDArray[np.int64]] = {start_key: start}
    best_g: dict[bytes, float] = {start_key: 0.0}
    parent: dict[bytes, tuple[bytes, int]] = {}
    heap: list[tuple[float, float, int, bytes]] = [(0.0, 0.0, 0, start_key)]
    counter = itertools.count(1)
    actions = np.tile(joint, (batch, 1))
    best_end, best_key = np.inf, b""
    expanded = 0
    while heap and heap[0][0] < best_end - 1e-9:
        popped: list[tuple[float, bytes]] = []
        while heap and len(popped) < batch and heap[0][0] < best_end - 1e-9:
            _, g, _, key = heapq.heappop(heap)
            if g <= best_g[key] + 1e-9:
                popped.append((g, key))
        if not popped:
            break
        expanded += len(popped)
        if expanded > max_expansions:
            raise RuntimeError(f"env_optimum: more than {max_expansions} states expanded")
        for i in range(batch):
            core.restore(
                slice(i * len(joint), (i + 1) * len(joint)),
                rows[popped[min(i, len(popped) - 1)][1]],
            )
        core.t[:] = 0  # time plays no part (and never truncates here)
        mask = core.avail_actions()
        valid = np.asarray(
            np.take_along_axis(mask, actions[..., None], axis=-1)[..., 0].all(axis=1)
        )
        valid[len(popped) * len(joint) :] = False
        out = core.step(actions)
        h = core.cost_to_go() if heuristic else np.zeros(len(actions))
        for slot in np.nonzero(valid)[0].tolist():
            g, key = popped[slot // len(joint)]
            ck = core.key(slot)
            cg = g - float(out.reward[slot])
            if cg >= best_g.get(ck, np.inf) - 1e-9:
                continue
            best_g[ck] = cg
            rows[ck] = core.snapshot(slot)
            parent[ck] = (key, int(slot % len(joint)))
            if out.terminated[slot]:
                if cg < best_end:
                    best_end, best_key = cg, ck
            else:
                heapq.heappush(heap, (cg + float(h[slot]), cg, next(counter), ck))
    if not best_key:
        raise RuntimeError("env_optimum: no finishing episode (a deadlock in the env rules)")
    path = _path(parent, best_key, joint)
    plan = replay(product, path).plan
    assert plan is not None  # the search's best episode finishes
    return EnvOptimum(-best_end, path, expanded, time.perf_counter() - t0, plan)


def _path(
    parent: dict[bytes, tuple[bytes, int]], key: bytes, joint: npt.NDArray[np.int64]
) -> tuple[tuple[int, ...], ...]:
    out = []
    while key in parent:
        key, j = parent[key]
        out.append(tuple(int(x) for x in joint[j]))
    return tuple(reversed(out))
