"""Product files: the YAML schema (docs/products.md), as the pydantic models that
check each field, its limits and its JSON Schema; :mod:`hrcd.product.parse` validates a
file with them and resolves it into the model (:mod:`hrcd.product.model`).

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

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

from hrcd.product.model import (
    ROBOT_CANNOT,
)

__all__ = [
    "MAX_CYCLE_TIME",
    "MAX_DURATION",
    "MAX_FILE_BYTES",
    "MAX_LAYOUTS",
    "MAX_LINE_DURATION",
    "MAX_TASKS",
    "MAX_TEAM",
    "json_schema",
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
"""Time steps of one task for one role at a station (the grid world's and the station's
arrays grow with it)."""
MAX_LINE_DURATION = 100_000
"""Time steps of one task in a line file (the published line-balancing data sets have task
times in the thousands); a line is planned, never walked in the grid world."""
MAX_SCREWS = 100
MAX_TIME_COST = 1e5
MIN_STEP_SECONDS, MAX_STEP_SECONDS = 1e-3, 1e5
MAX_ID_LENGTH, MAX_NAME_LENGTH = 64, 200
MAX_TEAM = 16
"""Agents in one team: the solver's model has one optional interval per (task, agent)."""
MAX_TOOLS = 16
"""End-effectors of one robot."""
MAX_LAYOUTS = 8
"""Layouts of one line: the line model has one optional interval per (task, station,
layout agent)."""
MAX_CYCLE_TIME = MAX_TASKS * MAX_LINE_DURATION
"""No station's schedule can need more: every task one after another at its longest."""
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
    duration: Annotated[int, Field(ge=1, le=MAX_LINE_DURATION), WHOLE] | None = None
    """Time steps; default: the task's screws (at least 1); at most 1000 outside a line."""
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
    duration: Annotated[int, Field(ge=1, le=MAX_LINE_DURATION), WHOLE] | None = None
    """Time steps; default: the task's screws (at least 1); at most 1000 outside a line."""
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


class _LayoutIn(_Strict):
    """What a station of a line can be: the team that works there and what it costs."""

    model_config = ConfigDict(title="Layout")
    id: str = Field(pattern=ID_PATTERN)
    """Unique id of the layout."""
    team: list[_AgentIn] = Field(min_length=1, max_length=MAX_TEAM)
    """The station's humans and robots (one operator is a team)."""
    cost: float = Field(0.0, ge=0.0, le=MAX_COST)
    """The cost of a station with this layout, on top of the line's station_cost."""
    limit: Annotated[int, Field(ge=1, le=MAX_TASKS), WHOLE] | None = None
    """At most this many stations in use have this layout (e.g. the robots owned)."""


class _LineIn(_Strict):
    """A line of stations: each does its share of the tasks within the cycle time."""

    model_config = ConfigDict(title="Line")
    cycle_time: Annotated[int, Field(ge=1, le=MAX_CYCLE_TIME), WHOLE] | None = None
    """Steps: every station's schedule ends within it; omitted, it is minimised."""
    stations: Annotated[int, Field(ge=1, le=MAX_TASKS), WHOLE] | None = None
    """The most stations (default: the number of tasks)."""
    station_cost: float = Field(0.0, ge=0.0, le=MAX_COST)
    """The cost of each station in use."""
    layouts: list[_LayoutIn] | None = Field(None, min_length=1, max_length=MAX_LAYOUTS)
    """What a station can be (default: one layout, 'station', with the file's team)."""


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
    line: _LineIn | None = None
    """A line of stations instead of one station (tasks to stations, a layout per station)."""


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
