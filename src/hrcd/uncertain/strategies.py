"""Strategies for a disassembly with failures, and one episode of the process under them.

- ``static``: the deterministic optimum run as planned, each agent taking its planned
  tasks in order as soon as their predecessors are done; a faulty remainder goes to the
  first human free to take it, before that human's next planned task.
- ``replan``: the same, but after every failure the rest is re-solved with CP-SAT from the
  state at that moment (assuming no further failures), and the new plan is followed.
- ``optimal``: the exact expected-cost policy (:class:`~hrcd.uncertain.dp.ExpectedDP`).
- ``clairvoyant``: each draw solved knowing its failures in advance (a lower bound no
  strategy can beat; :func:`clairvoyant_episode`).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.basics.limits import TooLargeError
from hrcd.planning.plan import Plan, ScheduledTask, ToolChange, entry_agent
from hrcd.planning.solve import solve, solve_knowing_failures
from hrcd.uncertain.dp import ExpectedDP
from hrcd.uncertain.process import IDLE, Model, Release, State, change_job

__all__ = [
    "CLAIRVOYANT_DP_STATES",
    "Clairvoyant",
    "Episode",
    "OptimalPolicy",
    "QueuePolicy",
    "ReplanPolicy",
    "Strategy",
    "clairvoyant_episode",
    "run_episode",
]


CLAIRVOYANT_DP_STATES = 200_000
"""Above this many states per draw the clairvoyant bound is solved by CP-SAT instead."""
CLAIRVOYANT_SECONDS = 10.0
"""CP-SAT's time limit for one draw's clairvoyant bound."""


@dataclass(frozen=True)
class Episode:
    objective: float
    makespan: int
    takeovers: int


class Strategy:
    """A decision rule that may remember what happened in the current episode."""

    def reset(self) -> None:
        """A new episode starts."""

    def decide(self, s: State, time: int, cost: float) -> tuple[int, ...]:
        raise NotImplementedError


class QueuePolicy(Strategy):
    """Each agent works through its own queue of tasks (``orders``: agent id → task ids;
    the pair's agents are ``human`` and ``robot``); with ``faulty_first`` a faulty task goes
    to the first free human who can take it, before its next queued task (otherwise it waits
    in a human's queue like any other). A robot whose next task needs another end-effector
    changes to it as soon as it is free."""

    def __init__(
        self, model: Model, orders: Mapping[str, Sequence[str]], *, faulty_first: bool = True
    ) -> None:
        self.model = model
        index = model.product.index
        self.queues = [[index[t] for t in orders.get(aid, ())] for aid in model.agent_ids]
        self.faulty_first = faulty_first
        robot_queued = [k for a in model.robots for k in self.queues[a]]
        human_queued = {k for a in model.humans for k in self.queues[a]}
        # a faulty task goes to a human in the order the robots failed on them
        self._robot_rank = {k: i for a in model.robots for i, k in enumerate(self.queues[a])}
        # in both kinds' queues: a robot tries first, a human completes what it failed on
        self._robot_first = set(robot_queued) & human_queued

    @classmethod
    def of_plan(cls, model: Model, plan: Plan) -> QueuePolicy:
        return cls(model, plan.agent_orders())

    def __call__(self, s: State) -> tuple[int, ...]:
        return self.decide(s, 0, 0.0)

    def decide(self, s: State, time: int, cost: float) -> tuple[int, ...]:
        m = self.model
        options = m.options(s)
        out = [IDLE] * len(options)
        taken: set[int] = set()
        waiting = m.faulty_tasks(s[1]) if self.faulty_first and s[1] else []
        waiting.sort(key=lambda k: self._robot_rank.get(k, k))
        for a, mine in enumerate(options):
            if not mine:
                continue  # busy
            ready = [k for k in waiting if k in mine and k not in taken]
            choice = ready[0] if ready and m.kinds[a] == "human" else self._next(a, s, mine)
            if choice >= 0 and (
                choice in taken
                or (m.zone[choice] >= 0 and any(m.zone[k] == m.zone[choice] for k in taken))
            ):
                choice = IDLE
            if choice >= 0:
                taken.add(choice)
            out[a] = choice
        return tuple(out)

    def _next(self, a: int, s: State, mine: list[int]) -> int:
        """Agent ``a``'s first queued task not started yet if it may start now, a change
        to the end-effector it needs, or IDLE."""
        m = self.model
        done, faulty = s[0], s[1]
        running = {m.job(s, b) for b in range(len(m.team))}
        human = m.kinds[a] == "human"
        for k in self.queues[a]:
            if done >> k & 1 or k in running:
                continue
            left = m.faulty_left(faulty, k) if faulty else 0
            if left and not human:
                continue  # the robot's failed attempt: no longer its task
            if human and not left and k in self._robot_first:
                return IDLE  # the rest of a robot's attempt, once it has failed
            if k in mine:
                return k
            tool, _ = m.mounted(s, a)
            need = m.need[a][k]
            if not human and need >= 0 and need != tool and change_job(need) in mine:
                return change_job(need)
            return IDLE
        return IDLE


class OptimalPolicy(Strategy):
    def __init__(self, dp: ExpectedDP) -> None:
        self.dp = dp

    def decide(self, s: State, time: int, cost: float) -> tuple[int, ...]:
        return self.dp.decide(s)


class ReplanPolicy(Strategy):
    """``static`` until a failure, then the CP-SAT optimum of the rest from that state. A
    plan starts from a state without a tool change under way, so while a robot is changing
    (or has changed and not yet started the task it changed for) the old plan goes on, a
    free human taking the faulty task first, and the replan follows."""

    def __init__(self, model: Model, plan: Plan, time_limit: float | None = 10.0) -> None:
        self.model = model
        self.first = QueuePolicy.of_plan(model, plan)
        self.time_limit = time_limit
        self._plans: dict[State, QueuePolicy] = {}
        self.reset()

    def reset(self) -> None:
        self.current = self.first
        self._faulty_seen = 0
        self._due = False
        self.solves = 0

    def decide(self, s: State, time: int, cost: float) -> tuple[int, ...]:
        faulty = s[1]
        if faulty and faulty != self._faulty_seen and self._new_failure(faulty):
            self._due = True
        self._faulty_seen = faulty
        if self._due and self._changing(s):
            held = copy.copy(self.current)
            held.faulty_first = True
            return held.decide(s, time, cost)
        if self._due:
            self.current = self._replan(s, time, cost)
            self._due = False
        return self.current.decide(s, time, cost)

    def _changing(self, s: State) -> bool:
        m = self.model
        return any(m.job(s, a) < IDLE or m.mounted(s, a)[1] for a in m.robots)

    def _new_failure(self, faulty: int) -> bool:
        before = set(self.model.faulty_tasks(self._faulty_seen))
        return any(k not in before for k in self.model.faulty_tasks(faulty))

    def _replan(self, s: State, time: int, cost: float) -> QueuePolicy:
        # the plan of the rest depends on the state only (not on the clock or the cost)
        cached = self._plans.get(s)
        if cached is None:
            state = self.model.midstate(s, time, cost)
            plan = solve(self.model.product, self.time_limit, state=state, workers=1)
            started = {a.task for a in state.active}
            orders: dict[str, list[str]] = {}
            for e in sorted(plan.schedule, key=lambda e: (e.start, e.task)):
                if e.task not in started:
                    orders.setdefault(e.who, []).append(e.task)
            cached = QueuePolicy(self.model, orders, faulty_first=False)
            self._plans[s] = cached
            self.solves += 1
        return cached


def run_episode(
    model: Model,
    strategy: Strategy,
    fail_at: npt.NDArray[np.int64],
    trace: list[ScheduledTask] | None = None,
    *,
    start: State | None = None,
    time: int = 0,
    changes: list[ToolChange] | None = None,
) -> Episode:
    """One disassembly under ``strategy`` with the robots' outcomes fixed by ``fail_at``
    (a row of :meth:`Model.draw`). ``trace`` receives every job as it ends (a faulty task
    appears twice: the robot's attempt, the human's rest), ``changes`` every tool change.

    From a state under way (``start`` at step ``time``), the objective counts what is paid
    from then on (a running robot job's charge included) plus time_cost × the end step."""
    strategy.reset()
    s = model.initial if start is None else start
    team = range(len(model.team))
    begun = [time] * len(model.team)
    t, cost, takeovers = time, 0.0, 0
    ends: dict[int, tuple[int, int, float]] = {}  # a robot's (duration, units left, cost)
    for a in model.robots:
        j = model.job(s, a)
        if j >= 0:
            dur, left, rcost = model.outcome(a, j, model.fail_unit(fail_at, a, j))
            ends[a] = (max(dur, model.count(s, a) + 1), left, rcost)  # overdue: ends next step
    while s[0] != model.all_done:
        d = strategy.decide(s, t, cost)
        if model.nothing_runs(s) and all(o == IDLE for o in d):
            raise RuntimeError(f"the strategy waits with nothing running at step {t}")
        was_free = [model.job(s, a) == IDLE for a in team]
        c, s = model.start(s, d)
        cost += c
        st = list(s)
        for a in team:
            j = st[2 + 2 * a]
            if not was_free[a] or j == IDLE:
                continue
            begun[a] = t
            if j >= 0 and model.kinds[a] == "robot":
                ends[a] = model.outcome(a, j, model.fail_unit(fail_at, a, j))
        for a in team:
            j = st[2 + 2 * a]
            if j == IDLE:
                continue
            who = entry_agent(model.product, model.agent_ids[a])
            if model.kinds[a] == "human" or j < IDLE:
                st[3 + 2 * a] -= 1
                if st[3 + 2 * a]:
                    continue
                if j >= 0:
                    if trace is not None:
                        trace.append(ScheduledTask(model.ids[j], "human", begun[a], t + 1, who))
                    st[0] |= 1 << j
                elif changes is not None:
                    tool = model.team[a].tools[-2 - j]
                    changes.append(ToolChange(model.agent_ids[a], tool, begun[a], t + 1))
                st[2 + 2 * a] = IDLE
                continue
            st[3 + 2 * a] += 1
            dur, left, rcost = ends[a]
            if st[3 + 2 * a] == dur:
                if trace is not None:
                    trace.append(ScheduledTask(model.ids[j], "robot", begun[a], t + 1, who))
                cost += rcost
                if left:
                    st[1] += left * model.radix[j]
                    takeovers += 1
                else:
                    st[0] |= 1 << j
                st[2 + 2 * a], st[3 + 2 * a] = IDLE, 0
        s = tuple(st)
        t += 1
    return Episode(cost + model.time_cost * t, t, takeovers)


def known_outcomes(model: Model, fail_at: npt.NDArray[np.int64]) -> Model:
    """A copy of ``model`` in which every robot attempt has the outcome ``fail_at`` gives."""
    known = copy.copy(model)
    known.releases = [[{} for _ in range(model.n)] for _ in model.team]
    for a in model.robots:
        for k in range(model.n):
            if model.can[a][k]:
                dur, left, cost = model.outcome(a, k, model.fail_unit(fail_at, a, k))
                known.releases[a][k] = {dur: [Release(1.0, left, cost)]}
    return known


class Clairvoyant:
    """The optimal disassembly of each draw, knowing every attempt's outcome in advance:
    by the dynamic programme while it stays small (it is then exact and fast), else by
    CP-SAT (:func:`hrcd.planning.solve_knowing_failures`), with
    ``time_limit`` seconds a draw: a draw not proven in time counts at CP-SAT's lower bound,
    so that the row stays a bound no strategy can beat (``unproven`` counts them)."""

    def __init__(
        self,
        model: Model,
        max_states: int = CLAIRVOYANT_DP_STATES,
        time_limit: float = CLAIRVOYANT_SECONDS,
    ) -> None:
        self.model = model
        self.max_states = max_states
        self.time_limit = time_limit
        self.use_dp = True
        self.unproven = 0

    def episode(self, fail_at: npt.NDArray[np.int64]) -> Episode:
        if self.use_dp:
            dp = ExpectedDP(known_outcomes(self.model, fail_at), max_states=self.max_states)
            try:
                dp.value()
            except TooLargeError:
                self.use_dp = False
            else:
                return run_episode(self.model, OptimalPolicy(dp), fail_at)
        m = self.model
        known = {
            (m.ids[k], m.agent_ids[a]): m.fail_unit(fail_at, a, k)
            for a in m.robots
            for k in range(m.n)
            if m.can[a][k]
        }
        plan = solve_knowing_failures(m.product, known, self.time_limit)
        seen: set[str] = set()
        takeovers = 0
        for e in plan.schedule:
            takeovers += e.task in seen
            seen.add(e.task)
        if not plan.optimal:
            self.unproven += 1
        value = plan.objective if plan.optimal else (plan.bound or 0.0)
        return Episode(value, plan.makespan, takeovers)


def clairvoyant_episode(model: Model, fail_at: npt.NDArray[np.int64]) -> Episode:
    """The optimal disassembly of one draw, knowing every attempt's outcome in advance."""
    return Clairvoyant(model).episode(fail_at)
