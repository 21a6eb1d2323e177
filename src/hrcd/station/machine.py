"""The station's state: a real disassembly as its events report it, and its plan of the rest.

Events (one per request, checked against the state before anything changes):

    {"agent": ID, "task": ID, "event": "start"|"done"|"fail"|"blocked", "screw": K,
     "time": T}

``agent`` is a team member's id; the pair's agents are ``human`` and ``robot``, and an
event may name its ``role`` instead where the team has one agent of that kind.

- ``start``: the agent starts the task. It must be free, able to do the task (a task the
  robots were blocked on is the humans'), and the task available: its predecessors done,
  or faulty (then only a human). The task's cost is charged now (a faulty task: that
  human's takeover cost, :func:`hrcd.planning.midstate.takeover`). A robot whose mounted
  end-effector is not the task's changes it first: the job takes ``tool_change`` steps
  more and is charged ``tool_change_cost`` more.
- ``done``: the agent finished the task it is doing.
- ``fail`` (robots only): the robot failed on screw ``K`` (0-based; omitted or 0 for a task
  without screws) of the task it is doing. It is released, is charged (K+1)/units of the
  task's cost (the charge at start is corrected; a tool change stays charged), and the
  task is faulty with ``units - K`` units left for a human.
- ``blocked`` (any agent may report it): no robot can do this task on this pack. A pending
  task becomes the humans'; if a robot is doing it, the robot stops, its charge for the
  task is refunded and the task returns to pending, the humans'.

``time`` is in steps since the start and never goes back; without it the caller supplies
the wall clock's step. After every accepted event the rest is re-planned with CP-SAT from the
mid-disassembly state (:func:`hrcd.solve` with ``state=``), assuming no further failures.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from hrcd.planning.midstate import ActiveTask, DisassemblyState, FaultyTask, takeover
from hrcd.planning.plan import Plan, entry_agent, names_agents
from hrcd.planning.solve import solve
from hrcd.product import Product, Role, Task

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
    agent: str = ""
    """The team member (empty: the pair's agent of ``role``)."""

    @property
    def who(self) -> str:
        return self.agent or self.role

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"role": self.role}
        if self.agent:
            out["agent"] = self.agent
        out |= {"task": self.task, "event": self.event, "time": self.time}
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
    agent: str = ""
    change: float = 0.0
    """The cost of the tool change that came first (kept when the attempt fails)."""
    setup: int = 0
    """The steps of that tool change (in ``duration``)."""
    takeover: bool = False
    """A human completing a task a robot failed on."""

    @property
    def who(self) -> str:
        return self.agent or self.role


