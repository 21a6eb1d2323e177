"""``hrcd station --replay DB``: a station file's events as a step table, and its J."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from hrcd.product import Product
from hrcd.station.ledger import Ledger, LedgerError
from hrcd.station.machine import Machine

__all__ = ["print_replay"]


def print_replay(console: Console, ledger: Ledger) -> None:
    product = ledger.product()
    if product is None:
        raise LedgerError(f"{ledger.path}: an empty station file (no product)")
    for pack in ledger.packs():
        _print_pack(console, ledger, product, pack)


def _print_pack(console: Console, ledger: Ledger, product: Product, pack: int) -> None:
    first = ledger.first_plan(product, pack)
    machine = Machine(product)
    table = Table(title=f"{product.name} — pack {pack} of {ledger.path}")
    who = "role" if product.is_pair else "agent"
    for col in ("#", "step", "s", who, "task", "event", "charged so far", "J so far"):
        table.add_column(col)
    for rec in ledger.records(pack):
        machine.apply(rec.event)
        ev = rec.event
        what = ev.event + (f" (screw {ev.screw})" if ev.screw is not None else "")
        table.add_row(
            str(rec.seq),
            str(ev.time),
            f"{ev.time * product.step_seconds:g}",
            ev.who,
            ev.task,
            what,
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
