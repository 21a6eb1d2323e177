"""Product files from spreadsheets and back (hrcd import/export), the product file's JSON
Schema (hrcd schema) and the picture of the precedence graph (hrcd graph)."""

from __future__ import annotations

import copy
import csv
import json
import random
from pathlib import Path
from typing import Any

import pytest
import yaml

from helpers.command import hrcd
from hrcd import generate, load_product
from hrcd.product import Product, ProductError, parse_product
from hrcd.product.generate import with_team
from hrcd.sheets import read_table, write_table

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.yaml"))


def products() -> list[Product]:
    """Every example, and generated products of both modes with failures, verification and
    teams with tools and zones."""
    out = [p for p in map(load_product, EXAMPLES) if p.line is None]  # lines stay YAML
    for seed in range(4):
        for mode in ("layered", "dag"):
            g = generate(3 + 3 * seed, mode, seed, fail_prob=0.1 * (seed % 2), max_verify=seed % 3)
            out += [g, with_team(g, 1 + seed % 2, 1 + seed % 3, seed=seed)]
    return out


# ------------------------------------------------------------------------ import ∘ export
@pytest.mark.parametrize("suffix", [".csv", ".xlsx"])
def test_import_of_an_export_is_the_same_product(suffix: str, tmp_path: Path) -> None:
    cases = products()
    assert any(not p.is_pair for p in cases) and any(p.mode == "dag" for p in cases)
    for product in cases:
        table = tmp_path / f"tasks{suffix}"
        write_table(product, table)
        again, _ = read_table(table)
        assert again == product, product.name


def test_the_cli_round_trip_writes_a_product_file_that_reads_back_equal(tmp_path: Path) -> None:
    team = ROOT / "examples" / "ms372p5s_team.yaml"
    for suffix in (".csv", ".xlsx"):
        table, out = tmp_path / f"t{suffix}", tmp_path / f"t{suffix}.yaml"
        r = hrcd("export", str(team), "--out", str(table))
        assert r.returncode == 0, r.stderr
        r = hrcd("import", str(table), "--out", str(out))
        assert r.returncode == 0, r.stderr
        assert "10 tasks, layered mode, a team of 1 human(s) and 2 robot(s)" in r.stderr
        assert load_product(out) == load_product(team)
    # a CSV export writes the team and the product's name beside the tasks
    assert {p.name for p in tmp_path.glob("t*.csv")} == {"t.csv", "t.team.csv", "t.product.csv"}


def test_ids_that_yaml_reads_as_numbers_stay_ids(tmp_path: Path) -> None:
    """A spreadsheet's ids 1, 2, '0o7', '1e3' are text in the product file it writes."""
    table = tmp_path / "t.csv"
    table.write_text("id,after,base_cost\n1,,2\n0o7,1,3\n1e3,0o7,1\nyes,1e3,1\n", encoding="utf-8")
    out = tmp_path / "p.yaml"
    assert hrcd("import", str(table), "--out", str(out)).returncode == 0
    assert [t.id for t in load_product(out).tasks] == ["1", "0o7", "1e3", "yes"]


def test_a_workbook_with_numeric_cells_and_a_formula_like_name(tmp_path: Path) -> None:
    import openpyxl

    book = openpyxl.Workbook()
    ws = book.active
    ws.title = "steps"
    ws.append(["id", "name", "level", "base_cost", "screws", "robot"])
    ws.append([1, "=not a formula", 1, 2.5, 3.0, None])
    ws.append([2, "lift", 2, 4, None, "no"])
    ws.cell(row=2, column=2).data_type = "s"
    book.save(tmp_path / "w.xlsx")
    product, _ = read_table(tmp_path / "w.xlsx", sheet="steps")
    assert [t.id for t in product.tasks] == ["1", "2"]
    assert product.tasks[0].name == "=not a formula" and product.tasks[0].screws == 3
    assert product.tasks[1].robot is None and product.name == "w"
    write_table(product, tmp_path / "back.xlsx")
    assert read_table(tmp_path / "back.xlsx")[0] == product


