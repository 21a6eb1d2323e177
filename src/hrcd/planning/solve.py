"""The exact optimum of a product: which model plans it, from the start, from a state, or
knowing the failures of a draw."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Literal

from hrcd.planning.levels import solve_by_levels, splits_by_levels
from hrcd.planning.midstate import DisassemblyState
from hrcd.planning.model import Failures, solve_joint
from hrcd.planning.plan import Plan
from hrcd.product import Product, refuse_line

__all__ = ["MACHINE_FREE_WORKERS", "solve", "solve_knowing_failures"]

MACHINE_FREE_WORKERS = 2
"""A worker count for callers that need the same plan on every machine. The workers take
turns (``interleave_search``), so the plan depends on their number and not on timing; the
default number follows the machine's cores, and among a product's several optimal plans a
one-core machine then returns another than a two-core one. A training run takes its step
limit (the plan's makespan) and its demonstration from the plan, so it solves with this."""


def solve(
    product: Product,
    time_limit: float | None = None,
    *,
    workers: int | None = None,
    seed: int = 0,
    method: Literal["auto", "joint", "levels"] = "auto",
    state: DisassemblyState | None = None,
    level_order: bool = False,
    answer_by: float | None = None,
    hint: Plan | None = None,
) -> Plan:
    """Optimal plan of ``product``; with ``time_limit`` (seconds) the best found and its bound.

    ``Plan.optimal`` says whether optimality is proven; ``Plan.bound`` is a lower bound on J
    (equal to J when optimal). ``method``: ``joint`` the CP-SAT model of
    :mod:`hrcd.planning.model`, ``levels`` the exact decomposition of a layered product
    without costly tool changes (:mod:`hrcd.planning.levels`); ``auto`` takes the
    decomposition where it is exact, and for a layered product with costly tool changes the
    joint model started from the decomposition of the same product with free changes.

    With ``state`` the plan is the optimal rest of a disassembly under way, assuming no
    further failures: its schedule holds the active tasks from ``state.time`` on and every
    task not yet done, and its J is that of the whole disassembly
    (:mod:`hrcd.planning.midstate`).

    With ``level_order`` each agent also starts its tasks in level order (never a task of a
    lower level after one of a higher level): the best plan among those, not J*. The grid
    world's agents cannot walk back up a row, so only such plans can be carried out there
    as they are (``hrcd.env.walk``). A layered product's plans are all in level order.

    ``answer_by`` (with ``state``): the best plan found by then, or the first one found
    after it, proven optimal or not (a station answering an event while its cell waits);
    ``hint`` (with ``state``): a plan to start from, such as the one standing before the
    event (a hint changes which of several optimal plans is found).
    """
    refuse_line(product, "the plan of one station")
    if state is None and (answer_by is not None or hint is not None):
        raise ValueError("answer_by and hint are for the rest of a disassembly under way")
    if state is not None:
        if level_order:
            raise ValueError("level_order is for a whole product, not a disassembly under way")
        if method == "levels":
            raise ValueError("the levels decomposition plans a whole product, not its rest")
        return solve_joint(
            product, time_limit, workers, seed, state=state, answer_by=answer_by, hint=hint
        )
    if method == "levels" or (method == "auto" and splits_by_levels(product)):
        return solve_by_levels(product, time_limit, workers, seed)
    if method == "auto" and product.mode == "layered" and product.n_levels > 1:
        return _joint_with_relaxation(product, time_limit, workers, seed)
    return solve_joint(product, time_limit, workers, seed, level_order=level_order)


def solve_knowing_failures(
    product: Product,
    fails: Failures | Mapping[str, int],
    time_limit: float | None = None,
    *,
    workers: int | None = 1,
    seed: int = 0,
) -> Plan:
    """The optimum when each robot attempt's outcome is known in advance (the clairvoyant
    bound of a failure draw): robot ``r``'s attempt on task ``t`` fails on unit
    ``fails[t, r]`` (not listed, or ``>= units``: it succeeds), is charged its share and is
    followed by the takeover (:func:`hrcd.planning.midstate.takeover`) of one human of the
    team, the model choosing which. In the schedule a failed task appears twice: the
    robot's attempt, then the human's rest. A key that is a task id alone (the pair's way
    of saying it) stands for every robot's attempt on that task."""
    refuse_line(product, "the clairvoyant plan")
    robots = [a.id for a in product.team if a.kind == "robot"]
    known: dict[tuple[str, str], int] = {}
    for key, unit in fails.items():
        for pair in [(key, r) for r in robots] if isinstance(key, str) else [key]:
            known[pair] = unit
    return solve_joint(product, time_limit, workers, seed, fails=known)


def _joint_with_relaxation(
    product: Product, time_limit: float | None, workers: int | None, seed: int
) -> Plan:
    """A layered product with costly tool changes: the same product with free changes
    splits by levels and solves in moments, and its J* is a lower bound (free changes only
    remove constraints and costs); its plan is the joint model's first hint. The plan is
    proven optimal once the joint model's J meets either bound."""
    free = tuple(replace(a, tool_change=0, tool_change_cost=0.0) for a in product.team)
    relaxed = solve_by_levels(replace(product, team=free), None, workers, seed)
    plan = solve_joint(product, time_limit, workers, seed, hint=relaxed)
    floor = relaxed.objective if relaxed.optimal else (relaxed.bound or 0.0)
    bound = max(plan.bound or 0.0, floor)
    proven = plan.optimal or math.isclose(plan.objective, bound, rel_tol=1e-9, abs_tol=1e-9)
    return replace(plan, bound=min(bound, plan.objective), optimal=proven)
