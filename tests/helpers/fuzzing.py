"""A mutation fuzzer over every way into hrcd: product files, line files, line-balancing
instances (``.alb``), line plan files, mid-disassembly state files,
sweep files, spreadsheets (``hrcd import``), plan files (``hrcd graph --plan``), ``--set``
settings, command-line options, run directories and the station's HTTP API.

Product, state, plan and sweep cases start from a valid document (the shipped examples,
with and without a team, a generated product, one in a generated cell, states of the paper
module, the optima of the paper module and the team example, the shipped sweep files) and
apply one to four mutations: a value replaced (by
huge, tiny, non-finite, negative, textual, boolean, nested or missing values), a key
deleted or added, an item duplicated, or the text itself cut or spliced. Spreadsheet cases
export a product's tables, change cells, columns, rows or headers and write them as CSV or
a workbook, sometimes cut short. Settings cases give ``hrcd train`` one or two ``--set
FIELD=VALUE`` (a field's edges, the wrong type, an unknown field); option cases give one
option of a command an edge or a wrong value. Run-directory cases damage one file of a
finished run (cut short, bytes flipped, emptied, or replaced by JSON of the wrong shape).
HTTP cases are requests to a real station (``hrcd station`` on 127.0.0.1): events, valid
and not, the next-job and state routes with good and bad parameters, bodies that are not
JSON.

Each case runs what a user would and is *accepted* (exit 0, a finite objective for solve;
HTTP 2xx), *refused* (exit 2, exactly one line on stderr; HTTP 4xx with a one-line body) or
*crashed* (anything else: a traceback, a second line, another status, HTTP 5xx). A case
that runs past its alarm is *hung*. A refused case must leave everything as it was (no
file written or changed, the station's state the same): checked, not assumed.

    python tests/helpers/fuzzing.py --cases 1000   # prints the table (docs/reliability.md)

``tests/test_reliability.py`` runs the same cases under hypothesis with a fixed seed.
"""

from __future__ import annotations

import argparse
import copy
import functools
import hashlib
import json
import math
import shutil
import signal
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = [
    ROOT / "examples" / "ms372p5s_module.yaml",
    ROOT / "examples" / "pack_top_cover.yaml",
    ROOT / "examples" / "ms372p5s_team.yaml",
]
PAPER = EXAMPLES[0]
SMALL_LINE = ROOT / "tests" / "data" / "small_line.yaml"
ALB = ROOT / "benchmarks" / "data" / "salbp" / "graphs" / "Jackson.alb"
TEAM_EXAMPLE = EXAMPLES[2]
SWEEPS = sorted((ROOT / "examples" / "sweeps").glob("*.yaml")) + sorted(
    (ROOT / "benchmarks" / "sweeps").glob("*.yaml")
)  # the benchmarks' use series (in team cells too), recipes, named configurations, init

VALUES = st.one_of(
    st.sampled_from(
        [
            math.inf,
            -math.inf,
            math.nan,
            1e308,
            1e300,
            -1,
            0,
            0.5,
            1e-320,
            2**63,
            10**40,
            99,
            1000,
            1001,
            True,
            False,
            None,
            "",
            "1",
            "1:30",
            "..",
            "-",
            "--help",
            "yes",
            "\x00",
            "é" * 300,
        ]
    ),
    st.integers(-(10**20), 10**20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.integers(0, 3), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(0, 9), max_size=2),
)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def product_texts(draw: st.DrawFn) -> str:
    """The text of a mutated product file."""
    from hrcd import generate

    source = draw(st.sampled_from(["paper", "cover", "layered", "dag", "team", "generated team"]))
    if source in ("paper", "cover", "team"):
        doc = yaml.safe_load(EXAMPLES[("paper", "cover", "team").index(source)].read_text())
    elif source == "generated team":
        from hrcd.product.generate import with_team

        n, seed = draw(st.integers(1, 10)), draw(st.integers(0, 99))
        mode = draw(st.sampled_from(["layered", "dag"]))
        team = with_team(generate(n, mode, seed, fail_prob=0.2), 1 + seed % 2, 1 + seed % 3)
        doc = team.to_dict()
    else:
        n = draw(st.integers(1, 12))
        doc = generate(n, source, draw(st.integers(0, 99)), fail_prob=0.2).to_dict()  # type: ignore[arg-type]
    return mutated_text(draw, doc)


def mutated_text(draw: st.DrawFn, doc: Any, as_json: bool = False) -> str:
    """``doc`` with one to four mutations, as YAML (or JSON) text, the text itself damaged
    one time in four."""
    for _ in range(draw(st.integers(1, 4))):
        paths = _paths(doc)[1:]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        action = draw(st.sampled_from(["set", "set", "delete", "add", "duplicate"]))
        if action == "set":
            parent[key] = draw(VALUES)
        elif action == "delete":
            del parent[key]
        elif action == "add" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=6))] = draw(VALUES)
        elif action == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
    try:
        text = json.dumps(doc) if as_json else yaml.safe_dump(doc, allow_unicode=True)
    except (yaml.YAMLError, ValueError, OverflowError, TypeError):
        text = json.dumps(doc, default=str)
    if draw(st.integers(0, 3)) == 0:  # damage the text itself
        cut = draw(st.integers(0, len(text)))
        splice = draw(
            st.sampled_from(
                [
                    "",
                    "[",
                    ":",
                    "\t",
                    "- {",
                    "&a *a",
                    "!!python/object:os.system",
                    "\n" * 3,
                    "key: v\nkey: w\n",
                ]
            )
        )
        text = text[:cut] + splice + text[cut + draw(st.integers(0, 20)) :]
    return text


RUN_FILES = [
    "metrics.csv",
    "result.json",
    "config.json",
    "plan.json",
    "best_plan.json",
    "rollout.json",
    "optimum.json",
    "product.yaml",
    "checkpoint.pt",
]


