"""Product files as spreadsheets: ``hrcd import`` and ``hrcd export``.

One row per task, one column per field of the product file (the dotted path of the YAML key:
``human.beta``, ``robot.fail_prob``, ``by.arm_b.duration``); a team on a second table, the
product's name and time cost on a third. In a workbook (.xlsx) the three are the sheets
``tasks``, ``team`` and ``product``; as CSV they are ``NAME.csv``, ``NAME.team.csv`` and
``NAME.product.csv``. The columns are listed in :data:`TASK_COLUMNS` and ``docs/authoring.md``.

A table is read into the same document a YAML file holds and checked by the same validation
(:func:`hrcd.product.parse_product`); a problem is one line naming the file, the sheet, the
row and the column. Exporting writes what differs from the defaults only (a cost that is
β × base_cost is left to the formula), so an engineer who changes β sees the cost follow.
"""

from __future__ import annotations

import csv
import io
import math
import re
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from hrcd.files import atomic_path, read_bounded
from hrcd.product import (
    MAX_TASKS,
    Product,
    ProductError,
    Role,
    parse_product,
)
from hrcd.product.schema import MAX_FILE_BYTES, MAX_TEAM
from hrcd.product.yaml12 import printable

__all__ = [
    "PRODUCT_KEYS",
    "TASK_COLUMNS",
    "TEAM_COLUMNS",
    "Column",
    "read_table",
    "write_table",
    "write_template",
]

Kind = Literal["id", "text", "ids", "int", "number", "no"]


@dataclass(frozen=True)
class Column:
    """A column of a sheet: its header, what its cells hold, what it means."""

    name: str
    kind: Kind
    meaning: str


TASK_COLUMNS: tuple[Column, ...] = (
    Column("id", "id", "required: unique task id (letters, digits, _ . -)"),
    Column("name", "text", "what the operator reads (default: the id)"),
    Column("level", "int", "layered mode: every task of a level after every task of the one below"),
    Column("after", "ids", "DAG mode: ids of the tasks finished first, separated by spaces or ,"),
    Column("base_cost", "number", "required: the cost that beta and alpha scale"),
    Column("screws", "int", "screws to remove: the default duration (at least 1 step)"),
    Column("human", "no", "'no' where no human can do the task"),
    Column("human.beta", "number", "human cost multiplier, 1 to 5 (default 1)"),
    Column("human.cost", "number", "explicit human cost instead of beta x base_cost"),
    Column("human.duration", "int", "human time steps (default: screws)"),
    Column("human.verify", "int", "steps to verify a task the robot failed on"),
    Column("human.verify_cost", "number", "cost of that verification"),
    Column("robot", "no", "'no' where no robot can do the task"),
    Column("robot.alpha", "number", "robot cost multiplier, 1 to 99 (99: cannot; default 1)"),
    Column("robot.cost", "number", "explicit robot cost instead of alpha x base_cost"),
    Column("robot.duration", "int", "robot time steps (default: screws)"),
    Column("robot.fail_prob", "number", "chance that one screw fails for the robot, 0 to <1"),
    Column("tool", "id", "the end-effector a robot needs for the task"),
    Column("zone", "id", "tasks of one zone never run at the same time"),
)
"""The task sheet's fixed columns. Per team member there are also ``by.AGENT`` ('no' where
that agent cannot do the task) and ``by.AGENT.FIELD`` for the fields of its kind (``beta``,
``cost``, ``duration``, ``verify``, ``verify_cost`` for a human; ``alpha``, ``cost``,
``duration``, ``fail_prob`` for a robot): what differs for that agent."""

TEAM_COLUMNS: tuple[Column, ...] = (
    Column("id", "id", "required: unique agent id"),
    Column("kind", "text", "required: human or robot"),
    Column("tools", "ids", "robots: the end-effectors it can mount, separated by spaces or ,"),
    Column("start_tool", "id", "robots: the end-effector mounted at the start (default: first)"),
    Column("tool_change", "int", "robots: time steps of one change of end-effector"),
    Column("tool_change_cost", "number", "robots: cost of one change of end-effector"),
)

PRODUCT_KEYS: tuple[Column, ...] = (
    Column("name", "text", "the product's name (default: the file's name)"),
    Column("description", "text", "free text"),
    Column("time_cost", "number", "cost of one time step of makespan (default 1)"),
    Column("step_seconds", "number", "seconds of one time step (default 1)"),
)

