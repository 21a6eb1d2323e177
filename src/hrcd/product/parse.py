"""Reading a product file: the fields checked by the schema's models
(:mod:`hrcd.product.schema`), then the whole file — ids unique, predecessors known, no
cycle, someone for every task, the team's tools — resolved into a :class:`Product`. Every
problem is a :class:`ProductError` of one line naming the file, the task and the field."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import ValidationError

from hrcd.product.model import (
    DEFAULT_LAYOUT,
    DEFAULT_TEAM,
    ROBOT_CANNOT,
    Agent,
    Layout,
    Line,
    Product,
    ProductError,
    Role,
    RoleSpec,
    Task,
)
from hrcd.product.schema import (
    MAX_DURATION,
    MAX_FILE_BYTES,
    MAX_ID_LENGTH,
    _AgentIn,
    _HumanIn,
    _LineIn,
    _ProductIn,
    _RobotIn,
    _TaskIn,
)
from hrcd.product.yaml12 import printable, read_yaml

__all__ = ["load_product", "parse_product"]


def load_product(path: str | Path) -> Product:
    """Read and validate a product file; raise :class:`ProductError` with a one-line message."""
    p = Path(path)
    try:
        data = read_yaml(p, MAX_FILE_BYTES, "a product file")
    except ValueError as exc:
        raise ProductError(str(exc)) from None
    return parse_product(data, source=str(p))


def parse_product(data: object, source: str = "<memory>") -> Product:
    """Validate an already-parsed YAML/JSON document (a mapping) into a :class:`Product`."""
    if not isinstance(data, Mapping):
        kind = "empty" if data is None else type(data).__name__
        raise ProductError(f"{source}: the file must be a mapping with 'name' and 'tasks' ({kind})")
    try:
        raw = _ProductIn.model_validate(data)
    except ValidationError as exc:
        raise _describe(source, data, exc) from None
    except RecursionError:
        raise ProductError(f"{source}: nested too deeply (not a product file)") from None
    return _resolve(raw, source)


def _describe(source: str, data: Mapping[Any, Any], exc: ValidationError) -> ProductError:
    """One line for the first pydantic error: file, task id, field, problem."""
    err = exc.errors()[0]
    loc = list(err["loc"])
    where = ""
    tid: object = None
    aid: object = None
    if len(loc) >= 2 and loc[0] == "tasks" and isinstance(loc[1], int):
        tid = _item_id(data, "tasks", loc[1])
        where = f" task '{printable(tid)}'" if isinstance(tid, str) else f" task #{loc[1] + 1}"
        loc = loc[2:]
    elif len(loc) >= 2 and loc[0] == "team" and isinstance(loc[1], int):
        aid = _item_id(data, "team", loc[1])
        where = f" team '{printable(aid)}'" if isinstance(aid, str) else f" team #{loc[1] + 1}"
        loc = loc[2:]
    elif len(loc) >= 3 and loc[:2] == ["line", "layouts"] and isinstance(loc[2], int):
        line = data.get("line")
        layout = _item_id(line, "layouts", loc[2]) if isinstance(line, Mapping) else None
        where = (
            f" layout '{printable(layout)}'"
            if isinstance(layout, str)
            else f" layout #{loc[2] + 1}"
        )
        loc = loc[3:]
        if len(loc) >= 2 and loc[0] == "team" and isinstance(loc[1], int):
            layouts = line.get("layouts") if isinstance(line, Mapping) else None
            at = err["loc"][2]
            item = layouts[at] if isinstance(layouts, list) and isinstance(at, int) else None
            aid = _item_id(item, "team", loc[1]) if isinstance(item, Mapping) else None
            where += f" team '{printable(aid)}'" if isinstance(aid, str) else f" team #{loc[1] + 1}"
            loc = loc[2:]
    fld = ".".join(str(x) for x in loc)
    msg = str(err["msg"])
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif err["type"] == "missing":
        msg = "required field is missing"
    elif err["type"] == "string_pattern_mismatch":
        msg = (
            f"must be 1 to {MAX_ID_LENGTH} letters, digits, '_', '.', '-', not starting "
            "with '.' or '-'"
        )
    field_part = f" field '{printable(fld)}'" if fld else ""
    return ProductError(
        f"{source}:{where}{field_part}: {printable(msg)}",
        task=tid if isinstance(tid, str) else None,
        agent=aid if isinstance(aid, str) else None,
        field=fld or None,
        problem=printable(msg),
    )


def _item_id(data: Mapping[Any, Any], key: str, k: int) -> object:
    items = data.get(key)
    if isinstance(items, list) and k < len(items) and isinstance(items[k], Mapping):
        return items[k].get("id")
    return None


def _fail(source: str, task: str | None, fld: str | None, msg: str) -> ProductError:
    where = f" task '{task}'" if task else ""
    field_part = f" field '{fld}'" if fld else ""
    return ProductError(f"{source}:{where}{field_part}: {msg}", task=task, field=fld, problem=msg)


def _role_spec(t: _TaskIn, role: Role, src: str) -> RoleSpec | None:
    return _spec(t, role, t.human if role == "human" else t.robot, src, role)


def _spec(
    t: _TaskIn, role: Role, given: _HumanIn | _RobotIn | None, src: str, where: str
) -> RoleSpec | None:
    """A task's spec for one kind (``where`` names the field: ``robot``, ``by.arm_b``)."""
    default_duration = max(1, t.screws)
    if isinstance(given, _HumanIn):
        cost = given.cost if given.cost is not None else given.beta * t.base_cost
        return RoleSpec(
            cost=cost,
            duration=given.duration or default_duration,
            multiplier=given.beta,
            verify=given.verify,
            verify_cost=given.verify_cost,
        )
    r = given
    if r is None or r.alpha >= ROBOT_CANNOT:
        if r is not None and r.fail_prob > 0:
            raise _fail(src, t.id, f"{where}.fail_prob", "set for a task the robot cannot do")
        return None
    if r.fail_prob > 0 and t.human is None:
        raise _fail(
            src, t.id, f"{where}.fail_prob", "robot failures are referred to the human, who is null"
        )
    cost = r.cost if r.cost is not None else r.alpha * t.base_cost
    return RoleSpec(
        cost=cost,
        duration=r.duration or default_duration,
        multiplier=r.alpha,
        fail_prob=r.fail_prob,
    )


