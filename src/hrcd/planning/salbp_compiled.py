"""The compiled one-worker line search (:mod:`hrcd.planning.salbp_kernel`'s kernel) with
the Python search's interface: a line graph's tables in the kernel's task order, the
search's state between calls, and the clock."""

from __future__ import annotations

import heapq
import time

import numpy as np
import numpy.typing as npt

from hrcd.planning.linebounds import LineGraph, task_weights
from hrcd.planning.salbp_kernel import ENDED, GOOD_ENOUGH, beam_kernel, kernel

__all__ = ["CompiledSearch", "priority_order"]

U64 = npt.NDArray[np.uint64]
I64 = npt.NDArray[np.int64]

MEMORY_BYTES = 1 << 28
"""The memory of sets reached (a hash table of their bit sets) takes at most this much;
when full, new sets take the place of old ones."""

CALL_SECONDS = 0.02
"""About how long one call of the kernel runs before the caller looks at the clock."""


def _words(mask: int, nw: int) -> U64:
    return np.array([(mask >> (64 * w)) & (2**64 - 1) for w in range(nw)], dtype=np.uint64)


def _csr(lists: list[list[int]]) -> tuple[I64, I64]:
    ptr = np.zeros(len(lists) + 1, dtype=np.int64)
    ptr[1:] = np.cumsum([len(x) for x in lists])
    idx = np.array([k for x in lists for k in x], dtype=np.int64)
    return ptr, idx


def _enumeration(lead: tuple[int, ...], n: int, nw: int) -> tuple[npt.NDArray[np.generic], ...]:
    """A node's enumeration of loads (``lead``: one per depth of the search, or one)."""
    depth = n + 2
    return (
        np.zeros((*lead, depth, nw), dtype=np.uint64),  # mask
        np.zeros((*lead, depth, nw), dtype=np.uint64),  # candidates
        np.zeros((*lead, depth), dtype=np.int64),  # load
        np.zeros((*lead, depth), dtype=np.int64),  # last position
        np.zeros((*lead, depth, 3), dtype=np.int64),  # bin sums
        np.zeros((*lead, depth), dtype=np.int64),  # cursor
        # depth of the enumeration, entering, which loads: those within the idle time's
        # share (0) or the others (1), the share
        np.zeros((*lead, 4), dtype=np.int64),
        np.zeros((*lead, n + 1), dtype=np.int64),  # later
        np.zeros((*lead, nw), dtype=np.uint64),  # the tasks the load must hold
    )


def priority_order(g: LineGraph) -> list[int]:
    """A topological order that takes, of the tasks ready, the longest first (ties: more
    tasks after it, then the lower index): tasks join a load in this order, so that a
    node's first load is the greedy one."""
    size = [a.bit_count() for a in g.after]
    waiting = [len(p) for p in g.preds]
    ready = [(-g.t[k], -size[k], k) for k in range(g.n) if not waiting[k]]
    heapq.heapify(ready)
    out = []
    while ready:
        k = heapq.heappop(ready)[2]
        out.append(k)
        for j in g.succ[k]:
            waiting[j] -= 1
            if not waiting[j]:
                heapq.heappush(ready, (-g.t[j], -size[j], j))
    return out