_SPEC_FIELDS: dict[Role, tuple[tuple[str, Kind], ...]] = {
    "human": (
        ("beta", "number"),
        ("cost", "number"),
        ("duration", "int"),
        ("verify", "int"),
        ("verify_cost", "number"),
    ),
    "robot": (
        ("alpha", "number"),
        ("cost", "number"),
        ("duration", "int"),
        ("fail_prob", "number"),
    ),
}

MAX_ROWS = MAX_TASKS + 1000
"""Rows read from one sheet (tasks, comments and blank rows); more is refused."""
MAX_COLUMNS = 200
MAX_UNPACKED = 64 * 1024 * 1024
"""Bytes a workbook may unpack to: a small file that inflates to gigabytes is refused."""
SHEETS = ("tasks", "team", "product")
_SPLIT = re.compile(r"[\s,;]+")


# ------------------------------------------------------------------------------ reading
@dataclass(frozen=True)
class _Table:
    """One sheet as read: its header and rows of cells, with the row numbers a user sees."""

    where: str  # "FILE, sheet 'tasks'" or "FILE"
    header: tuple[str, ...]
    rows: tuple[tuple[int, tuple[object, ...]], ...]

    def fail(self, problem: str, row: int | None = None, column: int | None = None) -> ProductError:
        at = self.where
        if row is not None:
            at += f", row {row}"
        if column is not None:
            at += f", column {_letter(column)} '{printable(self.header[column])}'"
        return ProductError(f"{at}: {problem}")


def _letter(k: int) -> str:
    out = ""
    k += 1
    while k:
        k, r = divmod(k - 1, 26)
        out = chr(ord("A") + r) + out
    return out


def _table(where: str, raw: Iterable[Sequence[object]], headed: bool = True) -> _Table:
    """Header and rows of a sheet: comment rows (first cell '# ...') and blank rows skipped.
    A sheet of key/value rows (``headed`` false) has the header ('key', 'value')."""
    header: tuple[str, ...] | None = None if headed else ("key", "value")
    rows: list[tuple[int, tuple[object, ...]]] = []
    for number, cells in enumerate(raw, start=1):
        if number > MAX_ROWS:
            raise ProductError(f"{where}: more than {MAX_ROWS:,} rows")
        values = tuple(_blank(c) for c in cells)
        if len(values) > MAX_COLUMNS and any(v is not None for v in values[MAX_COLUMNS:]):
            raise ProductError(f"{where}, row {number}: more than {MAX_COLUMNS} columns")
        values = values[:MAX_COLUMNS]
        if all(v is None for v in values):
            continue
        if isinstance(values[0], str) and values[0].lstrip().startswith("#"):
            continue
        if header is None:
            header = _header(where, number, values)
        else:
            rows.append((number, values))
    return _Table(where, header or (), tuple(rows))


def _blank(cell: object) -> object:
    return None if isinstance(cell, str) and not cell.strip() else cell


def _header(where: str, number: int, values: tuple[object, ...]) -> tuple[str, ...]:
    names: list[str] = []
    for k, v in enumerate(values):
        name = "" if v is None else str(v).strip()
        at = f"{where}, row {number}, column {_letter(k)}"
        if not name:
            if any(x is not None for x in values[k:]):
                raise ProductError(f"{at}: a column without a header")
            break
        if name in names:
            raise ProductError(f"{at} '{printable(name)}': a second column of that name")
        names.append(name)
    return tuple(names)


