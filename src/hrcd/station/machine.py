"""The station's state: a real disassembly as its events report it, and its plan of the rest.

Events (one per request, checked against the state before anything changes):

    {"role": "human"|"robot", "task": ID, "event": "start"|"done"|"fail"|"blocked",
     "screw": K, "time": T}

- ``start``: the role starts the task. It must be free, able to do the task (a task the
  robot was blocked on is the human's), and the task available: its predecessors done, or
  faulty (then only the human). The task's cost is charged now (a faulty task: the human's
  takeover cost, :func:`hrcd.midstate.takeover`).
- ``done``: the role finished the task it is doing.
- ``fail`` (robot only): the robot failed on screw ``K`` (0-based; omitted or 0 for a task
  without screws) of the task it is doing. It is released, is charged (K+1)/units of the
  task's robot cost (the charge at start is corrected), and the task is faulty with
  ``units - K`` units left for the human.
- ``blocked`` (either role may report it): the robot cannot do this task on this pack. A
  pending task becomes the human's; if the robot is doing it, the robot stops, its charge is
  refunded and the task returns to pending, the human's.

``time`` is in steps since the start and never goes back; without it the caller supplies
the wall clock's step. After every accepted event the rest is re-planned with CP-SAT from the
mid-disassembly state (:func:`hrcd.solve` with ``state=``), assuming no further failures.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from hrcd.midstate import ActiveTask, DisassemblyState, FaultyTask, takeover
from hrcd.product import Product, Role
from hrcd.schedule import Plan
from hrcd.solver import solve

__all__ = ["REPLAN_SECONDS", "Conflict", "Event", "Job", "Machine"]

EventKind = Literal["start", "done", "fail", "blocked"]
REPLAN_SECONDS = 10.0
"""CP-SAT's time limit for one replan (a 10-task module proves optimality in milliseconds)."""


class Conflict(ValueError):  # noqa: N818 (the HTTP status's name)
    """An event that does not fit the state (HTTP 409); the state is unchanged."""


@dataclass(frozen=True)
class Event:
    role: Role
    task: str
    event: EventKind
    time: int
    screw: int | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "role": self.role,
            "task": self.task,
            "event": self.event,
            "time": self.time,
        }
        if self.screw is not None:
            out["screw"] = self.screw
        return out


@dataclass(frozen=True)
class Job:
    task: str
    role: Role
    start: int
    duration: int
    charged: float


