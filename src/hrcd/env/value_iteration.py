"""The grid world's exact expected optimum under robot failures, over its own dynamics.

The env draws each robot attempt's outcome at reset; a policy may only learn it when the
robot is released. So the value is computed over *canonical* state rows: every attempt
is stepped by :class:`~hrcd.env.core.Core` as if it will succeed (the row's ``fail_at`` is
"never" everywhere), and after each step the attempt in progress branches as the
schedule-level process does (:mod:`hrcd.uncertain.process`): for each failure that would
release the robot after exactly the steps it has now worked, a row in which the task is
faulty with that many units left, at that failure's conditional probability, and the
robot's charge corrected to the share it worked. The rest of the mass continues (or, at the
full duration, succeeded). With several robots at work, their branches combine (each
robot's attempt fails or goes on independently: every task is attempted by one robot at
most). A robot that changes its end-effector to start a task starts the attempt's clock
after the change. What the policy sees in a canonical row (positions, statuses,
the robot's steps worked) is what it could see in the env, so the least fixed point of

    V(row) = min over joint actions of  step cost + sum over branches of
             P · (charge correction + V(next row))

is the best E[cost] of any policy that sees the whole grid but not the future outcomes:
a bound for decentralized agents that see 3×3 cells. Every reachable state is visited, with
no pruning: it is meant for small products (the paper module).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.basics.limits import TooLargeError
from hrcd.env.core import ACTIVE, DONE, FAULTY, PENDING, Core
from hrcd.env.optimum import joint_actions
from hrcd.env.options import EnvOptions
from hrcd.product import Product
from hrcd.uncertain.process import Model

__all__ = ["EnvExpected", "env_expected_optimum"]

Branch = tuple[float, int, int, float]
"""One way a robot's step can end: probability, its task, units left (0: it goes on) and
the correction of its charge."""


@dataclass(frozen=True)
class EnvExpected:
    expected_cost: float
    """The least expected episode cost (−return) of the grid world under failures."""
    states: int
    seconds: float


def env_expected_optimum(
    product: Product,
    fail_scale: float = 1.0,
    *,
    max_states: int = 2_000_000,
    tolerance: float = 1e-9,
    batch: int = 64,
) -> EnvExpected:
    """E[cost] of the best full-grid, non-anticipative policy in ``make_env(product)`` with
    the robot's failures (× ``fail_scale``); at ``fail_scale`` 0 it is −``env_optimum``.

    Walking makes the state graph cyclic (an agent can step left and back), so this is a
    stochastic shortest-path problem: every reachable canonical state and its branches are
    enumerated first (batched core steps), then value iteration runs to ``tolerance``.
    """
    t0 = time.perf_counter()
    graph = _Graph(product, fail_scale, max_states, batch)
    graph.explore()
    value = graph.iterate(tolerance)
    return EnvExpected(value, len(graph.keys), time.perf_counter() - t0)


class _Graph:
    """Reachable canonical states and, per (state, joint action), its weighted branches."""

    def __init__(self, product: Product, fail_scale: float, max_states: int, batch: int) -> None:
        self.model = Model(product, fail_scale)
        p = self.model.product
        failing = self.model.may_fail
        # failures on, so the env's rules for tasks that may fail hold; outcomes canonical
        root = Core(p, 1, EnvOptions(deterministic=not failing))
        root.reset(np.array([0]), [np.random.default_rng(0)])
        root.fail_at[:] = root.units
        self.joint = joint_actions(root.n_agents)
        self.batch = batch
        self.core = Core(
            p, batch * len(self.joint), EnvOptions(deterministic=not failing, max_steps=10**9)
        )
        layout = root.state_layout
        self.key_width = layout.key_width
        self.max_states = max_states
        self.robots = [int(a) for a in root.robots]
        self.dur, self.robot_cost = root.dur, root.cost
        self.change_steps = root.change_steps if root.tooled else None
        off = layout.offset
        self.o_status, self.o_worker = off["status"], off["worker"]
        self.o_remaining, self.o_started = off["remaining"], off["started_by"]
        self.o_busy, self.o_job, self.o_fails = off["busy"], off["job"], off["job_fails"]
        self.o_tool = off["tool"]
        self.keys: dict[bytes, int] = {}
        self.rows: list[npt.NDArray[np.int64]] = []
        self._index(root.snapshot(0))
        # one entry per branch: its (state, joint action) pair, probability, cost, next state
        self.pair: list[int] = []
        self.pair_state: list[int] = []
        self.prob: list[float] = []
        self.cost: list[float] = []
        self.next: list[int] = []  # -1: the episode ended

    def _index(self, row: npt.NDArray[np.int64]) -> int:
        key = row[: self.key_width].tobytes()
        i = self.keys.get(key)
        if i is None:
            if len(self.keys) >= self.max_states:
                raise TooLargeError(
                    f"the grid world's expected optimum needs more than {self.max_states:,} states"
                )
            i = self.keys[key] = len(self.rows)
            self.rows.append(row.copy())
        return i

    def explore(self) -> None:
        core, J = self.core, len(self.joint)
        actions = np.tile(self.joint, (self.batch, 1))
        slots = np.arange(len(actions))
        done = 0
        while done < len(self.rows):
            todo = list(range(done, min(done + self.batch, len(self.rows))))
            done = todo[-1] + 1
            for i, s in enumerate(todo):
                core.restore(slice(i * J, (i + 1) * J), self.rows[s])
            core.t[:] = 0
            before = core.S[::J].copy()
            mask = core.avail_actions()
            chosen = mask[slots[:, None], np.arange(core.n_agents)[None, :], actions]
            valid = np.asarray(chosen.all(axis=1))
            valid[len(todo) * J :] = False
            out = core.step(actions)
            after = core.S.copy()
            for slot in np.nonzero(valid)[0].tolist():
                s, row, nxt = todo[slot // J], before[slot // J], after[slot]
                pair = len(self.pair_state)
                self.pair_state.append(s)
                cost = float(-out.reward[slot])
                per_robot = [self._releases(row, nxt, a) for a in self.robots]
                for combo in itertools.product(*per_robot):
                    prob, fix, state = 1.0, 0.0, nxt
                    for a, (p_a, k, left, c_a) in zip(self.robots, combo, strict=True):
                        prob *= p_a
                        fix += c_a
                        if left:
                            state = self._failed(state, a, k, left)
                    if prob <= 1e-12:
                        continue
                    ended = state is nxt and bool(out.terminated[slot])
                    self._branch(pair, s, prob, cost + fix, -1 if ended else self._index(state))

    def _releases(
        self, row: npt.NDArray[np.int64], nxt: npt.NDArray[np.int64], a: int
    ) -> list[Branch]:
        """How robot ``a``'s step from ``row`` to ``nxt`` (stepped as a success) can end: a
        failure releasing it now (per failing unit) or, with the rest of the mass, going on."""
        n = self.model.n
        k = int(row[self.o_job + a])
        e = int(self.dur[a, k] - row[self.o_busy + a]) + 1 if k >= 0 else 0
        if k < 0:  # did the robot start a task this step?
            st0 = row[self.o_status : self.o_status + n]
            st1 = nxt[self.o_status : self.o_status + n]
            by = nxt[self.o_started : self.o_started + n]
            mine = np.nonzero((st0 == PENDING) & (st1 != PENDING) & (by == a))[0]
            if not len(mine):
                return [(1.0, -1, 0, 0.0)]
            k, e = int(mine[0]), 1
            if self.change_steps is not None and nxt[self.o_tool + a] != row[self.o_tool + a]:
                e -= int(self.change_steps[a])  # the attempt starts after the change
        out: list[Branch] = []
        rest = 1.0
        for rel in self.model.releases[a][k].get(e, ()):
            if rel.units_left:
                rest -= rel.prob
                out.append((rel.prob, k, rel.units_left, rel.cost - self.robot_cost[a, k]))
        out.append((rest, k, 0, 0.0))
        return out

    def _branch(self, pair: int, state: int, prob: float, cost: float, nxt: int) -> None:
        self.pair.append(pair)
        self.prob.append(prob)
        self.cost.append(cost)
        self.next.append(nxt)

    def iterate(self, tolerance: float) -> float:
        """Value iteration: V(s) = min over its pairs of sum of P · (cost + V(next))."""
        pair = np.array(self.pair)
        prob = np.array(self.prob)
        cost = np.array(self.cost)
        nxt = np.array(self.next)
        ends = nxt < 0
        nxt_safe = np.where(ends, 0, nxt)
        pair_state = np.array(self.pair_state)
        n_pairs = len(pair_state)
        base = np.bincount(pair, weights=prob * cost, minlength=n_pairs)
        v = np.zeros(len(self.rows))
        for _ in range(1_000_000):
            q = base + np.bincount(
                pair, weights=prob * np.where(ends, 0.0, v[nxt_safe]), minlength=n_pairs
            )
            new = np.full(len(v), np.inf)
            np.minimum.at(new, pair_state, q)
            if np.max(np.abs(new - v)) <= tolerance:
                return float(new[0])
            v = new
        raise RuntimeError("value iteration did not converge")

    def _failed(
        self, row: npt.NDArray[np.int64], a: int, k: int, left: int
    ) -> npt.NDArray[np.int64]:
        """``row`` with robot ``a``'s attempt on ``k`` (stepped as a success) failed now."""
        out = row.copy()
        assert out[self.o_status + k] in (ACTIVE, DONE)
        out[self.o_status + k] = FAULTY
        out[self.o_worker + k] = -1
        out[self.o_remaining + k] = left
        if out[self.o_job + a] == k:
            out[self.o_job + a] = -1
            out[self.o_busy + a] = 0
            out[self.o_fails + a] = 0
        return out