def _cell(table: _Table, row: int, col: int, value: object, kind: Kind) -> object:
    """A cell as the document's value, or a one-line error naming it."""

    def bad(expected: str) -> ProductError:
        shown = printable(str(value))[:60]
        return table.fail(f"expected {expected}, got '{shown}'", row, col)

    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise bad({"int": "a whole number", "number": "a number"}.get(kind, "text"))
    if kind == "text":
        return str(value)
    if isinstance(value, str):
        value = value.strip()
    if kind == "id":
        if isinstance(value, float) and value.is_integer():
            value = int(value)  # a spreadsheet's numeric id 7 is the id '7'
        return str(value)
    if kind == "ids":
        if isinstance(value, (int, float)):
            return [str(int(value))] if float(value).is_integer() else [str(value)]
        return [x for x in _SPLIT.split(value) if x]
    if kind == "no":
        if isinstance(value, str) and value.lower() in ("no", "yes"):
            return value.lower() == "no"
        raise bad("'no' (cannot do it) or nothing")
    number: float | int
    if isinstance(value, str):
        try:
            number = int(value) if re.fullmatch(r"[-+]?\d+", value) else float(value)
        except ValueError:
            raise bad("a whole number" if kind == "int" else "a number") from None
    else:
        number = value
    if not math.isfinite(number):
        raise bad("a finite number")
    if kind == "int":
        if isinstance(number, float):
            if not number.is_integer():
                raise bad("a whole number")
            number = int(number)
        return number
    return number


def _columns(table: _Table, known: Mapping[str, Kind]) -> dict[int, Kind]:
    kinds: dict[int, Kind] = {}
    for k, name in enumerate(table.header):
        kind = known.get(name) or _by_kind(name)
        if kind is None:
            raise table.fail("unknown column (hrcd import --template lists them)", None, k)
        kinds[k] = kind
    return kinds


def _by_kind(name: str) -> Kind | None:
    parts = name.split(".")
    if parts[0] != "by" or len(parts) not in (2, 3) or not parts[1]:
        return None
    if len(parts) == 2:
        return "no"
    fields = dict(_SPEC_FIELDS["human"]) | dict(_SPEC_FIELDS["robot"])
    return fields.get(parts[2])


def _records(table: _Table, known: Mapping[str, Kind]) -> list[tuple[int, dict[str, object]]]:
    kinds = _columns(table, known)
    out: list[tuple[int, dict[str, object]]] = []
    for number, cells in table.rows:
        record: dict[str, object] = {}
        for k, value in enumerate(cells):
            if value is None:
                continue
            if k not in kinds:
                raise table.fail("a value in a column without a header", number, None)
            record[table.header[k]] = _cell(table, number, k, value, kinds[k])
        out.append((number, record))
    return out


def _nest(table: _Table, number: int, record: Mapping[str, object]) -> dict[str, Any]:
    """A row's dotted columns as the nested mapping a YAML task holds."""
    doc: dict[str, Any] = {}
    for name, value in record.items():
        parts = name.split(".")
        if len(parts) == 1 and isinstance(value, bool):
            if value:  # 'no': the role (or agent) cannot do the task
                if any(other.startswith(name + ".") for other in record):
                    col = next(c for c in record if c.startswith(name + "."))
                    raise table.fail(
                        f"'{name}' is 'no' but '{col}' is given", number, table.header.index(name)
                    )
                doc[name] = None
            continue
        if parts[0] == "by":
            by = doc.setdefault("by", {})
            if len(parts) == 2:
                if value is True:
                    by[parts[1]] = None
                elif value is False:
                    by.setdefault(parts[1], {})
                continue
            if by.get(parts[1], {}) is None:
                flag = table.header.index(f"by.{parts[1]}")
                raise table.fail(f"'by.{parts[1]}' is 'no' but '{name}' is given", number, flag)
            by.setdefault(parts[1], {})[parts[2]] = value
            continue
        if len(parts) == 2:
            doc.setdefault(parts[0], {})[parts[1]] = value
        else:
            doc[name] = value
    return doc