def _team(items: list[_AgentIn], src: str, layout: str | None = None) -> tuple[Agent, ...]:
    """A team as the file lists it (the top-level ``team`` or a layout's)."""
    out: list[Agent] = []
    for a in items:

        def bad(fld: str, msg: str, aid: str = a.id) -> ProductError:
            return _agent_fail(src, aid, fld, msg, layout)

        if any(b.id == a.id for b in out):
            raise bad("id", "duplicate agent id")
        robot_only: dict[str, object] = {"tools": a.tools, "start_tool": a.start_tool}
        robot_only |= {"tool_change": a.tool_change, "tool_change_cost": a.tool_change_cost}
        if a.kind == "human":
            given = next((k for k, v in robot_only.items() if v is not None), None)
            if given is not None:
                raise bad(given, "only robots have tools")
            out.append(Agent(a.id, "human"))
            continue
        tools = tuple(a.tools or ())
        if len(set(tools)) != len(tools):
            raise bad("tools", "lists a tool twice")
        start = a.start_tool if a.start_tool is not None else (tools[0] if tools else None)
        if start is not None and start not in tools:
            raise bad("start_tool", f"'{start}' is not one of its tools")
        out.append(
            Agent(a.id, "robot", tools, start, a.tool_change or 0, a.tool_change_cost or 0.0)
        )
    return tuple(out)


