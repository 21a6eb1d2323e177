"""The exact optimum of a line of stations as one CP-SAT model.

Station ``k`` (0-based here, 1-based in plans) is used or not (``u[k]``, the used ones
first); a task is at one station (``x[t, k]``); a used station has one layout
(``y[k, l]``, at most ``limit`` stations of layout ``l``). Inside a station the team model
of :mod:`hrcd.planning.model` runs on station-local time: task ``t`` has one start ``S[t]``
and end ``E[t]`` in ``0..C``; each agent ``a`` of each layout ``l`` that can do it has a
presence literal ``p[t, k, l, a]`` (summing to ``x[t, k]``, only where ``y[k, l]``) with its
own start and end tied to ``S[t]``/``E[t]`` when present (as in the team model), an
optional interval, a NoOverlap per (station, agent id) and per (station, zone), and a
tool-change circuit per (station, layout, robot that changes tools).

Precedence between stations is ``st[p] <= st[t]`` with ``st[t] = sum_k k x[t, k]``; inside a
station ``E[p] <= S[t] + H (st[t] - st[p])``, which binds only when both are at one
station (``H`` bounds any station-local time). The cycle time ``C`` is the file's, or a
variable that every ``E[t]`` stays under and that J charges.

Redundant constraints for the bound: each agent's work at a station fits in C, and, with a
given C, the stations in use are at least the work over C times the largest team.
"""

from __future__ import annotations

import itertools
import math

from ortools.sat.python import cp_model

from hrcd.planning.cpsat import cp_solver, integer_scale
from hrcd.planning.line import LinePlan, StationEntries, line_of, make_line_plan
from hrcd.planning.model import SolverError, ancestors_of, tool_circuit
from hrcd.planning.plan import ScheduledTask
from hrcd.product import Agent, Product, RoleSpec

__all__ = ["cycle_horizon", "solve_line_model"]


def cycle_horizon(product: Product) -> int:
    """No station needs a longer cycle: every task one after another at its longest, with a
    tool change before each."""
    line = line_of(product)
    longest = 0
    for t in product.tasks:
        longest += max(
            s.duration
            for lay in line.layouts
            for a in lay.team
            if (s := product.spec_of(t, a)) is not None
        )
    changes = max((a.tool_change for lay in line.layouts for a in lay.team), default=0)
    return longest + changes * len(product.tasks)


