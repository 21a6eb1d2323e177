"""Strategies for a disassembly with failures, and one episode of the process under them.

- ``static``: the deterministic optimum run as planned, each agent taking its planned
  tasks in order as soon as their predecessors are done; a faulty remainder goes to the
  human as soon as it is free, before its next planned task.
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

from hrcd.limits import TooLargeError
from hrcd.product import Role
from hrcd.schedule import Plan, ScheduledTask
from hrcd.solver import solve, solve_knowing_failures
from hrcd.uncertain.dp import ExpectedDP
from hrcd.uncertain.process import IDLE, START, Model, Release, State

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


@dataclass(frozen=True)
class Episode:
    objective: float
    makespan: int
    takeovers: int


class Strategy:
    """A decision rule that may remember what happened in the current episode."""

    def reset(self) -> None:
        """A new episode starts."""

    def decide(self, s: State, time: int, cost: float) -> tuple[int, int]:
        raise NotImplementedError


class QueuePolicy(Strategy):
    """Each agent works through its own queue of tasks; with ``faulty_first`` a faulty task
    goes to the human before its next queued task (otherwise it waits in the human's queue
    like any other)."""

    def __init__(
        self, model: Model, orders: Mapping[Role, Sequence[str]], *, faulty_first: bool = True
    ) -> None:
        self.model = model
        index = model.product.index
        self.human = [index[t] for t in orders.get("human", ())]
        self.robot = [index[t] for t in orders.get("robot", ())]
        self.faulty_first = faulty_first
        # a faulty task goes to the human in the order the robot failed on them
        self._robot_rank = {k: i for i, k in enumerate(self.robot)}
        # in both queues: the robot tries first, the human completes what it failed on
        self._robot_first = set(self.human) & set(self.robot)

    @classmethod
    def of_plan(cls, model: Model, plan: Plan) -> QueuePolicy:
        return cls(model, plan.task_orders())

    def __call__(self, s: State) -> tuple[int, int]:
        return self.decide(s, 0, 0.0)

    def decide(self, s: State, time: int, cost: float) -> tuple[int, int]:
        m = self.model
        _done, faulty, hj, _, rj, _ = s
        h = r = IDLE
        if hj == IDLE:
            waiting = m.faulty_tasks(faulty) if self.faulty_first and faulty else []
            if waiting:
                h = min(waiting, key=lambda k: self._robot_rank.get(k, k))
            else:
                h = self._next(self.human, s, human=True)
        if rj == IDLE:
            r = self._next(self.robot, s, human=False)
            if r == h:
                r = IDLE
        return h, r

    def _next(self, queue: list[int], s: State, *, human: bool) -> int:
        """The first queued task not started yet, if it may start now; else IDLE."""
        m = self.model
        done, faulty, hj, _, rj, _ = s
        for k in queue:
            if done >> k & 1 or k in (hj, rj):
                continue
            left = m.faulty_left(faulty, k) if faulty else 0
            if left and not human:
                continue  # the robot's failed attempt: no longer its task
            if human and not left and k in self._robot_first:
                return IDLE  # the rest of the robot's attempt, once it has failed
            if m.pred_mask[k] & done != m.pred_mask[k]:
                return IDLE
            return k
        return IDLE


class OptimalPolicy(Strategy):
    def __init__(self, dp: ExpectedDP) -> None:
        self.dp = dp

    def decide(self, s: State, time: int, cost: float) -> tuple[int, int]:
        return self.dp.decide(s)


class ReplanPolicy(Strategy):
    """``static`` until a failure, then the CP-SAT optimum of the rest from that state."""

    def __init__(self, model: Model, plan: Plan, time_limit: float | None = 10.0) -> None:
        self.model = model
        self.first = QueuePolicy.of_plan(model, plan)
        self.time_limit = time_limit
        self._plans: dict[State, QueuePolicy] = {}
        self.reset()

    def reset(self) -> None:
        self.current = self.first
        self._faulty_seen = 0
        self.solves = 0

    def decide(self, s: State, time: int, cost: float) -> tuple[int, int]:
        faulty = s[1]
        if faulty and faulty != self._faulty_seen and self._new_failure(faulty):
            self.current = self._replan(s, time, cost)
        self._faulty_seen = faulty
        return self.current.decide(s, time, cost)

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
            orders: dict[Role, list[str]] = {"human": [], "robot": []}
            for e in sorted(plan.schedule, key=lambda e: (e.start, e.task)):
                if e.task not in started:
                    orders[e.role].append(e.task)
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
    start: State = START,
    time: int = 0,
) -> Episode:
    """One disassembly under ``strategy`` with the robot's outcomes fixed by ``fail_at``
    (per task, the unit its attempt fails on; ``units``: never). ``trace`` receives every
    job as it ends (a faulty task appears twice: the robot's attempt, the human's rest).

    From a state under way (``start`` at step ``time``), the objective counts what is paid
    from then on (a running robot job's charge included) plus time_cost × the end step."""
    strategy.reset()
    begun = [time, time]
    s, t, cost, takeovers = start, time, 0.0, 0
    robot_end: tuple[int, int, float] = (0, 0, 0.0)  # (duration, units left, cost) of its job
    if s[4] != IDLE:
        dur, left, rcost = model.outcome(s[4], int(fail_at[s[4]]))
        robot_end = (max(dur, s[5] + 1), left, rcost)  # an overdue job ends next step
    while s[0] != model.all_done:
        h, r = strategy.decide(s, t, cost)
        if s[2] == IDLE and s[4] == IDLE and h == IDLE and r == IDLE:
            raise RuntimeError(f"the strategy waits with nothing running at step {t}")
        human_was_free = s[2] == IDLE
        c, s = model.start(s, h, r)
        cost += c
        if human_was_free and s[2] != IDLE:
            begun[0] = t
        if s[4] != IDLE and s[5] == 0:
            robot_end = model.outcome(s[4], int(fail_at[s[4]]))
            begun[1] = t
        done, faulty, hj, hl, rj, re = s
        if hj != IDLE:
            hl -= 1
            if hl == 0:
                if trace is not None:
                    trace.append(ScheduledTask(model.ids[hj], "human", begun[0], t + 1))
                done, hj = done | 1 << hj, IDLE
        if rj != IDLE:
            re += 1
            dur, left, rcost = robot_end
            if re == dur:
                if trace is not None:
                    trace.append(ScheduledTask(model.ids[rj], "robot", begun[1], t + 1))
                cost += rcost
                if left:
                    faulty += left * model.radix[rj]
                    takeovers += 1
                else:
                    done |= 1 << rj
                rj, re = IDLE, 0
        s = (done, faulty, hj, hl, rj, re)
        t += 1
    return Episode(cost + model.time_cost * t, t, takeovers)


def known_outcomes(model: Model, fail_at: npt.NDArray[np.int64]) -> Model:
    """A copy of ``model`` in which every robot attempt has the outcome ``fail_at`` gives."""
    known = copy.copy(model)
    releases: list[dict[int, list[Release]]] = []
    for k in range(model.n):
        if not model.robot_can[k]:
            releases.append({})
            continue
        dur, left, cost = model.outcome(k, int(fail_at[k]))
        releases.append({dur: [Release(1.0, left, cost)]})
    known.releases = releases
    return known


class Clairvoyant:
    """The optimal disassembly of each draw, knowing every attempt's outcome in advance:
    by the dynamic programme while it stays small (it is then exact and fast), else by
    CP-SAT (:func:`hrcd.solver.solve_knowing_failures`; the two agree, tested)."""

    def __init__(self, model: Model, max_states: int = CLAIRVOYANT_DP_STATES) -> None:
        self.model = model
        self.max_states = max_states
        self.use_dp = True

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
        plan = solve_knowing_failures(m.product, {m.ids[k]: int(fail_at[k]) for k in range(m.n)})
        seen: set[str] = set()
        takeovers = 0
        for e in plan.schedule:
            takeovers += e.task in seen
            seen.add(e.task)
        return Episode(plan.objective, plan.makespan, takeovers)


def clairvoyant_episode(model: Model, fail_at: npt.NDArray[np.int64]) -> Episode:
    """The optimal disassembly of one draw, knowing every attempt's outcome in advance."""
    return Clairvoyant(model).episode(fail_at)
