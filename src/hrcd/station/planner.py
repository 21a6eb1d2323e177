"""What the station plans after each event: the exact expected-cost policy where the
product is small enough, CP-SAT from the mid-disassembly state otherwise.

A team is planned by CP-SAT (its plan of the rest from the state, tools and all). With the
policy (:mod:`hrcd.uncertain.dp`, one per set of blocked tasks, kept): ``/api/next``
is the policy's decision in the current state, and the plan shown is what the policy does
from now if nothing else fails (its J is that; ``expected_objective`` adds what failures
are expected to cost). With CP-SAT: the optimal rest assuming no further failures, and
``/api/next`` starts each role's next planned task once it may start.

With CP-SAT the answer to an event need not wait for the proof: ``answer_by`` seconds into
the solve (started from the standing plan) the best rest found so far is the answer, and
the station proves the rest in the background (:class:`hrcd.station.service.Service`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from hrcd.basics.limits import TooLargeError
from hrcd.planning.plan import Plan, ScheduledTask, rest_plan
from hrcd.product import Role
from hrcd.station.machine import REPLAN_SECONDS, Conflict, Event, Machine
from hrcd.uncertain.dp import ExpectedDP
from hrcd.uncertain.process import IDLE, Model, State
from hrcd.uncertain.strategies import OptimalPolicy, run_episode

__all__ = ["ANSWER_SECONDS", "POLICY_MAX_STATES", "Planned", "Planner", "on_plan"]

ROBOT = 1
"""The robot's place in the pair's team (the station plans the pair)."""

ANSWER_SECONDS = 0.03
"""How long the station's answer to an event waits for CP-SAT before it answers with the
best rest found (the proof goes on in the background): a robot's next job in well under
0.1 s (measured in docs/results.md, "Replanning per event")."""

POLICY_MAX_STATES = 500_000
"""A product whose policy needs more states than this is planned by CP-SAT (the policy is
solved when the station starts and again when a task is blocked: it must be quick)."""


@dataclass(frozen=True)
class Planned:
    plan: Plan | None
    method: str
    """``policy`` (the exact expected-cost policy) or ``cp-sat``."""
    expected_objective: float | None = None
    kept: bool = False
    """The standing plan, kept: the event happened as it said (no solve)."""


class Planner:
    def __init__(self, max_states: int = POLICY_MAX_STATES) -> None:
        self.max_states = max_states
        self._policies: dict[frozenset[str], tuple[Model, ExpectedDP] | None] = {}

    def _policy(self, machine: Machine) -> tuple[Model, ExpectedDP] | None:
        if not machine.product.is_pair:
            return None  # a team is re-planned by CP-SAT after every event
        key = frozenset(machine.blocked)
        if key not in self._policies:
            model = Model(machine.planning_product())
            dp = ExpectedDP(model, max_states=self.max_states)
            try:
                dp.value()
                self._policies[key] = (model, dp)
            except TooLargeError:
                self._policies[key] = None
        return self._policies[key]

    def plan(
        self,
        machine: Machine,
        standing: Plan | None = None,
        event: Event | None = None,
        answer_by: float | None = None,
    ) -> Planned:
        """The plan after ``event`` moved the machine on from the one ``standing``. A start
        or a completion that happens just as the standing optimal plan said keeps it: the
        state is the one the plan leads to, and the rest of an optimal plan is optimal from
        any state it leads to (no solve, no J given up). ``answer_by``: a CP-SAT replan
        answers by then with its best rest so far (``plan.optimal`` says if it is proven)."""
        if machine.finished:
            return Planned(None, "done")
        policy = self._policy(machine)
        if policy is None:
            if standing is not None and event is not None and on_plan(standing, machine, event):
                return Planned(_from_now(standing, machine), "cp-sat", kept=True)
            # the standing plan as a hint only for an early answer: a solve to the end
            # stays the hint-free one, whose plan is the same every time
            hint = standing if answer_by is not None else None
            return Planned(machine.replan(REPLAN_SECONDS, answer_by, hint), "cp-sat")
        model, dp = policy
        s = process_state(model, machine)
        trace: list[ScheduledTask] = []
        never = model.never_fails()
        ep = run_episode(model, OptimalPolicy(dp), never, trace, start=s, time=machine.time)
        already = _running_robot_cost(model, machine)
        rest = ep.objective - model.time_cost * ep.makespan - already
        plan = rest_plan(machine.product, trace, machine.time, machine.cost + rest, True)
        return Planned(plan, "policy", self._expected(machine, model, dp))

    def method(self, machine: Machine) -> str:
        if machine.finished:
            return "done"
        return "cp-sat" if self._policy(machine) is None else "policy"

    def restored(self, machine: Machine, plan: Plan | None) -> Planned:
        """A plan read back from the station file, with how it was made (no new solve)."""
        method = self.method(machine)
        if method != "policy":
            return Planned(plan, method)
        policy = self._policy(machine)
        assert policy is not None
        return Planned(plan, method, self._expected(machine, *policy))

    def _expected(self, machine: Machine, model: Model, dp: ExpectedDP) -> float:
        """E[J] of the whole disassembly from the machine's state under the policy."""
        already = _running_robot_cost(model, machine)
        return machine.cost - already + dp.value(process_state(model, machine))

    def next_for(
        self, machine: Machine, role: Role, agent: str, planned: Planned
    ) -> dict[str, Any]:
        policy = self._policy(machine) if planned.method == "policy" else None
        if policy is None or machine.finished or agent in machine.active:
            return machine.next_for(role, agent, planned.plan)
        model, dp = policy
        h, r = dp.decide(process_state(model, machine))
        k = h if role == "human" else r
        if k != IDLE:
            task = model.ids[k]
            try:
                machine.check(Event(role, task, "start", machine.time))
                return {"action": "start", "task": task}
            except Conflict:
                pass
        waiting = machine.next_for(role, agent, planned.plan)
        return {"action": "wait", "task": waiting.get("task")}


