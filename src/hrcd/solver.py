"""The exact optimum: allocation and sequencing with OR-Tools CP-SAT.

The model is the flexible-job-shop pattern of OR-Tools' examples. Task ``i`` has a start
``s[i]`` and end ``e[i]``; each role ``r`` that can do it has its own presence literal
``x[i, r]`` and its *own* start/end variables tied to ``s[i]``/``e[i]`` only when present,
with an optional interval of that role's duration. Sharing one start/end between two
optional intervals of different sizes has returned a wrong "OPTIMAL" in ortools 9.15 with
presolve on, which is why the variables are kept apart.

    minimise   sum_{i,r} cost[i, r] * x[i, r]  +  w * makespan
    s.t.       sum_r x[i, r] = 1                          one role per task
               NoOverlap(intervals of role r)             one task at a time per role
               e[p] <= s[i]  for p in after(i)            precedence
               e[i] <= makespan
               sum_i d[i, r] * x[i, r] <= makespan         (redundant, for the bound)

Costs may be fractional (Table 5 has 7.2); CP-SAT needs integers, so every coefficient is
scaled by the smallest power of ten that makes it integral (at most 10^6).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from typing import Literal

import numpy as np
from ortools.sat.python import cp_model

from hrcd.cpsat import cp_solver, integer_scale
from hrcd.limits import usable_cores
from hrcd.midstate import DisassemblyState, takeover
from hrcd.product import Product, Role, RoleSpec
from hrcd.schedule import Plan, ScheduledTask, make_plan, rest_plan, retime
from hrcd.teamsolver import TeamSolverError, solve_team

__all__ = [
    "MACHINE_FREE_WORKERS",
    "SolverError",
    "solve",
    "solve_by_levels",
    "solve_knowing_failures",
]

ENUMERATE_UP_TO = 16
"""A level with at most this many tasks two roles can do is solved by enumerating its 2^m
allocations; a larger one by a small CP-SAT model."""


MACHINE_FREE_WORKERS = 2
"""A worker count for callers that need the same plan on every machine. The workers take
turns (``interleave_search``), so the plan depends on their number and not on timing; the
default number follows the machine's cores, and among a product's several optimal plans a
one-core machine then returns another than a two-core one. A training run takes its step
limit (the plan's makespan) and its demonstration from the plan, so it solves with this."""


class SolverError(RuntimeError):
    """CP-SAT found no schedule (cannot happen for a valid product unless time ran out)."""


def _greedy(product: Product) -> Plan:
    """Every task to its cheaper role, sequenced in layer order, retimed earliest-start."""
    order = sorted(range(len(product.tasks)), key=lambda i: (product.tasks[i].level, i))
    seqs: dict[Role, list[str]] = {"human": [], "robot": []}
    for i in order:
        t = product.tasks[i]
        role = min(t.roles, key=lambda r: spec.cost if (spec := t.spec(r)) else math.inf)
        seqs[role].append(t.id)
    return retime(product, seqs)


def solve(
    product: Product,
    time_limit: float | None = None,
    *,
    workers: int | None = None,
    seed: int = 0,
    method: Literal["auto", "joint", "levels"] = "auto",
    state: DisassemblyState | None = None,
    level_order: bool = False,
) -> Plan:
    """Optimal plan of ``product``; with ``time_limit`` (seconds) the best found and its bound.

    ``Plan.optimal`` says whether optimality is proven; ``Plan.bound`` is a lower bound on J
    (equal to J when optimal). ``method``: ``joint`` is the CP-SAT model above, ``levels``
    the exact decomposition of a layered product (:func:`solve_by_levels`); ``auto`` takes
    the decomposition for layered products and the joint model otherwise. A team product
    (:attr:`~hrcd.product.Product.is_pair` false) is solved by :mod:`hrcd.teamsolver`,
    whose decomposition is exact only without tool changes (``auto`` knows when).

    With ``state`` (:class:`~hrcd.midstate.DisassemblyState`) the plan is the optimal rest
    of a disassembly under way, assuming no further failures: its schedule holds the
    active tasks from ``state.time`` on and every task not yet done, and its J is that of
    the whole disassembly (:mod:`hrcd.midstate`).

    With ``level_order`` each role also starts its tasks in level order (never a task of a
    lower level after one of a higher level): the best plan among those, not J*. The grid
    world's agents cannot walk back up a row, so only such plans can be carried out there
    as they are (``hrcd.env.walk``). A layered product's plans are all in level order.
    """
    if not product.is_pair:
        if level_order:
            product.require_pair("level_order")
        try:
            return solve_team(
                product,
                time_limit,
                workers=workers or min(8, usable_cores()),
                seed=seed,
                method=method,
                state=state,
            )
        except TeamSolverError as exc:
            raise SolverError(str(exc)) from None
    if state is not None:
        if level_order:
            raise ValueError("level_order is for a whole product, not a disassembly under way")
        return _solve_joint(product, time_limit, workers=workers, seed=seed, state=state)
    if method == "levels" or (method == "auto" and product.mode == "layered"):
        return solve_by_levels(product, time_limit, workers=workers, seed=seed)
    return _solve_joint(product, time_limit, workers=workers, seed=seed, level_order=level_order)


def solve_knowing_failures(
    product: Product,
    fail_at: Mapping[str, int],
    time_limit: float | None = None,
    *,
    workers: int | None = 1,
    seed: int = 0,
) -> Plan:
    """The optimum when each robot attempt's outcome is known in advance (the clairvoyant
    bound of a failure draw): a robot attempt on task ``t`` fails on unit ``fail_at[t]`` (a
    task not listed, or ``fail_at[t] >= units``, succeeds), is charged its share and is
    followed by the human's takeover (:func:`hrcd.midstate.takeover`). In the schedule a
    failed task appears twice: the robot's attempt, then the human's rest."""
    product.require_pair("planning with known failures")
    return _solve_joint(product, time_limit, workers=workers, seed=seed, failures=fail_at)


def _solve_joint(
    product: Product,
    time_limit: float | None,
    *,
    workers: int | None,
    seed: int,
    state: DisassemblyState | None = None,
    failures: Mapping[str, int] | None = None,
    level_order: bool = False,
) -> Plan:
    fresh = state is None and not failures
    st = state or DisassemblyState()
    tasks, t0 = product.tasks, st.time
    active = {a.task: a for a in st.active}
    faulty = {f.task: f for f in st.faulty}
    planned = [i for i, t in enumerate(tasks) if t.id not in active and t.id not in st.done]
    options: list[tuple[int, Role, RoleSpec]] = []
    rests: dict[int, RoleSpec] = {}  # a known robot failure: the human's takeover after it
    for i in planned:
        t = tasks[i]
        if t.id in faulty:  # only the human completes a task the robot failed on
            options.append((i, "human", takeover(product, t.id, faulty[t.id].screws_left)))
            continue
        for role in t.roles:
            spec = t.spec(role)
            assert spec is not None
            f = (failures or {}).get(t.id, t.units)
            if role == "robot" and f < t.units and t.human is not None:
                u = t.units
                spec = RoleSpec(
                    spec.cost * (f + 1) / u, max(1, -(-(f + 1) * spec.duration // u)), 1
                )
                rests[i] = takeover(product, t.id, u - f)
            options.append((i, role, spec))
    scale = integer_scale(
        [spec.cost for _, _, spec in options]
        + [r.cost for r in rests.values()]
        + [product.time_cost]
    )
    longest = {
        i: max(
            s.duration + (rests[i].duration if i in rests and r == "robot" else 0)
            for j, r, s in options
            if j == i
        )
        for i in planned
    }
    horizon = t0 + max((a.left for a in st.active), default=0) + sum(longest.values())

    m = cp_model.CpModel()
    start = {i: m.new_int_var(t0, horizon, f"s_{tasks[i].id}") for i in planned}
    end = {i: m.new_int_var(t0, horizon, f"e_{tasks[i].id}") for i in planned}
    makespan = m.new_int_var(t0, horizon, "makespan")
    present: dict[tuple[int, Role], cp_model.IntVar] = {}
    follow: dict[int, tuple[cp_model.IntVar, cp_model.IntVar]] = {}
    robot_end: dict[tuple[int, Role], cp_model.IntVar] = {}
    role_start: dict[tuple[int, Role], cp_model.IntVar] = {}
    intervals: dict[Role, list[cp_model.IntervalVar]] = {"human": [], "robot": []}
    for a in st.active:  # running tasks stay where they are
        intervals[a.role].append(m.new_fixed_size_interval_var(t0, a.left, f"run_{a.task}"))
        m.add(makespan >= t0 + a.left)
    for i, role, spec in options:
        tid = tasks[i].id
        x = m.new_bool_var(f"x_{tid}_{role}")
        s_r = m.new_int_var(t0, horizon, f"s_{tid}_{role}")
        e_r = m.new_int_var(t0, horizon, f"e_{tid}_{role}")
        intervals[role].append(
            m.new_optional_interval_var(s_r, spec.duration, e_r, x, f"iv_{tid}_{role}")
        )
        m.add(start[i] == s_r).only_enforce_if(x)
        present[i, role] = x
        role_start[i, role] = s_r
        if role == "robot" and i in rests:  # the human completes it after the robot's release
            rest = rests[i]
            h_s = m.new_int_var(t0, horizon, f"rest_s_{tid}")
            h_e = m.new_int_var(t0, horizon, f"rest_e_{tid}")
            intervals["human"].append(
                m.new_optional_interval_var(h_s, rest.duration, h_e, x, f"rest_{tid}")
            )
            m.add(h_s >= e_r).only_enforce_if(x)
            m.add(end[i] == h_e).only_enforce_if(x)
            follow[i] = (h_s, h_e)
        else:
            m.add(end[i] == e_r).only_enforce_if(x)
        robot_end[i, role] = e_r
    for i in planned:
        m.add_exactly_one(x for (j, _), x in present.items() if j == i)
        m.add(end[i] <= makespan)
        for p in product.predecessors[i]:
            if p in end:
                m.add(end[p] <= start[i])
            elif tasks[p].id in active:
                m.add(start[i] >= t0 + active[tasks[p].id].left)
    for ivs in intervals.values():
        m.add_no_overlap(ivs)
    if level_order:  # each role starts its tasks of a lower level before those of a higher one
        for (i, role), s_i in role_start.items():
            for (j, other), s_j in role_start.items():
                if other == role and tasks[i].level < tasks[j].level:
                    m.add(s_i <= s_j).only_enforce_if(present[i, role], present[j, role])
    # Redundant but tightening: each role's total work fits in the makespan. It lifts
    # CP-SAT's lower bound a lot on large products, where the gap is otherwise loose.
    for role in ("human", "robot"):
        work = [spec.duration * present[i, r] for i, r, spec in options if r == role]
        if role == "human":
            work += [rests[i].duration * present[i, "robot"] for i in rests]
        running = sum(a.left for a in st.active if a.role == role)
        m.add(t0 + running + sum(work) <= makespan)
    cost_terms = [round(spec.cost * scale) * present[i, role] for i, role, spec in options]
    cost_terms += [round(rests[i].cost * scale) * present[i, "robot"] for i in rests]
    m.minimize(sum(cost_terms) + round(product.time_cost * scale) * makespan)

    # A feasible start: each task to its cheaper role, in layer order. CP-SAT improves on it,
    # and it is what a very short time limit returns if nothing better was found.
    greedy = _greedy(product) if fresh else None
    if greedy is not None:
        at = {e.task: e for e in greedy.schedule}
        for i, t in enumerate(tasks):
            e = at[t.id]
            m.add_hint(start[i], e.start)
            m.add_hint(end[i], e.end)
            for role in t.roles:
                m.add_hint(present[i, role], role == e.role)
        m.add_hint(makespan, greedy.makespan)

    solver = cp_solver(time_limit, workers, seed)
    status = solver.solve(m)
    if status == cp_model.UNKNOWN and greedy is not None:  # time ran out before CP-SAT had one
        bound = max(0.0, min(greedy.objective, solver.best_objective_bound / scale))
        return dataclasses.replace(greedy, bound=bound if math.isfinite(bound) else 0.0)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        raise SolverError(f"{product.source}: CP-SAT says {solver.status_name(status)}")
    optimal = status == cp_model.OPTIMAL
    chosen = [
        (i, role, spec) for i, role, spec in options if solver.boolean_value(present[i, role])
    ]
    schedule = []
    for i, role, _ in chosen:
        tid = tasks[i].id
        if role == "robot" and i in follow:  # a known failure: the attempt, then the rest
            h_s, h_e = follow[i]
            schedule.append(
                ScheduledTask(tid, role, solver.value(start[i]), solver.value(robot_end[i, role]))
            )
            schedule.append(ScheduledTask(tid, "human", solver.value(h_s), solver.value(h_e)))
        else:
            schedule.append(ScheduledTask(tid, role, solver.value(start[i]), solver.value(end[i])))
    if fresh:
        plan = make_plan(product, schedule, optimal=optimal)
    else:  # the rest of a disassembly: J of the whole one, the active tasks from now on
        schedule += [ScheduledTask(a.task, a.role, t0, t0 + a.left) for a in st.active]
        total = st.cost + sum(spec.cost for _, _, spec in chosen)
        total += sum(rests[i].cost for i, role, _ in chosen if role == "robot" and i in rests)
        plan = rest_plan(product, schedule, t0, total, optimal)
    # The bound is CP-SAT's on the scaled objective; report it in J's units, never above J.
    raw_bound = st.cost + solver.best_objective_bound / scale
    bound = plan.objective if optimal else min(plan.objective, raw_bound)
    if not math.isfinite(bound):
        bound = 0.0
    return dataclasses.replace(plan, bound=bound)


def solve_by_levels(
    product: Product,
    time_limit: float | None = None,
    *,
    workers: int | None = None,
    seed: int = 0,
) -> Plan:
    """The exact optimum of a layered product, one level at a time.

    In layered mode every task of a level waits for every task of the levels before it, so
    an optimal schedule runs the levels one after another, and within a level the order of
    each agent's tasks does not matter (no precedence inside a level). J splits exactly:

        J = sum over levels of [ cost of the level's allocation + w · max(H_level, R_level) ]

    with H and R the human's and the robot's summed durations there, and each level's term
    is minimised on its own: by enumerating the allocations of small levels, by CP-SAT on
    larger ones. ``time_limit`` is shared out over the CP-SAT levels; a level not proven
    optimal in its share makes the plan not optimal, with the bound the sum of the levels'.
    """
    if product.mode != "layered":
        raise SolverError(f"{product.source}: only layered products split into levels")
    big = [
        lv
        for lv in product.levels
        if _free(product, lv) and len(_free(product, lv)) > ENUMERATE_UP_TO
    ]
    deadline = None if time_limit is None else time.monotonic() + time_limit
    schedule: list[ScheduledTask] = []
    bound, optimal, start = 0.0, True, 0
    for level in product.levels:
        share = None
        if deadline is not None and level in big:
            share = max(0.01, (deadline - time.monotonic()) / max(1, len(big)))
            big.remove(level)
        robot, level_bound, proven = _solve_level(product, level, share, workers, seed)
        optimal &= proven
        bound += level_bound
        clock = {"human": start, "robot": start}
        for i in level:
            t = product.tasks[i]
            role: Role = "robot" if i in robot else "human"
            spec = t.spec(role)
            assert spec is not None
            schedule.append(ScheduledTask(t.id, role, clock[role], clock[role] + spec.duration))
            clock[role] += spec.duration
        start = max(clock.values())
    plan = make_plan(product, schedule, optimal=optimal)
    return dataclasses.replace(
        plan, bound=plan.objective if optimal else min(bound, plan.objective)
    )


def _free(product: Product, level: tuple[int, ...]) -> list[int]:
    """The tasks of ``level`` both roles can do."""
    return [i for i in level if len(product.tasks[i].roles) == 2]


def _solve_level(
    product: Product,
    level: tuple[int, ...],
    time_limit: float | None,
    workers: int | None,
    seed: int,
) -> tuple[set[int], float, bool]:
    """(the tasks the robot does, a lower bound on the level's term, proven optimal)."""
    w = product.time_cost
    forced_robot = {i for i in level if product.tasks[i].roles == ("robot",)}
    free = _free(product, level)
    fixed_cost, fixed_h, fixed_r = 0.0, 0, 0
    for i in level:
        if i in free:
            continue
        role: Role = "robot" if i in forced_robot else "human"
        spec = product.tasks[i].spec(role)
        assert spec is not None
        fixed_cost += spec.cost
        fixed_h += spec.duration if role == "human" else 0
        fixed_r += spec.duration if role == "robot" else 0
    specs = [(product.tasks[i].human, product.tasks[i].robot) for i in free]
    ch = np.array([h.cost for h, _ in specs if h is not None])
    cr = np.array([r.cost for _, r in specs if r is not None])
    dh = np.array([h.duration for h, _ in specs if h is not None], dtype=np.int64)
    dr = np.array([r.duration for _, r in specs if r is not None], dtype=np.int64)
    m = len(free)
    if m <= ENUMERATE_UP_TO:
        bits = ((np.arange(2**m)[:, None] >> np.arange(m)[None, :]) & 1).astype(bool)
        cost = np.where(bits, cr, ch).sum(axis=1) if m else np.zeros(1)
        h_load = fixed_h + np.where(bits, 0, dh).sum(axis=1) if m else np.full(1, fixed_h)
        r_load = fixed_r + np.where(bits, dr, 0).sum(axis=1) if m else np.full(1, fixed_r)
        value = fixed_cost + cost + w * np.maximum(h_load, r_load)
        best = int(np.argmin(value))
        robot = forced_robot | {free[k] for k in range(m) if bits[best, k]}
        return robot, float(value[best]), True
    scale = integer_scale([*ch.tolist(), *cr.tolist(), w])
    model = cp_model.CpModel()
    x = [model.new_bool_var(f"robot_{product.tasks[i].id}") for i in free]
    horizon = int(fixed_h + fixed_r + dh.sum() + dr.sum())
    span = model.new_int_var(max(fixed_h, fixed_r), horizon, "makespan")
    model.add(fixed_h + sum(int(d) * (1 - xi) for d, xi in zip(dh, x, strict=True)) <= span)
    model.add(fixed_r + sum(int(d) * xi for d, xi in zip(dr, x, strict=True)) <= span)
    model.minimize(
        sum(round(c * scale) * (1 - xi) for c, xi in zip(ch, x, strict=True))
        + sum(round(c * scale) * xi for c, xi in zip(cr, x, strict=True))
        + round(w * scale) * span
    )
    solver = cp_solver(time_limit, workers, seed)
    status = solver.solve(model)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        # no allocation found in time: every free task to its cheaper role (always feasible)
        robot = forced_robot | {i for i, c_h, c_r in zip(free, ch, cr, strict=True) if c_r < c_h}
        return robot, fixed_cost + max(0.0, solver.best_objective_bound / scale), False
    robot = forced_robot | {i for i, xi in zip(free, x, strict=True) if solver.boolean_value(xi)}
    level_bound = fixed_cost + solver.best_objective_bound / scale
    return robot, level_bound, status == cp_model.OPTIMAL
