"""An independent exact enumerator for the scheduling problem (the solver's yardstick).

It shares nothing with the CP-SAT model: depth-first over every precedence-respecting
order, choosing a role for each task as it is placed, each task starting as early as its
role and its predecessors allow. For a fixed order and allocation this earliest-start
schedule is the best one, and every optimal schedule arises this way (sort it by start
time), so the minimum over the tree is the optimum. Branches whose partial J already
reaches the best found are cut; partial J never decreases, so the cut is exact.
"""

from __future__ import annotations

from hrcd.product import ROLES, Product, Role


def optimum(product: Product, allocation: dict[str, Role] | None = None) -> float:
    """Minimal J over all schedules (with ``allocation`` fixed, if given)."""
    tasks = product.tasks
    n = len(tasks)
    preds = [set(t.after) for t in tasks]
    w = product.time_cost
    best = [float("inf")]
    end: dict[str, int] = {}

    def dfs(placed: int, free: dict[Role, int], cost: float, makespan: int) -> None:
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
                if spec is None:
                    continue
                s = max(ready, free[role])
                end[t.id] = s + spec.duration
                dfs(
                    placed + 1,
                    {**free, role: s + spec.duration},
                    cost + spec.cost,
                    max(makespan, s + spec.duration),
                )
                del end[t.id]

    dfs(0, dict.fromkeys(ROLES, 0), 0.0, 0)
    return best[0]