def solve_line_model(
    product: Product,
    time_limit: float | None,
    workers: int | None,
    seed: int,
    *,
    robots: int | None = None,
) -> LinePlan | None:
    """The model above; ``robots`` the most robots the stations in use may have together
    (the robots owned). None: the model is infeasible (proven); a time limit that ends
    before any line is found raises :class:`SolverError`."""
    line = line_of(product)
    tasks = product.tasks
    n = len(tasks)
    n_st = min(line.stations, n)
    layouts = line.layouts
    given = line.cycle_time
    horizon = given if given is not None else cycle_horizon(product)
    # (station, layout, agent) slots, and which tasks each can do and how
    slots: list[tuple[int, int, Agent]] = [
        (k, li, a) for k in range(n_st) for li, lay in enumerate(layouts) for a in lay.team
    ]
    options: dict[tuple[int, int], RoleSpec] = {}
    for j, (_, _, agent) in enumerate(slots):
        for i, t in enumerate(tasks):
            spec = product.spec_of(t, agent)
            if spec is not None and spec.duration <= horizon:
                options[i, j] = spec
    costs = [s.cost for s in options.values()]
    costs += [a.tool_change_cost for lay in layouts for a in lay.team]
    costs += [line.station_cost, *(lay.cost for lay in layouts), product.time_cost]
    scale = integer_scale(costs)

    shortest = [horizon] * n
    for (i, _), spec in options.items():
        shortest[i] = min(shortest[i], spec.duration)
    m = cp_model.CpModel()
    cycle = m.new_int_var(given if given is not None else max(shortest), horizon, "cycle")
    used = [m.new_bool_var(f"u_{k}") for k in range(n_st)]
    for a, b in itertools.pairwise(used):
        m.add_implication(b, a)
    m.add(used[0] == 1)
    y = {
        (k, li): m.new_bool_var(f"y_{k}_{lay.id}")
        for k in range(n_st)
        for li, lay in enumerate(layouts)
    }
    for k in range(n_st):
        m.add(sum(y[k, li] for li in range(len(layouts))) == used[k])
    for li, lay in enumerate(layouts):
        if lay.limit is not None and lay.limit < n_st:
            m.add(sum(y[k, li] for k in range(n_st)) <= lay.limit)
    if robots is not None:
        per = [sum(a.kind == "robot" for a in lay.team) for lay in layouts]
        m.add(sum(per[li] * var for (_, li), var in y.items()) <= robots)
    x = {(i, k): m.new_bool_var(f"x_{tasks[i].id}_{k}") for i in range(n) for k in range(n_st)}
    station = {i: m.new_int_var(0, n_st - 1, f"st_{tasks[i].id}") for i in range(n)}
    start = {i: m.new_int_var(0, horizon, f"s_{tasks[i].id}") for i in range(n)}
    end = {i: m.new_int_var(0, horizon, f"e_{tasks[i].id}") for i in range(n)}
    for i in range(n):
        m.add_exactly_one(x[i, k] for k in range(n_st))
        m.add(station[i] == sum(k * x[i, k] for k in range(n_st)))
        m.add(end[i] <= cycle)
        for k in range(n_st):
            m.add_implication(x[i, k], used[k])
        for p in product.predecessors[i]:
            m.add(station[p] <= station[i])
            m.add(end[p] <= start[i] + horizon * (station[i] - station[p]))
    for k in range(n_st):  # a station in use holds a task
        m.add_bool_or([x[i, k] for i in range(n)]).only_enforce_if(used[k])

    p_lit: dict[tuple[int, int], cp_model.IntVar] = {}
    s_of: dict[tuple[int, int], cp_model.IntVar] = {}
    e_of: dict[tuple[int, int], cp_model.IntVar] = {}
    own: dict[tuple[int, str], list[cp_model.IntervalVar]] = {}
    zoned: dict[tuple[int, str], list[cp_model.IntervalVar]] = {}
    for (i, j), spec in options.items():
        k, li, agent = slots[j]
        name = f"{tasks[i].id}_{k}_{layouts[li].id}_{agent.id}"
        lit = p_lit[i, j] = m.new_bool_var(f"p_{name}")
        m.add_implication(lit, y[k, li])
        m.add_implication(lit, x[i, k])
        s_of[i, j] = m.new_int_var(0, horizon, f"s_{name}")
        e_of[i, j] = m.new_int_var(0, horizon, f"e_{name}")
        iv = m.new_optional_interval_var(s_of[i, j], spec.duration, e_of[i, j], lit, name)
        own.setdefault((k, agent.id), []).append(iv)
        zone = tasks[i].zone
        if zone is not None:
            zoned.setdefault((k, zone), []).append(iv)
        m.add(start[i] == s_of[i, j]).only_enforce_if(lit)
        m.add(end[i] == e_of[i, j]).only_enforce_if(lit)
    here: dict[tuple[int, int], list[cp_model.IntVar]] = {key: [] for key in x}
    work: dict[tuple[int, str], list[cp_model.LinearExprT]] = {key: [] for key in own}
    for (i, j), lit in p_lit.items():
        k, _, agent = slots[j]
        here[i, k].append(lit)
        work[k, agent.id].append(options[i, j].duration * lit)
    for key, lits in here.items():
        m.add(sum(lits) == x[key])
    for ivs in [*own.values(), *zoned.values()]:
        m.add_no_overlap(ivs)
    for loads in work.values():  # each agent's work at a station fits in the cycle
        m.add(sum(loads) <= cycle)
    changes: list[tuple[cp_model.IntVar, Agent]] = []
    ancestors = ancestors_of(product) if any(a.changes_tools for _, _, a in slots) else []
    for j, (_, _, agent) in enumerate(slots):
        if not agent.changes_tools:
            continue
        mine = {key: lit for key, lit in p_lit.items() if key[1] == j}
        assert agent.start_tool is not None
        made = tool_circuit(m, product, agent, j, mine, s_of, e_of, ancestors, agent.start_tool, 0)
        changes += [(c, agent) for c in made.values()]
    if given is not None:  # the stations in use hold all the work
        widest = max(len(lay.team) for lay in layouts)
        m.add(sum(used) >= math.ceil(sum(shortest) / (given * widest)))

    terms: list[cp_model.LinearExprT] = [
        round(options[key].cost * scale) * lit for key, lit in p_lit.items()
    ]
    terms += [round(agent.tool_change_cost * scale) * c for c, agent in changes]
    terms += [
        round((line.station_cost + layouts[li].cost) * scale) * var for (_, li), var in y.items()
    ]
    objective = cp_model.LinearExpr.sum(terms) + round(product.time_cost * scale) * cycle
    m.minimize(objective)

    solver = cp_solver(time_limit, workers, seed)
    status = solver.solve(m)
    if status == cp_model.INFEASIBLE:
        return None
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        raise SolverError(
            f"{product.source}: CP-SAT found no line in {time_limit} s "
            f"({solver.status_name(status)})"
        )
    stations: list[StationEntries] = []
    for k in range(n_st):
        if not solver.boolean_value(used[k]):
            break
        li = next(li for li in range(len(layouts)) if solver.boolean_value(y[k, li]))
        schedule = [
            ScheduledTask(
                tasks[i].id,
                slots[j][2].kind,
                solver.value(s_of[i, j]),
                solver.value(e_of[i, j]),
                slots[j][2].id,
            )
            for (i, j), lit in p_lit.items()
            if slots[j][0] == k and solver.boolean_value(lit)
        ]
        stations.append((layouts[li].id, schedule, None))
    optimal = status == cp_model.OPTIMAL
    bound = solver.best_objective_bound / scale
    plan = make_line_plan(product, stations, optimal=optimal, bound=bound)
    expected = solver.objective_value / scale
    assert math.isclose(plan.objective, expected, rel_tol=1e-6, abs_tol=1e-6) or (
        given is None and plan.objective < expected  # a station may end before the cycle
    ), (plan.objective, expected)
    return plan