# ------------------------------------------------------------------------ the template
def test_from_the_template_to_a_plan_and_a_picture(tmp_path: Path) -> None:
    """The README's recipe: template, fill in, import, solve, graph."""
    table = tmp_path / "tasks.csv"
    assert hrcd("import", "--template", str(table)).returncode == 0
    text = table.read_text()
    assert "# human.beta:" in text and "by.AGENT" in text  # annotated
    empty = hrcd("import", str(table), "--out", str(tmp_path / "p.yaml"))
    assert empty.returncode == 2 and "no tasks" in empty.stderr
    with table.open("a", newline="") as f:
        header = next(r for r in csv.reader(text.splitlines()) if not r[0].startswith("#"))
        w = csv.DictWriter(f, header)
        w.writerow({"id": "cover", "base_cost": 4, "screws": 2, "robot.alpha": 3})
        w.writerow({"id": "cells", "after": "cover", "base_cost": 6, "human.beta": 2})
        w.writerow({"id": "pcb", "after": "cover", "base_cost": 2, "robot": "no"})
    (tmp_path / "tasks.product.csv").write_text("key,value\nname,My pack\ntime_cost,1.5\n")
    product_file, plan, picture = tmp_path / "p.yaml", tmp_path / "plan.json", tmp_path / "g.svg"
    assert hrcd("import", str(table), "--out", str(product_file)).returncode == 0
    solved = hrcd("solve", str(product_file), "--json")
    assert solved.returncode == 0, solved.stderr
    plan.write_text(solved.stdout)
    r = hrcd("graph", str(product_file), "--plan", str(plan), "--out", str(picture))
    assert r.returncode == 0, r.stderr
    product = load_product(product_file)
    assert product.name == "My pack" and product.time_cost == 1.5 and product.mode == "dag"
    svg = picture.read_text()
    for tid in ("cover", "cells", "pcb"):
        assert f">{tid}<" in svg  # text stays text in the SVG
    assert "My pack" in svg and "plan J = " in svg


def test_the_workbook_template_has_the_sheets_and_notes(tmp_path: Path) -> None:
    import openpyxl

    assert hrcd("import", "--template", str(tmp_path / "t.xlsx")).returncode == 0
    book = openpyxl.load_workbook(tmp_path / "t.xlsx")
    assert book.sheetnames == ["tasks", "team", "product", "columns"]
    first = book["tasks"]["A1"]
    assert first.value == "id" and first.comment is not None
    r = hrcd("import", str(tmp_path / "t.xlsx"))
    assert r.returncode == 2 and "sheet 'tasks': no tasks" in r.stderr


# ------------------------------------------------------------------------ bad cells
PAPER_ROWS = 11  # header + 10 tasks of the paper module


def _paper_table(tmp: Path) -> list[list[str]]:
    write_table(load_product(ROOT / "examples" / "ms372p5s_module.yaml"), tmp / "m.csv")
    return list(csv.reader((tmp / "m.csv").open()))


