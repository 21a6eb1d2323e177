"""The exact optimum as one CP-SAT model, for any team (the paper's pair is the default
team: a human and a robot, no tools, no zones).

The model is the flexible-job-shop pattern of OR-Tools' examples. Task ``i`` has a start
``s[i]`` and end ``e[i]``; each agent ``k`` that can do it has its own presence literal
``x[i, k]`` and its *own* start/end variables tied to ``s[i]``/``e[i]`` only when present,
with an optional interval of that agent's duration. Sharing one start/end between two
optional intervals of different sizes has returned a wrong "OPTIMAL" in ortools 9.15 with
presolve on, which is why the variables are kept apart.

    minimise   sum cost[i, k] x[i, k] + sum change_cost[k] c[i, k] + w * makespan
    s.t.       sum_k x[i, k] = 1                          one agent per task
               NoOverlap(intervals of agent k)            one task at a time per agent
               NoOverlap(intervals of zone z)             one task at a time per zone
               e[p] <= s[i]  for p in after(i)            precedence
               e[i] <= makespan
               sum_i d[i, k] x[i, k] <= makespan          (redundant, for the bound)

Tool changes are sequence-dependent setups, so each robot that can change tools carries a
circuit over its candidate tasks (OR-Tools' ``AddCircuit``, node 0 the robot's start): an
arc i → j says j is the robot's next task after i, a self-loop that the robot does not do
the task. The mounted tool travels along the circuit as an integer per node: a task with a
tool mounts it, a task without one leaves the tool as it found it (which is why a plain
transition-time matrix between tasks would not be exact: the change before a task depends
on the last task *with* a tool, not on the last task). A task needs a change exactly when
the tool that reaches it differs from its own; on its incoming arc it then starts no
earlier than ``tool_change`` steps after the previous task's end (time 0 for the first),
and the change's cost enters J.

Identical agents (the same kind, tools and change times, and no task naming either in its
``by``) are interchangeable: of two such agents the first does the task of least index
among those the two do, so that a solution and its relabelling are not both searched.

Costs may be fractional (Table 5 has 7.2); CP-SAT needs integers, so every coefficient is
scaled by the smallest power of ten that makes it integral (at most 10^6). Plans are
checked by :func:`hrcd.planning.plan.make_plan`, which knows nothing of this model.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping

from ortools.sat.python import cp_model

from hrcd.planning.cpsat import cp_solver, integer_scale, solve_answering_by
from hrcd.planning.midstate import ActiveTask, DisassemblyState, takeover
from hrcd.planning.plan import (
    Plan,
    ScheduledTask,
    ToolChange,
    entry_agent,
    make_plan,
    names_agents,
    rest_plan,
)
from hrcd.planning.retime import retime
from hrcd.product import Agent, Product, RoleSpec

__all__ = [
    "Failures",
    "SolverError",
    "ancestors_of",
    "greedy_plan",
    "solve_joint",
    "tool_circuit",
]

Failures = Mapping[tuple[str, str], int]
"""Known outcomes of robot attempts: (task, robot) → the unit the attempt fails on (an
attempt not listed, or one at ``units`` or more, succeeds)."""


class SolverError(RuntimeError):
    """CP-SAT found no schedule (cannot happen for a valid product unless time ran out)."""


def greedy_plan(product: Product) -> Plan:
    """Every task to its cheapest agent (the first in team order among equals), taken in
    level order, retimed earliest-start: always feasible."""
    orders: dict[str, list[str]] = {a.id: [] for a in product.team}
    for t in sorted(product.tasks, key=lambda t: (t.level, product.index[t.id])):
        costs = [
            (spec.cost, k)
            for k, a in enumerate(product.team)
            if (spec := product.spec_of(t, a)) is not None
        ]
        orders[product.team[min(costs)[1]].id].append(t.id)
    return retime(product, orders)


def solve_joint(
    product: Product,
    time_limit: float | None,
    workers: int | None,
    seed: int,
    *,
    state: DisassemblyState | None = None,
    fails: Failures | None = None,
    level_order: bool = False,
    hint: Plan | None = None,
    answer_by: float | None = None,
) -> Plan:
    """The model above: from the start, from ``state`` (the active tasks stay on their
    agents, a faulty task goes to a human by the takeover rule, each robot starts from its
    mounted tool, J of the whole disassembly), or knowing the ``fails`` in advance (a
    failed attempt is charged its share and followed by a human's takeover, the model
    choosing which human; the schedule lists the attempt, then the rest). ``level_order``:
    each agent starts its tasks in level order. ``hint``: a plan to start from (of a
    relaxed product, or the plan that stood before the state's last event); without one a
    fresh solve starts from :func:`greedy_plan`, which is also what a time limit too short
    for CP-SAT returns. ``answer_by``: seconds after which the best plan found so far is
    returned, unproven (:func:`~hrcd.planning.cpsat.solve_answering_by`)."""
    tasks, team = product.tasks, product.team
    st = state or DisassemblyState()
    fresh = state is None and not fails
    t0 = st.time
    active = {a.task: a for a in st.active}
    faulty = {f.task: f.screws_left for f in st.faulty}
    planned = [i for i, t in enumerate(tasks) if t.id not in active and t.id not in st.done]
    humans = [h for h, a in enumerate(team) if a.kind == "human"]
    options: dict[tuple[int, int], RoleSpec] = {}
    # a robot's known failure on a task: what each human who can would take over
    rests: dict[tuple[int, int], dict[int, RoleSpec]] = {}
    for i in planned:
        t = tasks[i]
        for k, agent in enumerate(team):
            spec = product.spec_of(t, agent)
            if spec is None:
                continue
            if t.id in faulty:  # only a human completes a task a robot failed on
                if agent.kind == "human":
                    options[i, k] = takeover(product, t.id, faulty[t.id], spec)
                continue
            f = (fails or {}).get((t.id, agent.id), t.units)
            takers = {h: s for h in humans if (s := product.spec_of(t, team[h])) is not None}
            if agent.kind == "robot" and f < t.units and takers:
                u = t.units
                options[i, k] = RoleSpec(
                    spec.cost * (f + 1) / u, max(1, -(-(f + 1) * spec.duration // u)), 1
                )
                rests[i, k] = {h: takeover(product, t.id, u - f, s) for h, s in takers.items()}
                continue
            options[i, k] = spec
    scale = integer_scale(
        [s.cost for s in options.values()]
        + [r.cost for rest in rests.values() for r in rest.values()]
        + [a.tool_change_cost for a in team]
        + [product.time_cost]
    )
    changing = [k for k, a in enumerate(team) if a.changes_tools]
    ready = [t0] * len(team)  # when each agent is free
    for a in st.active:
        ready[_agent_index(product, a)] = t0 + a.left
    longest = {key: s.duration for key, s in options.items()}
    for key, rest in rests.items():
        longest[key] += max(r.duration for r in rest.values())
    horizon = max(ready) + sum(max(d for (j, _), d in longest.items() if j == i) for i in planned)
    horizon += sum(team[k].tool_change * len(planned) for k in changing)

    m = cp_model.CpModel()
    start = {i: m.new_int_var(t0, horizon, f"s_{tasks[i].id}") for i in planned}
    end = {i: m.new_int_var(t0, horizon, f"e_{tasks[i].id}") for i in planned}
    makespan = m.new_int_var(max(ready), horizon, "makespan")
    own: list[list[cp_model.IntervalVar]] = [[] for _ in team]  # each agent's intervals
    in_zone: dict[int, list[cp_model.IntervalVar]] = {}  # each task's intervals, for zones
    for a in st.active:  # running tasks stay where they are
        iv = m.new_fixed_size_interval_var(t0, a.left, f"run_{a.task}")
        own[_agent_index(product, a)].append(iv)
        in_zone.setdefault(product.index[a.task], []).append(iv)
    x: dict[tuple[int, int], cp_model.IntVar] = {}
    s_of: dict[tuple[int, int], cp_model.IntVar] = {}
    e_of: dict[tuple[int, int], cp_model.IntVar] = {}
    # after a known failure: (task, robot, human) → its literal, start, end, spec
    taking: dict[tuple[int, int, int], tuple[cp_model.IntVar, cp_model.IntVar, RoleSpec]] = {}
    for (i, k), spec in options.items():
        name = f"{tasks[i].id}_{team[k].id}"
        x[i, k] = m.new_bool_var(f"x_{name}")
        s_of[i, k] = m.new_int_var(ready[k], horizon, f"s_{name}")
        e_of[i, k] = m.new_int_var(ready[k], horizon, f"e_{name}")
        iv = m.new_optional_interval_var(s_of[i, k], spec.duration, e_of[i, k], x[i, k], name)
        own[k].append(iv)
        in_zone.setdefault(i, []).append(iv)
        m.add(start[i] == s_of[i, k]).only_enforce_if(x[i, k])
        if (i, k) not in rests:
            m.add(end[i] == e_of[i, k]).only_enforce_if(x[i, k])
            continue
        rest = rests[i, k]
        for h, took in rest.items():  # one human: the takeover is that human's
            y = x[i, k] if len(rest) == 1 else m.new_bool_var(f"y_{name}_{team[h].id}")
            r_s = m.new_int_var(t0, horizon, f"rs_{name}_{team[h].id}")
            r_e = m.new_int_var(t0, horizon, f"re_{name}_{team[h].id}")
            iv = m.new_optional_interval_var(r_s, took.duration, r_e, y, f"rest_{name}")
            own[h].append(iv)
            in_zone[i].append(iv)
            m.add(r_s >= e_of[i, k]).only_enforce_if(y)
            m.add(end[i] == r_e).only_enforce_if(y)
            taking[i, k, h] = (y, r_s, took)
        if len(rest) > 1:
            m.add(sum(taking[i, k, h][0] for h in rest) == x[i, k])
    for i in planned:
        m.add_exactly_one(x[i, k] for k in range(len(team)) if (i, k) in x)
        m.add(end[i] <= makespan)
        for p in product.predecessors[i]:
            if p in end:
                m.add(end[p] <= start[i])
            elif tasks[p].id in active:
                m.add(start[i] >= t0 + active[tasks[p].id].left)
    for ivs in own:
        m.add_no_overlap(ivs)
    zones: dict[str, list[cp_model.IntervalVar]] = {}
    for i, t in enumerate(tasks):
        if t.zone is not None:
            zones.setdefault(t.zone, []).extend(in_zone.get(i, []))
    for ivs in zones.values():
        m.add_no_overlap(ivs)
    if level_order:  # each agent starts its tasks of a lower level before those of a higher one
        for (i, k), s_i in s_of.items():
            for (j, kk), s_j in s_of.items():
                if kk == k and tasks[i].level < tasks[j].level:
                    m.add(s_i <= s_j).only_enforce_if(x[i, k], x[j, k])
    # Redundant but tightening: each agent's work fits in the makespan. It lifts CP-SAT's
    # lower bound a lot on large products, where the gap is otherwise loose.
    for k in range(len(team)):
        work = [s.duration * x[i, kk] for (i, kk), s in options.items() if kk == k]
        work += [took.duration * y for (_, _, h), (y, _, took) in taking.items() if h == k]
        m.add(ready[k] + sum(work) <= makespan)
    changes: dict[tuple[int, int], cp_model.IntVar] = {}
    if changing:
        ancestors = ancestors_of(product)
    for k in changing:
        tool = dict(st.tools).get(team[k].id, team[k].start_tool)
        assert tool is not None
        changes |= tool_circuit(m, product, team[k], k, x, s_of, e_of, ancestors, tool, ready[k])
        work = [s.duration * x[i, kk] for (i, kk), s in options.items() if kk == k]
        turns = [team[k].tool_change * c for (_, kk), c in changes.items() if kk == k]
        m.add(ready[k] + sum(work + turns) <= makespan)
    if fresh:  # agents then differ by what they do or will fail on
        for one, other in itertools.pairwise(range(len(team))):
            if product.interchangeable(team[one], team[other]):
                _first_task_order(m, len(tasks), one, other, x)

    terms = [round(s.cost * scale) * x[key] for key, s in options.items()]
    terms += [round(took.cost * scale) * y for y, _, took in taking.values()]
    terms += [round(team[k].tool_change_cost * scale) * c for (_, k), c in changes.items()]
    m.minimize(sum(terms) + round(product.time_cost * scale) * makespan)

    solver = cp_solver(time_limit, workers, seed)
    greedy = greedy_plan(product) if fresh and hint is None else None
    if greedy is not None:  # a feasible start; a very short time limit returns it
        at = {e.task: e for e in greedy.schedule}
        for i, t in enumerate(tasks):
            e = at[t.id]
            m.add_hint(start[i], e.start)
            m.add_hint(end[i], e.end)
            for k, agent in enumerate(team):
                if (i, k) in x:
                    m.add_hint(x[i, k], agent.id == e.who)
        m.add_hint(makespan, greedy.makespan)
    if hint is not None:  # where each task went and when, in a plan of a relaxed product
        # or the standing plan (its tasks done or under way are not the model's)
        # with such a hint, CP-SAT's neighbourhood search picks among equally good plans by
        # something other than the workers' turns (measured: one product's plan changed
        # with what the process had allocated before); without it the plan is the same
        # every time, and the models solved with a hint are small enough not to need it
        solver.parameters.use_lns = False
        chosen = {(e.task, e.who): e.start for e in hint.schedule}
        for (i, k), var in x.items():
            start_at = chosen.get((tasks[i].id, team[k].id))
            m.add_hint(var, start_at is not None)
            if start_at is not None:
                m.add_hint(s_of[i, k], start_at)
    status = solve_answering_by(solver, m, answer_by)
    if status == cp_model.UNKNOWN and greedy is not None:  # time ran out before CP-SAT had one
        bound = max(0.0, min(greedy.objective, solver.best_objective_bound / scale))
        return dataclasses.replace(greedy, bound=bound if math.isfinite(bound) else 0.0)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        raise SolverError(
            f"{product.source}: CP-SAT found no schedule in {time_limit} s "
            f"({solver.status_name(status)})"
        )
    optimal = status == cp_model.OPTIMAL
    schedule = [
        ScheduledTask(
            tasks[i].id,
            team[k].kind,
            solver.value(s_of[i, k]),
            solver.value(e_of[i, k]),
            entry_agent(product, team[k].id),
        )
        for (i, k) in options
        if solver.boolean_value(x[i, k])
    ]
    expected = solver.objective_value / scale
    if fresh:
        # the changes follow from each robot's sequence: the checker finds them again, and
        # its J is the model's only if the model charged exactly those
        plan = make_plan(product, schedule, optimal=optimal)
    else:
        taken = [key for key, (y, _, _) in taking.items() if solver.boolean_value(y)]
        for i, k, h in taken:  # after a known failure: the human's rest
            _, r_s, took = taking[i, k, h]
            begin = solver.value(r_s)
            who = entry_agent(product, team[h].id)
            schedule.append(ScheduledTask(tasks[i].id, "human", begin, begin + took.duration, who))
        extra = sum(taking[key][2].cost for key in taken)
        plan = _rest_plan(product, st, schedule, options, x, changes, solver, optimal, extra)
        expected += st.cost
    assert math.isclose(plan.objective, expected, rel_tol=1e-6, abs_tol=1e-6), (
        plan.objective,
        expected,
    )
    # The bound is CP-SAT's on the scaled objective; report it in J's units, never above J.
    bound = st.cost + solver.best_objective_bound / scale
    bound = plan.objective if optimal else min(plan.objective, bound)
    return dataclasses.replace(plan, bound=bound if math.isfinite(bound) else 0.0)


def _agent_index(product: Product, a: ActiveTask) -> int:
    return next(k for k, agent in enumerate(product.team) if agent.id == a.who)


def _rest_plan(
    product: Product,
    st: DisassemblyState,
    schedule: list[ScheduledTask],
    options: dict[tuple[int, int], RoleSpec],
    x: dict[tuple[int, int], cp_model.IntVar],
    changes: dict[tuple[int, int], cp_model.IntVar],
    solver: cp_model.CpSolver,
    optimal: bool,
    extra: float = 0.0,
) -> Plan:
    """The plan of the rest of a disassembly: the active tasks from now on, then what the
    model chose (``extra`` the cost of what follows known failures), with J of the whole
    disassembly."""
    team, tasks = product.team, product.tasks
    schedule = schedule + [
        ScheduledTask(a.task, a.role, st.time, st.time + a.left, a.agent) for a in st.active
    ]
    chosen = sum(s.cost for key, s in options.items() if solver.boolean_value(x[key]))
    total = st.cost + chosen + extra
    made = []
    for (i, k), c in changes.items():
        if solver.boolean_value(c):
            at = next(e.start for e in schedule if (e.task, e.who) == (tasks[i].id, team[k].id))
            tool = tasks[i].tool
            assert tool is not None
            made.append(ToolChange(team[k].id, tool, at - team[k].tool_change, at))
            total += team[k].tool_change_cost
    listed = tuple(made) if names_agents(product) else None
    return rest_plan(product, schedule, st.time, total, optimal, listed)


def ancestors_of(product: Product) -> list[set[int]]:
    out: list[set[int]] = []
    for i in range(len(product.tasks)):
        found: set[int] = set()
        todo = list(product.predecessors[i])
        while todo:
            p = todo.pop()
            if p not in found:
                found.add(p)
                todo.extend(product.predecessors[p])
        out.append(found)
    return out


def tool_circuit(
    m: cp_model.CpModel,
    product: Product,
    agent: Agent,
    k: int,
    x: dict[tuple[int, int], cp_model.IntVar],
    s_of: dict[tuple[int, int], cp_model.IntVar],
    e_of: dict[tuple[int, int], cp_model.IntVar],
    ancestors: list[set[int]],
    mounted: str,
    ready: int,
) -> dict[tuple[int, int], cp_model.IntVar]:
    """Robot ``agent``'s sequence (its tasks are the keys ``(i, k)`` of ``x``) as a circuit
    carrying its mounted tool (``mounted`` when it is free, at ``ready``); returns the
    literal of each of its candidate tasks that says "a change of tool comes right before
    it"."""
    tools = {tool: j for j, tool in enumerate(agent.tools)}
    mine = [i for (i, kk) in x if kk == k]
    node = {i: j + 1 for j, i in enumerate(mine)}
    last = len(tools) - 1
    tool_in = {i: m.new_int_var(0, last, f"in_{i}_{agent.id}") for i in mine}
    tool_out = {i: m.new_int_var(0, last, f"out_{i}_{agent.id}") for i in mine}
    change: dict[tuple[int, int], cp_model.IntVar] = {}
    for i in mine:
        need = product.tasks[i].tool
        c = m.new_bool_var(f"chg_{i}_{agent.id}")
        change[i, k] = c
        if need is None:
            m.add(tool_out[i] == tool_in[i])
            m.add(c == 0)
            continue
        m.add(tool_out[i] == tools[need])
        same = m.new_bool_var(f"same_{i}_{agent.id}")
        m.add(tool_in[i] == tools[need]).only_enforce_if(same)
        m.add(tool_in[i] != tools[need]).only_enforce_if(~same)
        # a change exactly when the task is done here and the tool reaching it differs
        m.add_bool_and([x[i, k], ~same]).only_enforce_if(c)
        m.add_bool_or([~x[i, k], same, c])
    arcs: list[tuple[int, int, cp_model.LiteralT]] = []
    idle = m.new_bool_var(f"idle_{agent.id}")
    arcs.append((0, 0, idle))
    for i in mine:
        # the robot's start (node 0) is on the circuit whenever it does a task: a circuit
        # that skipped it would leave the first task's tool unconstrained
        m.add_implication(idle, ~x[i, k])
        arcs.append((node[i], node[i], ~x[i, k]))
        first = m.new_bool_var(f"first_{i}_{agent.id}")
        arcs.append((0, node[i], first))
        m.add(tool_in[i] == tools[mounted]).only_enforce_if(first)
        m.add(s_of[i, k] >= ready + agent.tool_change * change[i, k]).only_enforce_if(first)
        arcs.append((node[i], 0, m.new_bool_var(f"last_{i}_{agent.id}")))
        for j in mine:
            if j == i or j in ancestors[i]:  # j cannot follow a task it precedes
                continue
            after = m.new_bool_var(f"arc_{i}_{j}_{agent.id}")
            arcs.append((node[i], node[j], after))
            m.add(tool_in[j] == tool_out[i]).only_enforce_if(after)
            m.add(s_of[j, k] >= e_of[i, k] + agent.tool_change * change[j, k]).only_enforce_if(
                after
            )
    m.add_circuit(arcs)
    # redundant, for the bound: the robot's work and changes fit in the makespan's horizon
    # (enforced through its last task's end), and every tool other than the mounted one
    # that it uses is changed to at least once
    for tool in tools:
        if tool == mounted:
            continue
        using = [i for i in mine if product.tasks[i].tool == tool]
        for i in using:
            m.add(sum(change[j, k] for j in using) >= x[i, k])
    return change


def _first_task_order(
    m: cp_model.CpModel, n: int, a: int, b: int, x: dict[tuple[int, int], cp_model.IntVar]
) -> None:
    """Of two interchangeable agents ``a`` < ``b``, ``a`` does the task of least index that
    either does (both doing none is allowed)."""
    first = {}
    for k in (a, b):
        first[k] = m.new_int_var(0, n, f"first_task_{k}")
        mine = [n + (i - n) * x[i, kk] for (i, kk) in x if kk == k]
        m.add_min_equality(first[k], mine or [cp_model.LinearExpr.constant(n)])
    m.add(first[a] <= first[b])
