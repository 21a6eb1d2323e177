"""The station's SQLite file: the product, the first plan and every accepted event.

WAL journal, ``synchronous=FULL``: an event is committed (with the state and plan after it)
in one transaction before the station answers, so a ``kill -9`` loses nothing that was
acknowledged. Opening an existing file replays its events through the same state machine
and takes the last stored plan, so a restarted station is where it was, with the same plan.

    meta(key PRIMARY KEY, value)                    product (its YAML)
    packs(pack PRIMARY KEY, started, first_plan, serial, note)
                                                    one row per disassembly (pack 1, 2, ...)
    events(seq PRIMARY KEY, pack, wall, event, state, plan)    event, state, plan: JSON

The file's format is its ``user_version`` (:data:`LEDGER_VERSION`); opening a file of an
older format migrates it in place, in one transaction (format 1 had no serial and note).
A file of a newer format is refused in one line.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from hrcd.planning.plan import Plan, ScheduledTask, ToolChange
from hrcd.product import ROLES, Product, ProductError, parse_product
from hrcd.station.credentials import Credentials
from hrcd.station.errors import StationError, Unavailable
from hrcd.station.machine import Conflict, Event, Machine

__all__ = ["LEDGER_VERSION", "Ledger", "LedgerError", "Record"]

LEDGER_VERSION = 3
"""The station file's format: 1 the first; 2 adds each pack's serial and note; 3 the
credentials and each event's sender."""


class LedgerError(StationError):
    """The station file is unreadable or belongs to another product (one line)."""


@dataclass(frozen=True)
class Record:
    seq: int
    wall: float
    event: Event
    state: dict[str, Any]
    plan: dict[str, Any] | None
    sender: str | None = None
    """The credential that posted the event (None in a file of format 1 or 2)."""


