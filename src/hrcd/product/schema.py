"""Product files: the YAML schema (README, "Product files") and its validation into the
resolved model (:mod:`hrcd.product.model`).

A product file describes the disassembly tasks of one battery product, their precedence
(layered ``level``, DAG ``after`` or the paper's priority matrix ``M_p``) and what each task
costs and takes for the human operator and for the robot. :func:`load_product` reads and
checks a file and returns a :class:`Product`; every problem raises :class:`ProductError`
with one line that names the file, the task and the field.

Costs follow the paper's Table 5: ``cost = multiplier * base_cost`` where the multiplier is
β (human, 1..5) or α (robot, 1..99; 99 means the robot cannot do the task), unless an explicit
``cost`` is given.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from hrcd.product.model import (
    DEFAULT_TEAM,
    ROBOT_CANNOT,
    Agent,
    Product,
    ProductError,
    Role,
    RoleSpec,
    Task,
)
from hrcd.product.yaml12 import printable, read_yaml

__all__ = [
    "MAX_DURATION",
    "MAX_FILE_BYTES",
    "MAX_TASKS",
    "MAX_TEAM",
    "json_schema",
    "load_product",
    "parse_product",
]

# ----------------------------------------------------------------------------- limits
# Every number is finite and bounded so that each later stage stays bounded too: CP-SAT
# scales costs to integers (by up to 10^6) and sums them with time_cost × makespan in 64 bits,
# the env's arrays grow with tasks, screws and durations, rendering with the grid.
MAX_FILE_BYTES = 8 * 1024 * 1024
"""A product file larger than this is refused before it is parsed."""
MAX_TASKS = 1000
MAX_BASE_COST = 1e5
MAX_COST = 1e7
"""An explicit ``cost``, and any multiplier × base_cost."""
MAX_DURATION = 1000
"""Time steps of one task for one role."""
MAX_SCREWS = 100
MAX_TIME_COST = 1e5
MIN_STEP_SECONDS, MAX_STEP_SECONDS = 1e-3, 1e5
MAX_ID_LENGTH, MAX_NAME_LENGTH = 64, 200
MAX_TEAM = 16
"""Agents in one team: the solver's model has one optional interval per (task, agent)."""
MAX_TOOLS = 16
"""End-effectors of one robot."""
ID_PATTERN = rf"^[A-Za-z0-9_][A-Za-z0-9_.-]{{0,{MAX_ID_LENGTH - 1}}}$"
"""Letters, digits, '_', '.', '-', not starting with '.' or '-' (so never an option or a path
like '..'): task, agent, tool and zone ids."""


# --------------------------------------------------------------------------- raw schema
def _whole(value: object) -> object:
    # JSON Schema's "integer" (and so an editor checking a file against the schema) counts
    # 2.0 as an integer; so does hrcd. True, "2" and 2.5 stay refused.
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


WHOLE = BeforeValidator(_whole)


class _Strict(BaseModel):
    # strict: no bool for a number, no "1" for 1; floats must be finite. The docstrings under
    # the fields are the descriptions of the JSON Schema (hrcd schema).
    model_config = ConfigDict(
        extra="forbid", strict=True, allow_inf_nan=False, use_attribute_docstrings=True
    )


class _HumanIn(_Strict):
    """What the task costs and takes when a human operator does it (null: no human can)."""

    model_config = ConfigDict(title="Human")
    beta: float = Field(1.0, ge=1.0, le=5.0)
    """β: the human's cost is β × base_cost (paper's Table 5: 1 easy .. 5 hard)."""
    cost: float | None = Field(None, ge=0.0, le=MAX_COST)
    """An explicit cost instead of β × base_cost."""
    duration: Annotated[int, Field(ge=1, le=MAX_DURATION), WHOLE] | None = None
    """Time steps; default: the task's screws (at least 1)."""
    verify: Annotated[int, Field(ge=0, le=MAX_DURATION), WHOLE] = 0
    """Extra steps to verify a task the robot failed on before the human completes it."""
    verify_cost: float = Field(0.0, ge=0.0, le=MAX_COST)
    """The extra cost of that verification."""


