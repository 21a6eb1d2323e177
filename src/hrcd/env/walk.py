"""A plan carried out in the grid world: the joint actions that walk each agent to its tasks.

A plan says who does which task in which order, not how the agents move. :func:`walk_plan`
turns the per-agent task orders (by agent id: ``human`` and ``robot`` for the pair) into
moves in the deterministic env: at every step each free agent takes the first move of a
shortest path to its next task (through floor, the waiting area and done blocks only, so it
starts nothing on the way), enters the block once the task is available to it, and
otherwise waits beside it. The trainer's demonstrations come from here
(``TrainConfig.demonstrations``).

The grid world has no move up, and a block is entered, not passed. So each agent's tasks are
first put in layer order (stable: the plan's order within a layer stays); when pending blocks
bar the way to its next task, the agent starts a later task of its own in the same row, and
when every agent is free and walled off by the others' blocks, the first (in the team's
order) that can take a block of another's in its row does so. The walked plan's J can then
be above the plan's (:attr:`Walk.plan` reports it); when nothing helps, :class:`WalkError`
says so.

A DAG product's optimal plan often has an agent go back up a level (a task of level 1
after one of level 2 that does not need it); walked in layer order its timing breaks.
:func:`demonstration_walk`, the walk the trainer's demonstrations use, also walks the
solver's best plan in level order (``hrcd.planning.solve(level_order=True)``, most often at
J* too) and keeps the better walk. Which of a product's many optimal plans the solver
returns decides how often blocks in a row bar the way, so when the walk is still above J*
a local search reorders each role's tasks (a task moved up to three places earlier in its
role's order, each candidate walked, a better walk kept) until the walk is at J*, a pass
finds nothing better, or :data:`SEARCH_WALKS` walks are spent. The allocation stays the
plan's.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.env.core import DONE, DOWN, LEFT, RIGHT, STAY, Core
from hrcd.env.options import EnvOptions
from hrcd.env.replay import plan_of
from hrcd.planning.plan import Plan, at_optimum
from hrcd.planning.solve import MACHINE_FREE_WORKERS, solve
from hrcd.product import Product, ProductError

__all__ = ["SEARCH_WALKS", "Walk", "WalkError", "demonstration_walk", "reorder_walk", "walk_plan"]

BoolArray = npt.NDArray[np.bool_]
_MOVES = ((DOWN, 1, 0), (LEFT, 0, -1), (RIGHT, 0, 1))
SEARCH_WALKS = 400
"""The most walks :func:`demonstration_walk`'s reordering search tries (about 0.1 s each on
a 40-task product)."""
_REACH = 3  # how many places earlier the search moves a task in its role's order


class WalkError(ProductError):
    """The plan's orders cannot be carried out in the grid world within the step limit."""


@dataclass(frozen=True)
class Walk:
    actions: tuple[tuple[int, ...], ...]
    """The joint actions from the env's reset to the last task's end."""
    cost: float
    """−return of the episode: the plan's J plus the walking."""
    plan: Plan
    """The episode's task orders retimed (what a greedy rollout of these actions gives)."""


def walk_plan(
    product: Product, orders: Mapping[str, Sequence[str]], max_steps: int | None = None
) -> Walk:
    """The joint actions that carry out ``orders`` (agent id → task ids in start order)."""
    core = Core(product, 1, EnvOptions(deterministic=True, max_steps=max_steps))
    core.reset(np.array([0]), [np.random.default_rng(0)])
    index = {t.id: k for k, t in enumerate(product.tasks)}
    agents = range(core.n_agents)
    queues = []
    for name in core.agent_ids:
        ks = [index[t] for t in orders.get(name, ())]
        queues.append(deque(sorted(ks, key=lambda k: int(core.row_of[k]))))
    actions: list[tuple[int, ...]] = []
    cost = 0.0
    while True:
        ok = core.startable()
        mask = core.avail_actions(ok)[0]
        moves = [_own_move(core, a, queues[a], ok) for a in agents]
        if all(m is None for m in moves):
            # all free and walled off, each by another's next block: the first that can
            # take a block of another's in its row does so
            for a in agents:
                theirs = [k for o in agents if o != a for k in queues[o]]
                moves[a] = _take_over(core, a, theirs, ok)
                if moves[a] is not None:
                    break
        joint = [STAY if m is None or not mask[a, m] else m for a, m in enumerate(moves)]
        out = core.step(np.array([joint], dtype=np.int64), ok)
        actions.append(tuple(joint))
        cost -= float(out.reward[0])
        for q in queues:
            for k in list(q):
                if core.started_by[0, k] >= 0:
                    q.remove(k)
        if out.terminated[0]:
            break
        if out.truncated[0]:
            left = [product.tasks[q[0]].id for q in queues if q]
            raise WalkError(
                f"{product.source}: the plan's orders do not finish in the grid world within "
                f"{core.max_steps} steps (next tasks: {', '.join(left) or 'none'})"
            )
    plan = plan_of(core)
    assert plan is not None  # the episode terminated: every task is done
    return Walk(tuple(actions), cost, plan)