def _document(
    tasks: _Table, team: _Table | None, product: _Table | None, default_name: str
) -> tuple[dict[str, Any], dict[str, int], dict[str, int]]:
    """The product document of the three tables, and the row of each task and agent id."""
    doc: dict[str, Any] = {"name": default_name}
    if product is not None:
        known = {c.name: c.kind for c in PRODUCT_KEYS}
        for number, cells in product.rows:
            key = cells[0]
            value = cells[1] if len(cells) > 1 else None
            if key is None or value is None or key == "key":
                continue
            if not isinstance(key, str) or key.strip() not in known:
                raise product.fail(f"unknown key '{printable(str(key))}'", number, 0)
            doc[key.strip()] = _cell(product, number, 1, value, known[key.strip()])
    task_rows: dict[str, int] = {}
    tasks_kinds = {c.name: c.kind for c in TASK_COLUMNS}
    if "id" not in tasks.header:
        raise tasks.fail("no column 'id' (hrcd import --template writes an empty sheet)")
    items: list[dict[str, Any]] = []
    for number, record in _records(tasks, tasks_kinds):
        item = _nest(tasks, number, record)
        if "id" not in item:
            raise tasks.fail("a task without an id", number, tasks.header.index("id"))
        tid = str(item["id"])
        if tid in task_rows:
            where = tasks.header.index("id")
            raise tasks.fail(f"duplicate task id (row {task_rows[tid]} has it too)", number, where)
        task_rows[tid] = number
        items.append(item)
    if not items:
        raise tasks.fail("no tasks (one row per task below the header)")
    agent_rows: dict[str, int] = {}
    if team is not None and team.rows:
        agents: list[dict[str, Any]] = []
        for number, record in _records(team, {c.name: c.kind for c in TEAM_COLUMNS}):
            agents.append(dict(record))
            aid = str(record.get("id", ""))
            if aid and aid in agent_rows:
                where = team.header.index("id")
                raise team.fail(
                    f"duplicate agent id (row {agent_rows[aid]} has it too)", number, where
                )
            agent_rows[aid] = number
        if len(agents) > MAX_TEAM:
            raise team.fail(f"more than {MAX_TEAM} agents")
        doc["team"] = agents
    doc["tasks"] = items
    return doc, task_rows, agent_rows


def read_table(path: Path, sheet: str | None = None) -> tuple[Product, dict[str, Any]]:
    """A product from a workbook (.xlsx) or CSV file, and the document it was read into
    (what ``hrcd import`` writes as YAML). Raises :class:`ProductError` with one line."""
    suffix = path.suffix.lower()
    if suffix == ".xlsx":
        tables = _read_workbook(path, sheet)
    elif suffix == ".csv":
        if sheet is not None:
            raise ProductError(f"{path}: --sheet is for workbooks (.xlsx); a CSV is one sheet")
        tables = _read_csvs(path)
    else:
        raise ProductError(f"{path}: expected a .xlsx workbook or a .csv file")
    tasks, team, product = tables
    doc, task_rows, agent_rows = _document(tasks, team, product, path.stem)
    try:
        parsed = parse_product(doc, source=str(path))
    except ProductError as exc:
        raise _located(exc, tasks, team, task_rows, agent_rows) from None
    return parsed, doc


def _located(
    exc: ProductError,
    tasks: _Table,
    team: _Table | None,
    task_rows: Mapping[str, int],
    agent_rows: Mapping[str, int],
) -> ProductError:
    """The validation's error, pointing at the row and column it is about."""
    if exc.problem is None:
        return exc
    table, row = None, None
    if exc.task is not None and exc.task in task_rows:
        table, row = tasks, task_rows[exc.task]
    elif exc.agent is not None and team is not None and exc.agent in agent_rows:
        table, row = team, agent_rows[exc.agent]
    if table is None:
        return exc
    column = None
    if exc.field is not None:
        name = exc.field
        below = [h for h in table.header if h.startswith(f"{name}.")]
        if name not in table.header and below:
            return table.fail(f"{name}: {exc.problem}", row, table.header.index(below[0]))
        while name and name not in table.header:
            name = name.rpartition(".")[0]
        column = table.header.index(name) if name else None
        if column is not None and name != exc.field:
            return table.fail(f"{exc.field}: {exc.problem}", row, column)
    return table.fail(exc.problem, row, column)


def _read_csvs(path: Path) -> tuple[_Table, _Table | None, _Table | None]:
    stem = path.with_suffix("")
    siblings = [stem.with_name(f"{stem.name}.{kind}.csv") for kind in ("team", "product")]
    tasks = _table(str(path), _csv_rows(path))
    team_path, product_path = siblings
    team = _table(str(team_path), _csv_rows(team_path)) if team_path.exists() else None
    product = (
        _table(str(product_path), _csv_rows(product_path), headed=False)
        if product_path.exists()
        else None
    )
    return tasks, team, product