_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS packs (
    pack INTEGER PRIMARY KEY, started REAL NOT NULL, first_plan TEXT NOT NULL,
    serial TEXT, note TEXT
);
CREATE TABLE IF NOT EXISTS events (
    seq INTEGER PRIMARY KEY, pack INTEGER NOT NULL, wall REAL NOT NULL, event TEXT NOT NULL,
    state TEXT NOT NULL, plan TEXT, sender TEXT
);
"""


class Ledger:
    """A station file; ``migrate=False`` reads one of an older format as it is (for
    ``--replay``, which changes nothing)."""

    def __init__(self, path: Path, *, migrate: bool = True) -> None:
        self.path = path
        try:
            self.db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
            if migrate:
                self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            version = int(self.db.execute("PRAGMA user_version").fetchone()[0])
            if version > LEDGER_VERSION:
                raise LedgerError(
                    f"{path}: a station file of format {version}, newer than this hrcd's "
                    f"({LEDGER_VERSION}): open it with a newer hrcd"
                )
            self.version = version
            tables = {str(r[0]) for r in self.db.execute("SELECT name FROM sqlite_master")}
            if not migrate and not {"meta", "packs", "events"} <= tables:
                raise LedgerError(f"{path}: not a station file (no meta, packs and events)")
            if migrate:
                with self._transaction():  # executescript would commit: one at a time
                    for statement in _SCHEMA.split(";"):
                        if statement.strip():
                            self.db.execute(statement)
                    self._migrate()
                self.version = LEDGER_VERSION
        except sqlite3.OperationalError as exc:
            if "readonly" in str(exc) or "read-only" in str(exc):
                raise LedgerError(
                    f"{path}: the station file cannot be written (read-only): make it "
                    "writable, or give another --db"
                ) from None
            raise LedgerError(f"{path}: not a station file ({exc})") from None
        except sqlite3.DatabaseError as exc:
            raise LedgerError(f"{path}: not a station file ({exc})") from None

    def _migrate(self) -> None:
        """Bring a file of an older format to :data:`LEDGER_VERSION` (inside a transaction)."""
        columns = {str(r[1]) for r in self.db.execute("PRAGMA table_info(packs)")}
        for column in ("serial", "note"):  # format 1 -> 2
            if column not in columns:
                self.db.execute(f"ALTER TABLE packs ADD COLUMN {column} TEXT")
        events = {str(r[1]) for r in self.db.execute("PRAGMA table_info(events)")}
        if "sender" not in events:  # format 2 -> 3 (the credentials table: CREATE above)
            self.db.execute("ALTER TABLE events ADD COLUMN sender TEXT")
        Credentials.create_table(self.db)
        self.db.execute(f"PRAGMA user_version = {LEDGER_VERSION}")

    def close(self) -> None:
        self.db.close()

    # ----------------------------------------------------------------- product, packs
    def meta(self, key: str) -> str | None:
        row = self._one("SELECT value FROM meta WHERE key = ?", (key,))
        return None if row is None else str(row[0])

    def create(self, product: Product, first: Plan) -> float:
        """A new station for ``product`` and its first pack; returns the pack's start."""
        text = yaml.safe_dump(product.to_dict(), sort_keys=False)
        with self._transaction():
            self.db.execute("INSERT INTO meta (key, value) VALUES ('product', ?)", (text,))
            return self._insert_pack(1, first)

    def new_pack(self, first: Plan) -> tuple[int, float]:
        """The next pack (the same product, a fresh disassembly): its number and start."""
        with self._transaction():
            pack = self.current_pack() + 1
            return pack, self._insert_pack(pack, first)

    def _insert_pack(self, pack: int, first: Plan) -> float:
        started = time.time()
        self.db.execute(
            "INSERT INTO packs (pack, started, first_plan) VALUES (?, ?, ?)",
            (pack, started, json.dumps(first.to_json())),
        )
        return started

    def label(self, pack: int, serial: str | None, note: str | None) -> None:
        """Give ``pack`` the serial and note the operator scanned or typed."""
        with self._transaction():
            self.db.execute(
                "UPDATE packs SET serial = ?, note = ? WHERE pack = ?", (serial, note, pack)
            )

    def labels(self, pack: int) -> tuple[str | None, str | None]:
        """(serial, note) of ``pack`` (none in a file of format 1)."""
        if self.version < 2:
            self.started(pack)  # the pack exists
            return None, None
        row = self._one("SELECT serial, note FROM packs WHERE pack = ?", (pack,))
        if row is None:
            raise LedgerError(f"{self.path}: no pack {pack}")
        return row[0], row[1]

    def current_pack(self) -> int:
        row = self._one("SELECT MAX(pack) FROM packs")
        return int(row[0] or 0)

    def packs(self) -> list[int]:
        return [int(r[0]) for r in self._rows("SELECT pack FROM packs ORDER BY pack")]

    def product(self) -> Product | None:
        text = self.meta("product")
        if text is None:
            return None
        try:
            return parse_product(yaml.safe_load(text), source=f"{self.path} (its product)")
        except (yaml.YAMLError, ProductError) as exc:
            raise LedgerError(f"{self.path}: its product is damaged ({exc})") from None

    def started(self, pack: int) -> float:
        row = self._one("SELECT started FROM packs WHERE pack = ?", (pack,))
        if row is None:
            raise LedgerError(f"{self.path}: no pack {pack}")
        return float(row[0])

    def first_plan(self, product: Product, pack: int) -> Plan:
        row = self._one("SELECT first_plan FROM packs WHERE pack = ?", (pack,))
        return self._plan(product, None if row is None else str(row[0]))

    # ------------------------------------------------------------------------- events
    def append(
        self,
        pack: int,
        event: Event,
        state: dict[str, Any],
        plan: Plan | None,
        sender: str | None = None,
    ) -> None:
        with self._transaction():
            self.db.execute(
                "INSERT INTO events (pack, wall, event, state, plan, sender) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (
                    pack,
                    time.time(),
                    json.dumps(event.to_json()),
                    json.dumps(state),
                    None if plan is None else json.dumps(plan.to_json()),
                    sender,
                ),
            )

    def replace_plan(self, pack: int, plan: Plan) -> None:
        """Store ``plan`` as the plan after ``pack``'s last event (a better one, proven
        after the event was answered)."""
        with self._transaction():
            self.db.execute(
                "UPDATE events SET plan = ? WHERE seq = "
                "(SELECT MAX(seq) FROM events WHERE pack = ?)",
                (json.dumps(plan.to_json()), pack),
            )

    def count(self, pack: int) -> int:
        row = self._one("SELECT COUNT(*) FROM events WHERE pack = ?", (pack,))
        return int(row[0])

    def records(self, pack: int) -> Iterator[Record]:
        sender = "sender" if self.version >= 3 else "NULL"
        rows = self._rows(
            f"SELECT seq, wall, event, state, plan, {sender} FROM events WHERE pack = ? "
            "ORDER BY seq",
            (pack,),
        )
        for seq, wall, event, state, plan, who in rows:
            try:
                ev = _event(json.loads(event))
                yield Record(
                    int(seq),
                    float(wall),
                    ev,
                    json.loads(state),
                    plan and json.loads(plan),
                    None if who is None else str(who),
                )
            except (ValueError, KeyError, TypeError, AttributeError) as exc:
                raise LedgerError(f"{self.path}: event {seq} is damaged ({exc})") from None

    def replay(self, machine: Machine, pack: int) -> Iterator[Record]:
        """Each stored event of ``pack``, applied to ``machine`` before it is yielded: what
        a restart, ``--replay`` and ``hrcd calibrate`` read."""
        for rec in self.records(pack):
            try:
                machine.apply(rec.event)
            except Conflict as exc:
                raise LedgerError(f"{self.path}: event {rec.seq} does not replay ({exc})") from None
            yield rec

    def restore(self, product: Product, pack: int) -> tuple[Machine, Plan | None, Plan | None]:
        """The machine after every stored event of ``pack``, the plan stored with the last
        one and the plan before it (what the last replan changed)."""
        machine = Machine(product)
        plan: Plan | None = self.first_plan(product, pack)
        before: Plan | None = None
        for rec in self.replay(machine, pack):
            before = plan
            plan = None if rec.plan is None else self._plan(product, json.dumps(rec.plan))
        return machine, plan, before

    # ------------------------------------------------------------------------ helpers
    def _plan(self, product: Product, text: str | None) -> Plan:
        """A stored plan of the rest as it was written (its J counts the whole disassembly,
        its schedule only what was left: so not re-checked as a full plan)."""
        if text is None:
            raise LedgerError(f"{self.path}: no plan stored")
        try:
            d = json.loads(text)
            schedule = tuple(
                ScheduledTask(
                    str(e["task"]),
                    e["role"],
                    int(e["start"]),
                    int(e["end"]),
                    str(e.get("agent", "")),
                )
                for e in d["schedule"]
            )
            team = {a.id for a in product.team}
            if any(
                e.task not in product.index
                or e.role not in ROLES
                or (e.agent and e.agent not in team)
                for e in schedule
            ):
                raise ValueError("a task or agent the product does not have")
            changes = d.get("tool_changes")
            return Plan(
                product.name,
                schedule,
                float(d["objective"]),
                float(d["total_cost"]),
                int(d["makespan"]),
                bool(d["optimal"]),
                None if d.get("bound") is None else float(d["bound"]),
                None
                if changes is None
                else tuple(
                    ToolChange(str(c["agent"]), str(c["tool"]), int(c["start"]), int(c["end"]))
                    for c in changes
                ),
            )
        except (ValueError, KeyError, TypeError) as exc:
            raise LedgerError(f"{self.path}: a stored plan is damaged ({exc})") from None

    def _transaction(self) -> Any:
        return _Transaction(self.db, self.path)

    def _rows(self, sql: str, args: tuple[Any, ...] = ()) -> list[Any]:
        """A query's rows; a damaged file is a :class:`LedgerError` naming it."""
        try:
            return self.db.execute(sql, args).fetchall()
        except sqlite3.Error as exc:
            raise LedgerError(f"{self.path}: the station file is damaged ({exc})") from None

    def _one(self, sql: str, args: tuple[Any, ...] = ()) -> Any:
        rows = self._rows(sql, args)
        return rows[0] if rows else None


