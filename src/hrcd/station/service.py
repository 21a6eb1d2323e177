"""One station: its state machine, its SQLite file and its current plan, behind one lock.

A station works one pack at a time; when a pack is finished, ``POST /api/packs`` starts the
next pack of the same product (a fresh disassembly, numbered; the file keeps them all),
with the serial the operator scanned or typed and a note. Posted before a pack's first
event, it gives that pack its serial and note instead (a new station's first pack too).

Every request that changes something goes through :meth:`Service.post`: the event is
checked, applied, re-planned and committed to the file before the answer; a conflict
changes nothing. ``changes`` says, for the operator page, what the last replan changed.

An event that CP-SAT must replan for is answered with the best rest found in
:data:`~hrcd.station.planner.ANSWER_SECONDS` (started from the standing plan); where that
rest is not proven optimal, a thread of the station's solves the state to the end and, if
no event has come since, puts its plan in place (and in the file, as the plan after that
event), telling the listeners as a commit does. Only the latest such state is solved.

Writers take turns (one lock); readers take no lock: they see the last committed state, a
snapshot replaced whole after each commit, so ``/api/state`` and ``/api/next`` answer at
once while an event's replan (up to CP-SAT's time limit) runs. Each commit is told to the
listeners (:meth:`Service.listen`): the OPC UA server beside the HTTP one refreshes its
address space from it, whichever interface brought the event.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hrcd.planning.model import SolverError
from hrcd.planning.plan import Plan
from hrcd.product import Product
from hrcd.station.credentials import LEGACY, Credential, Forbidden
from hrcd.station.errors import Unavailable
from hrcd.station.ledger import Ledger, LedgerError
from hrcd.station.machine import Conflict, Event, Machine
from hrcd.station.planner import ANSWER_SECONDS, Planned, Planner

__all__ = ["Committed", "EventIn", "Service"]

EventIn = dict[str, Any]

RECENT = 8
"""The pack's last events the state lists, newest first, each with who sent it."""


@dataclass(frozen=True)
class Committed:
    """What readers see: a machine and its plan as committed, the state JSON of both and
    each agent's last event of the pack (none is changed after it is made: a write builds
    new ones)."""

    machine: Machine
    planned: Planned
    state: dict[str, Any]
    last: dict[str, Event]