class _RobotIn(_Strict):
    """What the task costs and takes when a robot does it (null: no robot can)."""

    model_config = ConfigDict(title="Robot")
    alpha: float = Field(1.0, ge=1.0, le=ROBOT_CANNOT)
    """α: the robot's cost is α × base_cost; 99 means the robot cannot do the task."""
    cost: float | None = Field(None, ge=0.0, le=MAX_COST)
    """An explicit cost instead of α × base_cost."""
    duration: Annotated[int, Field(ge=1, le=MAX_DURATION), WHOLE] | None = None
    """Time steps; default: the task's screws (at least 1)."""
    fail_prob: float = Field(0.0, ge=0.0, lt=1.0)
    """The chance that one screw (or the whole attempt of a task without screws) fails; a
    failed task goes to a human."""


class _TaskIn(_Strict):
    """One disassembly task."""

    model_config = ConfigDict(title="Task")
    id: str = Field(pattern=ID_PATTERN)
    """Unique id: letters, digits, '_', '.', '-'."""
    name: str | None = Field(None, max_length=MAX_NAME_LENGTH)
    """What the operator reads; default: the id."""
    level: Annotated[int, Field(ge=-(10**9), le=10**9), WHOLE] | None = None
    """Layered mode: every task of a level comes after every task of the level below it."""
    after: list[str] | None = None
    """DAG mode: the ids of the tasks that must be finished first."""
    base_cost: float = Field(ge=0.0, le=MAX_BASE_COST)
    """The cost the multipliers β and α scale."""
    screws: Annotated[int, Field(ge=0, le=MAX_SCREWS), WHOLE] = 0
    """Screws to remove; the default duration for both roles."""
    human: _HumanIn | None = Field(default_factory=_HumanIn)
    robot: _RobotIn | None = Field(default_factory=_RobotIn)
    tool: str | None = Field(None, pattern=ID_PATTERN)
    """The end-effector a robot must have mounted to do this task (a team's robots)."""
    zone: str | None = Field(None, pattern=ID_PATTERN)
    """Tasks of one zone never run at the same time, whoever does them."""
    by: dict[str, dict[str, Any] | None] = Field(default_factory=dict, max_length=MAX_TEAM)
    """Per team member: the fields of its kind's spec (human or robot) that differ for this
    agent, or null where this agent cannot do the task."""


class _AgentIn(_Strict):
    """One member of the team."""

    model_config = ConfigDict(title="Agent")
    id: str = Field(pattern=ID_PATTERN)
    """Unique id of the agent, used by the tasks' 'by'."""
    kind: Literal["human", "robot"]
    """A human takes a task's 'human' spec, a robot its 'robot' spec."""
    tools: list[Annotated[str, Field(pattern=ID_PATTERN)]] | None = Field(
        None, max_length=MAX_TOOLS
    )
    """Robots: the end-effectors it can mount."""
    start_tool: str | None = Field(None, pattern=ID_PATTERN)
    """Robots: the end-effector mounted at the start; default: the first of 'tools'."""
    tool_change: Annotated[int, Field(ge=0, le=MAX_DURATION), WHOLE] | None = None
    """Robots: time steps one change of end-effector takes."""
    tool_change_cost: float | None = Field(None, ge=0.0, le=MAX_COST)
    """Robots: the cost of one change of end-effector."""


