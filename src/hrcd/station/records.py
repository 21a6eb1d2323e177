"""``hrcd station --replay DB``: a station file's events as a step table, and its J; with
``--csv``/``--json`` its pack records (serial, events, planned against realized J)."""

from __future__ import annotations

import csv
import io
from datetime import UTC, datetime
from typing import Any

from rich.console import Console
from rich.table import Table

from hrcd.planning.plan import names_agents
from hrcd.product import Product
from hrcd.station.ledger import Ledger, LedgerError
from hrcd.station.machine import Machine

__all__ = ["pack_records", "print_replay", "records_csv"]


def print_replay(console: Console, ledger: Ledger) -> None:
    product = ledger.product()
    if product is None:
        raise LedgerError(f"{ledger.path}: an empty station file (no product)")
    for pack in ledger.packs():
        _print_pack(console, ledger, product, pack)


def _print_pack(console: Console, ledger: Ledger, product: Product, pack: int) -> None:
    first = ledger.first_plan(product, pack)
    machine = Machine(product)
    serial, _ = ledger.labels(pack)
    label = f" (serial {serial})" if serial else ""
    table = Table(title=f"{product.name} — pack {pack}{label} of {ledger.path}")
    who = "agent" if names_agents(product) else "role"
    for col in ("#", "step", "s", who, "task", "event", "sent by", "charged so far", "J so far"):
        table.add_column(col)
    for rec in ledger.replay(machine, pack):
        ev = rec.event
        what = ev.event + (f" (screw {ev.screw})" if ev.screw is not None else "")
        table.add_row(
            str(rec.seq),
            str(ev.time),
            f"{ev.time * product.step_seconds:g}",
            ev.who,
            ev.task,
            what,
            rec.sender or "—",
            f"{machine.cost:.2f}",
            f"{machine.objective_so_far():.2f}",
        )
    console.print(table)
    if machine.finished:
        j = machine.objective_so_far()
        console.print(
            f"pack {pack}: realized J = {j:.2f} (finished at step {machine.finished_at}); the "
            f"first plan's J = {first.objective:.2f} ({j - first.objective:+.2f})",
            highlight=False,
        )
    else:
        console.print(
            f"pack {pack}: not finished: {len(product.tasks) - len(machine.done)} task(s) left "
            f"at step {machine.time}; J so far {machine.objective_so_far():.2f}; the first "
            f"plan's J = {first.objective:.2f}",
            highlight=False,
        )


def pack_records(ledger: Ledger) -> list[dict[str, Any]]:
    """Each pack of a station file as a record: serial and note, when it started, every
    event with its step, seconds and wall-clock time and who reported it, the failures,
    and the planned against the realized J and makespan (None while unfinished)."""
    product = ledger.product()
    if product is None:
        raise LedgerError(f"{ledger.path}: an empty station file (no product)")
    out = []
    for pack in ledger.packs():
        first = ledger.first_plan(product, pack)
        serial, note = ledger.labels(pack)
        machine = Machine(product)
        events = []
        for rec in ledger.replay(machine, pack):
            ev = rec.event
            events.append(
                {
                    "seq": rec.seq,
                    "step": ev.time,
                    "seconds": ev.time * product.step_seconds,
                    "wall": _iso(rec.wall),
                    "agent": ev.who,
                    "role": ev.role,
                    "task": ev.task,
                    "event": ev.event,
                    "screw": ev.screw,
                    "sender": rec.sender,
                }
            )
        done = machine.finished
        out.append(
            {
                "pack": pack,
                "serial": serial,
                "note": note,
                "started": _iso(ledger.started(pack)),
                "finished": done,
                "planned_objective": first.objective,
                "planned_makespan": first.makespan,
                "objective": machine.objective_so_far() if done else None,
                "makespan": machine.finished_at if done else None,
                "failures": sum(e["event"] == "fail" for e in events),
                "blocked": sorted(machine.blocked),
                "events": events,
            }
        )
    return out


CSV_PACK_COLUMNS = (
    "pack",
    "serial",
    "note",
    "started",
    "finished",
    "planned_objective",
    "planned_makespan",
    "objective",
    "makespan",
    "failures",
)
CSV_EVENT_COLUMNS = (
    "seq",
    "step",
    "seconds",
    "wall",
    "agent",
    "role",
    "task",
    "event",
    "screw",
    "sender",
)
"""``sender``: the credential that posted the event (empty in a file of format 1 or 2)."""


def records_csv(records: list[dict[str, Any]]) -> str:
    """One row per event, its pack's columns first (a pack without events: one row)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*CSV_PACK_COLUMNS, *CSV_EVENT_COLUMNS])
    for r in records:
        head = ["" if r[c] is None else r[c] for c in CSV_PACK_COLUMNS]
        for e in r["events"] or [dict.fromkeys(CSV_EVENT_COLUMNS)]:
            w.writerow([*head, *("" if e[c] is None else e[c] for c in CSV_EVENT_COLUMNS)])
    return buf.getvalue()


def _iso(wall: float) -> str:
    return datetime.fromtimestamp(wall, tz=UTC).isoformat(timespec="milliseconds")