@dataclass
class Machine:
    """The state of one disassembly; :meth:`apply` is the only way it changes."""

    product: Product
    time: int = 0
    cost: float = 0.0
    done: list[str] = field(default_factory=list)
    active: dict[str, Job] = field(default_factory=dict)
    """The running job of each busy agent, by id (the pair's: ``human``, ``robot``)."""
    faulty: dict[str, int] = field(default_factory=dict)
    blocked: set[str] = field(default_factory=set)
    finished_at: int | None = None
    tools: dict[str, str] = field(default_factory=dict)
    """The end-effector each robot with tools has mounted."""

    def __post_init__(self) -> None:
        if not self.tools:
            self.tools = {a.id: a.start_tool for a in self.product.team if a.start_tool is not None}

    def copy(self) -> Machine:
        """An independent copy (the containers too): a trial to apply an event to."""
        return dataclasses.replace(
            self,
            done=list(self.done),
            active=dict(self.active),
            faulty=dict(self.faulty),
            blocked=set(self.blocked),
            tools=dict(self.tools),
        )

    def agent_of(self, role: str | None, agent: str | None) -> tuple[Role, str]:
        """The (kind, id) an event or request names: its ``agent``, else the only agent of
        its ``role``. :class:`Conflict` when it names none, or no one of the team."""
        team = self.product.team
        if agent:
            found = next((a for a in team if a.id == agent), None)
            if found is None:
                raise Conflict(f"no agent '{agent}' in the team")
            if role is not None and role != found.kind:
                raise Conflict(f"'{agent}' is a {found.kind}, not a {role}")
            return found.kind, found.id
        kind = next((r for r in ("human", "robot") if r == role), None)
        if kind is None:
            raise Conflict("name the 'agent' (or the 'role' where the team has one of its kind)")
        of_kind = [a.id for a in team if a.kind == kind]
        if len(of_kind) != 1:
            raise Conflict(f"the team has {len(of_kind)} {kind}s: name the 'agent'")
        return kind, of_kind[0]

    def event_agent(self, agent_id: str) -> str:
        """An agent's id as events and jobs carry it (empty for the pair's)."""
        return entry_agent(self.product, agent_id)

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
        who = ev.who
        agent = next((a for a in p.team if a.id == who), None)
        if agent is None or agent.kind != ev.role:
            raise Conflict(f"no {ev.role} '{who}' in the team")
        mine = self.active.get(who)
        if ev.task in self.done:
            raise Conflict(f"'{ev.task}' is done already")
        if ev.event == "start":
            if mine is not None:
                raise Conflict(f"the {who} is doing '{mine.task}'")
            other = next((j for j in self.active.values() if j.task == ev.task), None)
            if other is not None:
                raise Conflict(f"the {other.who} is doing '{ev.task}'")
            zone = t.zone
            busy = next(
                (j for j in self.active.values() if zone and p.task(j.task).zone == zone), None
            )
            if busy is not None:
                raise Conflict(f"zone '{zone}' is taken: the {busy.who} is doing '{busy.task}'")
            if ev.task in self.faulty:
                if ev.role != "human" or p.spec_of(t, agent) is None:
                    raise Conflict(f"'{ev.task}' is faulty: only a human completes it")
                return
            if p.spec_of(t, agent) is None or (ev.role == "robot" and ev.task in self.blocked):
                raise Conflict(f"the {who} cannot do '{ev.task}'")
            waiting = [q for q in t.after if q not in self.done]
            if waiting:
                raise Conflict(f"'{ev.task}' is not available: '{waiting[0]}' is not done")
        elif ev.event in ("done", "fail"):
            if ev.event == "fail" and ev.role != "robot":
                raise Conflict(f"only {'a' if names_agents(p) else 'the'} robot reports a failure")
            if mine is None or mine.task != ev.task:
                doing = f"'{mine.task}'" if mine else "nothing"
                raise Conflict(f"the {who} is not doing '{ev.task}' (it is doing {doing})")
            if ev.event == "fail":
                k = 0 if ev.screw is None else ev.screw
                if not 0 <= k < t.units:
                    what = f"0 to {t.screws - 1}" if t.screws else "0 or omitted (no screws)"
                    raise Conflict(f"screw {k} of '{ev.task}': expected {what}")
                if not self._humans_can(t.id):
                    raise Conflict(f"'{ev.task}' cannot fail over to the human (human null)")
        else:  # blocked
            if not self._humans_can(t.id):
                raise Conflict(
                    f"'{ev.task}' cannot be blocked for the robot: the human cannot do it"
                )
            if ev.task in self.faulty:
                whose = "humans'" if names_agents(p) else "human's"
                raise Conflict(f"'{ev.task}' is faulty: it is the {whose} already")
            human = next(
                (j for j in self.active.values() if j.role == "human" and j.task == ev.task), None
            )
            if human is not None:
                raise Conflict(f"the {human.who} is doing '{ev.task}'")
            if ev.task in self.blocked:
                raise Conflict(f"'{ev.task}' is blocked for the robot already")

    def _humans_can(self, task_id: str) -> bool:
        t = self.product.task(task_id)
        return any(self.product.spec_of(t, a) for a in self.product.team if a.kind == "human")

    def apply(self, ev: Event) -> None:
        """Apply a checked event (:meth:`check` first; this raises the same conflicts)."""
        self.check(ev)
        p = self.product
        t = p.task(ev.task)
        who = ev.who
        agent = p.agent(who)
        self.time = ev.time
        if ev.event == "start":
            spec = p.spec_of(t, agent)
            assert spec is not None
            rest = ev.task in self.faulty
            if rest:
                spec = takeover(p, ev.task, self.faulty.pop(ev.task), spec)
            change, setup = 0.0, 0
            mounted = self.tools.get(who)
            if agent.kind == "robot" and t.tool is not None and mounted != t.tool:
                if agent.changes_tools:  # a change that takes no time and costs nothing: none
                    change, setup = agent.tool_change_cost, agent.tool_change
                self.tools[who] = t.tool
            self.active[who] = Job(
                ev.task,
                ev.role,
                ev.time,
                spec.duration + setup,
                spec.cost + change,
                ev.agent,
                change,
                setup,
                rest,
            )
            self.cost += spec.cost + change
        elif ev.event == "done":
            del self.active[who]
            self.done.append(ev.task)
            if self.finished:
                self.finished_at = ev.time
        elif ev.event == "fail":
            job = self.active.pop(who)
            k = 0 if ev.screw is None else ev.screw
            attempt = job.charged - job.change
            worked = attempt * (k + 1) / t.units
            self.cost += worked - attempt
            self.faulty[ev.task] = t.units - k
        else:
            running = next(
                (j for j in self.active.values() if j.role == "robot" and j.task == ev.task), None
            )
            if running is not None:
                del self.active[running.who]
                self.cost -= running.charged - running.change
            self.blocked.add(ev.task)

    # ------------------------------------------------------------------------ planning
    def state(self) -> DisassemblyState:
        """The mid-disassembly state now (an overdue job counts one step left)."""
        return DisassemblyState(
            time=self.time,
            cost=self.cost,
            done=tuple(self.done),
            active=tuple(
                ActiveTask(j.task, j.role, max(1, j.start + j.duration - self.time), j.agent)
                for j in self.active.values()
            ),
            faulty=tuple(FaultyTask(k, left) for k, left in self.faulty.items()),
            tools=tuple((a.id, self.tools[a.id]) for a in self.product.team if a.id in self.tools),
        )

    def planning_product(self) -> Product:
        """The product as it is on this pack: the blocked tasks are the humans'."""
        if not self.blocked:
            return self.product
        robots = {a.id for a in self.product.team if a.kind == "robot"}

        def humans_only(t: Task) -> Task:
            by = tuple((who, None if who in robots else s) for who, s in t.by)
            return dataclasses.replace(t, robot=None, by=by)

        tasks = tuple(humans_only(t) if t.id in self.blocked else t for t in self.product.tasks)
        return dataclasses.replace(self.product, tasks=tasks)

    def replan(
        self,
        time_limit: float = REPLAN_SECONDS,
        answer_by: float | None = None,
        hint: Plan | None = None,
    ) -> Plan | None:
        """The optimal rest from now (None once everything is done); with ``answer_by``
        (seconds) the best rest found by then from ``hint``, perhaps not proven optimal."""
        if self.finished:
            return None
        product, state = self.planning_product(), self.state()
        return solve(
            product, time_limit, state=state, workers=1, seed=0, answer_by=answer_by, hint=hint
        )

    def objective_so_far(self) -> float:
        """What has been charged plus time_cost × the time elapsed (J, once finished)."""
        end = self.finished_at if self.finished_at is not None else self.time
        return self.cost + self.product.time_cost * end

    def next_for(self, role: Role, agent: str, plan: Plan | None) -> dict[str, Any]:
        """``/api/next``: start the agent's next planned task if it may start now, else
        wait (``agent`` a team member's id; the pair's are its roles)."""
        if self.finished:
            return {"action": "finished", "task": None}
        job = self.active.get(agent)
        if job is not None:
            return {"action": "wait", "task": None, "doing": job.task}
        running = {j.task for j in self.active.values()}
        mine = sorted(
            (
                e
                for e in (plan.schedule if plan else ())
                if e.who == agent and e.task not in running and e.task not in self.done
            ),
            key=lambda e: (e.start, e.task),
        )
        if not mine:
            return {"action": "wait", "task": None}
        nxt = mine[0].task
        try:
            self.check(Event(role, nxt, "start", self.time, agent=self.event_agent(agent)))
        except Conflict:
            return {"action": "wait", "task": nxt}
        return {"action": "start", "task": nxt}