@dataclass
class Machine:
    """The state of one disassembly; :meth:`apply` is the only way it changes."""

    product: Product
    time: int = 0
    cost: float = 0.0
    done: list[str] = field(default_factory=list)
    active: dict[Role, Job] = field(default_factory=dict)
    faulty: dict[str, int] = field(default_factory=dict)
    blocked: set[str] = field(default_factory=set)
    finished_at: int | None = None

    def copy(self) -> Machine:
        """An independent copy (the containers too): a trial to apply an event to."""
        return dataclasses.replace(
            self,
            done=list(self.done),
            active=dict(self.active),
            faulty=dict(self.faulty),
            blocked=set(self.blocked),
        )

    @property
    def finished(self) -> bool:
        return len(self.done) == len(self.product.tasks)

    # ------------------------------------------------------------------------- events
    def check(self, ev: Event) -> None:
        """Raise :class:`Conflict` if ``ev`` does not fit the state."""
        p = self.product
        if ev.task not in p.index:
            raise Conflict(f"unknown task '{ev.task}'")
        if ev.time < self.time:
            raise Conflict(f"time {ev.time} is before the station's time {self.time}")
        t = p.task(ev.task)
        mine = self.active.get(ev.role)
        if ev.task in self.done:
            raise Conflict(f"'{ev.task}' is done already")
        if ev.event == "start":
            if mine is not None:
                raise Conflict(f"the {ev.role} is doing '{mine.task}'")
            other = next((j for j in self.active.values() if j.task == ev.task), None)
            if other is not None:
                raise Conflict(f"the {other.role} is doing '{ev.task}'")
            if ev.task in self.faulty:
                if ev.role != "human":
                    raise Conflict(f"'{ev.task}' is faulty: only the human completes it")
                return
            if t.spec(ev.role) is None or (ev.role == "robot" and ev.task in self.blocked):
                raise Conflict(f"the {ev.role} cannot do '{ev.task}'")
            waiting = [q for q in t.after if q not in self.done]
            if waiting:
                raise Conflict(f"'{ev.task}' is not available: '{waiting[0]}' is not done")
        elif ev.event in ("done", "fail"):
            if ev.event == "fail" and ev.role != "robot":
                raise Conflict("only the robot reports a failure")
            if mine is None or mine.task != ev.task:
                doing = f"'{mine.task}'" if mine else "nothing"
                raise Conflict(f"the {ev.role} is not doing '{ev.task}' (it is doing {doing})")
            if ev.event == "fail":
                k = 0 if ev.screw is None else ev.screw
                if not 0 <= k < t.units:
                    what = f"0 to {t.screws - 1}" if t.screws else "0 or omitted (no screws)"
                    raise Conflict(f"screw {k} of '{ev.task}': expected {what}")
                if t.human is None:
                    raise Conflict(f"'{ev.task}' cannot fail over to the human (human null)")
        else:  # blocked
            if t.human is None:
                raise Conflict(
                    f"'{ev.task}' cannot be blocked for the robot: the human cannot do it"
                )
            if ev.task in self.faulty:
                raise Conflict(f"'{ev.task}' is faulty: it is the human's already")
            human = self.active.get("human")
            if human is not None and human.task == ev.task:
                raise Conflict(f"the human is doing '{ev.task}'")
            if ev.task in self.blocked:
                raise Conflict(f"'{ev.task}' is blocked for the robot already")

    def apply(self, ev: Event) -> None:
        """Apply a checked event (:meth:`check` first; this raises the same conflicts)."""
        self.check(ev)
        p = self.product
        t = p.task(ev.task)
        self.time = ev.time
        if ev.event == "start":
            if ev.task in self.faulty:
                spec = takeover(p, ev.task, self.faulty.pop(ev.task))
            else:
                s = t.spec(ev.role)
                assert s is not None
                spec = s
            self.active[ev.role] = Job(ev.task, ev.role, ev.time, spec.duration, spec.cost)
            self.cost += spec.cost
        elif ev.event == "done":
            del self.active[ev.role]
            self.done.append(ev.task)
            if self.finished:
                self.finished_at = ev.time
        elif ev.event == "fail":
            job = self.active.pop("robot")
            k = 0 if ev.screw is None else ev.screw
            worked = job.charged * (k + 1) / t.units
            self.cost += worked - job.charged
            self.faulty[ev.task] = t.units - k
        else:
            running = self.active.get("robot")
            if running is not None and running.task == ev.task:
                del self.active["robot"]
                self.cost -= running.charged
            self.blocked.add(ev.task)

    # ------------------------------------------------------------------------ planning
    def state(self) -> DisassemblyState:
        """The mid-disassembly state now (an overdue job counts one step left)."""
        return DisassemblyState(
            time=self.time,
            cost=self.cost,
            done=tuple(self.done),
            active=tuple(
                ActiveTask(j.task, j.role, max(1, j.start + j.duration - self.time))
                for j in self.active.values()
            ),
            faulty=tuple(FaultyTask(k, left) for k, left in self.faulty.items()),
        )

    def planning_product(self) -> Product:
        """The product as it is on this pack: the blocked tasks are the human's."""
        if not self.blocked:
            return self.product
        tasks = tuple(
            dataclasses.replace(t, robot=None) if t.id in self.blocked else t
            for t in self.product.tasks
        )
        return dataclasses.replace(self.product, tasks=tasks)

    def replan(self, time_limit: float = REPLAN_SECONDS) -> Plan | None:
        """The optimal rest from now (None once everything is done)."""
        if self.finished:
            return None
        return solve(self.planning_product(), time_limit, state=self.state(), workers=1, seed=0)

    def objective_so_far(self) -> float:
        """What has been charged plus time_cost × the time elapsed (J, once finished)."""
        end = self.finished_at if self.finished_at is not None else self.time
        return self.cost + self.product.time_cost * end

    def next_for(self, role: Role, plan: Plan | None) -> dict[str, Any]:
        """``/api/next``: start the role's next planned task if it may start now, else wait."""
        if self.finished:
            return {"action": "finished", "task": None}
        job = self.active.get(role)
        if job is not None:
            return {"action": "wait", "task": None, "doing": job.task}
        running = {j.task for j in self.active.values()}
        mine = sorted(
            (
                e
                for e in (plan.schedule if plan else ())
                if e.role == role and e.task not in running
            ),
            key=lambda e: (e.start, e.task),
        )
        if not mine:
            return {"action": "wait", "task": None}
        nxt = mine[0].task
        try:
            self.check(Event(role, nxt, "start", self.time))
        except Conflict:
            return {"action": "wait", "task": nxt}
        return {"action": "start", "task": nxt}
