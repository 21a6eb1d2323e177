"""The exact optimum of a layered product, one level at a time.

In layered mode every task of a level waits for every task of the levels before it, so an
optimal schedule runs the levels one after another. Without costly tool changes nothing
carries across a level boundary, and J splits exactly:

    J = sum over levels of [ cost of the level's allocation + w · the level's makespan ]

Each level's term is minimised on its own. A level without zones has no order to decide:
there is no precedence inside a level, so each agent does its tasks back to back and the
level's makespan is the largest agent's load; its allocations are enumerated while there
are at most 2^16 of them, else a small CP-SAT model of loads chooses. A level with zones
is a small scheduling problem of its own, solved by the joint model.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time

import numpy as np
import numpy.typing as npt
from ortools.sat.python import cp_model

from hrcd.planning.cpsat import cp_solver, integer_scale
from hrcd.planning.model import SolverError, solve_joint
from hrcd.planning.plan import Plan, ScheduledTask, entry_agent, make_plan
from hrcd.product import Product, RoleSpec

__all__ = ["ENUMERATE_UP_TO", "solve_by_levels", "splits_by_levels"]

ENUMERATE_UP_TO = 2**16
"""A level with at most this many allocations is solved by enumerating them; a larger one
by a small CP-SAT model."""
SMALL_LEVEL = 16
"""Up to this many allocations they are enumerated without NumPy, whose set-up per call
costs more than such a level's whole enumeration."""


def splits_by_levels(product: Product) -> bool:
    """Whether the decomposition is exact: a layered product whose robots change no tools
    at a cost (with such changes the mounted tools carry from one level into the next)."""
    return product.mode == "layered" and not any(a.changes_tools for a in product.team)


def solve_by_levels(
    product: Product, time_limit: float | None, workers: int | None, seed: int
) -> Plan:
    """The decomposition above. ``time_limit`` is shared out over the levels CP-SAT solves;
    a level not proven optimal in its share makes the plan not optimal, with the bound the
    sum of the levels'."""
    if not splits_by_levels(product):
        raise SolverError(
            f"{product.source}: only layered products without costly tool changes split into levels"
        )
    options = [_options(product, level) for level in product.levels]
    zoned = [any(product.tasks[i].zone is not None for i in lv) for lv in product.levels]
    # the levels CP-SAT solves: the zoned ones, and those with too many allocations
    by_cp = [
        k
        for k, opts in enumerate(options)
        if zoned[k] or math.prod(len(o) for o in opts) > ENUMERATE_UP_TO
    ]
    deadline = None if time_limit is None else time.monotonic() + time_limit
    schedule: list[ScheduledTask] = []
    bound, optimal, offset = 0.0, True, 0
    for k, level in enumerate(product.levels):
        share = None
        if deadline is not None and k in by_cp:
            share = max(0.01, (deadline - time.monotonic()) / max(1, len(by_cp)))
            by_cp.remove(k)
        if zoned[k]:
            part = _zoned_level(product, level, share, workers, seed)
            entries = [
                dataclasses.replace(e, start=e.start + offset, end=e.end + offset)
                for e in part.schedule
            ]
            level_bound = part.bound if part.bound is not None else part.objective
            proven, span = part.optimal, part.makespan
        else:
            chosen, level_bound, proven = _allocate(product, options[k], share, workers, seed)
            entries, span = _back_to_back(product, level, chosen, offset)
        schedule += entries
        optimal &= proven
        bound += level_bound
        offset += span
    plan = make_plan(product, schedule, optimal=optimal)
    return dataclasses.replace(
        plan, bound=plan.objective if optimal else min(bound, plan.objective)
    )


def _options(product: Product, level: tuple[int, ...]) -> list[list[tuple[int, RoleSpec]]]:
    """For each task of ``level``: (agent index, spec) of every agent that can do it."""
    return [
        [
            (k, spec)
            for k, agent in enumerate(product.team)
            if (spec := product.spec_of(product.tasks[i], agent)) is not None
        ]
        for i in level
    ]


def _back_to_back(
    product: Product,
    level: tuple[int, ...],
    chosen: list[tuple[int, RoleSpec]],
    offset: int,
) -> tuple[list[ScheduledTask], int]:
    """Each agent's tasks of the level (``chosen[j]``: who does task ``level[j]``, and at
    what) one after another from ``offset``, in level order; the entries and the level's
    makespan."""
    clock = [offset] * len(product.team)
    out = []
    for i, (k, spec) in zip(level, chosen, strict=True):
        agent = product.team[k]
        end = clock[k] + spec.duration
        who = entry_agent(product, agent.id)
        out.append(ScheduledTask(product.tasks[i].id, agent.kind, clock[k], end, who))
        clock[k] = end
    return out, max(clock) - offset