def _event(e: Any) -> Event:
    """A stored event, its fields of the right types (a damaged file's are not)."""
    if not isinstance(e, dict):
        raise ValueError("not an object")
    time, screw, agent = e["time"], e.get("screw"), e.get("agent", "")
    if e["role"] not in ROLES or e["event"] not in ("start", "done", "fail", "blocked"):
        raise ValueError(f"role {e['role']!r} or event {e['event']!r}")
    if not isinstance(e["task"], str) or not isinstance(agent, str):
        raise ValueError("task and agent must be text")
    for name, value in (("time", time), ("screw", screw)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
            raise ValueError(f"{name} must be a whole number")
    if time is None or time < 0:
        raise ValueError("time must be a whole number >= 0")
    return Event(e["role"], e["task"], e["event"], time, screw, agent)


class _Transaction:
    """One write; a file that cannot take it (full, read-only, locked too long) rolls it
    back and says so as :class:`Unavailable`."""

    def __init__(self, db: sqlite3.Connection, path: Path) -> None:
        self.db, self.path = db, path

    def __enter__(self) -> None:
        try:
            self.db.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as exc:
            raise _unavailable(self.path, exc) from None

    def __exit__(self, kind: object, exc: object, _: object) -> None:
        if kind is not None:
            if self.db.in_transaction:
                self.db.execute("ROLLBACK")
            if isinstance(exc, sqlite3.OperationalError):
                raise _unavailable(self.path, exc) from None
            return
        try:
            self.db.execute("COMMIT")
        except sqlite3.OperationalError as error:
            if self.db.in_transaction:
                self.db.execute("ROLLBACK")
            raise _unavailable(self.path, error) from None


def _unavailable(path: Path, exc: sqlite3.OperationalError) -> Unavailable:
    return Unavailable(
        f"{path}: the station file cannot be written ({exc}): nothing was recorded; "
        "send it again once the file can be written"
    )
