"""The schedule-level decision process of a disassembly with robot failures.

No grid and no walking: at every time step each free agent either starts a task it may
start or waits; a task's cost is paid when it is settled and every step costs ``time_cost``
until the last task is done, so a run's total is its J.

A robot attempt on a task of ``u`` units (its screws, or the task as one unit) fails on
unit ``f`` (0-based) with probability ``p (1 - p)^f`` and succeeds with ``(1 - p)^u``. On a
failure the robot is released after ``max(1, ceil((f + 1) d / u))`` steps, is charged
``(f + 1) / u`` of its cost, and the task becomes *faulty* with ``u - f`` units left; only
the human completes it, at ``verify_cost + share × cost`` in ``verify + max(1, ceil(share ×
duration))`` steps (:func:`hrcd.midstate.takeover`). The policy sees the state below and
learns an attempt's outcome when the robot is released (still being busy after a step at
which a failure would have released it is seen too: it is part of the state).

A state is ``(done, faulty, human_task, human_left, robot_task, robot_elapsed)``: ``done``
a bit mask, ``faulty`` the units left of each faulty task packed in one integer (mixed
radix), a job ``-1`` when that agent is free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.midstate import ActiveTask, DisassemblyState, FaultyTask, takeover
from hrcd.product import Product, scale_failures

__all__ = ["IDLE", "Model", "Release", "State"]

IDLE = -1
State = tuple[int, int, int, int, int, int]
"""(done, faulty, human_task, human_left, robot_task, robot_elapsed)."""


@dataclass(frozen=True)
class Release:
    """The robot is released after ``elapsed`` steps with this conditional probability,
    leaving ``units_left`` (0: success) and charging ``cost``."""

    prob: float
    units_left: int
    cost: float


class Model:
    """A product's tables for the process: costs, durations, attempt outcomes, precedence."""

    def __init__(self, product: Product, fail_scale: float = 1.0) -> None:
        product.require_pair("planning under failures")
        self.product = p = scale_failures(product, fail_scale)
        self.fail_scale = fail_scale
        self.n = n = len(p.tasks)
        self.ids = [t.id for t in p.tasks]
        self.all_done = (1 << n) - 1
        self.time_cost = p.time_cost
        self.pred_mask = [sum(1 << j for j in ps) for ps in p.predecessors]
        self.units = [t.units for t in p.tasks]
        self.human_cost = [t.human.cost if t.human else 0.0 for t in p.tasks]
        self.human_dur = [t.human.duration if t.human else 0 for t in p.tasks]
        self.robot_cost = [t.robot.cost if t.robot else 0.0 for t in p.tasks]
        self.robot_dur = [t.robot.duration if t.robot else 0 for t in p.tasks]
        self.human_can = [t.human is not None for t in p.tasks]
        self.robot_can = [t.robot is not None for t in p.tasks]
        self.fail_prob = [t.robot.fail_prob if t.robot else 0.0 for t in p.tasks]
        # faulty units left, packed: left_k * radix[k], radix the product of (u_j + 1), j < k
        self.radix = [1] * n
        for k in range(1, n):
            self.radix[k] = self.radix[k - 1] * (self.units[k - 1] + 1)
        self.takeover = [
            [(0.0, 0)] + [self._takeover(k, left) for left in range(1, self.units[k] + 1)]
            for k in range(n)
        ]
        self.attempts = [self._attempt(k) for k in range(n)]
        self.releases = [self._releases(k) for k in range(n)]

    # ------------------------------------------------------------------ robot attempts
    def _takeover(self, k: int, left: int) -> tuple[float, int]:
        if not self.human_can[k]:
            return (0.0, 0)
        spec = takeover(self.product, self.product.tasks[k].id, left)
        return spec.cost, spec.duration

    def _attempt(self, k: int) -> list[tuple[float, int, int, float]]:
        """Every outcome of a robot attempt on ``k``: (probability, duration, units left,
        cost), failures first (by unit), then success."""
        if not self.robot_can[k]:
            return []
        u, d, c, q = self.units[k], self.robot_dur[k], self.robot_cost[k], self.fail_prob[k]
        out = []
        if q > 0:
            for f in range(u):
                dur = max(1, -(-(f + 1) * d // u))
                out.append((q * (1 - q) ** f, dur, u - f, c * (f + 1) / u))
        out.append(((1 - q) ** u if q > 0 else 1.0, d, 0, c))
        return out

    def _releases(self, k: int) -> dict[int, list[Release]]:
        """For each elapsed step at which an attempt on ``k`` may end: the outcomes, with
        their probabilities given that the robot was still busy before that step."""
        by_step: dict[int, list[tuple[float, int, float]]] = {}
        for prob, dur, left, cost in self.attempts[k]:
            if prob > 0:
                by_step.setdefault(dur, []).append((prob, left, cost))
        out: dict[int, list[Release]] = {}
        alive = 1.0
        for step in sorted(by_step):
            here = by_step[step]
            out[step] = [Release(prob / alive, left, cost) for prob, left, cost in here]
            alive -= sum(prob for prob, _, _ in here)
            alive = max(alive, 0.0)
        return out

    # -------------------------------------------------------------------------- state
    def faulty_left(self, faulty: int, k: int) -> int:
        return (faulty // self.radix[k]) % (self.units[k] + 1)

    def faulty_tasks(self, faulty: int) -> list[int]:
        return [k for k in range(self.n) if faulty and self.faulty_left(faulty, k)]

    def options(self, s: State) -> tuple[list[int], list[int]]:
        """What each agent may do now: ``[IDLE, tasks...]``, or ``[]`` while it works."""
        done, faulty, hj, _, rj, _ = s
        human: list[int] = []
        robot: list[int] = []
        if hj == IDLE:
            human.append(IDLE)
        if rj == IDLE:
            robot.append(IDLE)
        for k in range(self.n):
            bit = 1 << k
            if done & bit or k in (hj, rj):
                continue
            if faulty and self.faulty_left(faulty, k):
                if hj == IDLE:
                    human.append(k)
                continue
            if self.pred_mask[k] & done != self.pred_mask[k]:
                continue
            if hj == IDLE and self.human_can[k]:
                human.append(k)
            if rj == IDLE and self.robot_can[k]:
                robot.append(k)
        return human, robot

    def start(self, s: State, h: int, r: int) -> tuple[float, State]:
        """Start ``h`` (human) and ``r`` (robot) (``IDLE``: wait; ignored for a busy agent):
        the human's cost now and the state after the decision. The robot's cost is paid
        when its outcome is known (:meth:`advance`)."""
        done, faulty, hj, hl, rj, re = s
        cost = 0.0
        if hj == IDLE and h != IDLE:
            left = self.faulty_left(faulty, h) if faulty else 0
            if left:
                cost, hl = self.takeover[h][left]
                faulty -= left * self.radix[h]
            else:
                cost, hl = self.human_cost[h], self.human_dur[h]
            hj = h
        if rj == IDLE and r != IDLE:
            rj, re = r, 0
        return cost, (done, faulty, hj, hl, rj, re)

    def advance(self, s: State) -> list[tuple[float, float, State]]:
        """One time step after a decision: (probability, cost, next state) of each branch.
        The step's ``time_cost`` is not included."""
        done, faulty, hj, hl, rj, re = s
        if hj != IDLE:
            hl -= 1
            if hl == 0:
                done |= 1 << hj
                hj = IDLE
        if rj == IDLE:
            return [(1.0, 0.0, (done, faulty, hj, hl, IDLE, 0))]
        re += 1
        out: list[tuple[float, float, State]] = []
        rest = 1.0
        for rel in self.releases[rj].get(re, ()):
            rest -= rel.prob
            if rel.units_left:
                nxt = (done, faulty + rel.units_left * self.radix[rj], hj, hl, IDLE, 0)
            else:
                nxt = (done | 1 << rj, faulty, hj, hl, IDLE, 0)
            out.append((rel.prob, rel.cost, nxt))
        if rest > 1e-12:
            out.append((rest, 0.0, (done, faulty, hj, hl, rj, re)))
        return out

    def outcome(self, k: int, fail_at: int) -> tuple[int, int, float]:
        """A robot attempt on ``k`` that fails on unit ``fail_at`` (``units``: never):
        (duration, units left, cost)."""
        u, d, c = self.units[k], self.robot_dur[k], self.robot_cost[k]
        if fail_at >= u:
            return d, 0, c
        return max(1, -(-(fail_at + 1) * d // u)), u - fail_at, c * (fail_at + 1) / u

    # --------------------------------------------------------------------- draws, states
    def draw(self, episodes: int, seed: int) -> npt.NDArray[np.int64]:
        """(episodes, n): the unit each robot attempt would fail on (``units``: never), the
        common random numbers every strategy is run on."""
        rng = np.random.default_rng(seed)
        n, top = self.n, max(self.units)
        u = rng.random((episodes, n, top))
        q = np.array(self.fail_prob)[None, :, None]
        fits = np.arange(top)[None, None, :] < np.array(self.units)[None, :, None]
        fails = (u < q) & fits
        units = np.array(self.units)[None, :]
        return np.where(fails.any(axis=2), fails.argmax(axis=2), units).astype(np.int64)

    def midstate(self, s: State, time: int, cost: float) -> DisassemblyState:
        """The disassembly state (:mod:`hrcd.midstate`) of process state ``s`` at ``time``,
        for replanning. A running robot attempt is reported as if it will succeed."""
        done, faulty, hj, hl, rj, re = s
        ids = self.ids
        active = []
        if hj != IDLE:
            active.append(ActiveTask(ids[hj], "human", hl))
        if rj != IDLE:
            active.append(ActiveTask(ids[rj], "robot", self.robot_dur[rj] - re))
        return DisassemblyState(
            time=time,
            cost=cost,
            done=tuple(ids[k] for k in range(self.n) if done >> k & 1),
            active=tuple(active),
            faulty=tuple(
                FaultyTask(ids[k], self.faulty_left(faulty, k)) for k in self.faulty_tasks(faulty)
            ),
        )


START: State = (0, 0, IDLE, 0, IDLE, 0)
