"""The exact expected-cost optimum of the schedule-level process, by dynamic programming.

Every state of :mod:`hrcd.uncertain.process` is met at most once on any run (something
starts, works or is released at every step; both agents waiting with nothing running is
never allowed, it changes nothing), so the states form an acyclic graph and E[J] is a
memoised recursion over it:

    V(s)  = min over the joint decisions a of  cost(s, a) + W(s after a)      (V = 0 when done)
    W(s') = time_cost + sum over the step's branches of  P · (cost + V(next))

The same recursion with a fixed decision rule instead of the minimum evaluates a strategy
exactly (``policy``): the static plan, for example.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable

from hrcd.limits import TooLargeError
from hrcd.uncertain.process import IDLE, START, Model, State

__all__ = ["DEFAULT_MAX_STATES", "ExpectedDP", "Policy"]

Policy = Callable[[State], tuple[int, int]]
"""A decision rule: the state → (the human's task or IDLE, the robot's task or IDLE)."""

DEFAULT_MAX_STATES = 3_000_000
"""States (before and after decisions) the recursion may hold: about 1 GB."""


class ExpectedDP:
    """E[J] from every state, minimised over decisions (or of one ``policy``)."""

    def __init__(
        self, model: Model, policy: Policy | None = None, max_states: int = DEFAULT_MAX_STATES
    ) -> None:
        self.model = model
        self.policy = policy
        self.max_states = max_states
        self._v: dict[State, float] = {}
        self._w: dict[State, float] = {}

    @property
    def states(self) -> int:
        return len(self._v) + len(self._w)

    def value(self, s: State = START) -> float:
        limit = sys.getrecursionlimit()
        # two frames per time step; Python-to-Python calls do not grow the C stack
        sys.setrecursionlimit(max(limit, 200_000))
        try:
            return self._value(s)
        finally:
            sys.setrecursionlimit(limit)

    def decide(self, s: State) -> tuple[int, int]:
        """The decision at ``s`` (the minimising one; the first of equals in task order)."""
        if self.policy is not None:
            return self.policy(s)
        self.value(s)
        best, best_val = (IDLE, IDLE), math.inf
        for h, r in self._joint(s):
            c, post = self.model.start(s, h, r)
            val = c + self._w[post]
            if val < best_val - 1e-9:
                best, best_val = (h, r), val
        return best

    # -------------------------------------------------------------------- recursion
    def _joint(self, s: State) -> list[tuple[int, int]]:
        human, robot = self.model.options(s)
        hs = human or [IDLE]
        rs = robot or [IDLE]
        nothing_runs = s[2] == IDLE and s[4] == IDLE
        out = []
        for h in hs:
            for r in rs:
                if h == r and h != IDLE:
                    continue
                if nothing_runs and h == IDLE and r == IDLE:
                    continue
                out.append((h, r))
        return out

    def _value(self, s: State) -> float:
        v = self._v.get(s)
        if v is not None:
            return v
        if s[0] == self.model.all_done:
            self._v[s] = 0.0
            return 0.0
        m = self.model
        if self.policy is not None:
            h, r = self.policy(s)
            if h == IDLE and r == IDLE and s[2] == IDLE and s[4] == IDLE:
                raise RuntimeError(f"the policy waits with nothing running in state {s}")
            c, post = m.start(s, h, r)
            best = c + self._after(post)
        else:
            best = math.inf
            for h, r in self._joint(s):
                c, post = m.start(s, h, r)
                val = c + self._after(post)
                if val < best:
                    best = val
        self._v[s] = best
        return best

    def _after(self, post: State) -> float:
        w = self._w.get(post)
        if w is not None:
            return w
        if len(self._v) + len(self._w) >= self.max_states:
            raise TooLargeError(
                f"the expected-cost optimum needs more than {self.max_states:,} states"
            )
        total = self.model.time_cost
        for prob, cost, nxt in self.model.advance(post):
            total += prob * (cost + self._value(nxt))
        self._w[post] = total
        return total