def _agent_fail(
    src: str, agent: str, fld: str, msg: str, layout: str | None = None
) -> ProductError:
    where = f"layout '{layout}' team" if layout is not None else "team"
    return ProductError(
        f"{src}: {where} '{agent}' field '{fld}': {msg}", agent=agent, field=fld, problem=msg
    )


def _line_fail(src: str, fld: str, msg: str) -> ProductError:
    return ProductError(f"{src}: field 'line.{fld}': {msg}", field=f"line.{fld}", problem=msg)


def _line(raw: _ProductIn, n_tasks: int, src: str) -> tuple[Line | None, tuple[Agent, ...]]:
    """The line (None without one) and the product's team: the file's, or every agent of
    every layout (an id in several layouts is one agent, always of one kind)."""
    if raw.line is None:
        return None, _team(raw.team, src) if raw.team is not None else DEFAULT_TEAM
    given: _LineIn = raw.line
    if given.cycle_time is None and given.stations is None:
        raise _line_fail(src, "cycle_time", "give cycle_time, stations or both")
    if given.layouts is not None and raw.team is not None:
        raise _line_fail(src, "layouts", "a top-level team and layouts: give one or the other")
    stations = given.stations if given.stations is not None else n_tasks
    if given.layouts is None:
        team = _team(raw.team, src) if raw.team is not None else DEFAULT_TEAM
        layouts: tuple[Layout, ...] = (Layout(DEFAULT_LAYOUT, team),)
    else:
        made: list[Layout] = []
        for raw_layout in given.layouts:
            lid = raw_layout.id
            if any(other.id == lid for other in made):
                raise _line_fail(src, "layouts", f"duplicate layout id '{lid}'")
            team = _team(raw_layout.team, src, lid)
            made.append(Layout(lid, team, raw_layout.cost, raw_layout.limit))
        layouts = tuple(made)
    union: dict[str, Agent] = {}
    for lay in layouts:
        for a in lay.team:
            seen = union.setdefault(a.id, a)
            if seen.kind != a.kind:
                raise _agent_fail(src, a.id, "kind", f"is a {seen.kind} in another layout", lay.id)
    line = Line(given.cycle_time, stations, given.station_cost, layouts, given.layouts is not None)
    return line, tuple(union.values())


def _per_agent(
    t: _TaskIn, team: tuple[Agent, ...], src: str
) -> tuple[tuple[str, RoleSpec | None], ...]:
    """A task's ``by``: each agent's spec, the kind's merged key by key with the override."""
    out: list[tuple[str, RoleSpec | None]] = []
    kinds = {a.id: a for a in team}
    for who, override in t.by.items():
        where = f"by.{printable(who)}"
        agent = kinds.get(who)
        if agent is None:
            raise _fail(src, t.id, where, "not an agent of the team")
        base = t.human if agent.kind == "human" else t.robot
        if base is None:
            raise _fail(src, t.id, where, f"the {agent.kind} spec is null: by cannot enable it")
        if override is None:
            out.append((who, None))
            continue
        model = _HumanIn if agent.kind == "human" else _RobotIn
        merged = base.model_dump(exclude_unset=True) | override
        try:
            given = model.model_validate(merged)
        except ValidationError as exc:
            err = exc.errors()[0]
            fld = ".".join(str(x) for x in err["loc"])
            msg = "unknown key" if err["type"] == "extra_forbidden" else str(err["msg"])
            raise _fail(src, t.id, f"{where}.{fld}" if fld else where, printable(msg)) from None
        out.append((who, _spec(t, agent.kind, given, src, where)))
    return tuple(out)


def _check_team(product: Product, src: str, team: tuple[Agent, ...]) -> None:
    """What only the whole team can say: a tool some robot has, someone for every task, a
    human for every task a robot may fail on."""
    all_tools = {x for a in team for x in a.tools}
    for t in product.tasks:
        if t.tool is not None and t.tool not in all_tools:
            raise _fail(src, t.id, "tool", f"'{t.tool}' is the tool of no robot of the team")
        able = [a for a in team if product.spec_of(t, a) is not None]
        if not able:
            raise _fail(src, t.id, "human", "nobody of the team can do this task")
        _check_takeover(product, t, able, src)


