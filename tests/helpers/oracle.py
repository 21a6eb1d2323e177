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

from hrcd.planning.midstate import DisassemblyState
from hrcd.product import ROLES, Agent, Product, Role, RoleSpec, Task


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
                if t.id in faulty:  # written out here, not taken from hrcd.planning.midstate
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


def team_optimum(product: Product, state: DisassemblyState | None = None) -> float:
    """Minimal J of a team product (or of the rest of one from ``state``): the same
    depth-first search, with an agent (not a role) chosen for each task as it is placed.
    Written out here from the product file's rules, not taken from hrcd: an agent can do a
    task if its ``by`` entry allows it, else if its kind's spec does, and a robot only if it
    has the task's tool; a robot whose mounted tool is not the task's changes first
    (``tool_change`` steps after its previous task, ``tool_change_cost`` more), a task
    without a tool leaves the tool mounted; tasks of one zone never overlap. From a state:
    done tasks need nothing, active ones hold their agent (and zone) until time + left, a
    faulty one goes to a human at its remaining screws' share, each robot starts from the
    tool the state names, nothing starts before the state's time.
    For a fixed order and allocation the earliest-start schedule is again the best one
    (sorting an optimal schedule by start time gives the order whose greedy schedule is no
    later anywhere), so the minimum over the tree is the optimum."""
    st = state or DisassemblyState()
    tasks = product.tasks
    w = product.time_cost
    best = [float("inf")]
    end: dict[str, int] = dict.fromkeys(st.done, st.time)
    ids = [a.id for a in product.team]
    free0 = [st.time] * len(ids)
    zone0: dict[str, int] = {}
    for a in st.active:
        end[a.task] = free0[ids.index(a.agent or a.role)] = st.time + a.left
        zone = product.task(a.task).zone
        if zone is not None:
            zone0[zone] = st.time + a.left
    faulty = {f.task: f.screws_left for f in st.faulty}
    mounted = dict(st.tools)
    n = len(tasks)

    def can(t: Task, agent: Agent) -> RoleSpec | None:
        if agent.kind == "robot" and t.tool is not None and t.tool not in agent.tools:
            return None
        for who, spec in t.by:
            if who == agent.id:
                return _rest(t, spec) if spec and t.id in faulty else spec
        spec = t.human if agent.kind == "human" else t.robot
        return _rest(t, spec) if spec and t.id in faulty else spec

    def _rest(t: Task, spec: RoleSpec) -> RoleSpec:
        left, units = faulty[t.id], max(1, t.screws)
        share_cost = spec.verify_cost + spec.cost * left / units
        steps = spec.verify + max(1, math.ceil(left * spec.duration / units))
        return RoleSpec(share_cost, steps, 1)

    def dfs(
        placed: int,
        free: tuple[int, ...],
        tools: tuple[str | None, ...],
        zone_free: dict[str, int],
        cost: float,
        makespan: int,
    ) -> None:
        if cost + w * makespan >= best[0] - 1e-9:
            return
        if placed == n:
            best[0] = cost + w * makespan
            return
        for t in tasks:
            if t.id in end or any(p not in end for p in t.after):
                continue
            ready = max([0, *(end[p] for p in t.after)])
            if t.zone is not None:
                ready = max(ready, zone_free.get(t.zone, 0))
            ready = max(ready, st.time)
            for k, agent in enumerate(product.team):
                spec = can(t, agent)
                if spec is None or (t.id in faulty and agent.kind != "human"):
                    continue
                change = agent.kind == "robot" and t.tool is not None and t.tool != tools[k]
                s = max(ready, free[k] + (agent.tool_change if change else 0))
                e = s + spec.duration
                end[t.id] = e
                dfs(
                    placed + 1,
                    (*free[:k], e, *free[k + 1 :]),
                    (*tools[:k], t.tool if change else tools[k], *tools[k + 1 :]),
                    {**zone_free, t.zone: e} if t.zone is not None else zone_free,
                    cost + spec.cost + (agent.tool_change_cost if change else 0.0),
                    max(makespan, e),
                )
                del end[t.id]

    tools = tuple(mounted.get(a.id, a.start_tool) for a in product.team)
    dfs(len(end), tuple(free0), tools, zone0, st.cost, max([st.time, *free0]))
    return best[0]
