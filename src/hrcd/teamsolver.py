"""The exact optimum of a team product: several humans and robots, end-effectors and tool
changes, zones (README, "Teams").

The model extends the pair's flexible-job-shop model (:mod:`hrcd.solver`): one optional
interval per (task, agent that can do it), each with its own start and end tied to the
task's when present; NoOverlap per agent and per zone.

Tool changes are sequence-dependent setups, so each robot that can change tools carries a
circuit over its candidate tasks (OR-Tools' ``AddCircuit``, node 0 the robot's start): an
arc i → j says j is the robot's next task after i, a self-loop that the robot does not do
the task. The mounted tool travels along the circuit as an integer per node: a task with a
tool mounts it, a task without one leaves the tool as it found it (which is why a plain
transition-time matrix between tasks would not be exact: the change before a task depends
on the last task *with* a tool, not on the last task). A task needs a change exactly when
the tool that reaches it differs from its own; on its incoming arc it then starts no
earlier than ``tool_change`` steps after the previous task's end (time 0 for the first),
and the change's cost enters J. This is exact for every sequence and needs no big-M over
all pairs, only the circuit's arcs.

    minimise   sum cost[i, a] x[i, a] + sum change_cost[a] c[i, a] + w * makespan

Identical agents (the same kind, tools and change times, and no task naming either in its
``by``) are interchangeable: of two such agents the first does the task of least index
among those the two do, so that a solution and its relabelling are not both searched.

A layered product whose robots change no tools at a cost splits into one team problem per
level, as the pair's does (levels are separated in time and nothing carries across a
boundary); with tool changes the mounted tools carry from one level into the next, and the
joint model plans it. Plans are checked by :func:`hrcd.schedule.make_team_plan`, which
knows nothing of this model.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import replace

from ortools.sat.python import cp_model

from hrcd.cpsat import cp_solver, integer_scale
from hrcd.midstate import ActiveTask, DisassemblyState, takeover
from hrcd.product import Product, RoleSpec
from hrcd.schedule import Plan, ScheduledTask, ToolChange, make_team_plan, rest_plan

__all__ = ["TeamSolverError", "solve_team", "solve_team_knowing_failures"]


class TeamSolverError(RuntimeError):
    """CP-SAT found no schedule within its time limit."""


def solve_team(
    product: Product,
    time_limit: float | None = None,
    *,
    workers: int = 8,
    seed: int = 0,
    method: str = "auto",
    state: DisassemblyState | None = None,
) -> Plan:
    """The optimal plan of a team product (or, with ``time_limit``, the best found and its
    bound). ``method``: ``joint`` the model above, ``levels`` the decomposition of a layered
    product without costly tool changes, ``auto`` the decomposition where it is exact.

    With ``state`` the plan is the optimal rest of a disassembly under way (no further
    failures): the active tasks stay on their agents from ``state.time`` on, a faulty task
    goes to one of the humans by the takeover rule with that human's spec, each robot
    starts from the tool the state says is mounted, and J is that of the whole disassembly
    (:mod:`hrcd.midstate`). The joint model plans it."""
    if state is not None:
        if method == "levels":
            raise ValueError("the levels decomposition plans a whole product, not its rest")
        return _joint(product, time_limit, workers, seed, state=state)
    splits = product.mode == "layered" and not any(a.changes_tools for a in product.team)
    if method == "levels" and not splits:
        raise ValueError("the levels decomposition needs a layered product without tool changes")
    if method == "levels" or (method == "auto" and splits and product.n_levels > 1):
        return _by_levels(product, time_limit, workers, seed)
    if method == "auto" and product.mode == "layered" and product.n_levels > 1:
        return _joint_with_relaxation(product, time_limit, workers, seed)
    return _joint(product, time_limit, workers, seed)


def solve_team_knowing_failures(
    product: Product,
    fails: Mapping[tuple[str, str], int],
    time_limit: float | None = None,
    *,
    workers: int = 1,
    seed: int = 0,
) -> Plan:
    """The optimum of a team product when each robot attempt's outcome is known in advance
    (the clairvoyant bound of a failure draw): robot ``r``'s attempt on task ``t`` fails on
    unit ``fails[t, r]`` (not listed, or ``>= units``: it succeeds), is charged its share
    and is followed by the takeover of one human of the team, the model choosing which. In
    the schedule a failed task appears twice: the robot's attempt, then the human's rest."""
    return _joint(product, time_limit, workers, seed, fails=fails)


def _joint_with_relaxation(
    product: Product, time_limit: float | None, workers: int, seed: int
) -> Plan:
    """A layered product with costly tool changes: the same product with free changes
    splits by levels and solves in moments, and its J* is a lower bound (free changes only
    remove constraints and costs); its plan is the joint model's first hint. The plan is
    proven optimal once the joint model's J meets either bound."""
    free = tuple(replace(a, tool_change=0, tool_change_cost=0.0) for a in product.team)
    relaxed = _by_levels(replace(product, team=free), None, workers, seed)
    plan = _joint(product, time_limit, workers, seed, hint=relaxed)
    floor = relaxed.objective if relaxed.optimal else (relaxed.bound or 0.0)
    bound = max(plan.bound or 0.0, floor)
    proven = plan.optimal or math.isclose(plan.objective, bound, rel_tol=1e-9, abs_tol=1e-9)
    return replace(plan, bound=min(bound, plan.objective), optimal=proven)


