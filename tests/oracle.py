"""An independent exact enumerator for the scheduling problem (the solver's yardstick).

It shares nothing with the CP-SAT model: depth-first over every precedence-respecting
order, choosing a role for each task as it is placed, each task starting as early as its
role and its predecessors allow. For a fixed order and allocation this earliest-start
schedule is the best one, and every optimal schedule arises this way (sort it by start
time), so the minimum over the tree is the optimum. Branches whose partial J already
reaches the best found are cut; partial J never decreases, so the cut is exact.
"""

from __future__ import annotations

import math

from hrcd.midstate import DisassemblyState
from hrcd.product import ROLES, Product, Role


def optimum(
    product: Product,
    allocation: dict[str, Role] | None = None,
    state: DisassemblyState | None = None,
    level_order: bool = False,
) -> float:
    """Minimal J over all schedules (with ``allocation`` fixed, if given), or over all rests
    of a disassembly from ``state``: done tasks need nothing more, active ones hold their
    role until time + left, a faulty one goes to the human at its remaining screws' share
    of cost and duration, nothing starts before ``state.time``. With ``level_order``, over
    the schedules in which each role starts its tasks in non-decreasing level only (a role's
    tasks are placed in its start order, so the last level it placed is all it takes)."""
    st = state or DisassemblyState()
    tasks = product.tasks
    preds = [set(t.after) for t in tasks]
    w = product.time_cost
    best = [float("inf")]
    end: dict[str, int] = dict.fromkeys(st.done, st.time)
    free = dict.fromkeys(ROLES, st.time)
    for a in st.active:
        end[a.task] = free[a.role] = st.time + a.left
    faulty = {f.task: f.screws_left for f in st.faulty}
    n = len(tasks)

    def dfs(
        placed: int, free: dict[Role, int], cost: float, makespan: int, level: dict[Role, int]
    ) -> None:
        if cost + w * makespan >= best[0] - 1e-9:
            return
        if placed == n:
            best[0] = cost + w * makespan
            return
        for t in tasks:
            if t.id in end or not preds[tasks.index(t)] <= end.keys():
                continue
            ready = max((end[p] for p in t.after), default=0)
            roles = (allocation[t.id],) if allocation else ROLES
            for role in roles:
                spec = t.spec(role)
                if spec is None or (t.id in faulty and role != "human"):
                    continue
                if level_order and t.level < level[role]:
                    continue
                if t.id in faulty:  # written out here, not taken from hrcd.midstate
                    left, units = faulty[t.id], max(1, t.screws)
                    share_cost = spec.verify_cost + spec.cost * left / units
                    steps = spec.verify + max(1, math.ceil(left * spec.duration / units))
                    spec = type(spec)(share_cost, steps, 1)
                s = max(ready, free[role])
                end[t.id] = s + spec.duration
                dfs(
                    placed + 1,
                    {**free, role: s + spec.duration},
                    cost + spec.cost,
                    max(makespan, s + spec.duration),
                    {**level, role: t.level},
                )
                del end[t.id]

    started = len(end)
    span = max([st.time, *free.values()])
    dfs(started, free, st.cost, span, dict.fromkeys(ROLES, 0))
    return best[0]