@st.composite
def run_damage(draw: st.DrawFn) -> tuple[str, str, bytes | None]:
    """(file, how, bytes): which file of a finished run to damage and with what."""
    name = draw(st.sampled_from(RUN_FILES))
    how = draw(st.sampled_from(["cut", "flip", "empty", "json", "delete"]))
    payload: bytes | None = None
    if how == "json":
        payload = json.dumps(
            draw(
                st.one_of(
                    VALUES.filter(lambda v: not isinstance(v, float) or math.isfinite(v)),
                    st.dictionaries(
                        st.sampled_from(
                            ["gap", "optimum", "algo", "seed", "actions", "schedule", "episodes"]
                        ),
                        VALUES,
                        max_size=4,
                    ),
                )
            ),
            default=str,
        ).encode()
    elif how == "cut":
        payload = draw(st.integers(0, 4000)).to_bytes(4, "little")
    elif how == "flip":
        payload = bytes(draw(st.lists(st.integers(0, 255), min_size=1, max_size=8)))
    return name, how, payload


def apply_damage(run: Path, damage: tuple[str, str, bytes | None]) -> None:
    name, how, payload = damage
    path = run / name
    if not path.exists():
        return
    data = path.read_bytes()
    if how == "delete":
        path.unlink()
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "cut" and payload is not None:
        path.write_bytes(data[: int.from_bytes(payload, "little") % (len(data) + 1)])
    elif how == "flip" and payload is not None and data:
        b = bytearray(data)
        for i, x in enumerate(payload):
            b[(x * 7919 + i * 104729) % len(b)] ^= x or 1
        path.write_bytes(bytes(b))
    elif how == "json" and payload is not None:
        path.write_bytes(payload)


class HungError(Exception):
    pass


def _alarm(signum: int, frame: Any) -> None:
    raise HungError


def run_cli(args: list[str], seconds: int = 60) -> tuple[int, str, str]:
    """The command line in this process with captured output (``command.hrcd``), given
    ``seconds`` before it counts as hung: (status, stdout, stderr)."""
    from helpers.command import hrcd

    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(seconds)
    try:
        r = hrcd(*args)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return r.returncode, r.stdout, r.stderr


def classify(args: list[str], solve_json: bool = False) -> str:
    """'accepted' or 'refused'; raises AssertionError for a crash (with what it printed)."""
    try:
        code, out, err = run_cli(args)
    except HungError:
        raise
    except Exception as exc:  # an exception out of main() is a crash
        raise AssertionError(f"{args}: {type(exc).__name__}: {exc}") from exc
    if code == 2:
        assert err.count("\n") == 1 and err.startswith("hrcd: error: "), (args, err)
        assert "Traceback" not in err, (args, err)
        return "refused"
    assert code == 0, (args, code, err[-2000:])
    if solve_json:
        assert math.isfinite(json.loads(out)["objective"]), (args, out)
    return "accepted"


def snapshot(root: Path, skip: tuple[str, ...] = (".lock",)) -> dict[str, str]:
    """Every file under ``root`` with a digest of its bytes: what a refusal must not change."""
    return {
        str(f.relative_to(root)): hashlib.sha256(f.read_bytes()).hexdigest()
        for f in sorted(root.rglob("*"))
        if f.is_file() and f.name not in skip
    }


def unchanged(
    args: list[str], root: Path, solve_json: bool = False, made: Path | None = None
) -> str:
    """``classify(args)``, and a refusal leaves every file under ``root`` as it was and
    makes no directory ``made`` (the run or comparison the command would have written)."""
    before = snapshot(root)
    outcome = classify(args, solve_json)
    if outcome == "refused":
        assert snapshot(root) == before, (args, "a refused input changed files")
        assert made is None or not made.exists(), (args, "a refused command left its directory")
    return outcome


def check_product(text: str, tmp: Path) -> str:
    path = tmp / "fuzz.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    outcomes = {
        unchanged(["validate", str(path)], tmp),
        unchanged(["solve", str(path), "--time-limit", "5", "--json"], tmp, solve_json=True),
    }
    assert len(outcomes) == 1, (text[:500], outcomes)  # the file is good or bad for both
    outcome = outcomes.pop()
    rendered = unchanged(["render", str(path)], tmp)
    assert rendered == outcome, (text[:500], rendered)  # the grid world takes every product
    return outcome


def check_run(source: Path, damage: tuple[str, str, bytes | None], tmp: Path) -> str:
    run = tmp / "run"
    shutil.rmtree(run, ignore_errors=True)
    shutil.copytree(source, run, ignore=shutil.ignore_patterns(".lock", "report.html"))
    apply_damage(run, damage)
    unchanged(["plan", str(run), "--json"], run)  # never a crash (refused: no plan finishes)
    return unchanged(["report", str(run)], run)


# ------------------------------------------------------------ mid-disassembly states
STATES: list[dict[str, Any]] = [
    {"time": 0, "cost": 0.0, "done": [], "active": [], "faulty": []},
    {
        "time": 3,
        "cost": 14.0,
        "done": ["remove_upper_cover"],
        "active": [{"task": "loosen_m6_screws", "role": "robot", "left": 1}],
        "faulty": [],
    },
    {
        "time": 9,
        "cost": 40.0,
        "done": ["remove_upper_cover", "loosen_m6_screws"],
        "active": [{"task": "remove_m6_screws", "role": "human", "left": 1}],
        "faulty": [{"task": "loosen_m4_screws", "screws_left": 2}],
    },
]


TEAM_STATES: list[dict[str, Any]] = [
    {
        "time": 3,
        "cost": 20.0,
        "done": ["remove_upper_cover"],
        "active": [{"task": "loosen_m6_screws", "agent": "nutrunner_arm", "left": 1}],
        "faulty": [],
        "tools": {"gripper_arm": "gripper"},
    },
    {
        "time": 2,
        "cost": 4.0,
        "done": ["remove_upper_cover"],
        "active": [],
        "faulty": [{"task": "loosen_m6_screws", "screws_left": 3}],
        "tools": {"nutrunner_arm": "gripper", "gripper_arm": "gripper"},
    },
]


