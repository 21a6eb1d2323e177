"""A product written as tables (``hrcd export``, ``hrcd template``): only what differs
from the defaults, so that a formula's cell follows its inputs."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hrcd.basics.files import atomic_path
from hrcd.product import (
    Product,
    ProductError,
)
from hrcd.sheets.columns import PRODUCT_KEYS, SHEETS, TASK_COLUMNS, TEAM_COLUMNS

__all__ = ["write_table", "write_template"]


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
    """Write ``product`` as a workbook or CSV files (by ``path``'s suffix); the paths written.
    A line of stations is refused: the sheets hold one station's product."""
    if product.line is not None:
        raise ProductError(
            f"{product.source}: a line of stations; a spreadsheet holds one station's product "
            "(keep a line as YAML)"
        )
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
