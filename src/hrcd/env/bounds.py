"""Bounds on what is left of an episode: the admissible cost-to-go (the env optimum's A*
heuristic) and the shaping potential built on it. Functions of a
:class:`~hrcd.env.core.Core`, which calls them (``core.cost_to_go``, ``core.potential``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from hrcd.env.state import DONE, FAULTY, PENDING

if TYPE_CHECKING:
    from hrcd.env.core import Core

__all__ = ["BoundTables", "cost_to_go", "potential"]


@dataclass(frozen=True)
class BoundTables:
    """What the cost-to-go bound reads of a product (:mod:`hrcd.env.bounds`, and the
    compiled kernels the same): per task, the cheapest cost and the shortest duration of
    any agent, the tasks in row order, and each task's predecessors."""

    min_cost: npt.NDArray[np.float64]
    min_dur: npt.NDArray[np.int64]
    topo: npt.NDArray[np.int64]
    pred_idx: tuple[npt.NDArray[np.int64], ...]

    @classmethod
    def of(
        cls,
        can_do: npt.NDArray[np.bool_],
        cost: npt.NDArray[np.float64],
        dur: npt.NDArray[np.int64],
        row_of: npt.NDArray[np.int64],
        pred: npt.NDArray[Any],
    ) -> BoundTables:
        """From a product's [agent, task] tables, its task rows and its [pred, task] matrix."""
        return cls(
            min_cost=np.where(can_do, cost, np.inf).min(axis=0),
            min_dur=np.where(can_do, dur, np.iinfo(np.int64).max).min(axis=0),
            topo=np.argsort(row_of, kind="stable"),
            pred_idx=tuple(np.nonzero(pred[:, k])[0] for k in range(len(row_of))),
        )


def cost_to_go(core: Core) -> npt.NDArray[np.float64]:
    """(B,) an admissible lower bound on the cost still to pay (minus the return to come).

    The cheapest role's cost of every task not started (the human's share of faulty
    ones) plus ``time_cost`` times the longest chain of remaining work (cheapest
    durations; running tasks count their remaining busy time). The env optimum's A*
    heuristic, and the potential the trainer shapes its rewards with.
    """
    st = core.status
    s = core.units
    rem = core.remaining
    h = core.humans
    if len(h) == 1:  # the pair's (and any one operator's): no minimum to take
        faulty_cost = core.verify_cost[h[0]] + core.cost[h[0]] * rem / s
        faulty_dur = core.verify[h[0]] + np.maximum(1, -(-rem * core.dur[h[0]] // s))
    else:  # the cheapest and the quickest human's takeover
        rem3 = rem[:, None, :]
        faulty_cost = (core.verify_cost[h] + core.cost[h] * rem3 / s).min(axis=1)
        faulty_dur = (core.verify[h] + np.maximum(1, -(-rem3 * core.dur[h] // s))).min(axis=1)
    cost = np.where(st == PENDING, core.bound_tables.min_cost, 0.0) + np.where(
        st == FAULTY, faulty_cost, 0
    )
    left = np.where(st == PENDING, core.bound_tables.min_dur, 0) + np.where(
        st == FAULTY, faulty_dur, 0
    )
    b = np.arange(core.num_envs)
    for a in range(core.n_agents):
        working = core.job[:, a] >= 0
        left[b[working], core.job[working, a]] = core.busy[working, a]
    finish = np.zeros(left.shape, dtype=np.int64)
    for k in core.bound_tables.topo:
        ps = core.bound_tables.pred_idx[k]
        start = finish[:, ps].max(axis=1) if len(ps) else 0
        finish[:, k] = start + left[:, k]
    return np.asarray(cost.sum(axis=1) + core.product.time_cost * finish.max(axis=1))


def potential(
    core: Core, lag_weight: float = 0.0, walk_weight: float = 0.0
) -> npt.NDArray[np.float64]:
    """(B,) a shaping potential: −cost_to_go, minus ``lag_weight`` × time_cost per row
    that each agent is behind the first unfinished layer (an agent left behind cannot
    help), minus ``walk_weight`` × time_cost × :attr:`walk_steps` per task not started
    yet (pending or faulty: somebody still has to walk to it, which the admissible bound
    leaves out). Any function of the state shapes rewards without changing optimal
    policies."""
    phi = -cost_to_go(core)
    if walk_weight:
        left = ((core.status == PENDING) | (core.status == FAULTY)).sum(axis=1)
        phi -= walk_weight * core.product.time_cost * core.walk_steps * left
    if lag_weight:
        unfinished = core.status != DONE
        frontier = np.where(unfinished, core.row_of, core.layout.height).min(axis=1)
        lag = np.maximum(0, frontier[:, None] - core.row).sum(axis=1)
        phi -= lag_weight * core.product.time_cost * lag
    return phi