class _ProductIn(_Strict):
    """An hrcd product file: one battery product's disassembly tasks, their precedence and
    what each costs and takes for each member of the team."""

    model_config = ConfigDict(title="hrcd product file", populate_by_name=True)
    name: str = Field(min_length=1, max_length=MAX_NAME_LENGTH)
    """The product's name."""
    description: str = Field("", max_length=20_000)
    time_cost: float = Field(1.0, ge=0.0, le=MAX_TIME_COST)
    """The cost of one time step of makespan in J = costs + time_cost × makespan."""
    step_seconds: float = Field(1.0, ge=MIN_STEP_SECONDS, le=MAX_STEP_SECONDS)
    """Seconds of one time step (for display and the station)."""
    tasks: list[_TaskIn] = Field(min_length=1, max_length=MAX_TASKS)
    priority_matrix: list[list[Annotated[int, WHOLE]]] | None = Field(None, alias="M_p")
    """The paper's priority matrix: row i, column j is 1 where task i comes before task j
    (instead of 'level' or 'after')."""
    team: list[_AgentIn] | None = Field(None, min_length=1, max_length=MAX_TEAM)
    """The cell's humans and robots; default: one human and one robot (the paper's pair)."""


SCHEMA_ID = "https://hrcd.invalid/product.schema.json"
"""The schema's ``$id``: a name, not an address (the schema ships in the package)."""


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a product file, from the models that check it.

    It says what the models say field by field; what only the whole file can say (ids
    unique, predecessors known, no cycle, someone for every task) and "finite" (JSON Schema
    has no word for NaN) stay with ``hrcd validate``.
    """
    schema = _ProductIn.model_json_schema(by_alias=True, mode="validation")
    # Python's re (jsonschema) lets '$' match before a final newline; a lookahead for the end
    # means the end in Python and in ECMAScript (editors). pydantic checks the plain pattern
    # with its Rust engine, whose '$' is the end.
    exact = ID_PATTERN.removesuffix("$") + r"(?![\s\S])"
    # the models' class names are private; the definitions go by their titles
    titles = {key: d["title"] for key, d in schema["$defs"].items()}
    schema["$defs"] = {titles[key]: d for key, d in schema["$defs"].items()}

    def visit(node: object) -> None:
        if isinstance(node, dict):
            if node.get("pattern") == ID_PATTERN:
                node["pattern"] = exact
            if "$ref" in node:
                node["$ref"] = "#/$defs/" + titles[node["$ref"].removeprefix("#/$defs/")]
            for value in node.values():
                visit(value)
        elif isinstance(node, list):
            for value in node:
                visit(value)

    visit(schema)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": SCHEMA_ID} | schema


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


def _team(raw: _ProductIn, src: str) -> tuple[Agent, ...]:
    if raw.team is None:
        return DEFAULT_TEAM
    out: list[Agent] = []
    for a in raw.team:

        def bad(fld: str, msg: str, aid: str = a.id) -> ProductError:
            return _agent_fail(src, aid, fld, msg)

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


def _agent_fail(src: str, agent: str, fld: str, msg: str) -> ProductError:
    return ProductError(
        f"{src}: team '{agent}' field '{fld}': {msg}", agent=agent, field=fld, problem=msg
    )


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


def _check_team(product: Product, src: str) -> None:
    """What only the whole team can say: a tool some robot has, someone for every task, a
    human for every task a robot may fail on."""
    all_tools = {x for a in product.team for x in a.tools}
    for t in product.tasks:
        if t.tool is not None and t.tool not in all_tools:
            raise _fail(src, t.id, "tool", f"'{t.tool}' is the tool of no robot of the team")
        able = [a for a in product.team if product.spec_of(t, a) is not None]
        if not able:
            raise _fail(src, t.id, "human", "nobody of the team can do this task")
        fails = any(
            a.kind == "robot" and (spec := product.spec_of(t, a)) is not None and spec.fail_prob > 0
            for a in able
        )
        if fails and not any(a.kind == "human" for a in able):
            raise _fail(
                src, t.id, "robot.fail_prob", "robot failures go to a human; no human can do it"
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
    team = _team(raw, src)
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
    )
    _check_team(product, src)
    return product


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
