"""Reading the ``.alb`` files of SALBPGen and of the published line-balancing data sets
(Scholl's SALBP-1 and SALBP-2 instances) into line product files.

The format is sections opened by a tag line: ``<number of tasks>`` (n), ``<cycle time>``
(c), ``<task times>`` (lines "i t", tasks 1..n, integers >= 1), ``<precedence relations>``
(lines "i,j", "i j" or "i j 1": task i before task j), and ``<end>``. Tags are read without
regard to case. Other sections (``<order strength>``, ``<hazardous>``, ``<Demand>``, ...)
are skipped and named in the notes. A relation with a third field 2 is an OR relation
(some disassembly data sets have them), which a product file cannot say: refused.

The product is SALBP-1 (the fewest stations at cycle time c: one worker per station, J =
the number of stations) or, given ``stations`` m, SALBP-2 (the shortest cycle of m
stations: J = C).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hrcd.product.model import Product, ProductError
from hrcd.product.parse import parse_product
from hrcd.product.schema import MAX_FILE_BYTES, MAX_LINE_DURATION, MAX_TASKS

__all__ = ["read_alb"]

_KNOWN = ("<number of tasks>", "<cycle time>", "<task times>", "<precedence relations>", "<end>")


def read_alb(path: Path, stations: int | None = None) -> tuple[Product, dict[str, Any], list[str]]:
    """The line product of an ``.alb`` file, its document (what ``hrcd import`` writes) and
    notes (the sections skipped). Every problem is one :class:`ProductError` line naming
    the file and the line number."""
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ProductError(f"{path}: larger than {MAX_FILE_BYTES // 2**20} MiB")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProductError(f"{path}: cannot read it ({type(exc).__name__})") from None
    sections: dict[str, list[tuple[int, str]]] = {}
    notes: list[str] = []
    current: str | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        row = raw.strip()
        if not row:
            continue
        if row.startswith("<"):
            tag = row.lower()
            if not tag.endswith(">"):
                raise ProductError(f"{path}:{number}: a section tag ends with '>'")
            if tag in sections:
                raise ProductError(f"{path}:{number}: section {row} given twice")
            if tag == "<end>":
                break
            current = tag
            sections[tag] = []
            if tag not in _KNOWN:
                notes.append(f"skipped section {row}")
            continue
        if current is None:
            raise ProductError(f"{path}:{number}: text before the first section")
        sections[current].append((number, row))
    n = _single(path, sections, "<number of tasks>", 1, MAX_TASKS)
    cycle = None if stations is not None else _single(path, sections, "<cycle time>", 1, 10**8)
    times = _times(path, sections, n)
    after = _relations(path, sections, n)
    tasks = [
        {
            "id": f"t{i}",
            "base_cost": 0,
            "human": {"cost": 0, "duration": times[i]},
            "robot": None,
            **({"after": [f"t{p}" for p in after[i]]} if after[i] else {}),
        }
        for i in range(1, n + 1)
    ]
    if stations is None:
        line: dict[str, Any] = {"cycle_time": cycle, "station_cost": 1}
        words = f"SALBP-1 at cycle time {cycle}: J = the number of stations"
    else:
        if not 1 <= stations <= n:
            raise ProductError(f"{path}: --stations must be 1..{n} (the tasks), got {stations}")
        line = {"stations": stations}
        words = f"SALBP-2 with {stations} stations: J = the cycle time"
    document: dict[str, Any] = {
        "name": path.stem,
        "description": f"{words} (imported from {path.name})",
        "time_cost": 0 if stations is None else 1,
        "team": [{"id": "worker", "kind": "human"}],
        "line": line,
        "tasks": tasks,
    }
    return parse_product(document, source=str(path)), document, notes


def _single(
    path: Path, sections: dict[str, list[tuple[int, str]]], tag: str, low: int, high: int
) -> int:
    lines = sections.get(tag)
    if not lines:
        raise ProductError(f"{path}: no {tag} section (or it is empty)")
    number, text = lines[0]
    if len(lines) > 1:
        raise ProductError(f"{path}:{lines[1][0]}: {tag} holds one number")
    return _int(path, number, text, low, high, tag)


def _int(path: Path, number: int, text: str, low: int, high: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise ProductError(f"{path}:{number}: {what}: '{text[:40]}' is not an integer") from None
    if not low <= value <= high:
        raise ProductError(f"{path}:{number}: {what}: {value} is not in {low}..{high}")
    return value


def _times(path: Path, sections: dict[str, list[tuple[int, str]]], n: int) -> dict[int, int]:
    times: dict[int, int] = {}
    for number, text in sections.get("<task times>", []):
        parts = text.split()
        if len(parts) != 2:
            raise ProductError(f"{path}:{number}: a task time is 'task time', got '{text[:40]}'")
        task = _int(path, number, parts[0], 1, n, "task")
        if task in times:
            raise ProductError(f"{path}:{number}: task {task} has two times")
        times[task] = _int(path, number, parts[1], 1, MAX_LINE_DURATION, "task time")
    missing = next((i for i in range(1, n + 1) if i not in times), None)
    if missing is not None:
        raise ProductError(f"{path}: task {missing} has no time in <task times>")
    return times


def _relations(
    path: Path, sections: dict[str, list[tuple[int, str]]], n: int
) -> dict[int, list[int]]:
    after: dict[int, list[int]] = {i: [] for i in range(1, n + 1)}
    for number, text in sections.get("<precedence relations>", []):
        parts = text.replace(",", " ").split()
        if len(parts) not in (2, 3):
            raise ProductError(f"{path}:{number}: a relation is 'i,j', got '{text[:40]}'")
        if len(parts) == 3 and parts[2] != "1":
            if parts[2] == "2":
                raise ProductError(
                    f"{path}:{number}: an OR relation (third field 2): a product file has "
                    "AND precedence only"
                )
            raise ProductError(
                f"{path}:{number}: the third field of a relation is 1, not '{parts[2][:20]}'"
            )
        first = _int(path, number, parts[0], 1, n, "task")
        then = _int(path, number, parts[1], 1, n, "task")
        if first == then:
            raise ProductError(f"{path}:{number}: task {first} cannot come before itself")
        if first not in after[then]:
            after[then].append(first)
    return after
