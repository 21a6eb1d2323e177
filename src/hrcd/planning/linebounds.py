"""A simple line (one worker per station, a station's time the sum of its tasks'): its
precedence graph in one direction, and the lower bounds on it: the stations a set of task
times needs at a cycle time whatever the precedence, the stations a task's predecessors
and successors need with it, and the cycle time a number of stations needs. These are the
bounds of the line-balancing literature (Scholl and Klein, INFORMS Journal on Computing 9,
1997; Martello and Toth's bin-packing bound L2) that the exact search cuts and proves by.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = [
    "LineGraph",
    "SalbpInstance",
    "cycle_bound",
    "half_thirds_bound",
    "martello_toth",
    "station_bound",
    "sum_of",
    "task_weights",
]


@dataclass(frozen=True)
class SalbpInstance:
    durations: Sequence[int]
    predecessors: Sequence[Sequence[int]]
    """Each task's direct predecessors (task indices)."""


class LineGraph:
    """An instance in one direction, tasks renumbered so that predecessors come first."""

    def __init__(self, inst: SalbpInstance, backwards: bool) -> None:
        n = len(inst.durations)
        preds = [list(p) for p in inst.predecessors]
        if backwards:
            succ: list[list[int]] = [[] for _ in range(n)]
            for i, ps in enumerate(preds):
                for p in ps:
                    succ[p].append(i)
            preds = succ
        order = topological_order(preds)
        self.original = order  # new index -> task index
        new = {old: k for k, old in enumerate(order)}
        self.n = n
        self.t = [inst.durations[old] for old in order]
        self.pred_mask = [0] * n
        # each task's direct predecessors and successors, both in increasing index
        self.preds: list[list[int]] = [sorted({new[p] for p in preds[old]}) for old in order]
        self.succ: list[list[int]] = [[] for _ in range(n)]
        for k, ps in enumerate(self.preds):
            for p in ps:
                self.pred_mask[k] |= 1 << p
                self.succ[p].append(k)
        self.total = sum(self.t)
        after = [0] * n  # mask of every task after k
        for k in range(n - 1, -1, -1):
            for j in self.succ[k]:
                after[k] |= after[j] | 1 << j
        before = [0] * n
        for k in range(n):
            for j in self.preds[k]:
                before[k] |= before[j] | 1 << j
        self.after = after
        """Each task's successors, direct or not (a mask)."""
        self.tail_time = [self.t[k] + sum_of(self.t, after[k]) for k in range(n)]
        """Each task's time and that of every task after it."""
        self.head_time = [self.t[k] + sum_of(self.t, before[k]) for k in range(n)]
        """Each task's time and that of every task before it."""

    @functools.cached_property
    def dominators(self) -> list[list[int]]:
        """For each task j, the tasks that potentially dominate it (Jackson's rule), by
        increasing time: task i takes no less time and every task after j is after i, ties
        broken by time, then by the number of tasks after, then by the lower index."""
        n, after = self.n, self.after
        size = [a.bit_count() for a in after]
        out: list[list[int]] = []
        for j in range(n):
            key = (self.t[j], size[j], -j)
            doms = [
                i
                for i in range(n)
                if i != j
                and self.t[i] >= self.t[j]
                and not after[j] & ~after[i]
                and (self.t[i], size[i], -i) > key
            ]
            doms.sort(key=lambda i: self.t[i])
            out.append(doms)
        return out

    @functools.cached_property
    def _tail_times(self) -> list[list[int]]:
        """Each task's time and the times of every task after it (the cycle does not
        change them, and every search and probe asks for its tails)."""
        return [[self.t[j] for j in _members(self.after[k])] + [self.t[k]] for k in range(self.n)]

    def tails(self, cycle: int) -> list[int]:
        """Each task's tail bound: the stations it and all the tasks after it need (the
        better of their times over the cycle, rounded up, and the half and thirds bounds
        of their times): no line of m stations has a task before station m + 1 - tail."""
        return [
            max(-(-self.tail_time[k] // cycle), half_thirds_bound(times, cycle))
            for k, times in enumerate(self._tail_times)
        ]

    def heads(self, cycle: int) -> list[int]:
        """Each task's head bound: the earliest station it can be at (it and all the tasks
        before it, over the cycle)."""
        return [-(-x // cycle) for x in self.head_time]

    def precedence_bound(self, cycle: int) -> int:
        """The stations that some task's head and tail need together."""
        return max(h + t - 1 for h, t in zip(self.heads(cycle), self.tails(cycle), strict=True))


def _members(mask: int) -> list[int]:
    bits = bin(mask)[:1:-1]  # the binary digits, lowest first
    return [k for k, bit in enumerate(bits) if bit == "1"]


def sum_of(times: Sequence[int], mask: int) -> int:
    """The times of the tasks in ``mask`` (bit k: task k)."""
    return sum(times[k] for k in _members(mask))


def topological_order(preds: list[list[int]]) -> list[int]:
    n = len(preds)
    indegree = [len(p) for p in preds]
    succ: list[list[int]] = [[] for _ in range(n)]
    for i, ps in enumerate(preds):
        for p in ps:
            succ[p].append(i)
    ready = [i for i in range(n) if indegree[i] == 0]
    out = []
    while ready:
        i = ready.pop(0)
        out.append(i)
        for j in succ[i]:
            indegree[j] -= 1
            if indegree[j] == 0:
                ready.append(j)
    return out


def half_thirds_bound(times: Sequence[int], cycle: int) -> int:
    """The better of the half and the thirds bounds on the stations that ``times`` need."""
    half = sum(1 for x in times if 2 * x > cycle)
    halves = sum(1 for x in times if 2 * x == cycle)
    thirds = 0.0
    for x in times:
        if 3 * x > 2 * cycle:
            thirds += 1
        elif 3 * x == 2 * cycle:
            thirds += 2 / 3
        elif 3 * x > cycle:
            thirds += 1 / 2
        elif 3 * x == cycle:
            thirds += 1 / 3
    return max(half + math.ceil(halves / 2), math.ceil(thirds - 1e-9))


def station_bound(times: Sequence[int], cycle: int) -> int:
    """The stations ``times`` need at ``cycle`` whatever the precedence: the best of the
    work, half, thirds and Martello and Toth's bin-packing bounds."""
    if not times:
        return 0
    work = math.ceil(sum(times) / cycle)
    return max(work, half_thirds_bound(times, cycle), martello_toth(times, cycle))


def martello_toth(times: Sequence[int], cycle: int) -> int:
    """Martello and Toth's L2 bin-packing bound: for each threshold k <= C/2, the tasks
    over C - k each need a station of their own, those over C/2 too, and the tasks from k
    to C/2 fill what the latter leave, the rest needing stations of their own."""
    best = 0
    for k in sorted({x for x in times if 2 * x <= cycle} | {0}):
        big = [x for x in times if x > cycle - k]
        mid = [x for x in times if 2 * x > cycle and x <= cycle - k]
        small = sum(x for x in times if k <= x and 2 * x <= cycle)
        room = len(mid) * cycle - sum(mid)
        best = max(best, len(big) + len(mid) + max(0, -(-(small - room) // cycle)))
    return best


def task_weights(x: int, cycle: int) -> tuple[int, int, int]:
    """A task's share of the half and thirds bounds: (over half, exactly half, sixths of
    the thirds bound)."""
    over, half = int(2 * x > cycle), int(2 * x == cycle)
    if 3 * x > 2 * cycle:
        sixths = 6
    elif 3 * x == 2 * cycle:
        sixths = 4
    elif 3 * x > cycle:
        sixths = 3
    elif 3 * x == cycle:
        sixths = 2
    else:
        sixths = 0
    return over, half, sixths


def cycle_bound(durations: Sequence[int], stations: int) -> int:
    """A lower bound on the cycle time of ``stations`` stations: the work over the
    stations, the longest task, and, for k = 1, 2, ..., the k + 1 shortest of the k m + 1
    longest tasks (some station holds k + 1 of them)."""
    times = sorted(durations, reverse=True)
    low = max(times[0], math.ceil(sum(times) / stations))
    k = 1
    while k * stations < len(times):
        top = times[: k * stations + 1]
        low = max(low, sum(top[-(k + 1) :]))
        k += 1
    return low