def _check_takeover(product: Product, t: Task, able: list[Agent], src: str) -> None:
    fails = any(
        a.kind == "robot" and (spec := product.spec_of(t, a)) is not None and spec.fail_prob > 0
        for a in able
    )
    if fails and not any(a.kind == "human" for a in able):
        raise _fail(
            src, t.id, "robot.fail_prob", "robot failures go to a human; no human can do it"
        )


def _check_line(product: Product, line: Line, src: str) -> None:
    """The team's checks, line-wide: some agent of some layout for every task, its tool on
    some robot of some layout, a human beside every robot that may fail on it (in that
    robot's layout), and, with a cycle time, some agent who can do it within the cycle."""
    all_tools = {x for lay in line.layouts for a in lay.team for x in a.tools}
    for t in product.tasks:
        if t.tool is not None and t.tool not in all_tools:
            raise _fail(src, t.id, "tool", f"'{t.tool}' is the tool of no robot of any layout")
        specs = [
            spec
            for lay in line.layouts
            for a in lay.team
            if (spec := product.spec_of(t, a)) is not None
        ]
        if not specs:
            raise _fail(src, t.id, "human", "no agent of any layout can do this task")
        for lay in line.layouts:
            able = [a for a in lay.team if product.spec_of(t, a) is not None]
            _check_takeover(product, t, able, src)
        c = line.cycle_time
        if c is not None and min(s.duration for s in specs) > c:
            raise _fail(
                src, t.id, "duration", f"takes longer than the cycle time {c} for every agent"
            )


def _resolve(raw: _ProductIn, src: str) -> Product:
    ids = [t.id for t in raw.tasks]
    seen: set[str] = set()
    for tid in ids:
        if tid in seen:
            raise _fail(src, tid, "id", "duplicate task id")
        seen.add(tid)

    with_level = [t.id for t in raw.tasks if t.level is not None]
    with_after = [t.id for t in raw.tasks if t.after is not None]
    if raw.priority_matrix is not None:
        if with_level or with_after:
            tid = (with_level + with_after)[0]
            fld = "level" if with_level else "after"
            raise _fail(src, tid, fld, "M_p is given; use either M_p or level/after, not both")
        preds = _matrix_preds(raw.priority_matrix, ids, src)
        mode: Literal["layered", "dag"] = "dag"
    elif with_level and with_after:
        raise _fail(src, with_after[0], "after", "mixes modes: other tasks use 'level'")
    elif with_level:
        if len(with_level) != len(ids):
            missing = next(t.id for t in raw.tasks if t.level is None)
            raise _fail(src, missing, "level", "missing (layered mode: every task needs a level)")
        mode = "layered"
        preds = {}
    else:
        mode = "dag"
        known = set(ids)
        preds = {}
        for t in raw.tasks:
            after = list(t.after or [])
            for p in after:
                if p not in known:
                    raise _fail(src, t.id, "after", f"unknown predecessor '{p}'")
                if p == t.id:
                    raise _fail(src, t.id, "after", "a task cannot come after itself")
            if len(set(after)) != len(after):
                raise _fail(src, t.id, "after", "lists a predecessor twice")
            preds[t.id] = after

    specs = {t.id: (_role_spec(t, "human", src), _role_spec(t, "robot", src)) for t in raw.tasks}
    line, team = _line(raw, len(ids), src)
    if line is None:
        _check_durations(raw, src)
    if team == DEFAULT_TEAM:
        for tid, (h, r) in specs.items():
            if h is None and r is None:
                raise _fail(
                    src, tid, "human", "nobody can do this task (human null, robot null/α=99)"
                )
    per_agent = {t.id: _per_agent(t, team, src) for t in raw.tasks}

    if mode == "layered":
        ranks = sorted({t.level for t in raw.tasks if t.level is not None})
        rank = {lv: k for k, lv in enumerate(ranks)}
        layer = {t.id: rank[t.level] for t in raw.tasks if t.level is not None}
        by_layer: dict[int, list[str]] = {}
        for tid in ids:
            by_layer.setdefault(layer[tid], []).append(tid)
        preds = {tid: by_layer.get(layer[tid] - 1, []) for tid in ids}
    else:
        layer = _longest_path_layers(ids, preds, src)

    tasks = tuple(
        Task(
            id=t.id,
            name=t.name or t.id,
            base_cost=t.base_cost,
            screws=t.screws,
            level=layer[t.id],
            after=tuple(preds[t.id]),
            human=specs[t.id][0],
            robot=specs[t.id][1],
            tool=t.tool,
            zone=t.zone,
            by=per_agent[t.id],
        )
        for t in raw.tasks
    )
    product = Product(
        name=raw.name,
        description=raw.description,
        time_cost=raw.time_cost,
        step_seconds=raw.step_seconds,
        tasks=tasks,
        mode=mode,
        source=src,
        team=team,
        line=line,
    )
    if line is None:
        _check_team(product, src, product.team)
    else:
        _check_line(product, line, src)
    return product