def _set(rows: list[list[str]], row: int, column: str, value: str) -> None:
    if column not in rows[0]:
        rows[0].append(column)
        for r in rows[1:]:
            r.append("")
    rows[row - 1][rows[0].index(column)] = value


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ([(3, "human.beta", "7")], "row 3, column F 'human.beta': Input should be less than"),
        ([(3, "human.beta", "abc")], "row 3, column F 'human.beta': expected a number, got 'abc'"),
        ([(4, "screws", "1.5")], "row 4, column E 'screws': expected a whole number"),
        ([(4, "base_cost", "inf")], "row 4, column D 'base_cost': expected a finite number"),
        ([(4, "level", "")], "row 4, column C 'level': missing (layered mode"),
        ([(4, "id", "remove_upper_cover")], "row 4, column A 'id': duplicate task id (row 2"),
        ([(4, "id", "a b")], "row 4, column A 'id': must be 1 to 64 letters"),
        ([(4, "robot", "maybe")], "row 4, column H 'robot': expected 'no'"),
        ([(4, "colour", "red")], "column L 'colour': unknown column"),
        ([(4, "human", "no"), (4, "human.beta", "2")], "'human' is 'no' but 'human.beta'"),
        ([(4, "by.ghost.alpha", "2")], "row 4, column L 'by.ghost.alpha': by.ghost: not an agent"),
        ([(4, "after", "remove_upper_cover")], "row 4, column L 'after': mixes modes"),
        (
            [(5, "robot.fail_prob", "0.5"), (5, "human", "no")]
            + [(5, f"human.{f}", "") for f in ("beta", "duration")],
            "row 5, column K 'robot.fail_prob': robot failures are referred to the human",
        ),
    ],
)
def test_a_bad_cell_is_one_line_naming_file_row_and_column(
    changes: list[tuple[int, str, str]], needle: str, tmp_path: Path
) -> None:
    rows = _paper_table(tmp_path)
    assert len(rows) == PAPER_ROWS
    for row, column, value in changes:
        _set(rows, row, column, value)
    bad = tmp_path / "bad.csv"
    with bad.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    out = tmp_path / "out.yaml"
    r = hrcd("import", str(bad), "--out", str(out))
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith(f"hrcd: error: {bad}, ") and needle in r.stderr, r.stderr
    assert not out.exists()


def test_a_bad_team_cell_names_the_team_file(tmp_path: Path) -> None:
    write_table(load_product(ROOT / "examples" / "ms372p5s_team.yaml"), tmp_path / "t.csv")
    team = tmp_path / "t.team.csv"
    rows = list(csv.reader(team.open()))
    rows[2][rows[0].index("tool_change")] = "-1"
    with team.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    r = hrcd("import", str(tmp_path / "t.csv"))
    assert r.returncode == 2
    assert f"{team}, row 3, column E 'tool_change': Input should be greater" in r.stderr