@st.composite
def state_texts(draw: st.DrawFn) -> tuple[Path, str]:
    """(product, the text of a mutated state file of it): the paper module's, or the team
    example's (agents and mounted tools), as hrcd writes them."""
    team = draw(st.booleans())
    state = copy.deepcopy(draw(st.sampled_from(TEAM_STATES if team else STATES)))
    return (TEAM_EXAMPLE if team else PAPER), mutated_text(draw, state, as_json=True)


def check_state(case: tuple[Path, str], tmp: Path) -> str:
    product, text = case
    path = tmp / "state.json"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    args = ["solve", str(product), "--from", str(path), "--time-limit", "5", "--json"]
    return unchanged(args, tmp, solve_json=True)


# ------------------------------------------------------------------------ spreadsheets
@st.composite
def sheet_cases(draw: st.DrawFn) -> tuple[str, list[list[Any]], list[list[Any]] | None, int]:
    """(format, task rows, team rows, cut): an exported product's tables with one to four
    cells, columns or rows changed, as CSV or a workbook (cut: bytes of it kept, 0 all)."""
    from hrcd import generate, load_product
    from hrcd.product.generate import with_team
    from hrcd.sheets.write import _sheets

    source = draw(st.sampled_from(["paper", "cover", "team", "generated", "generated team"]))
    if source in ("paper", "cover", "team"):
        product = load_product(EXAMPLES[("paper", "cover", "team").index(source)])
    else:
        n, seed = draw(st.integers(1, 10)), draw(st.integers(0, 99))
        product = generate(n, draw(st.sampled_from(["layered", "dag"])), seed, fail_prob=0.2)
        if source == "generated team":
            product = with_team(product, 1 + seed % 2, 1 + seed % 3, seed=seed)
    sheets = _sheets(product)
    tasks, team = sheets["tasks"], sheets.get("team")
    for _ in range(draw(st.integers(1, 4))):
        table = team if team is not None and draw(st.integers(0, 3)) == 0 else tasks
        action = draw(st.sampled_from(["cell", "cell", "cell", "column", "row", "header"]))
        r = draw(st.integers(0, len(table) - 1))
        c = draw(st.integers(0, len(table[0]) - 1))
        if action == "cell":
            value = draw(VALUES)
            table[r][c] = value if isinstance(value, (str, int, float)) else str(value)
        elif action == "column":
            for row in table:
                del row[c]
        elif action == "row":
            table.append(list(table[r]))
        else:
            table[0][c] = draw(st.sampled_from(["", "id", "by.x", "by.x.alpha", "colour", "#"]))
    fmt = draw(st.sampled_from(["csv", "xlsx"]))
    cut = draw(st.sampled_from([0, 0, 0, 1, 100, 2000]))
    return fmt, tasks, team, cut


def _write_sheet(
    fmt: str, tasks: list[list[Any]], team: list[list[Any]] | None, path: Path
) -> None:
    import csv

    if fmt == "csv":
        for rows, target in ((tasks, path), (team, path.with_name("fuzz.team.csv"))):
            if rows is None:
                target.unlink(missing_ok=True)
                continue
            with target.open("w", newline="", encoding="utf-8", errors="surrogatepass") as f:
                csv.writer(f).writerows(rows)
        return
    import openpyxl
    from openpyxl.utils.exceptions import IllegalCharacterError

    book = openpyxl.Workbook()
    book.remove(book.active)
    for name, rows in (("tasks", tasks), ("team", team)):
        if rows is None:
            continue
        ws = book.create_sheet(name)
        for row in rows:
            try:
                ws.append(row)
            except (IllegalCharacterError, ValueError):  # a workbook cannot hold that cell
                ws.append([str(v).encode("unicode_escape").decode() for v in row])
    book.save(path)


def check_sheet(case: tuple[str, list[list[Any]], list[list[Any]] | None, int], tmp: Path) -> str:
    from hrcd import load_product
    from hrcd.sheets import read_table

    fmt, tasks, team, cut = case
    path = tmp / f"fuzz.{fmt}"
    _write_sheet(fmt, tasks, team, path)
    if cut:
        path.write_bytes(path.read_bytes()[:cut])
    out = tmp / "imported.yaml"
    out.unlink(missing_ok=True)
    outcome = unchanged(["import", str(path), "--out", str(out)], tmp, made=out)
    if outcome == "accepted":  # what it wrote is the product it read
        assert load_product(out) == read_table(path)[0], (fmt, tasks[:3])
    return outcome


# ------------------------------------------------------------------------ plan files
@functools.cache
def _plans() -> list[tuple[Path, dict[str, Any]]]:
    from hrcd import load_product, solve

    return [(path, solve(load_product(path)).to_json()) for path in (PAPER, TEAM_EXAMPLE)]


@st.composite
def plan_texts(draw: st.DrawFn) -> tuple[str, str]:
    """(product file, text): a mutated plan JSON of the paper module's or the team
    example's optimum, as ``hrcd graph --plan`` reads it."""
    path, plan = draw(st.sampled_from(_plans()))
    return str(path), mutated_text(draw, copy.deepcopy(plan), as_json=True)


def check_plan(case: tuple[str, str], tmp: Path) -> str:
    product, text = case
    path = tmp / "plan.json"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    out = tmp / "graph.svg"
    out.unlink(missing_ok=True)
    return unchanged(["graph", product, "--plan", str(path), "--out", str(out)], tmp, made=out)


@functools.cache
def _line_plan() -> dict[str, Any]:
    from hrcd import load_product
    from hrcd.planning.lines import solve_line

    plan = solve_line(load_product(SMALL_LINE))
    assert plan is not None
    return plan.to_json()


@st.composite
def line_plan_texts(draw: st.DrawFn) -> str:
    """A mutated line plan JSON of the small line's optimum, as ``hrcd report DIR`` and
    ``hrcd graph LINE --plan`` read it."""
    return mutated_text(draw, copy.deepcopy(_line_plan()), as_json=True)