def _csv_rows(path: Path) -> list[list[str]]:
    try:
        data = read_bounded(path, MAX_FILE_BYTES, "a CSV file")
    except ValueError as exc:
        raise ProductError(str(exc)) from None
    try:
        text = data.decode("utf-8-sig")  # Excel's "CSV UTF-8" starts with a byte-order mark
    except UnicodeDecodeError as exc:
        raise ProductError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    first = next((line for line in text.splitlines() if line and not line.startswith("#")), "")
    # a spreadsheet in a locale with a decimal comma writes ';' between cells
    delimiter = max(",;\t", key=first.count)
    try:
        return list(csv.reader(io.StringIO(text), delimiter=delimiter, strict=True))
    except csv.Error as exc:
        raise ProductError(f"{path}: not a readable CSV file ({printable(str(exc))})") from None


def _read_workbook(path: Path, sheet: str | None) -> tuple[_Table, _Table | None, _Table | None]:
    import openpyxl

    try:
        data = read_bounded(path, MAX_FILE_BYTES, "a workbook")  # read once, bounded
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            if sum(i.file_size for i in z.infolist()) > MAX_UNPACKED:
                raise ProductError(f"{path}: unpacks to more than {MAX_UNPACKED >> 20} MiB")
        book = openpyxl.load_workbook(io.BytesIO(data), read_only=True, data_only=True)
    except ProductError:
        raise
    except ValueError as exc:
        raise ProductError(str(exc)) from None
    except Exception as exc:  # openpyxl reads untrusted zip/XML: any failure is a bad file
        raise ProductError(
            f"{path}: not a readable .xlsx workbook ({type(exc).__name__})"
        ) from None
    try:
        names = list(book.sheetnames)
        name = sheet or ("tasks" if "tasks" in names else names[0])
        if name not in names:
            raise ProductError(f"{path}: no sheet '{printable(name)}' (it has {', '.join(names)})")

        def rows(title: str) -> list[tuple[object, ...]]:
            ws = book[title]
            try:
                return list(
                    ws.iter_rows(max_row=MAX_ROWS + 1, max_col=MAX_COLUMNS + 1, values_only=True)
                )
            except Exception as exc:  # malformed sheet XML
                raise ProductError(
                    f"{path}, sheet '{printable(title)}': unreadable ({type(exc).__name__})"
                ) from None

        tasks = _table(f"{path}, sheet '{printable(name)}'", rows(name))
        team = _table(f"{path}, sheet 'team'", rows("team")) if "team" in names else None
        product = (
            _table(f"{path}, sheet 'product'", rows("product"), headed=False)
            if "product" in names
            else None
        )
    finally:
        book.close()
    return tasks, team, product


# ------------------------------------------------------------------------------ writing
def _flat(doc: Mapping[str, Any], prefix: str = "") -> dict[str, object]:
    """A task's nested mapping as dotted columns: ``None`` is 'no', a list ids by spaces."""
    out: dict[str, object] = {}
    for key, value in doc.items():
        name = f"{prefix}{key}"
        if name == "by":
            for who, spec in value.items():
                # 'yes': this agent's entry is there and changes nothing
                out[f"by.{who}"] = "no" if spec is None else (None if spec else "yes")
                out |= _flat(spec or {}, f"by.{who}.")
        elif isinstance(value, Mapping):
            out |= _flat(value, f"{name}.")
        elif value is None:
            out[name] = "no"
        elif isinstance(value, list):
            out[name] = " ".join(str(x) for x in value)
        else:
            out[name] = value
    return out


def _sheets(product: Product) -> dict[str, list[list[object]]]:
    """The product's three tables, each a header and rows (cells: str, int, float, None)."""
    doc = product.to_dict(minimal=True)
    flats = [_flat(task) for task in doc["tasks"]]
    order = [c.name for c in TASK_COLUMNS]
    level_or_after = "level" if product.mode == "layered" else "after"
    used = {"id", "base_cost", level_or_after} | {
        k for f in flats for k, v in f.items() if v is not None
    }
    agents = [a.id for a in product.team]
    extra = sorted(
        (k for k in used if k not in order),
        key=lambda k: (agents.index(k.split(".")[1]), k.count("."), k),
    )
    header = [c for c in order if c in used] + extra
    sheets: dict[str, list[list[object]]] = {
        "tasks": [list(header), *[[f.get(c) for c in header] for f in flats]]
    }
    if "team" in doc:
        team_header = [c.name for c in TEAM_COLUMNS]
        rows = [[_cell_out(a.get(c)) for c in team_header] for a in doc["team"]]
        sheets["team"] = [list[object](team_header), *rows]
    sheets["product"] = [
        ["key", "value"],
        *[[c.name, doc[c.name]] for c in PRODUCT_KEYS if c.name in doc],
    ]
    return sheets


