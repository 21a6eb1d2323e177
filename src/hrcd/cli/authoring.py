"""The commands of the engineer's desk: ``import`` and ``export`` (product files as
spreadsheets), ``schema`` (the product file's JSON Schema) and ``graph`` (a picture of the
precedence graph)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from hrcd.basics.files import write_atomic
from hrcd.cli.app import ProductArg, UserError, app, console, err_console
from hrcd.planning.line import line_plan_from_json
from hrcd.planning.plan import ScheduleError, names_agents, plan_from_json
from hrcd.product import MAX_TASKS, load_product
from hrcd.product.alb import read_alb
from hrcd.product.schema import json_schema
from hrcd.product.yaml12 import dump_yaml
from hrcd.runs.rundir import read_json
from hrcd.sheets import read_table, write_table, write_template

SHEET_SUFFIXES = (".xlsx", ".csv")


def _sheet_path(path: Path, option: str) -> None:
    if path.suffix.lower() not in SHEET_SUFFIXES:
        raise UserError(f"{option} {path}: expected a .xlsx workbook or a .csv file")


@app.command("import")
def import_(
    table: Annotated[
        Path | None,
        typer.Argument(
            help="the tasks: a workbook (.xlsx) or a CSV file (docs/authoring.md), or a "
            "line-balancing instance (.alb, docs/lines.md)"
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="write the product file (YAML) here")
    ] = None,
    sheet: Annotated[
        str | None, typer.Option("--sheet", help="the workbook's task sheet (default: tasks)")
    ] = None,
    template: Annotated[
        Path | None,
        typer.Option("--template", help="write an empty, annotated sheet (.xlsx or .csv)"),
    ] = None,
    stations: Annotated[
        int | None,
        typer.Option(
            "--stations", min=1, max=MAX_TASKS, help=".alb: the SALBP-2 line of this many stations"
        ),
    ] = None,
) -> None:
    """Read a product from a spreadsheet (one row per task) and write its product file."""
    if template is not None:
        if table is not None or out is not None or sheet is not None:
            raise UserError("--template writes an empty sheet: give it alone")
        _sheet_path(template, "--template")
        for path in write_template(template):
            err_console.print(f"wrote {path}")
        return
    if table is None:
        raise UserError("give a spreadsheet to import (or --template FILE for an empty one)")
    alb = table.suffix.lower() == ".alb"
    if not alb:
        _sheet_path(table, "import")
        if stations is not None:
            raise UserError("--stations is for a line-balancing instance (.alb)")
    if out is not None and out.suffix.lower() not in (".yaml", ".yml"):
        raise UserError(f"--out {out}: a product file is YAML (name it .yaml)")
    if alb:
        product, document, notes = read_alb(table, stations)
        for note in notes:
            err_console.print(f"note: {table}: {note}")
    else:
        product, document = read_table(table, sheet)
    text = dump_yaml(document)
    if out is None:
        typer.echo(text, nl=False)
        return
    write_atomic(out, text)
    team = f", {product.team_words()}" if names_agents(product) else ""
    err_console.print(f"wrote {out} ({len(product.tasks)} tasks, {product.mode} mode{team})")


@app.command()
def export(
    product: ProductArg,
    out: Annotated[Path, typer.Option("--out", help="the workbook (.xlsx) or CSV file")],
) -> None:
    """Write a product file as a spreadsheet (hrcd import reads it back)."""
    _sheet_path(out, "--out")
    p = load_product(product)
    for path in write_table(p, out):
        err_console.print(f"wrote {path}")


@app.command()
def schema() -> None:
    """Print the product file's JSON Schema (for an editor's YAML language server)."""
    typer.echo(json.dumps(json_schema(), indent=2, ensure_ascii=False))


@app.command()
def graph(
    product: ProductArg,
    out: Annotated[Path, typer.Option("--out", help="the picture: .svg or .png")],
    plan: Annotated[
        Path | None,
        typer.Option(
            "--plan",
            help="a plan JSON (hrcd solve --json): who does each task, when (a line's: "
            "coloured by station)",
        ),
    ] = None,
) -> None:
    """Draw the precedence graph: tasks by level, who can do each (or, with --plan, does)."""
    from hrcd.report.graph import precedence_graph

    if out.suffix.lower() not in (".svg", ".png"):
        raise UserError(f"--out {out}: the picture is written as SVG or PNG (.svg, .png)")
    p = load_product(product)
    try:
        if p.line is not None:
            line_plan = None if plan is None else line_plan_from_json(p, read_json(plan))
            precedence_graph(p, out, line_plan=line_plan)
            console.print(f"wrote {out}")
            return
        done = None if plan is None else plan_from_json(p, read_json(plan))
    except ScheduleError as exc:
        raise UserError(f"--plan {plan}: {exc}") from None
    precedence_graph(p, out, done)
    console.print(f"wrote {out}")
