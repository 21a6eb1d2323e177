"""Replaying joint actions in the deterministic env: the plan and pictures of an episode.

A greedy rollout is stored as its joint actions (``rollout.json`` of a run directory), so
its plan and its frames can be had again without the policy that chose them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.env.core import Core
from hrcd.env.render import render_rgb
from hrcd.product import Product
from hrcd.schedule import Plan, ScheduleError, retime

__all__ = ["Replay", "plan_of", "replay"]


@dataclass(frozen=True)
class Replay:
    plan: Plan | None
    """The episode's task orders retimed without walking; None if it did not finish."""
    cost: float
    """−return of the episode: the plan's J plus what walking and waiting added."""
    finished: bool


def plan_of(core: Core, b: int = 0) -> Plan | None:
    """The plan of environment ``b``'s finished episode (None if it is not finished)."""
    try:
        return retime(core.product, core.task_orders(b))  # type: ignore[arg-type]
    except ScheduleError:
        return None


def replay(
    product: Product,
    actions: Sequence[tuple[int, int]],
    *,
    max_steps: int | None = None,
    frames: list[npt.NDArray[np.uint8]] | None = None,
) -> Replay:
    """Step ``make_env(product, deterministic=True)`` from its reset through ``actions``.

    With ``frames``, an RGB picture of the grid is appended before every step and after the
    last. Actions outside the mask are no-ops (and cost the invalid penalty), as in the env.
    """
    core = Core(product, 1, deterministic=True, max_steps=max_steps or len(actions) + 1)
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
    return Replay(plan_of(core) if finished else None, cost, finished)