def _cell_out(value: object) -> object:
    return " ".join(value) if isinstance(value, list) else value


def write_table(product: Product, path: Path) -> list[Path]:
    """Write ``product`` as a workbook or CSV files (by ``path``'s suffix); the paths written."""
    return _write(path, _sheets(product), {})


def write_template(path: Path) -> list[Path]:
    """An empty, annotated table: the headers, and what each column holds."""
    keys: list[list[object]] = [[c.name, None] for c in PRODUCT_KEYS]
    sheets: dict[str, list[list[object]]] = {
        "tasks": [[c.name for c in TASK_COLUMNS]],
        "team": [[c.name for c in TEAM_COLUMNS]],
        "product": [["key", "value"], *keys],
    }
    notes = {
        "tasks": {c.name: c.meaning for c in TASK_COLUMNS},
        "team": {c.name: c.meaning for c in TEAM_COLUMNS},
    }
    return _write(path, sheets, notes)


_BY_NOTE = (
    "per team member AGENT, extra columns: by.AGENT ('no': that agent cannot do the task) and "
    "by.AGENT.FIELD (beta/alpha, cost, duration, fail_prob, verify, verify_cost) for what "
    "differs for that agent"
)


def _write(
    path: Path, sheets: Mapping[str, list[list[object]]], notes: Mapping[str, Mapping[str, str]]
) -> list[Path]:
    suffix = path.suffix.lower()
    if suffix == ".xlsx":
        _write_workbook(path, sheets, notes)
        return [path]
    if suffix != ".csv":
        raise ProductError(f"{path}: expected a .xlsx or .csv file to write")
    stem = path.with_suffix("")
    written: list[Path] = []
    for name in SHEETS:
        stale = stem.with_name(f"{stem.name}.{name}.csv")
        if name not in sheets and stale.exists():
            stale.unlink()  # an old team beside a product without one would be read back
    for name, rows in sheets.items():
        target = path if name == "tasks" else stem.with_name(f"{stem.name}.{name}.csv")
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        for column, meaning in notes.get(name, {}).items():
            writer.writerow([f"# {column}: {meaning}"])
        if name == "tasks" and notes:
            writer.writerow([f"# {_BY_NOTE}"])
            writer.writerow(
                [f"# a team goes in {stem.name}.team.csv, the name in {stem.name}.product.csv"]
            )
        for row in rows:
            writer.writerow(["" if v is None else _text(v) for v in row])
        with atomic_path(target) as tmp:
            tmp.write_text(buf.getvalue(), encoding="utf-8")
        written.append(target)
    return written


def _text(value: object) -> str:
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return repr(value) if isinstance(value, float) else str(value)


def _write_workbook(
    path: Path, sheets: Mapping[str, list[list[object]]], notes: Mapping[str, Mapping[str, str]]
) -> None:
    import openpyxl
    from openpyxl.comments import Comment
    from openpyxl.styles import Font

    book = openpyxl.Workbook()
    book.remove(book.active)
    for name, rows in sheets.items():
        ws = book.create_sheet(name)
        for row in rows:
            ws.append([_cell_out(v) for v in row])
        for line in ws.iter_rows():
            for cell in line:
                if isinstance(cell.value, str) and cell.value.startswith("="):
                    cell.data_type = "s"  # text that starts with '=', not a formula
        for cell in ws[1]:
            cell.font = Font(bold=True)
            meaning = notes.get(name, {}).get(str(cell.value))
            if meaning:
                cell.comment = Comment(meaning, "hrcd")
        ws.freeze_panes = "B2" if name == "tasks" else "A2"
    if notes:
        ws = book.create_sheet("columns")
        ws.append(["sheet", "column", "meaning"])
        for name, meanings in notes.items():
            for column, meaning in meanings.items():
                ws.append([name, column, meaning])
        ws.append(["tasks", "by.AGENT, by.AGENT.FIELD", _BY_NOTE])
        for cell in ws[1]:
            cell.font = Font(bold=True)
    with atomic_path(path) as tmp:
        book.save(tmp)