def check_line_plan(text: str, tmp: Path) -> str:
    run = tmp / "line"
    shutil.rmtree(run, ignore_errors=True)
    run.mkdir()
    shutil.copy(SMALL_LINE, run / "product.yaml")
    (run / "line_plan.json").write_text(text, encoding="utf-8", errors="surrogatepass")
    out = tmp / "graph.svg"
    out.unlink(missing_ok=True)
    drawn = unchanged(
        ["graph", str(SMALL_LINE), "--plan", str(run / "line_plan.json"), "--out", str(out)],
        tmp,
        made=out,
    )
    reported = unchanged(["report", str(run)], run, made=run / "report.html")
    assert drawn == reported, (text[:300], drawn, reported)  # the same plan check for both
    return drawn


# ------------------------------------------------------------------------ sweep files
@st.composite
def sweep_texts(draw: st.DrawFn) -> str:
    """The text of a mutated sweep file (the shipped ones, their products made absolute)."""
    file = draw(st.sampled_from(SWEEPS))
    doc = yaml.safe_load(file.read_text())
    doc["products"] = [
        str((file.parent / p).resolve()) if isinstance(p, str) else p
        for p in doc.get("products", [])
    ]
    return mutated_text(draw, doc)


def check_sweep(text: str, tmp: Path) -> str:
    path = tmp / "sweep.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    return unchanged(["sweep", str(path), "--check"], tmp)  # checks, starts nothing


# ------------------------------------------------------------------ --set settings
def _edges() -> dict[str, list[Any]]:
    """Each TrainConfig field's values at and beyond the ends of its range."""
    from hrcd.learn.config import TrainConfig

    out: dict[str, list[Any]] = {}
    for name, value in TrainConfig().to_dict().items():
        if isinstance(value, bool) or value is None:
            out[name] = [True, False, None, 0, "yes", value]
        elif isinstance(value, (int, float)):
            out[name] = [0, 1, 2, -1, 0.5, 1.0, 1e-9, 4096, 4097, 10**7, 10**7 + 1, 1e308]
            out[name] += [value] * 4  # the default: most cases of two settings then run
        else:
            out[name] = ["gru", "paper", "features", "attention", "numpy", "cuda", "", "x", value]
    return out


@st.composite
def setting_args(draw: st.DrawFn) -> list[str]:
    """One or two ``--set FIELD=VALUE`` (mostly real fields at their edges)."""
    edges = _edges()
    # a short run either way: a setting that would lengthen it is drawn as another field
    free = sorted(set(edges) - {"episodes", "seconds", "stop_after_optimal", "device"})
    args: list[str] = []
    for _ in range(draw(st.integers(1, 2))):
        keys = [*free, "epsilon", "", "lr "]
        key = keys[draw(st.integers(0, 2**32)) % len(keys)]  # small draws are likelier
        near = edges.get(key, [1])
        edge = near[draw(st.integers(0, 2**32)) % len(near)]
        value = draw(st.one_of(st.just(edge), st.just(edge), VALUES))
        text = value if isinstance(value, str) else json.dumps(value)
        args += ["--set", f"{key}={text}"]
    return args


def small_product(tmp: Path) -> Path:
    from hrcd import generate

    path = tmp / "small.yaml"
    if not path.exists():
        path.write_text(yaml.safe_dump(generate(4, "layered", 2).to_dict()))
    return path


def check_setting(args: list[str], tmp: Path) -> str:
    out = tmp / "set-run"
    shutil.rmtree(out, ignore_errors=True)
    train = ["train", str(small_product(tmp)), "--episodes", "16", "--seconds", "2"]
    return unchanged([*train, "--out", str(out), *args], tmp, made=out)


# ------------------------------------------------------------- command-line options
OPTION_VALUES = [
    "-1",
    "0",
    "1",
    "2",
    "0.5",
    "1e3",
    "4097",
    "10000001",
    "4294967296",
    "1e400",
    "inf",
    "-inf",
    "nan",
    "",
    "x",
    "0x10",
    "--help",
    "teams=0+2",
    "teams=pair/9+9",
    "teams=1+",
    "tasks=4-5,count=2,teams=pair/1+2",
]
"""What a hostile user types for a number (or a pool SPEC)."""
OPTIONS: list[tuple[str, ...]] = [
    ("solve", "{paper}", "--json", "--time-limit", "{}"),
    ("solve", "{paper}", "--json", "--fail-scale", "{}", "--time-limit", "5"),
    ("simulate", "{paper}", "--episodes", "{}", "--strategies", "static", "--json"),
    ("simulate", "{paper}", "--episodes", "50", "--seed", "{}", "--json"),
    ("simulate", "{paper}", "--episodes", "50", "--fail-scale", "{}", "--json"),
    ("simulate", "{paper}", "--episodes", "50", "--sweep-fail-scale", "{}", "--json"),
    ("plan", "--generalist", "--product", "{paper}", "--samples", "{}"),
    ("generate", "{}", "--out", "{tmp}/generated.yaml"),
    ("generate", "5", "--seed", "{}", "--out", "{tmp}/generated.yaml"),
    ("generate", "5", "--fail-prob", "{}", "--out", "{tmp}/generated.yaml"),
    ("train", "{small}", "--seed", "{}", "--episodes", "16", "--seconds", "2", "--out", "{run}"),
    ("train", "{small}", "--episodes", "{}", "--seconds", "2", "--out", "{run}"),
    ("train", "{small}", "--seconds", "{}", "--episodes", "16", "--out", "{run}"),
    (
        "train",
        "{small}",
        "--fail-scale",
        "{}",
        "--episodes",
        "16",
        "--seconds",
        "2",
        "--out",
        "{run}",
    ),
    ("train", "{small}", "--checkpoint-interval", "{}", "--episodes", "16", "--out", "{run}"),
    ("compare", "{small}", "--algos", "qmix", "--seeds", "{}", "--jobs", "0", "--out", "{run}"),
    ("train", "--products", "{}", "--episodes", "16", "--seconds", "2", "--out", "{run}"),
    (
        "compare",
        "{small}",
        "--algos",
        "qmix",
        "--seeds",
        "1",
        "--jobs",
        "{}",
        "--episodes",
        "16",
        "--seconds",
        "2",
        "--out",
        "{run}",
    ),
]
"""Commands with one option left open: each value of OPTION_VALUES goes there."""