class Service:
    def __init__(
        self,
        product: Product,
        db: Path,
        elsewhere: Mapping[str, int] | None = None,
        answer_by: float | None = ANSWER_SECONDS,
    ) -> None:
        """``elsewhere``: for one station of a line, the station of each task of the line's
        other stations (an event for one is refused, saying where it is done).
        ``answer_by``: how long an event's replan may take before it answers with the best
        rest so far and goes on in the background (None: every answer waits for the proof)."""
        self.elsewhere = dict(elsewhere or {})
        self.answer_by = answer_by
        self._prover: _Prover | None = None
        self._closed = False
        self.ledger = Ledger(db)
        stored = self.ledger.product()
        previous: Plan | None = None
        self.planner = Planner()
        if stored is None:
            self.machine = Machine(product)
            self.planned = self.planner.plan(self.machine)
            assert self.planned.plan is not None
            self.started = self.ledger.create(product, self.planned.plan)
            self.pack = 1
        else:
            if stored.to_dict() != product.to_dict():
                raise LedgerError(
                    f"{db}: this station file is for '{stored.name}' as it was then; start a "
                    "new --db for another or changed product"
                )
            self.pack = self.ledger.current_pack()
            self.machine, plan, previous = self.ledger.restore(stored, self.pack)
            # the plan as stored (not solved again); the policy, if any, is: it is deterministic
            self.planned = self.planner.restored(self.machine, plan)
            self.started = self.ledger.started(self.pack)
        self.first = self.ledger.first_plan(self.machine.product, self.pack)
        self.product = self.machine.product
        self.changes: list[str] = _changes(previous, self.planned.plan)
        self.version = self.ledger.count(self.pack)
        self.labels = self.ledger.labels(self.pack)
        records = list(self.ledger.records(self.pack))
        self.last = {rec.event.who: rec.event for rec in records}
        self.recent = [_recent(r.event, r.sender) for r in records[-RECENT:]][::-1]
        self._lock = threading.Lock()  # writers, one at a time
        self._listeners: list[Callable[[], None]] = []
        self._commit()
        self._prove_later(previous)  # a restart after an answer whose proof was not done

    def close(self) -> None:
        if self._prover is not None:
            self._prover.stop()
        with self._lock:  # a proof that lands from now on finds the station closed
            self._closed = True
            self.ledger.close()

    def _prove_later(self, before: Plan | None) -> None:
        """Have the prover solve the current state if its plan is CP-SAT's, unproven."""
        plan = self.planned.plan
        if plan is None or plan.optimal or self.planned.method != "cp-sat":
            return
        if self._prover is None:
            self._prover = _Prover(self._proven)
        self._prover.ask(_Asked(self.pack, self.version, self.machine, before))

    def _proven(self, asked: _Asked, plan: Plan) -> None:
        """The prover's plan for ``asked``: in place if no event came since and it is
        better or proven (the same J, proven optimal)."""
        with self._lock:
            current = self.planned.plan
            if self._closed or current is None:
                return
            if (self.pack, self.version) != (asked.pack, asked.version):
                return
            better = plan.objective < current.objective - 1e-9
            proven = plan.optimal and plan.objective <= current.objective + 1e-9
            if current.optimal or not (better or proven):
                return
            try:
                self.ledger.replace_plan(self.pack, plan)
            except Unavailable:
                return  # the file cannot be written: the answered plan stands
            self.planned = Planned(plan, "cp-sat")
            self.changes = _changes(asked.before, plan)
            self._commit()

    def clock(self) -> int:
        """The step the wall clock is at (the station's time never goes back)."""
        elapsed = (time.time() - self.started) / self.product.step_seconds
        return max(self.machine.time, math.floor(elapsed))

    # ------------------------------------------------------------------------ reading
    def _commit(self) -> None:
        """Publish the written state to readers (one reference, replaced whole), then tell
        the listeners (in the writer's thread: a listener only schedules its work)."""
        self._view = Committed(self.machine, self.planned, self._state(), dict(self.last))
        for listener in self._listeners:
            listener()

    def listen(self, listener: Callable[[], None]) -> None:
        """Call ``listener`` after every commit from now on."""
        self._listeners.append(listener)

    def committed(self) -> Committed:
        return self._view

    def state(self) -> dict[str, Any]:
        return self._view.state

    def _state(self) -> dict[str, Any]:
        m = self.machine
        out = m.state().to_json()
        plan = self.planned.plan
        out["plan"] = None if plan is None else plan.to_json()
        out["finished"] = m.finished
        out["planner"] = self.planned.method
        out["expected_objective"] = self.planned.expected_objective
        out["blocked"] = sorted(m.blocked)
        out["objective_so_far"] = m.objective_so_far()
        out["first_plan_objective"] = self.first.objective
        out["changes"] = list(self.changes)
        out["version"] = self.version
        out["pack"] = self.pack
        out["serial"], out["note"] = self.labels
        out["recent"] = list(self.recent)
        return out

    def next(
        self, role: str | None = None, agent: str | None = None, view: Committed | None = None
    ) -> dict[str, Any]:
        """What an agent (by id, or the only one of its role) should do now (as of ``view``,
        default the last commit)."""
        view = view or self._view
        if agent is None and role not in ("human", "robot"):
            raise Conflict(f"role must be 'human' or 'robot', not '{role}'")
        kind, who = view.machine.agent_of(role, agent)
        return self.planner.next_for(view.machine, kind, who, view.planned)

    # ------------------------------------------------------------------------ writing
    def post(self, body: EventIn, sender: Credential | None = None) -> dict[str, Any]:
        """Check, apply, replan and commit one event, recording who sent it;
        :class:`Conflict` and :class:`Forbidden` (``sender`` may not post this agent's
        events) change nothing. ``sender`` None: the station's own token."""
        where = self.elsewhere.get(str(body.get("task")))
        if where is not None:
            raise Conflict(f"task '{body['task']}' is done at station {where} of the line")
        with self._lock:
            kind, who = self.machine.agent_of(body.get("role"), body.get("agent"))
            why = None if sender is None else sender.refuses_event(who, kind)
            if why is not None:
                raise Forbidden(why)
            ev = Event(
                kind,
                body["task"],
                body["event"],
                self.clock() if body.get("time") is None else int(body["time"]),
                body.get("screw"),
                self.machine.event_agent(who),
            )
            self.machine.check(ev)
            before = self.planned.plan
            trial = self.machine.copy()
            trial.apply(ev)
            planned = self.planner.plan(trial, before, ev, self.answer_by)
            # committed before the state changes in memory: an answer means it is on disk
            name = LEGACY if sender is None else sender.name
            self.ledger.append(self.pack, ev, trial.state().to_json(), planned.plan, name)
            self.machine, self.planned = trial, planned
            self.last[ev.who] = ev
            self.recent = [_recent(ev, name), *self.recent[: RECENT - 1]]
            self.version += 1
            self.changes = _changes(before, planned.plan)
            self._commit()
            self._prove_later(before)
            return self._view.state

    def next_pack(
        self, serial: str | None = None, note: str | None = None, sender: Credential | None = None
    ) -> dict[str, Any]:
        """Start the next pack of the same product (once this one is finished) with its
        serial and note; given a serial or note before the current pack's first event,
        label that one instead."""
        why = None if sender is None else sender.refuses_packs()
        if why is not None:
            raise Forbidden(why)
        with self._lock:
            labelling = serial is not None or note is not None
            if labelling and self.version == 0 and not self.machine.finished:
                if self.labels[0] is not None and serial is not None:
                    raise Conflict(f"pack {self.pack} has its serial already: {self.labels[0]}")
                self.ledger.label(self.pack, serial, note)
                self.labels = (serial, note)
                self._commit()
                return self._view.state
            if not self.machine.finished:
                left = len(self.product.tasks) - len(self.machine.done)
                raise Conflict(f"pack {self.pack} is not finished ({left} task(s) left)")
            machine = Machine(self.product)
            planned = self.planner.plan(machine)
            assert planned.plan is not None
            self.pack, self.started = self.ledger.new_pack(planned.plan)
            self.ledger.label(self.pack, serial, note)
            self.machine, self.planned, self.first = machine, planned, planned.plan
            self.changes, self.version, self.labels = [], 0, (serial, note)
            self.last, self.recent = {}, []
            self._commit()
            return self._view.state