def on_plan(plan: Plan, machine: Machine, event: Event) -> bool:
    """Whether ``event`` (a start or a completion, now applied to ``machine``) happened as
    the optimal ``plan`` said, and the machine is where the plan leads: every task done
    ended in the plan by now, every running job is the plan's (its agent, its start after
    any tool change, its end), nothing the plan starts later was due before now, and no
    task has failed."""
    if not plan.optimal or event.event not in ("start", "done") or machine.faulty:
        return False
    t = machine.time
    entries: dict[str, ScheduledTask] = {}
    for e in plan.schedule:
        if e.task in entries:  # a failed attempt and its takeover: not the plan's rest
            return False
        entries[e.task] = e
    due = {(c.agent, c.end): c.start for c in plan.tool_changes or ()}
    if any(entries[k].end > t for k in machine.done if k in entries):
        return False
    # a job that ran when the plan was made is listed from then on: its end and agent are
    # the plan's; one started since was checked against the plan when it started
    running = {job.task: job for job in machine.active.values()}
    for job in running.values():
        entry = entries.get(job.task)
        if entry is None or job.takeover or entry.who != job.who:
            return False
        if entry.end != job.start + job.duration or entry.end <= t:
            return False
    for k, e in entries.items():
        if k not in machine.done and k not in running and due.get((e.who, e.start), e.start) < t:
            return False
    if event.event == "done":
        return entries[event.task].end == t
    job = running[event.task]
    return job.start == t and entries[event.task].start == t + job.setup


def _from_now(plan: Plan, machine: Machine) -> Plan:
    """``plan`` as a replan from now lists it: without what is done, the running jobs from
    now on (the same J: it is the same plan)."""
    t = machine.time
    schedule = tuple(
        replace(e, start=max(e.start, t)) for e in plan.schedule if e.task not in machine.done
    )
    changes = plan.tool_changes
    if changes is not None:
        changes = tuple(c for c in changes if c.end > t)
    return replace(plan, schedule=schedule, tool_changes=changes)


def _running_robot_cost(model: Model, machine: Machine) -> float:
    """The cost of the robot's running attempt: the station charged it at its start, the
    process charges it at its end."""
    running = machine.active.get("robot")
    if running is None:
        return 0.0
    return model.cost[ROBOT][model.product.index[running.task]]


def process_state(model: Model, machine: Machine) -> State:
    """The station's state as a state of the schedule-level process (an overdue job is
    counted as ending at the next step)."""
    index = model.product.index
    done = sum(1 << index[t] for t in machine.done)
    faulty = sum(left * model.radix[index[t]] for t, left in machine.faulty.items())
    hj, hl, rj, re = IDLE, 0, IDLE, 0
    human = machine.active.get("human")
    if human is not None:
        hj, hl = index[human.task], max(1, human.start + human.duration - machine.time)
    robot = machine.active.get("robot")
    if robot is not None:
        rj = index[robot.task]
        re = min(machine.time - robot.start, model.dur[ROBOT][rj] - 1)
    return (done, faulty, hj, hl, rj, re)