def demonstration_walk(
    product: Product,
    optimum: Plan,
    max_steps: int | None = None,
    search_walks: int = SEARCH_WALKS,
) -> Walk:
    """The best walk found of the optimal plan ``optimum``: that plan walked, and, when it
    has a role go back up a level, the solver's best plan in level order walked; the better
    of the two (the lower walked J, then the lower episode cost), then reordered by the
    search of the module docstring while above J*. :class:`WalkError` only when neither
    plan walks."""
    candidates = [optimum]
    if not _in_level_order(product, optimum):
        candidates.append(solve(product, level_order=True, workers=MACHINE_FREE_WORKERS))
    tried: list[tuple[Walk, dict[str, list[str]]]] = []
    error: WalkError | None = None
    for plan in candidates:
        orders = plan.agent_orders()
        try:
            tried.append((walk_plan(product, orders, max_steps), orders))
        except WalkError as e:
            error = error or e
    if not tried:
        assert error is not None
        raise error
    best, orders = min(tried, key=lambda t: _key(t[0]))
    return reorder_walk(product, orders, optimum.objective, max_steps, search_walks, best)


def _key(walk: Walk) -> tuple[float, float]:
    return (round(walk.plan.objective, 9), round(walk.cost, 9))


def reorder_walk(
    product: Product,
    orders: Mapping[str, Sequence[str]],
    target: float,
    max_steps: int | None = None,
    budget: int = SEARCH_WALKS,
    walked: Walk | None = None,
) -> Walk:
    """The walk of ``orders`` (``walked``, when the caller has it), improved by the local
    search of the module docstring until its plan's J is at ``target``, a pass finds
    nothing better, or ``budget`` walks are spent; deterministic."""
    orders = {a.id: list(orders.get(a.id, ())) for a in product.team}
    best = walked if walked is not None else walk_plan(product, orders, max_steps)
    improved = True
    while improved and not at_optimum(best.plan.objective, target):
        improved = False
        for role in orders:
            for i in range(len(orders[role])):
                seq = orders[role]
                for j in range(i + 1, min(len(seq), i + 1 + _REACH)):
                    if budget == 0:
                        return best
                    budget -= 1
                    moved = {**orders, role: [*seq[:i], seq[j], *seq[i:j], *seq[j + 1 :]]}
                    try:
                        walk = walk_plan(product, moved, max_steps)
                    except WalkError:
                        continue
                    if _key(walk) < _key(best):
                        best, orders, improved = walk, moved, True
                        if at_optimum(best.plan.objective, target):
                            return best
                        break
    return best


def _in_level_order(product: Product, plan: Plan) -> bool:
    level = {t.id: t.level for t in product.tasks}
    for tasks in plan.agent_orders().values():
        levels = [level[t] for t in tasks]
        if levels != sorted(levels):
            return False
    return True


def _own_move(core: Core, a: int, queue: deque[int], ok: BoolArray) -> int | None:
    """The agent's move toward its next task (stay while busy or done); when pending blocks
    bar the way to it, toward the first later one in its row that can be started now (going
    down instead would leave the next one behind for good). None: free and walled off."""
    if core.busy[0, a] or not queue:
        return STAY
    row = core.row[0, a]
    for i, k in enumerate(queue):
        if i and not (ok[0, a, k] and core.row_of[k] == row):
            continue
        move = _next_move(core, a, k, bool(ok[0, a, k]))
        if move is not None:
            return move
    return None


def _take_over(core: Core, a: int, theirs: Sequence[int], ok: BoolArray) -> int | None:
    """A move onto a block of the other agents' queues in this agent's row, if there is one
    it can start and reach."""
    row = core.row[0, a]
    for k in theirs:
        if ok[0, a, k] and core.row_of[k] == row:
            move = _next_move(core, a, k, True)
            if move is not None:
                return move
    return None


def _next_move(core: Core, agent: int, task: int, startable: bool) -> int | None:
    """The first move of a shortest path from the agent to ``task``'s block (or, while the
    task cannot be started yet, to a cell beside it: stay once there); None if there is no
    such path (the block is above the agent or walled off by pending blocks)."""
    lay = core.layout
    goal = (int(core.row_of[task]), int(core.col_of[task]))
    start = (int(core.row[0, agent]), int(core.col[0, agent]))

    def passable(r: int, c: int) -> bool:
        k = int(lay.cell_task[r, c])
        return k < 0 or int(core.status[0, k]) == DONE

    first: dict[tuple[int, int], int] = {start: STAY}
    frontier = deque([start])
    while frontier:
        r, c = cell = frontier.popleft()
        for move, dr, dc in _MOVES:
            nxt = (r + dr, c + dc)
            if not (0 <= nxt[0] <= goal[0] and 0 <= nxt[1] < lay.width) or nxt in first:
                continue
            step = move if cell == start else first[cell]
            if nxt == goal:
                return step if startable else first[cell]
            if passable(*nxt):
                first[nxt] = step
                frontier.append(nxt)
    return None