@st.composite
def option_args(draw: st.DrawFn) -> tuple[tuple[str, ...], str]:
    pick = draw(st.integers(0, 2**32))  # small draws are likelier: spread them
    value = draw(st.one_of(st.just(OPTION_VALUES[pick % len(OPTION_VALUES)]), st.text(max_size=6)))
    return OPTIONS[(pick // len(OPTION_VALUES)) % len(OPTIONS)], value


def check_option(case: tuple[tuple[str, ...], str], tmp: Path) -> str:
    template, value = case
    run = tmp / "option-run"
    shutil.rmtree(run, ignore_errors=True)
    (tmp / "generated.yaml").unlink(missing_ok=True)
    fill = {"{paper}": str(PAPER), "{small}": str(small_product(tmp)), "{run}": str(run)}
    args = [
        value if part == "{}" else fill.get(part, part.replace("{tmp}", str(tmp)))
        for part in template
    ]
    return unchanged(args, tmp, solve_json=args[0] == "solve", made=run)


# ------------------------------------------------------------------------ station files
STATION_FILE = ROOT / "tests" / "data" / "station_format1.db"
"""Two finished packs of the paper module, in the first format (opened, it migrates)."""


@st.composite
def station_file_damage(draw: st.DrawFn) -> tuple[str, Any]:
    """(how, what): a station file's bytes cut or flipped, or one of its rows, its
    product, a stored plan or its format replaced through SQL."""
    how = draw(
        st.sampled_from(["cut", "flip", "event", "event", "plan", "product", "version", "drop"])
    )
    if how == "cut":
        return how, draw(st.integers(0, 70_000))
    if how == "flip":
        return how, (draw(st.integers(0, 65_535)), draw(st.integers(0, 255)))
    if how == "event":
        keys = ["role", "agent", "task", "event", "time", "screw"]
        body = draw(st.dictionaries(st.sampled_from(keys), VALUES, max_size=6))
        return how, (draw(st.integers(1, 46)), json.dumps(body, default=str))
    if how == "plan":
        return how, json.dumps(draw(VALUES), default=str)
    if how == "product":
        return how, draw(st.sampled_from(["", "name: x", "{", "tasks: []", "\x00"]))
    if how == "version":
        return how, draw(st.sampled_from([-1, 1, 3, 2**31 - 1]))
    return how, draw(st.sampled_from(["events", "packs", "meta"]))


def _damage_station_file(path: Path, how: str, what: Any) -> None:
    import sqlite3

    data = bytearray(path.read_bytes())
    if how == "cut":
        path.write_bytes(bytes(data[: what % (len(data) + 1)]))
        return
    if how == "flip":
        at, value = what
        data[at % len(data)] = value
        path.write_bytes(bytes(data))
        return
    with sqlite3.connect(path) as db:
        if how == "event":
            db.execute("UPDATE events SET event = ? WHERE seq = ?", (what[1], what[0]))
        elif how == "plan":
            db.execute("UPDATE packs SET first_plan = ? WHERE pack = 1", (what,))
        elif how == "product":
            db.execute("UPDATE meta SET value = ? WHERE key = 'product'", (what,))
        elif how == "version":
            db.execute(f"PRAGMA user_version = {int(what)}")
        else:
            db.execute(f"DROP TABLE {what}")
    db.close()


def check_station_file(case: tuple[str, Any], tmp: Path) -> str:
    """``hrcd station --replay F --json`` (which must not change F) and ``hrcd calibrate
    F PAPER``: accepted, or refused in one line with nothing written."""
    path = tmp / "station.db"
    path.write_bytes(STATION_FILE.read_bytes())
    _damage_station_file(path, *case)
    before = path.read_bytes()
    out = tmp / "records.json"
    out.unlink(missing_ok=True)
    replayed = unchanged(["station", "--replay", str(path), "--json", str(out)], tmp)
    assert path.read_bytes() == before, (case, "an export changed the station file")
    calibrated = tmp / "calibrated.yaml"
    calibrated.unlink(missing_ok=True)
    unchanged(["calibrate", str(path), str(PAPER), "--out", str(calibrated)], tmp)
    return replayed


# ------------------------------------------------------------------ the station's HTTP API
TASKS = [
    "remove_upper_cover",
    "loosen_m6_screws",
    "remove_m6_screws",
    "loosen_m4_screws",
    "remove_pcb",
    "",
    "x" * 300,
    "../../etc",
    "🔧",
]
HTTP_VALUES: list[Any] = [None, True, -1, 0, 1, 3, 10**12, 1.5, "1", [], {}, "start", "robot"]


def _requests(draw: st.DrawFn, who: list[str], by_agent: bool) -> tuple[str, str, Any]:
    """(method, path with query, JSON body or raw bytes): mostly events of every shape;
    ("FOLLOW", agent, event) works the plan as a robot or operator would (:func:`check_http`
    turns it into the event that fits the state), so that the station goes through whole
    packs. ``who``: the team's agents; ``by_agent``: events name an ``agent``, else a
    ``role``."""
    kinds = ["next", "read", "raw", "pack"] + ["event"] * 7 + ["follow"] * 6
    kind = kinds[draw(st.integers(0, 2**32)) % len(kinds)]  # small draws are likelier
    if kind == "pack":  # a pack's serial and note, of every shape
        labels = st.sampled_from(["serial", "note", "extra"])
        serial = st.one_of(st.sampled_from(["SN-1", "", "a\nb", "x" * 101]), VALUES)
        return "POST", "/api/packs", draw(st.dictionaries(labels, serial, max_size=3))
    if kind == "follow":
        agent = draw(st.sampled_from(who))
        return "FOLLOW", agent, draw(st.sampled_from(["done", "done", "fail", "blocked"]))
    if kind == "next":
        queries = ["role=human", "role=robot", "role=cat", "", "role=", "x=1"]
        queries += [f"agent={a}" for a in who] + ["agent=arm_z", "agent=", "agent=x&role=robot"]
        return "GET", f"/api/next?{draw(st.sampled_from(queries))}", None
    if kind == 1:
        return (
            "GET",
            draw(st.sampled_from(["/api/state", "/api/product", "/api/plan", "/api/nope"])),
            None,
        )
    if kind == "raw":
        raw = draw(st.sampled_from([b"{", b"[]", b"null", b"\xff\xfe", b'{"role": "human"', b"42"]))
        return "POST", "/api/events", raw
    body: dict[str, Any] = {}
    if by_agent:
        body["agent"] = draw(st.sampled_from([*who, "arm_z", "", None]))
        if draw(st.integers(0, 3)) == 0:
            body["role"] = draw(st.sampled_from(["human", "robot", "cat"]))
    else:
        body["role"] = draw(st.sampled_from(["human", "robot", "cat", None]))
    body["task"] = draw(st.sampled_from(TASKS))
    body["event"] = draw(st.sampled_from(["start", "done", "fail", "blocked", "explode"]))
    for key in ("screw", "time", "extra"):
        if draw(st.booleans()):
            body[key] = draw(st.one_of(st.sampled_from(HTTP_VALUES), VALUES))
    if draw(st.integers(0, 3)) == 0:
        del body[draw(st.sampled_from(list(body)[:3]))]
    return "POST", "/api/events", body


@st.composite
def http_requests(draw: st.DrawFn) -> tuple[str, str, Any]:
    """Requests to the pair's station (events by role)."""
    return _requests(draw, ["human", "robot"], by_agent=False)


TEAM_AGENTS = ["operator", "nutrunner_arm", "gripper_arm"]
"""The team of ``examples/ms372p5s_team.yaml``."""


@st.composite
def team_http_requests(draw: st.DrawFn) -> tuple[str, str, Any]:
    """Requests to a team's station (events by agent)."""
    return _requests(draw, TEAM_AGENTS, by_agent=True)


STATION_ROLES = {
    "operator": ("--operator",),
    "viewer": ("--viewer",),
    "nutrunner": ("--agent", "nutrunner_arm"),
    "admin": ("--admin",),
}
"""The credentials the team station's requests are also sent with (one per role)."""


@st.composite
def role_http_requests(draw: st.DrawFn) -> tuple[str, tuple[str, str, Any]]:
    """A team station's request, sent with one role's credential."""
    return draw(st.sampled_from(sorted(STATION_ROLES))), draw(team_http_requests())


_ROLE_CLIENTS: dict[tuple[str, str], Any] = {}


def _as_role(station: Any, role: str) -> Any:
    """A station whose requests carry ``role``'s credential (made once, in its file)."""
    key = (str(station.db), role)
    if key not in _ROLE_CLIENTS:
        import httpx

        secret_file = station.tmp / f"fuzz-{role}.secret"
        if not secret_file.exists():
            args = ["credentials", "add", f"fuzz-{role}", "--db", str(station.db)]
            code, _, err = run_cli([*args, *STATION_ROLES[role], "--secret-file", str(secret_file)])
            assert code == 0, err
        headers = {"Authorization": f"Bearer {secret_file.read_text().strip()}"}
        _ROLE_CLIENTS[key] = httpx.Client(base_url=station.url, headers=headers)

    class _Role:
        http = _ROLE_CLIENTS[key]

        @staticmethod
        def state() -> dict[str, Any]:
            return dict(station.state())

    return _Role()


def check_role_http(station: Any, case: tuple[str, tuple[str, str, Any]]) -> str:
    """:func:`check_http` with one role's credential: a refusal (403 among them) changes
    nothing."""
    role, request = case
    return check_http(_as_role(station, role), request)


def _follow(station: Any, state: dict[str, Any], who: str, event: str) -> tuple[str, str, Any]:
    """The request a worker following the plan sends now: start its next task, or end
    (done; for a robot maybe fail or blocked) the one it is doing; a finished pack is
    followed by the next pack."""
    if state["finished"]:
        return "POST", "/api/packs", {}
    nxt = station.http.get("/api/next", params={"agent": who}).json()
    doing = next((a for a in state["active"] if (a.get("agent") or a["role"]) == who), None)
    if doing is not None:
        ending = event if doing["role"] == "robot" else "done"
        at = state["time"] + doing["left"]
        body = {"agent": who, "task": doing["task"], "event": ending, "time": at}
        return "POST", "/api/events", body
    if nxt.get("action") == "start":
        body = {"agent": who, "task": nxt["task"], "event": "start", "time": state["time"]}
        return "POST", "/api/events", body
    return "GET", "/api/state", None


PROVEN_KEYS = ("plan", "changes")
"""What a station's background proof may put in place at any moment, between any two
requests: a plan proven optimal, no worse than the one answered, and what it changed."""


def unchanged_but_a_proof(before: dict[str, Any], after: dict[str, Any]) -> bool:
    """``after`` is ``before``, or ``before`` with its answered plan replaced by a proof."""
    rest = [{k: v for k, v in state.items() if k not in PROVEN_KEYS} for state in (before, after)]
    if rest[0] != rest[1]:
        return False
    if after["plan"] == before["plan"]:
        return bool(after["changes"] == before["changes"])
    old, new = before["plan"], after["plan"]
    return bool(old and new and new["optimal"] and new["objective"] <= old["objective"] + 1e-9)


def check_http(station: Any, request: tuple[str, str, Any]) -> str:
    """Accepted (2xx) or refused (4xx, one line, the state unchanged); a 5xx, a dropped
    connection or a state that no longer reads is a crash."""
    method, path, body = request
    before = station.state()
    if method == "FOLLOW":
        method, path, body = _follow(station, before, path, body)
    # as a client would send them: Python's JSON writes NaN and Infinity, which JSON has not
    content = body if isinstance(body, bytes) else json.dumps(body).encode()
    r = station.http.request(
        method, path, content=content, headers={"Content-Type": "application/json"}
    )
    assert r.status_code < 500, (request, r.status_code, r.text[:300])
    after = station.state()  # it still answers
    if r.status_code >= 400:
        assert "\n" not in r.text, (request, r.text[:300])
        assert unchanged_but_a_proof(before, after), (
            request,
            "a refused request changed the state",
        )
        return "refused"
    assert 200 <= r.status_code < 300, (request, r.status_code)
    return "accepted"


OPCUA_ARGS: list[Any] = [None, True, -1, 0, 3, 2**40, 1.5, "", "x" * 300, "a\nb", b"\xff"]
"""Plain Python values, sent as asyncua types them (int: Int64, float: Double, ...)."""


def _int32(v: int) -> Any:
    from asyncua import ua

    return ua.Variant(v, ua.VariantType.Int32)


@st.composite
def opcua_calls(draw: st.DrawFn) -> tuple[str, str, list[Any]]:
    """(object, method, arguments) for the pair station's OPC UA server: methods of every
    agent (and of none) with arguments of every type, count and range; ("FOLLOW", agent,
    event) works the plan over OPC UA as :func:`_follow` does over HTTP."""
    if draw(st.integers(0, 2**32)) % 2 == 0:  # as often as not (small draws are likelier)
        agent = draw(st.sampled_from(["human", "robot"]))
        return "FOLLOW", agent, [draw(st.sampled_from(["done", "done", "fail", "blocked"]))]
    where = draw(st.sampled_from(["Agents/human", "Agents/robot", "Agents/arm_z", ""]))
    method = draw(st.sampled_from(["Start", "Done", "Fail", "Blocked", "NextPack", "Explode"]))
    ints = st.sampled_from([-2, -1, 0, 1, 2, 5, 1000, 1001, 10**7 + 1, 2**31 - 1]).map(_int32)
    arrays = st.lists(st.integers(-3, 3), min_size=1, max_size=3)  # an Int64 array
    one = st.one_of(st.sampled_from(TASKS), ints, st.sampled_from(OPCUA_ARGS), arrays)
    return where, method, draw(st.lists(one, max_size=4))


def check_opcua(station: Any, call: tuple[str, str, list[Any]]) -> str:
    """Accepted (Good) or refused (a Bad status with the reason in a LastError, the state
    unchanged); an unexpected or internal error, a lost session or an address space that
    no longer agrees with the HTTP state is a crash."""
    from asyncua import ua

    from hrcd.station.opcua_space import NAMESPACE, node_id

    client = station.ua()
    ns = client.get_namespace_index(NAMESPACE)
    where, method, args = call
    before = station.state()
    if where == "FOLLOW":
        _, path, body = _follow(station, before, method, args[0])
        if path == "/api/state":
            return "accepted"
        if path == "/api/packs":
            where, method, args = "", "NextPack", ["", ""]
        else:
            where, method = f"Agents/{body['agent']}", body["event"].capitalize()
            args = [body["task"], *([_int32(0)] if method == "Fail" else []), _int32(body["time"])]
    parent = node_id("Station" + (f"/{where}" if where else ""), ns)
    try:
        client.get_node(parent).call_method(
            node_id(f"Station/{where}/{method}".replace("//", "/"), ns), *args
        )
        outcome = "accepted"
    except ua.UaStatusCodeError as exc:
        name = type(exc).__name__
        assert name not in ("BadUnexpectedError", "BadInternalError"), (call, name)
        assert unchanged_but_a_proof(before, station.state()), (
            call,
            "a refused call changed the state",
        )
        outcome = "refused"
    after = station.state()
    seen = json.loads(client.get_node(node_id("Station/State", ns)).read_value())
    assert seen == after, (call, "OPC UA and HTTP disagree")
    return outcome


def finished_run(tmp: Path) -> Path:
    from hrcd import generate, load_product
    from hrcd.learn.training import run_training

    product = tmp / "p.yaml"
    product.write_text(yaml.safe_dump(generate(4, "layered", 2).to_dict()))
    run = tmp / "finished"
    run_training(load_product(product), product, run, episodes=48, num_envs=8, eval_interval=8)
    return run


@st.composite
def line_texts(draw: st.DrawFn) -> str:
    """The text of a mutated line file: a small line of three layouts, or an imported
    SALBP-1 or SALBP-2 instance."""
    from hrcd.product.alb import read_alb

    source = draw(st.sampled_from(["small", "salbp1", "salbp2"]))
    if source == "small":
        doc = yaml.safe_load(SMALL_LINE.read_text())
    else:
        doc = read_alb(ALB, 4 if source == "salbp2" else None)[1]
    return mutated_text(draw, doc)


def check_line(text: str, tmp: Path) -> str:
    path = tmp / "line.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    outcomes = {
        unchanged(["validate", str(path)], tmp),
        unchanged(["solve", str(path), "--time-limit", "5", "--json"], tmp, solve_json=True),
    }
    assert len(outcomes) == 1, (text[:500], outcomes)
    return outcomes.pop()


@st.composite
def alb_texts(draw: st.DrawFn) -> tuple[str, bool]:
    """A line-balancing instance with one to four of its lines replaced, deleted, doubled
    or cut (numbers out of range, words, OR relations, tags), and whether to import it as
    SALBP-2."""
    rows = ALB.read_text().splitlines()
    for _ in range(draw(st.integers(1, 4))):
        k = draw(st.integers(0, len(rows) - 1))
        how = draw(st.sampled_from(["replace", "delete", "double", "cut"]))
        if how == "delete":
            del rows[k]
        elif how == "double":
            rows.insert(k, rows[k])
        elif how == "cut":
            rows = rows[:k]
        else:
            rows[k] = draw(
                st.sampled_from(
                    [
                        "1 2 2",
                        "3,1",
                        "0 5",
                        "4 -1",
                        "x y",
                        "99999999999",
                        "<task times>",
                        "<end",
                        "2 0",
                        "1,12",
                        "5 5 5 5",
                        "",
                        "<hazardous>",
                        "1 100001",
                    ]
                )
                | st.text(max_size=12)
            )
    return "\n".join(rows) + "\n", draw(st.booleans())


def check_alb(case: tuple[str, bool], tmp: Path) -> str:
    text, salbp2 = case
    path = tmp / "case.alb"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    out = tmp / "imported.yaml"
    extra = ["--stations", "4"] if salbp2 else []
    outcome = unchanged(["import", str(path), "--out", str(out), *extra], tmp)
    if outcome == "accepted":
        assert classify(["solve", str(out), "--time-limit", "5", "--json"], True) == "accepted"
        out.unlink()
    return outcome


SURFACES: list[tuple[str, Any, float]] = [
    ("product files", product_texts, 1.0),
    ("line files", line_texts, 0.3),
    (".alb files", alb_texts, 0.3),
    ("line plan files", line_plan_texts, 0.2),
    ("state files", state_texts, 0.5),
    ("sweep files", sweep_texts, 0.5),
    ("spreadsheets", sheet_cases, 0.5),
    ("plan files", plan_texts, 0.2),
    ("--set settings", setting_args, 0.1),
    ("options", option_args, 0.2),
    ("run directories", run_damage, 1 / 3),
    ("station files", station_file_damage, 0.2),
    ("station HTTP", http_requests, 1.0),
    ("team station HTTP", team_http_requests, 0.5),
    ("station HTTP by role", role_http_requests, 0.5),
    ("station OPC UA", opcua_calls, 0.3),
]
"""Each surface's case strategy and its share of ``--cases``."""


def checker(
    surface: str, tmp: Path, run: Path, station: Any, team_station: Any = None
) -> Callable[[Any], str]:
    """The check of one case of ``surface`` (``team_station``: a station of the team
    example, for its surface)."""
    return {
        "product files": lambda case: check_product(case, tmp),
        "line files": lambda case: check_line(case, tmp),
        ".alb files": lambda case: check_alb(case, tmp),
        "line plan files": lambda case: check_line_plan(case, tmp),
        "state files": lambda case: check_state(case, tmp),
        "sweep files": lambda case: check_sweep(case, tmp),
        "spreadsheets": lambda case: check_sheet(case, tmp),
        "plan files": lambda case: check_plan(case, tmp),
        "--set settings": lambda case: check_setting(case, tmp),
        "options": lambda case: check_option(case, tmp),
        "run directories": lambda case: check_run(run, case, tmp),
        "station files": lambda case: check_station_file(case, tmp),
        "station HTTP": lambda case: check_http(station, case),
        "team station HTTP": lambda case: check_http(team_station, case),
        "station HTTP by role": lambda case: check_role_http(team_station, case),
        "station OPC UA": lambda case: check_opcua(station, case),
    }[surface]


def fuzz(
    surface: str, strategy: Any, cases: int, check: Callable[[Any], str]
) -> tuple[Counter[str], list[str]]:
    """``cases`` cases of one surface under hypothesis (fixed seed): the outcome counts and
    the first crashes."""
    counts: Counter[str] = Counter()
    crashes: list[str] = []

    @settings(
        max_examples=cases,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(case=strategy())
    def one(case: Any) -> None:
        try:
            counts[check(case)] += 1
        except HungError:
            counts["hung"] += 1
        except AssertionError as exc:
            counts["crashed"] += 1
            crashes.append(f"{surface}: {str(exc)[:300]}")

    one()
    return counts, crashes


def main() -> None:
    from helpers.stations import Station

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--cases", type=int, default=1000, help="product cases; the other surfaces in proportion"
    )
    ap.add_argument("--only", help="one surface, by its name in the table")
    args = ap.parse_args()
    rows, crashes = [], []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        run = finished_run(tmp)
        station = Station(tmp / "station-dir", opcua=True)
        station.tmp.mkdir()
        station.start()
        team_station = Station(tmp / "team-station-dir", TEAM_EXAMPLE)
        team_station.tmp.mkdir()
        team_station.start()
        try:
            for name, strategy, share in SURFACES:
                if args.only and name != args.only:
                    continue
                work = tmp / "work"
                work.mkdir(exist_ok=True)
                n = max(1, round(args.cases * share))
                check = checker(name, work, run, station, team_station)
                began = time.perf_counter()
                counts, found = fuzz(name, strategy, n, check)
                rows.append((name, counts, time.perf_counter() - began))
                crashes += found
        finally:
            station.kill(signal.SIGTERM)
            team_station.kill(signal.SIGTERM)
    print(f"| {'surface':<17} | cases | refused | accepted | crashed | hung | seconds |")
    print(f"|{'-' * 19}|------:|--------:|---------:|--------:|-----:|--------:|")
    total: Counter[str] = Counter()
    for name, c, seconds in rows:
        total.update(c)
        print(
            f"| {name:<17} | {sum(c.values()):>5} | {c['refused']:>7} | {c['accepted']:>8} "
            f"| {c['crashed']:>7} | {c['hung']:>4} | {seconds:>7.1f} |"
        )
    print(
        f"| {'all':<17} | {sum(total.values()):>5} | {total['refused']:>7} | "
        f"{total['accepted']:>8} | {total['crashed']:>7} | {total['hung']:>4} | "
        f"{sum(r[2] for r in rows):>7.1f} |"
    )
    for c in crashes[:20]:
        print("CRASH", c)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src"))
    sys.path.insert(0, str(ROOT / "tests"))  # run as a script: the helpers package
    main()
