"""A product's tables read (``hrcd import``): CSV files or a workbook, into the document a
product file holds, checked by the product file's validation."""

from __future__ import annotations

import csv
import io
import math
import re
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hrcd.basics.files import read_bounded
from hrcd.product import (
    Product,
    ProductError,
    parse_product,
)
from hrcd.product.schema import MAX_FILE_BYTES, MAX_TEAM
from hrcd.product.yaml12 import printable
from hrcd.sheets.columns import (
    MAX_COLUMNS,
    MAX_ROWS,
    MAX_UNPACKED,
    PRODUCT_KEYS,
    SPEC_FIELDS,
    SPLIT,
    TASK_COLUMNS,
    TEAM_COLUMNS,
    Kind,
)

__all__ = ["read_table"]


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
        return [x for x in SPLIT.split(value) if x]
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
    fields = dict(SPEC_FIELDS["human"]) | dict(SPEC_FIELDS["robot"])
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
