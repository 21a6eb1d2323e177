"""The exact expected-cost optimum of the schedule-level process, by dynamic programming.

Every state of :mod:`hrcd.uncertain.process` is met at most once on any run (something
starts, works or is released at every step, a tool change being work too; every agent
waiting with nothing running is never allowed, it changes nothing; and a robot's changes
cannot go round in a circle, the process's rule for a fresh robot), so the states form an
acyclic graph and E[J] is a memoised recursion over it:

    V(s)  = min over the joint decisions a of  cost(s, a) + W(s after a)      (V = 0 when done)
    W(s') = time_cost + sum over the step's branches of  P · (cost + V(next))

The same recursion with a fixed decision rule instead of the minimum evaluates a strategy
exactly (``policy``): the static plan, for example.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable

from hrcd.basics.limits import TooLargeError
from hrcd.uncertain.process import IDLE, Model, State

__all__ = ["DEFAULT_MAX_STATES", "ExpectedDP", "Policy"]

Policy = Callable[[State], tuple[int, ...]]
"""A decision rule: the state → each agent's task, change or IDLE, in team order."""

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
        # the optimum does not care which of two interchangeable agents does what; a given
        # decision rule may
        self._key: Callable[[State], State] | None = (
            model.canonical if policy is None and model.twins else None
        )

    @property
    def states(self) -> int:
        return len(self._v) + len(self._w)

    def value(self, s: State | None = None) -> float:
        s = self.model.initial if s is None else s
        limit = sys.getrecursionlimit()
        # two frames per time step; Python-to-Python calls do not grow the C stack
        sys.setrecursionlimit(max(limit, 200_000))
        try:
            return self._value(s)
        finally:
            sys.setrecursionlimit(limit)

    def decide(self, s: State) -> tuple[int, ...]:
        """The decision at ``s`` (the minimising one; the first of equals in task order)."""
        if self.policy is not None:
            return self.policy(s)
        self.value(s)
        best: tuple[int, ...] | None = None
        best_val = math.inf
        for d in self.model.joint(s):
            c, post = self.model.start(s, d)
            val = c + self._w.get(self._key(post) if self._key else post, math.inf)
            if val < best_val - 1e-9:
                best, best_val = d, val
        if best is None:
            raise RuntimeError(f"no decision at {s} leads to the end")
        return best

    # -------------------------------------------------------------------- recursion

    def _value(self, s: State) -> float:
        key = self._key(s) if self._key else s
        v = self._v.get(key)
        if v is not None:
            return v
        if s[0] == self.model.all_done:
            self._v[key] = 0.0
            return 0.0
        m = self.model
        if self.policy is not None:
            d = self.policy(s)
            if m.nothing_runs(s) and all(o == IDLE for o in d):
                raise RuntimeError(f"the policy waits with nothing running in state {s}")
            c, post = m.start(s, d)
            best = c + self._after(post)
        else:
            best = math.inf
            for d in m.joint(s):
                c, post = m.start(s, d)
                val = c + self._after(post)
                if val < best:
                    best = val
        self._v[key] = best
        return best

    def _after(self, post: State) -> float:
        key = self._key(post) if self._key else post
        w = self._w.get(key)
        if w is not None:
            return w
        if len(self._v) + len(self._w) >= self.max_states:
            raise TooLargeError(
                f"the expected-cost optimum needs more than {self.max_states:,} states"
            )
        total = self.model.time_cost
        for prob, cost, nxt in self.model.advance(post):
            total += prob * (cost + self._value(nxt))
        self._w[key] = total
        return total