def _allocate(
    product: Product,
    options: list[list[tuple[int, RoleSpec]]],
    time_limit: float | None,
    workers: int | None,
    seed: int,
) -> tuple[list[tuple[int, RoleSpec]], float, bool]:
    """(each task's chosen option, a lower bound on the level's term, proven optimal)."""
    w, n_agents = product.time_cost, len(product.team)
    fixed_cost, fixed_load = 0.0, np.zeros(n_agents, dtype=np.int64)
    for opts in options:
        if len(opts) == 1:
            k, spec = opts[0]
            fixed_cost += spec.cost
            fixed_load[k] += spec.duration
    free = [j for j, opts in enumerate(options) if len(opts) > 1]
    chosen = [opts[0] for opts in options]
    radix = [len(options[j]) for j in free]
    count = math.prod(radix)
    if count <= min(SMALL_LEVEL, ENUMERATE_UP_TO) and len(free) < 8:
        return _enumerate_small(options, free, chosen, fixed_cost, fixed_load, w)
    if count <= ENUMERATE_UP_TO:
        # allocation b gives free task j its option (b // stride_j) % radix_j: for the pair,
        # bit j of b says "the robot" (its options are the human, then the robot)
        strides = np.cumprod([1, *radix[:-1]]).astype(np.int64)
        digits = (np.arange(count)[:, None] // strides[None, :]) % np.array(radix, dtype=np.int64)
        width = max(radix, default=1)
        cost_of = np.zeros((len(free), width))
        took = np.zeros((n_agents, len(free), width), dtype=np.int64)
        for col, j in enumerate(free):
            for o, (k, spec) in enumerate(options[j]):
                cost_of[col, o] = spec.cost
                took[k, col, o] = spec.duration
        cols = np.arange(len(free))[None, :]
        load = fixed_load[None, :] + took[:, cols, digits].sum(axis=2).T
        value = fixed_cost + cost_of[cols, digits].sum(axis=1) + w * load.max(axis=1)
        best = int(np.argmin(value))
        for col, j in enumerate(free):
            chosen[j] = options[j][int(digits[best, col])]
        return chosen, float(value[best]), True
    scale = integer_scale([s.cost for opts in options for _, s in opts] + [w])
    model = cp_model.CpModel()
    x = {(j, k): model.new_bool_var(f"x_{j}_{k}") for j in free for k, _ in options[j]}
    horizon = int(fixed_load.sum() + sum(s.duration for j in free for _, s in options[j]))
    span = model.new_int_var(int(fixed_load.max()), horizon, "makespan")
    for j in free:
        model.add_exactly_one(x[j, k] for k, _ in options[j])
    for k in range(n_agents):
        work = [s.duration * x[j, kk] for j in free for kk, s in options[j] if kk == k]
        model.add(int(fixed_load[k]) + sum(work) <= span)
    model.minimize(
        sum(round(s.cost * scale) * x[j, k] for j in free for k, s in options[j])
        + round(w * scale) * span
    )
    solver = cp_solver(time_limit, workers, seed)
    status = solver.solve(model)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        # no allocation found in time: every free task to its cheapest agent (feasible)
        for j in free:
            chosen[j] = min(options[j], key=lambda option: option[1].cost)
        return chosen, fixed_cost + max(0.0, solver.best_objective_bound / scale), False
    for j in free:
        chosen[j] = next(o for o in options[j] if solver.boolean_value(x[j, o[0]]))
    level_bound = fixed_cost + solver.best_objective_bound / scale
    return chosen, level_bound, status == cp_model.OPTIMAL


def _enumerate_small(
    options: list[list[tuple[int, RoleSpec]]],
    free: list[int],
    chosen: list[tuple[int, RoleSpec]],
    fixed_cost: float,
    fixed_load: npt.NDArray[np.int64],
    w: float,
) -> tuple[list[tuple[int, RoleSpec]], float, bool]:
    """The enumeration above without arrays, for the many small levels of a large layered
    product: the same allocations in the same order, and the same sums (NumPy adds fewer
    than eight numbers one after another, as this does), so the same choice."""
    best_value, best = math.inf, None
    # the first free task's option varies fastest, as the allocation's lowest digit
    for combo in itertools.product(*(options[j] for j in reversed(free))):
        picks = combo[::-1]
        cost = 0.0
        load = [int(x) for x in fixed_load]
        for k, spec in picks:
            cost += spec.cost
            load[k] += spec.duration
        value = fixed_cost + cost + w * max(load)
        if value < best_value:
            best_value, best = value, picks
    assert best is not None
    for j, pick in zip(free, best, strict=True):
        chosen[j] = pick
    return chosen, float(best_value), True


def _zoned_level(
    product: Product,
    level: tuple[int, ...],
    time_limit: float | None,
    workers: int | None,
    seed: int,
) -> Plan:
    """A level with zones as a product of its own (no precedence inside it), by the joint
    model, its schedule from 0."""
    tasks = tuple(dataclasses.replace(product.tasks[i], after=(), level=0) for i in level)
    return solve_joint(dataclasses.replace(product, tasks=tasks), time_limit, workers, seed)