def _check_durations(raw: _ProductIn, src: str) -> None:
    """Outside a line a duration is at most :data:`MAX_DURATION` (the schema allows a
    line's longer ones)."""
    for t in raw.tasks:
        given: list[tuple[str, object]] = [
            (f"{kind}.duration", spec.duration)
            for kind, spec in (("human", t.human), ("robot", t.robot))
            if spec is not None
        ]
        given += [
            (f"by.{printable(who)}.duration", o.get("duration"))
            for who, o in t.by.items()
            if o is not None
        ]
        for fld, value in given:
            if isinstance(value, (int, float)) and value > MAX_DURATION:
                msg = f"Input should be less than or equal to {MAX_DURATION}"
                raise _fail(src, t.id, fld, msg)


def _matrix_preds(m: Sequence[Sequence[int]], ids: list[str], src: str) -> dict[str, list[str]]:
    n = len(ids)
    if len(m) != n:
        raise _fail(src, None, "M_p", f"must be {n}×{n} (one row per task), has {len(m)} rows")
    preds: dict[str, list[str]] = {tid: [] for tid in ids}
    for i, row in enumerate(m):
        if len(row) != n:
            raise _fail(src, ids[i], "M_p", f"row {i + 1} has {len(row)} entries, expected {n}")
        for j, v in enumerate(row):
            if v not in (0, 1):
                raise _fail(src, ids[i], "M_p", f"entry [{i + 1}][{j + 1}] must be 0 or 1")
            if v == 1:
                if i == j:
                    raise _fail(src, ids[i], "M_p", "a task cannot precede itself")
                preds[ids[j]].append(ids[i])
    return preds


def _longest_path_layers(
    ids: list[str], preds: Mapping[str, Iterable[str]], src: str
) -> dict[str, int]:
    """Longest-path layer of each task; a cycle is reported with its members in order."""
    layer: dict[str, int] = {}
    state: dict[str, int] = {}  # 1 = on the DFS stack, 2 = finished
    for root in ids:
        if root in state:
            continue
        stack: list[tuple[str, list[str]]] = [(root, list(preds[root]))]
        state[root] = 1
        path = [root]
        while stack:
            node, todo = stack[-1]
            if todo:
                p = todo.pop()
                if state.get(p) == 1:
                    cycle = [*path[path.index(p) :], p]
                    raise _fail(
                        src, p, "after", "precedence cycle: " + " -> ".join(reversed(cycle))
                    )
                if p not in state:
                    state[p] = 1
                    path.append(p)
                    stack.append((p, list(preds[p])))
                continue
            stack.pop()
            path.pop()
            state[node] = 2
            layer[node] = 1 + max((layer[p] for p in preds[node]), default=-1)
    return layer
