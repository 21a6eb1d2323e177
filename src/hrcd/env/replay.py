"""Replaying joint actions in the deterministic env: the plan and pictures of an episode.

A greedy rollout is stored as its joint actions (``rollout.json`` of a run directory), so
its plan and its frames can be had again without the policy that chose them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.env.core import ACTIVE, DONE, FAULTY, Core
from hrcd.env.options import EnvOptions
from hrcd.env.render import render_rgb
from hrcd.planning.plan import Plan, ScheduleError
from hrcd.planning.retime import retime_sequence
from hrcd.product import Product

__all__ = ["Replay", "plan_of", "replay", "stall_report", "task_starts"]


@dataclass(frozen=True)
class Replay:
    plan: Plan | None
    """The episode's task orders retimed without walking; None if it did not finish."""
    cost: float
    """−return of the episode: the plan's J plus what walking and waiting added."""


def task_starts(core: Core, b: int = 0) -> list[tuple[str, str]]:
    """Every started task as (task id, agent id), in the order their work began (faulty
    takeovers not counted)."""
    k = np.nonzero(core.started_by[b] >= 0)[0]
    k = k[np.argsort(core.start_t[b, k], kind="stable")]
    return [(core.product.tasks[int(i)].id, core.agent_ids[int(core.started_by[b, i])]) for i in k]


def plan_of(core: Core, b: int = 0) -> Plan | None:
    """The plan of environment ``b``'s finished episode (None if it is not finished)."""
    try:
        return retime_sequence(core.product, task_starts(core, b))
    except ScheduleError:
        return None


def replay(
    product: Product,
    actions: Sequence[tuple[int, ...]],
    *,
    max_steps: int | None = None,
    frames: list[npt.NDArray[np.uint8]] | None = None,
) -> Replay:
    """Step ``make_env(product, deterministic=True)`` from its reset through ``actions``.

    With ``frames``, an RGB picture of the grid is appended before every step and after the
    last. Actions outside the mask are no-ops (and cost the invalid penalty), as in the env.
    """
    core = Core(product, 1, EnvOptions(deterministic=True, max_steps=max_steps or len(actions) + 1))
    core.reset(np.array([0]), [np.random.default_rng(0)])
    cost, finished = 0.0, False
    for joint in actions:
        if frames is not None:
            frames.append(render_rgb(core))
        out = core.step(np.array([joint], dtype=np.int64))
        cost -= float(out.reward[0])
        if out.terminated[0] or out.truncated[0]:
            finished = bool(out.terminated[0])
            break
    if frames is not None:
        frames.append(render_rgb(core))
    return Replay(plan_of(core) if finished else None, cost)


def stall_report(
    product: Product, actions: Sequence[tuple[int, ...]], max_steps: int | None = None
) -> str:
    """Why an episode did not finish, in words: what is left at its end, where each agent
    is and how long it has stood there, and what it could have started."""
    core = Core(product, 1, EnvOptions(deterministic=True, max_steps=max_steps or len(actions) + 1))
    core.reset(np.array([0]), [np.random.default_rng(0)])
    agents = range(core.n_agents)
    still = [0 for _ in agents]  # steps each agent has stood idle at the same cell, to the end
    for joint in actions:
        before = [(int(core.row[0, a]), int(core.col[0, a])) for a in agents]
        out = core.step(np.array([joint], dtype=np.int64))
        for a in agents:
            idle = core.busy[0, a] == 0 and before[a] == (int(core.row[0, a]), int(core.col[0, a]))
            still[a] = still[a] + 1 if idle else 0
        if out.terminated[0]:
            return "the episode finished"
    ok = core.startable()[0]
    names = core.agent_ids
    left = [k for k in range(core.n) if core.status[0, k] != DONE]
    parts, waiting = [], 0
    for k in left:
        st = int(core.status[0, k])
        if st == ACTIVE:
            parts.append(
                f"'{product.tasks[k].id}' in progress by the {names[int(core.worker[0, k])]}"
            )
        elif st == FAULTY:
            parts.append(f"'{product.tasks[k].id}' faulty, waiting for a human")
        elif ok[:, k].any():
            who = " and the ".join(names[a] for a in agents if ok[a, k])
            parts.append(f"'{product.tasks[k].id}' available to the {who}")
        else:
            waiting += 1
    shown = parts[:4] + ([f"{len(parts) - 4} more ready"] if len(parts) > 4 else [])
    if waiting:
        shown.append(f"{waiting} waiting on predecessors")
    lay = core.layout
    said = []
    for a in agents:
        r, c = int(core.row[0, a]), int(core.col[0, a])
        where = "the entry row" if r == 0 else f"layer {r}"
        cell = "the waiting area" if c == lay.waiting_col else f"column {c + 1}"
        could = [product.tasks[k].id for k in left if ok[a, k]]
        tail = f", and could start '{could[0]}'" if could and still[a] else ""
        said.append(f"the {names[a]} has stood at {where}, {cell} for {still[a]} steps{tail}")
    verdict = (
        "the learned policy stalls: a task it could start is left"
        if any(ok[a].any() and still[a] for a in agents)
        else "no agent could start anything there"
    )
    return (
        f"after {len(actions)} steps {len(left)} tasks are left ({', '.join(shown)}); "
        f"{'; '.join(said)}: {verdict}"
    )
