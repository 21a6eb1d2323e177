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
from dataclasses import replace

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


def team_optimum(
    product: Product, state: DisassemblyState | None = None, horizon: int | None = None
) -> float:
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
    later anywhere), so the minimum over the tree is the optimum. With ``horizon``, over
    the schedules that end by then only (inf: none does); an earliest-start schedule ends
    no later than any schedule of its order, so the cut is exact."""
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
                if horizon is not None and e > horizon:
                    continue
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


def line_optimum(product: Product) -> float:
    """Minimal J of a line of stations (inf: no line exists), by dynamic programming over
    the ideals of the precedence order (the tasks done by the end of a station), written
    out here from the line's rules: the next station takes any nonempty set of tasks whose
    predecessors are done or in the set, with any layout within its limit, at the cost of
    :func:`team_optimum` of those tasks by that layout's team (time cost 0, within the
    cycle time, predecessors inside the set kept, the others done) plus station_cost and
    the layout's cost; at most ``stations`` stations. J = that + time_cost × C, for the
    given C or, when it is free, the least over every C up to the longest possible
    station (all tasks one after another at their longest, a tool change before each)."""
    line = product.line
    assert line is not None
    tasks = product.tasks
    n = len(tasks)
    pred = [sum(1 << product.index[p] for p in t.after) for t in tasks]
    layouts = line.layouts
    limits = [lay.limit if lay.limit is not None else n for lay in layouts]
    cache: dict[tuple[int, int, int], float] = {}

    def station_cost(members: int, li: int, cycle: int) -> float:
        key = (members, li, cycle)
        if key not in cache:
            chosen = [t for k, t in enumerate(tasks) if members >> k & 1]
            ids = {t.id for t in chosen}
            sub = replace(
                product,
                tasks=tuple(
                    replace(t, after=tuple(p for p in t.after if p in ids)) for t in chosen
                ),
                team=layouts[li].team,
                time_cost=0.0,
                line=None,
            )
            cache[key] = team_optimum(sub, horizon=cycle)
        return cache[key]

    def best_at(cycle: int) -> float:
        full = (1 << n) - 1
        memo: dict[tuple[int, tuple[int, ...], int], float] = {}

        def go(done: int, counts: tuple[int, ...], stations: int) -> float:
            if done == full:
                return 0.0
            if stations == line.stations:
                return math.inf
            key = (done, counts, stations)
            if key in memo:
                return memo[key]
            best = math.inf
            rest = full & ~done
            sub = rest
            while sub:
                ok = all(pred[k] & ~(done | sub) == 0 for k in range(n) if sub >> k & 1)
                if ok:
                    for li in range(len(layouts)):
                        if counts[li] >= limits[li]:
                            continue
                        here = station_cost(sub, li, cycle)
                        if here == math.inf:
                            continue
                        more = (*counts[:li], counts[li] + 1, *counts[li + 1 :])
                        total = here + line.station_cost + layouts[li].cost
                        best = min(best, total + go(done | sub, more, stations + 1))
                sub = (sub - 1) & rest
            memo[key] = best
            return best

        return go(0, (0,) * len(layouts), 0)

    if line.cycle_time is not None:
        return best_at(line.cycle_time) + product.time_cost * line.cycle_time
    longest = sum(
        max(s.duration for lay in layouts for a in lay.team if (s := _spec_of(t, a)) is not None)
        for t in tasks
    )
    longest += n * max((a.tool_change for lay in layouts for a in lay.team), default=0)
    return min(best_at(c) + product.time_cost * c for c in range(1, longest + 1))


def _spec_of(t: Task, agent: Agent) -> RoleSpec | None:
    if agent.kind == "robot" and t.tool is not None and t.tool not in agent.tools:
        return None
    for who, spec in t.by:
        if who == agent.id:
            return spec
    return t.human if agent.kind == "human" else t.robot