def _recent(event: Event, sender: str | None) -> dict[str, Any]:
    """An event as the state lists it: the agent, the task, the event, the step and the
    credential that sent it (None: a file from before credentials)."""
    return {
        "agent": event.who,
        "task": event.task,
        "event": event.event,
        "time": event.time,
        "sender": sender,
    }


def _changes(before: Plan | None, after: Plan | None) -> list[str]:
    """What the replan changed, in words: tasks that moved to another agent or in time."""
    if before is None or after is None:
        return []
    old = {e.task: e for e in before.schedule}
    out = []
    for e in sorted(after.schedule, key=lambda e: (e.start, e.task)):
        was = old.get(e.task)
        if was is None:
            continue
        if was.who != e.who:
            out.append(f"{e.task}: now the {e.who}'s (was the {was.who}'s)")
        elif was.start != e.start:
            out.append(f"{e.task}: starts at step {e.start} (was {was.start})")
    if not math.isclose(before.objective, after.objective):
        out.append(f"planned J {before.objective:.2f} → {after.objective:.2f}")
    return out


@dataclass(frozen=True)
class _Asked:
    """A state whose answered plan is to be proven: the pack and event count it is of,
    the machine then (not changed after its commit) and the plan before its event."""

    pack: int
    version: int
    machine: Machine
    before: Plan | None


class _Prover:
    """One daemon thread that solves the latest asked state to the end; an older one not
    yet begun is dropped (an event came since: its own answer is newer)."""

    def __init__(self, done: Callable[[_Asked, Plan], None]) -> None:
        self.done = done
        self._asked: _Asked | None = None
        self._stopped = False
        self._wake = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="hrcd-prover", daemon=True)
        self._thread.start()

    def ask(self, asked: _Asked) -> None:
        with self._wake:
            self._asked = asked
            self._wake.notify()

    def stop(self) -> None:
        with self._wake:
            self._stopped = True
            self._wake.notify()

    def _run(self) -> None:
        while True:
            with self._wake:
                while self._asked is None and not self._stopped:
                    self._wake.wait()
                if self._stopped:
                    return
                asked, self._asked = self._asked, None
            assert asked is not None
            try:
                plan = asked.machine.replan()
            except SolverError:  # none found in the time limit: the answered plan stands
                continue
            if plan is not None:
                self.done(asked, plan)