def _by_levels(product: Product, time_limit: float | None, workers: int, seed: int) -> Plan:
    schedule: list[ScheduledTask] = []
    offset, optimal, bound = 0, True, 0.0
    share = None if time_limit is None else time_limit / product.n_levels
    for level in product.levels:
        tasks = tuple(replace(product.tasks[i], after=(), level=0) for i in level)
        part = _joint(replace(product, tasks=tasks), share, workers, seed)
        schedule += [replace(e, start=e.start + offset, end=e.end + offset) for e in part.schedule]
        offset += part.makespan
        optimal = optimal and part.optimal
        bound += part.bound if part.bound is not None else part.objective
    plan = make_team_plan(product, schedule, optimal=optimal)
    return replace(plan, bound=plan.objective if optimal else min(bound, plan.objective))


def _joint(
    product: Product,
    time_limit: float | None,
    workers: int,
    seed: int,
    hint: Plan | None = None,
    state: DisassemblyState | None = None,
    fails: Mapping[tuple[str, str], int] | None = None,
) -> Plan:
    tasks, team = product.tasks, product.team
    st = state or DisassemblyState()
    t0 = st.time
    active = {a.task: a for a in st.active}
    faulty = {f.task: f.screws_left for f in st.faulty}
    planned = [i for i, t in enumerate(tasks) if t.id not in active and t.id not in st.done]
    options: dict[tuple[int, int], RoleSpec] = {}
    # a robot's known failure on a task: the human (of those who can) who completes it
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
            if agent.kind == "robot" and f < t.units:  # a known failure: a human completes it
                u = t.units
                options[i, k] = RoleSpec(
                    spec.cost * (f + 1) / u, max(1, -(-(f + 1) * spec.duration // u)), 1
                )
                rests[i, k] = {
                    h: takeover(product, t.id, u - f, hs)
                    for h, human in enumerate(team)
                    if human.kind == "human" and (hs := product.spec_of(t, human)) is not None
                }
                continue
            options[i, k] = spec
    scale = integer_scale(
        [s.cost for s in options.values()]
        + [r.cost for rest in rests.values() for r in rest.values()]
        + [a.tool_change_cost for a in team]
        + [product.time_cost]
    )
    changing = [k for k, a in enumerate(team) if a.changes_tools]
    # when each agent is free, and what each robot has mounted then
    ready = [t0] * len(team)
    for a in st.active:
        ready[_agent_index(product, a)] = t0 + a.left
    mounted = dict(st.tools)
    longest = {key: s.duration for key, s in options.items()}
    for key, rest in rests.items():
        longest[key] += max(r.duration for r in rest.values())
    horizon = max(ready) + sum(max(d for (j, _), d in longest.items() if j == i) for i in planned)
    horizon += sum(team[k].tool_change * len(planned) for k in changing)

    m = cp_model.CpModel()
    start = {i: m.new_int_var(t0, horizon, f"s_{tasks[i].id}") for i in planned}
    end = {i: m.new_int_var(t0, horizon, f"e_{tasks[i].id}") for i in planned}
    makespan = m.new_int_var(max(ready), horizon, "makespan")
    x: dict[tuple[int, int], cp_model.IntVar] = {}
    s_of: dict[tuple[int, int], cp_model.IntVar] = {}
    e_of: dict[tuple[int, int], cp_model.IntVar] = {}
    intervals: dict[tuple[int, int], cp_model.IntervalVar] = {}
    for (i, k), spec in options.items():
        name = f"{tasks[i].id}_{team[k].id}"
        x[i, k] = m.new_bool_var(f"x_{name}")
        s_of[i, k] = m.new_int_var(ready[k], horizon, f"s_{name}")
        e_of[i, k] = m.new_int_var(ready[k], horizon, f"e_{name}")
        intervals[i, k] = m.new_optional_interval_var(
            s_of[i, k], spec.duration, e_of[i, k], x[i, k], f"iv_{name}"
        )
        m.add(start[i] == s_of[i, k]).only_enforce_if(x[i, k])
        if (i, k) not in rests:
            m.add(end[i] == e_of[i, k]).only_enforce_if(x[i, k])
    y: dict[tuple[int, int, int], cp_model.IntVar] = {}
    rest_s: dict[tuple[int, int, int], cp_model.IntVar] = {}
    rest_iv: dict[tuple[int, int, int], cp_model.IntervalVar] = {}
    for (i, k), rest in rests.items():
        for h, spec in rest.items():
            trio = (i, k, h)
            name = f"{tasks[i].id}_{team[k].id}_{team[h].id}"
            y[trio] = m.new_bool_var(f"y_{name}")
            rest_s[trio] = m.new_int_var(t0, horizon, f"rs_{name}")
            rest_e = m.new_int_var(t0, horizon, f"re_{name}")
            rest_iv[trio] = m.new_optional_interval_var(
                rest_s[trio], spec.duration, rest_e, y[trio], f"rest_{name}"
            )
            m.add(rest_s[trio] >= e_of[i, k]).only_enforce_if(y[trio])
            m.add(end[i] == rest_e).only_enforce_if(y[trio])
        m.add(sum(y[i, k, h] for h in rest) == x[i, k])
    running: dict[int, cp_model.IntervalVar] = {}  # the active tasks, where they are
    for a in st.active:
        running[product.index[a.task]] = m.new_fixed_size_interval_var(t0, a.left, f"run_{a.task}")
    for i in planned:
        m.add_exactly_one(x[i, k] for k in range(len(team)) if (i, k) in x)
        m.add(end[i] <= makespan)
        for p in product.predecessors[i]:
            if p in end:
                m.add(end[p] <= start[i])
            elif tasks[p].id in active:
                m.add(start[i] >= t0 + active[tasks[p].id].left)
    for k in range(len(team)):
        mine = [iv for (i, kk), iv in intervals.items() if kk == k]
        mine += [iv for (_, _, h), iv in rest_iv.items() if h == k]
        mine += [running[product.index[a.task]] for a in st.active if _agent_index(product, a) == k]
        m.add_no_overlap(mine)
        # redundant, for the bound: an agent's work fits in the makespan
        work = sum(s.duration * x[i, kk] for (i, kk), s in options.items() if kk == k)
        rest_work = sum(rests[i, r][h].duration * v for (i, r, h), v in y.items() if h == k)
        m.add(ready[k] + work + rest_work <= makespan)
    zones: dict[str, list[int]] = {}
    for i, t in enumerate(tasks):
        if t.zone is not None:
            zones.setdefault(t.zone, []).append(i)
    for members in zones.values():
        ivs = [iv for (i, _), iv in intervals.items() if i in members]
        ivs += [iv for (i, _, _), iv in rest_iv.items() if i in members]
        ivs += [iv for i, iv in running.items() if i in members]
        m.add_no_overlap(ivs)
    changes: dict[tuple[int, int], cp_model.IntVar] = {}
    ancestors = _ancestors(product)
    for k in changing:
        tool = mounted.get(team[k].id, team[k].start_tool)
        assert tool is not None
        changes |= _tool_circuit(m, product, k, x, s_of, e_of, ancestors, tool, ready[k])
        work = sum(s.duration * x[i, kk] for (i, kk), s in options.items() if kk == k)
        turns = sum(team[k].tool_change * c for (_, kk), c in changes.items() if kk == k)
        m.add(ready[k] + work + turns <= makespan)
    if state is None and not fails:  # agents then differ by what they do or will fail on
        for one, other in itertools.pairwise(range(len(team))):
            if product.interchangeable(team[one], team[other]):
                _first_task_order(m, len(tasks), one, other, x)

    terms = [round(s.cost * scale) * x[key] for key, s in options.items()]
    terms += [round(team[k].tool_change_cost * scale) * c for (_, k), c in changes.items()]
    terms += [round(rests[i, k][h].cost * scale) * v for (i, k, h), v in y.items()]
    m.minimize(sum(terms) + round(product.time_cost * scale) * makespan)

    solver = cp_solver(time_limit, workers, seed)
    if hint is not None:  # where each task went and when, in a plan of a relaxed product
        # with a hint, CP-SAT's neighbourhood search picks among equally good plans by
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
    status = solver.solve(m)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        raise TeamSolverError(
            f"{product.source}: CP-SAT found no team schedule in {time_limit} s "
            f"({solver.status_name(status)})"
        )
    schedule = [
        ScheduledTask(
            tasks[i].id,
            team[k].kind,
            solver.value(s_of[i, k]),
            solver.value(e_of[i, k]),
            team[k].id,
        )
        for (i, k) in options
        if solver.boolean_value(x[i, k])
    ]
    optimal = status == cp_model.OPTIMAL
    expected = solver.objective_value / scale
    if state is None and not fails:
        # the changes follow from each robot's sequence: the checker finds them again, and
        # its J is the model's only if the model charged exactly those
        plan = make_team_plan(product, schedule, optimal=optimal)
    else:
        taken = [key for key, v in y.items() if solver.boolean_value(v)]
        for i, k, h in taken:  # after a known failure: the human's rest
            at = solver.value(rest_s[i, k, h])
            took = rests[i, k][h].duration
            schedule.append(ScheduledTask(tasks[i].id, "human", at, at + took, team[h].id))
        extra = sum(rests[i, k][h].cost for i, k, h in taken)
        plan = _rest_plan(product, st, schedule, options, x, changes, solver, optimal, extra)
        expected += st.cost
    assert math.isclose(plan.objective, expected, rel_tol=1e-6, abs_tol=1e-6), (
        plan.objective,
        expected,
    )
    bound = st.cost + solver.best_objective_bound / scale
    return replace(plan, bound=plan.objective if optimal else min(bound, plan.objective))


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
        ScheduledTask(a.task, a.role, st.time, st.time + a.left, a.who) for a in st.active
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
    return rest_plan(product, schedule, st.time, total, optimal, tuple(made))


def _ancestors(product: Product) -> list[set[int]]:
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


def _tool_circuit(
    m: cp_model.CpModel,
    product: Product,
    k: int,
    x: dict[tuple[int, int], cp_model.IntVar],
    s_of: dict[tuple[int, int], cp_model.IntVar],
    e_of: dict[tuple[int, int], cp_model.IntVar],
    ancestors: list[set[int]],
    mounted: str,
    ready: int,
) -> dict[tuple[int, int], cp_model.IntVar]:
    """Robot ``k``'s sequence as a circuit carrying its mounted tool (``mounted`` when it
    is free, at ``ready``); returns the literal of each of its candidate tasks that says "a
    change of tool comes right before it"."""
    agent = product.team[k]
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