@pytest.mark.parametrize(
    ("content", "name", "needle"),
    [
        (b"PK\x03\x04 not really", "w.xlsx", "not a readable .xlsx workbook"),
        (b"id,base_cost\n", "w.txt", "expected a .xlsx workbook or a .csv file"),
        (b"\xff\xfe\x00", "w.csv", "not UTF-8 text"),
        (b'id,base_cost\n"t1,2\n', "w.csv", "not a readable CSV file"),
        (b"base_cost\n2\n", "w.csv", "no column 'id'"),
        (b"id,,base_cost\nt1,,2\n", "w.csv", "column B: a column without a header"),
        (b"id,id\nt1,t2\n", "w.csv", "a second column of that name"),
    ],
)
def test_an_unreadable_table_is_one_line(
    content: bytes, name: str, needle: str, tmp_path: Path
) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    r = hrcd("import", str(path), "--out", str(tmp_path / "p.yaml"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr, r.stderr
    assert not (tmp_path / "p.yaml").exists()


def test_a_semicolon_csv_and_a_missing_sheet(tmp_path: Path) -> None:
    (tmp_path / "s.csv").write_text("id;level;base_cost\nt1;1;2,5\n")
    r = hrcd("import", str(tmp_path / "s.csv"))
    assert r.returncode == 2 and "expected a number, got '2,5'" in r.stderr  # no decimal comma
    (tmp_path / "s.csv").write_text("id;level;base_cost\nt1;1;2.5\nt2;2;1\n")
    assert hrcd("import", str(tmp_path / "s.csv")).returncode == 0
    write_table(generate(3, "layered", 0), tmp_path / "w.xlsx")
    r = hrcd("import", str(tmp_path / "w.xlsx"), "--sheet", "Sheet9")
    assert r.returncode == 2 and "no sheet 'Sheet9' (it has tasks, product)" in r.stderr


# ------------------------------------------------------------------------ the JSON Schema
def _validator() -> Any:
    import jsonschema

    schema = json.loads((ROOT / "src" / "hrcd" / "product" / "product.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_the_shipped_schema_is_the_generated_one() -> None:
    r = hrcd("schema")
    assert r.returncode == 0
    shipped = (ROOT / "src" / "hrcd" / "product" / "product.schema.json").read_text()
    assert json.loads(r.stdout) == json.loads(shipped)  # regenerate: hrcd schema > that file
    schema = json.loads(shipped)
    task = schema["$defs"]["Task"]["properties"]
    assert task["screws"]["maximum"] == 100 and "description" in task["base_cost"]


def test_every_example_and_generated_product_validates_against_the_schema() -> None:
    validator = _validator()
    for p in EXAMPLES:
        assert not list(validator.iter_errors(yaml.safe_load(p.read_text()))), p
    for product in products():
        validator.validate(product.to_dict())


_BAD_VALUES: list[Any] = [
    -1,
    0,
    2.5,
    1e9,
    1e308,
    True,
    None,
    "",
    "1",
    "a b",
    "x\n",
    [],
    {},
    [1],
    {"k": 1},
    "é" * 300,
]


def _mutations(doc: Any, rng: random.Random) -> Any:
    """``doc`` with one value replaced, one key deleted or one key added."""
    doc = copy.deepcopy(doc)
    paths: list[tuple[Any, Any]] = []

    def walk(node: Any) -> None:
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for k, v in list(items):
            paths.append((node, k))
            if isinstance(v, (dict, list)):
                walk(v)

    walk(doc)
    parent, key = rng.choice(paths)
    action = rng.choice(["set", "set", "set", "delete", "add"])
    if action == "set":
        parent[key] = copy.deepcopy(rng.choice(_BAD_VALUES))
    elif action == "delete":
        del parent[key]
    elif isinstance(parent, dict):
        parent[rng.choice(["extra", "Level", "beta", "tools", "M_p"])] = 1
    return doc


def test_what_validate_refuses_for_a_schema_reason_the_schema_refuses() -> None:
    """Field by field the schema is at least as strict as hrcd: no file an editor passes is
    refused for a field's type, range, pattern or key (JSON documents: string keys, no NaN,
    which JSON Schema cannot express)."""
    from pydantic import ValidationError

    from hrcd.product.schema import _ProductIn

    validator = _validator()
    rng = random.Random(7)
    sources = [yaml.safe_load(p.read_text()) for p in EXAMPLES]
    sources += [p.to_dict() for p in products()[:8]]
    refused = 0
    for k in range(1500):
        doc = _mutations(sources[k % len(sources)], rng)
        try:
            _ProductIn.model_validate(doc)
        except ValidationError:
            refused += 1
            assert not validator.is_valid(doc), json.dumps(doc)[:400]
    assert refused > 500  # the mutations reach the schema's checks


def test_a_whole_float_counts_as_an_integer_as_in_json_schema() -> None:
    doc: dict[str, Any] = {"name": "p", "tasks": [{"id": "a", "base_cost": 1, "screws": 2.0}]}
    assert parse_product(doc).tasks[0].screws == 2
    for bad in (2.5, True, "2"):
        doc["tasks"][0]["screws"] = bad
        with pytest.raises(ProductError, match="screws"):
            parse_product(doc)


# ------------------------------------------------------------------------ the graph
def _reduction(product: Product) -> set[tuple[str, str]]:
    """The transitive reduction by its definition: an arrow a -> b stays unless b is also
    reached from a through another successor."""
    succ = {t.id: set() for t in product.tasks}
    for t in product.tasks:
        for p in t.after:
            succ[p].add(t.id)

    def reach(a: str) -> set[str]:
        seen, todo = set(), list(succ[a])
        while todo:
            n = todo.pop()
            if n not in seen:
                seen.add(n)
                todo += succ[n]
        return seen

    return {(a, b) for a in succ for b in succ[a] if not any(b in reach(c) for c in succ[a] - {b})}


def test_the_graph_draws_the_transitive_reduction_and_orders_columns() -> None:
    from hrcd.report.graph import _edges, column_order

    for seed in range(5):
        product = generate(30, "dag", seed, edge_prob=0.25)
        edges = _edges(product)
        assert set(edges) == _reduction(product)
        columns = column_order(product, edges)
        assert [sorted(c) for c in columns] == [
            sorted(product.tasks[i].id for i in level) for level in product.levels
        ]

        def length(cols: list[list[str]], edges: list[tuple[str, str]] = edges) -> float:
            y = {t: k - (len(c) - 1) / 2 for c in cols for k, t in enumerate(c)}
            return sum(abs(y[a] - y[b]) for a, b in edges)

        file_order = [[product.tasks[i].id for i in level] for level in product.levels]
        assert length(columns) < length(file_order)  # the arrows got shorter
    assert _edges(generate(10, "layered", 0)) == []  # layered: one arrow between levels


@pytest.mark.parametrize("which", ["71 tasks", "team"])
def test_graph_with_a_plan_names_every_task_and_agent(which: str, tmp_path: Path) -> None:
    from hrcd.planning.solve import solve

    if which == "team":
        src = ROOT / "examples" / "ms372p5s_team.yaml"
        product = load_product(src)
    else:
        product = generate(71, "dag", 3)
        src = tmp_path / "p.yaml"
        src.write_text(yaml.safe_dump(product.to_dict()))
    plan = solve(product, time_limit=5)
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(json.dumps(plan.to_json()))
    for out in (tmp_path / "g.svg", tmp_path / "g.png"):
        r = hrcd("graph", str(src), "--plan", str(plan_file), "--out", str(out))
        assert r.returncode == 0, r.stderr
    svg = (tmp_path / "g.svg").read_text()
    assert all(f">{t.id}<" in svg for t in product.tasks)
    agents = {e.who for e in plan.schedule}
    assert len(agents) > 1 and all(f">{who}<" in svg for who in agents)  # the legend
    assert (tmp_path / "g.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_graph_refuses_bad_input(tmp_path: Path) -> None:
    paper = str(ROOT / "examples" / "ms372p5s_module.yaml")
    cases = [
        (["graph", paper, "--out", str(tmp_path / "g.pdf")], "written as SVG or PNG"),
        (["graph", paper, "--out", str(tmp_path / "g.svg"), "--plan", paper], "not readable JSON"),
    ]
    (tmp_path / "other.json").write_text(json.dumps({"schedule": [{"task": "x"}]}))
    cases.append(
        (
            [
                "graph",
                paper,
                "--out",
                str(tmp_path / "g.svg"),
                "--plan",
                str(tmp_path / "other.json"),
            ],
            "not a plan JSON",
        )
    )
    for args, needle in cases:
        r = hrcd(*args)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr, r.stderr
    assert not (tmp_path / "g.svg").exists()


def test_the_documented_columns_are_the_read_ones() -> None:
    from hrcd.sheets import PRODUCT_KEYS, TASK_COLUMNS, TEAM_COLUMNS

    doc = (ROOT / "docs" / "authoring.md").read_text()
    for c in (*TASK_COLUMNS, *TEAM_COLUMNS, *PRODUCT_KEYS):
        assert f"| `{c.name}` | {c.kind} | {c.meaning} |" in doc, c.name


def test_both_documents_of_a_product_parse_back_to_it() -> None:
    """``to_dict()`` (every field explicit, as run directories keep a product) and
    ``to_dict(minimal=True)`` (what export writes) are the same product."""
    for product in products():
        assert parse_product(product.to_dict()) == product, product.name
        minimal = product.to_dict(minimal=True)
        assert parse_product(minimal) == product, product.name
        assert len(json.dumps(minimal)) <= len(json.dumps(product.to_dict()))