class CompiledSearch:
    """The compiled branch and bound for a line of fewer than ``best`` stations, with the
    Python search's interface: :meth:`run`, ``found`` (each station's task mask, in the
    forward graph's numbering, first station first), ``best``, ``nodes`` and
    ``timed_out``; ``stop_at``: stop at the first line of at most this many stations.
    ``graphs``: the instance forwards and backwards; ``back_first``: fill the line from its
    last station."""

    def __init__(
        self,
        graphs: tuple[LineGraph, LineGraph],
        cycle: int,
        best: int,
        deadline: float | None,
        *,
        dominance: bool = True,
        back_first: bool = False,
    ) -> None:
        g, back = graphs
        self.g, self.cycle, self.best, self.deadline = g, cycle, best, deadline
        self.found: list[int] | None = None
        self.nodes = 0
        self.timed_out = False
        self.stop_at = 0
        self.beam_capped = False
        self._dominance, self._back = dominance, back_first
        n, nw = g.n, max(1, (g.n + 63) // 64)
        self._nw = nw
        self._perm = perm = priority_order(g)  # kernel index -> graph index
        new = {old: k for k, old in enumerate(perm)}
        # the backward graph's index -> kernel index
        task_at = {task: k for k, task in enumerate(g.original)}
        from_back = [new[task_at[task]] for task in back.original]
        to_back = {k: b for b, k in enumerate(from_back)}
        preds = [sorted(new[p] for p in g.preds[old]) for old in perm]
        succ = [sorted(new[j] for j in g.succ[old]) for old in perm]
        doms = [[new[i] for i in g.dominators[old]] if dominance else [] for old in perm]
        back_doms = [
            [from_back[i] for i in back.dominators[to_back[k]]] if dominance else []
            for k in range(n)
        ]
        t = np.array([g.t[old] for old in perm], dtype=np.int64)
        predw, succw = np.zeros((n, nw), dtype=np.uint64), np.zeros((n, nw), dtype=np.uint64)
        for k in range(n):
            predw[k] = _words(sum(1 << p for p in preds[k]), nw)
            succw[k] = _words(sum(1 << j for j in succ[k]), nw)
        tails, heads = g.tails(cycle), back.tails(cycle)
        tail = np.array([tails[old] for old in perm], dtype=np.int64)
        head = np.array([heads[to_back[k]] for k in range(n)], dtype=np.int64)
        w3 = np.array([task_weights(x, cycle) for x in t], dtype=np.int64).reshape(n, 3)
        self._g = (
            *(t, predw, *_csr(preds), *_csr(succ), *_csr(doms), w3, tail, cycle),
            *(succw, *_csr(back_doms), head),
        )
        self._w0 = w3.sum(axis=0)
        self._ended = False
        self._budget = 1024
        self._allocate()

    def run(self, until: float | None = None) -> bool:
        """Search until ``until`` (default: the deadline given), going on from where the
        last call stopped; True when it ended (the best found is then proven, or it is a
        line of at most ``stop_at`` stations)."""
        if self._ended:
            return True
        until = self.deadline if until is None else until
        run = kernel()
        st = self._state
        st[1], st[2] = min(int(st[1]), self.best), self.stop_at
        while True:
            began, before = time.monotonic(), int(st[5])
            code = run(self._g, st, *self._arrays, self._budget, self._dominance, self._back)
            self.nodes = int(st[3])
            if st[4] and int(st[1]) < self.best:
                self.best = int(st[1])
                masks = [0] * self.best
                for k, station in enumerate(self._sol):
                    masks[int(station)] |= 1 << self._perm[k]
                self.found = masks
                st[4] = 0
            if code in (ENDED, GOOD_ENOUGH):
                self._ended = True
                return True
            now = time.monotonic()
            if until is not None and now > until:
                self.timed_out = True
                return False
            # about CALL_SECONDS a call
            rate = (int(st[5]) - before) / max(now - began, 1e-6)
            self._budget = int(min(max(rate * CALL_SECONDS, 64), 1 << 24))

    def beam(
        self, width: int, per_node: int, seconds: float, scan: int | None = None
    ) -> list[int] | None:
        """A line of fewer than ``best`` stations found by the kernel's beam search from
        this search's end (each station's task mask, first station first), or None: the
        beam died out, or it ran past about ``seconds`` (``beam_capped`` then True). Each
        node keeps the ``per_node`` fullest of its first ``scan`` loads (default: its first
        ``per_node``)."""
        n, nw = self.g.n, self._nw
        levels = max(1, self.best - 1)
        beam = (
            np.zeros((width, nw), dtype=np.uint64),
            np.zeros(width, dtype=np.int64),
            np.zeros((width, 3), dtype=np.int64),
        )
        beam[1][0], beam[2][0] = self.g.total, self._w0
        wide = width * per_node
        cands = (
            np.zeros((wide, nw), dtype=np.uint64),
            np.zeros(wide, dtype=np.int64),
            np.zeros((wide, 3), dtype=np.int64),
            np.zeros(wide, dtype=np.int64),
            np.zeros((wide, nw), dtype=np.uint64),
            np.zeros(wide, dtype=np.int64),
        )
        hist = (
            np.zeros((levels, width), dtype=np.int64),
            np.zeros((levels, width, nw), dtype=np.uint64),
        )
        spare = _enumeration((), n, nw)
        sol = np.full(n, -1, dtype=np.int64)
        chain = np.zeros(n + 1, dtype=np.int64)
        taken = np.zeros(1, dtype=np.int64)
        steps = max(64, int(seconds * self._budget / CALL_SECONDS))
        began = time.monotonic()
        stations = beam_kernel()(
            self._g,
            self.best,
            per_node,
            max(per_node, scan or 0),
            self._back,
            self._dominance,
            steps,
            *(beam, cands, hist, spare, chain, sol, taken),
        )
        # the kernel's steps a second here: the next call's budget, the exact search's too
        rate = int(taken[0]) / max(time.monotonic() - began, 1e-6)
        self._budget = int(min(max(rate * CALL_SECONDS, 64), 1 << 24))
        self.beam_capped = stations < 0
        if stations <= 0:
            return None
        masks = [0] * int(stations)
        for k, station in enumerate(sol):
            masks[int(station)] |= 1 << self._perm[k]
        return masks

    def _allocate(self) -> None:
        n, nw = self.g.n, self._nw
        depth = n + 2
        done = np.zeros((depth, nw), dtype=np.uint64)
        left = np.zeros(depth, dtype=np.int64)
        bins = np.zeros((depth, 3), dtype=np.int64)
        left[0] = self.g.total
        bins[0] = self._w0
        node = (done, left, bins, np.zeros((depth, nw), dtype=np.uint64))
        enum = _enumeration((depth,), n, nw)
        cap = 1 << max(10, (MEMORY_BYTES // (8 * (nw + 1))).bit_length() - 1)
        mem = (
            np.zeros((cap, nw), dtype=np.uint64),
            np.zeros(cap, dtype=np.int64),
            np.zeros(1, dtype=np.int64),
        )
        self._sol = np.full(n, -1, dtype=np.int64)
        self._arrays = (node, enum, self._sol, mem, np.zeros(n + 1, dtype=np.int64))
        self._state = np.array([-1, self.best, self.stop_at, 0, 0, 0], dtype=np.int64)
