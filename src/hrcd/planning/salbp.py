"""Simple assembly line balancing (one worker per station, a station's time the sum of its
tasks'): the fewest stations for a cycle time (SALBP-1) and the shortest cycle for a
number of stations (SALBP-2), exact.

The search is station-oriented branch and bound with memory, after SALOME (Scholl and
Klein, INFORMS Journal on Computing 9, 1997) and branch, bound and remember (Sewell and
Jacobson, INFORMS Journal on Computing 24, 2012). A node is the set of tasks assigned to
the stations opened so far; its children are the maximal loads of the next station (no
available task fits beside them, which loses no optimum: a task moved to an earlier
station keeps every later station feasible). A node is cut when its stations plus a lower
bound on the rest reach the best line known, or when the same set of tasks was reached
before with no more stations (the memory). The bounds are the classic ones: the work over
the cycle; tasks over half the cycle, each needing its own station; and the thirds bound
(tasks over two thirds, between a third and two thirds, exactly a third, weighted 1, 1/2
and 1/3). The search runs forwards and backwards (on the reversed precedence graph), as
SALOME does: some instances are far easier one way. This module's search is the Python
one, the reference; after its first half second the compiled search of
:mod:`hrcd.planning.salbp_kernel` takes over where numba is installed.

SALBP-2 halves the range of cycle times between its lower bound (the work over the
stations, the longest task, and the two tasks of m + 1 largest that must share a station)
and the best line found, each probe a SALBP-1 search for a line of at most m stations;
a probe that runs out of time is taken up again, where it stopped, in a later round.
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass

from hrcd.planning import salbp_kernel
from hrcd.planning.linebounds import (
    LineGraph,
    SalbpInstance,
    cycle_bound,
    station_bound,
    task_weights,
)
from hrcd.planning.model import SolverError
from hrcd.planning.salbp_compiled import CompiledSearch

__all__ = [
    "Balance",
    "SalbpInstance",
    "min_cycle",
    "min_stations",
]

CHECK_EVERY = 512
"""Nodes between two looks at the clock."""


@dataclass(frozen=True)
class Balance:
    """A line: each station's tasks (indices), and how far it is proven."""

    loads: tuple[tuple[int, ...], ...]
    cycle: int
    """The cycle time it was made for (SALBP-1: the given one; SALBP-2: the optimum found)."""
    proven: bool
    lower: int
    """A proven lower bound on the stations (SALBP-1)."""
    lower_cycle: int
    """A proven lower bound on the cycle time for its number of stations (SALBP-2)."""

    @property
    def stations(self) -> int:
        return len(self.loads)


class _Search:
    """Branch and bound with memory for a line of fewer than ``best`` stations."""

    def __init__(self, g: LineGraph, cycle: int, best: int, deadline: float | None) -> None:
        self.g, self.cycle, self.best = g, cycle, best
        self.w = [task_weights(x, cycle) for x in g.t]
        self.tail = g.tails(cycle)
        self.deadline = deadline
        self.found: list[int] | None = None  # each station's task mask
        self.seen: dict[int, int] = {}
        self.nodes = 0
        self.timed_out = False
        self.stop_at = 0  # stop at the first line of at most this many stations

    def run(self) -> bool:
        """Search; True when it ended (the best found is then proven)."""
        start = tuple(sum(w[j] for w in self.w) for j in range(3))
        try:
            self._node(0, 0, self.g.total, start, [])
        except _StopSearchError:
            return not self.timed_out
        return True

    def _bound(self, left: int, bins: tuple[int, ...]) -> int:
        if left == 0:
            return 0
        over, half, sixths = bins
        return max(-(-left // self.cycle), over + (half + 1) // 2, -(-sixths // 6))

    def _node(
        self, done: int, stations: int, left: int, bins: tuple[int, ...], loads: list[int]
    ) -> None:
        self._tick()
        if left == 0:
            if stations < self.best:
                self.best, self.found = stations, list(loads)
                if stations <= self.stop_at:
                    raise _StopSearchError
            return
        if stations + self._bound(left, bins) >= self.best:
            return
        if self.seen.get(done, 1 << 30) <= stations:
            return
        self.seen[done] = stations
        # a station's load must leave the rest within the stations left under the best
        least = left - (self.best - 2 - stations) * self.cycle
        loads_here = self._loads(done, least)
        if stations + max(self.tail[k] for k in self._avail) >= self.best:
            return
        for mask, load, used in loads_here:
            rest = (bins[0] - used[0], bins[1] - used[1], bins[2] - used[2])
            if stations + 1 + self._bound(left - load, rest) >= self.best:
                continue
            loads.append(mask)
            self._node(done | mask, stations + 1, left - load, rest, loads)
            loads.pop()
            if stations + self._bound(left, bins) >= self.best:
                return

    def _loads(self, done: int, least: int = 0) -> list[tuple[int, int, tuple[int, int, int]]]:
        """The maximal loads of the next station of at least ``least``, fullest first.
        Tasks are taken in increasing (topological) index, so each load comes once; a load
        is kept when no available task fits beside it. The available tasks are carried
        along: a task added releases only its own successors. A partial load is dropped
        when even every later-numbered task left could not bring it to ``least``."""
        g, cycle = self.g, self.cycle
        avail = [k for k in range(g.n) if not done >> k & 1 and not g.pred_mask[k] & ~done]
        self._avail = avail
        # a task can join this station only with the chain of its unassigned predecessors:
        # the longest such chain over the cycle rules it out
        chain = [0] * g.n
        for k in range(g.n):
            if not done >> k & 1:
                chain[k] = g.t[k] + max((chain[p] for p in g.preds[k]), default=0)
        later = [0] * (g.n + 1)  # the time of the tasks that may still join, from index k on
        for k in range(g.n - 1, -1, -1):
            joins = not done >> k & 1 and chain[k] <= cycle
            later[k] = later[k + 1] + (g.t[k] if joins else 0)
        out: list[tuple[int, int, tuple[int, int, int]]] = []
        stack: list[tuple[int, int, int, list[int], tuple[int, int, int]]]
        stack = [(0, 0, -1, avail, (0, 0, 0))]
        w = self.w
        while stack:
            mask, load, last, cands, used = stack.pop()
            self._tick()
            if load + later[last + 1] < least:
                continue
            room = cycle - load
            maximal = True
            for k in cands:
                if g.t[k] > room:
                    continue
                maximal = False
                if k <= last:  # the load with k comes from the branch that took k first
                    continue
                have = done | mask | 1 << k
                released = [j for j in g.succ[k] if not g.pred_mask[j] & ~have]
                rest = [c for c in cands if c != k]
                for j in released:  # kept in increasing index: children in a fixed order
                    bisect.insort(rest, j)
                wk = w[k]
                more = (used[0] + wk[0], used[1] + wk[1], used[2] + wk[2])
                stack.append((mask | 1 << k, load + g.t[k], k, rest, more))
            if maximal and load >= least:
                out.append((mask, load, used))
        out.sort(key=lambda ml: -ml[1])
        return out

    def _tick(self) -> None:
        self.nodes += 1
        late = self.deadline is not None and self.nodes % CHECK_EVERY == 0
        if late and time.monotonic() > self.deadline:  # type: ignore[operator]
            self.timed_out = True
            raise _StopSearchError


class _StopSearchError(Exception):
    """Ends the search: a line good enough, or the time is up."""


def _greedy(g: LineGraph, cycle: int) -> list[int]:
    """Station by station, the available task of longest time that fits (ties: more
    tasks after it, then the lowest index): an upper bound."""
    follow = [0] * g.n
    for k in range(g.n - 1, -1, -1):
        for j in g.preds[k]:
            follow[j] += 1 + follow[k]
    waiting = [len(p) for p in g.preds]
    avail = [k for k in range(g.n) if not waiting[k]]  # in increasing index
    loads = []
    while avail:
        mask, load = 0, 0
        while True:
            pick = max(
                (k for k in avail if load + g.t[k] <= cycle),
                key=lambda k: (g.t[k], follow[k]),
                default=None,
            )
            if pick is None:
                break
            avail.remove(pick)
            mask |= 1 << pick
            load += g.t[pick]
            for j in g.succ[pick]:
                waiting[j] -= 1
                if not waiting[j]:
                    bisect.insort(avail, j)
        loads.append(mask)
    return loads


def _to_loads(g: LineGraph, masks: list[int]) -> tuple[tuple[int, ...], ...]:
    loads = tuple(tuple(sorted(g.original[k] for k in range(g.n) if m >> k & 1)) for m in masks)
    return loads


PYTHON_FIRST = 0.5
"""Seconds the Python search has before the compiled search takes over."""


class _StationsSearch:
    """The search for a line of fewer than ``best`` stations at ``cycle`` (the fewest, or
    the first of at most ``stop_at``), in steps that each call of :meth:`run` goes on
    with: a SALBP-2 probe that ran out of time takes up its work where it left it.

    The Python search first, for at most ``python_first`` seconds where numba is
    installed (most instances end there, and the compiled search's first use compiles
    it); then the compiled one. Some instances are far easier one way than the other: the
    Python search runs forwards with half its time, then backwards; the compiled search
    runs both by turns, in slices that double, and after each slice two beam searches
    from the same end (:data:`SCANS`), twice as wide each turn, look for a line of
    ``stop_at`` stations.
    Without numba each call runs the Python search anew."""

    def __init__(
        self,
        graphs: tuple[LineGraph, LineGraph],
        cycle: int,
        best: int,
        stop_at: int,
        python_first: float = PYTHON_FIRST,
    ) -> None:
        self.graphs, self.cycle, self.best, self.stop_at = graphs, cycle, best, stop_at
        self.found: tuple[tuple[int, ...], ...] | None = None
        self.ended = False
        self._python_first = python_first
        self._until: float | None = None
        self._steps = self._search_steps()

    def run(self, deadline: float | None) -> bool:
        """Search until ``deadline``; True when the search ended (``found`` is then the
        fewest stations, or a line of at most ``stop_at``, or None: there is none)."""
        if self.ended:
            return True
        if not salbp_kernel.available():
            found, self.ended = _python_search(
                self.graphs, self.cycle, self.best, deadline, self.stop_at
            )
            self._take(found)
            return self.ended
        self._until = deadline
        # each step runs until the deadline at most; between steps, a look at the clock
        return all(deadline is None or time.monotonic() < deadline for _ in self._steps)

    def _take(self, found: tuple[tuple[int, ...], ...] | None) -> None:
        if found is not None and len(found) < self.best:
            self.found, self.best = found, len(found)

    def _slice(self, span: float) -> float | None:
        now = time.monotonic()
        return now + span if self._until is None else min(self._until, now + span)

    def _seconds(self, span: float) -> float:
        return span if self._until is None else min(span, self._until - time.monotonic())

    def _search_steps(self) -> Iterator[None]:
        if self._python_first > 0:
            found, self.ended = _python_search(
                self.graphs, self.cycle, self.best, self._slice(self._python_first), self.stop_at
            )
            self._take(found)
            if self.ended:
                return
            yield
        searches = [
            CompiledSearch(self.graphs, self.cycle, self.best, None, back_first=b)
            for b in (False, True)
        ]
        span = FIRST_SLICE
        widths = [FIRST_WIDTH] * len(SCANS)  # each beam's, doubled while it is not capped
        while True:
            capped = [False] * len(SCANS)
            for s in searches:
                s.best, s.stop_at = self.best, self.stop_at
                self.ended = s.run(self._slice(span))
                if s.found is not None and s.best < self.best:
                    self._take(_to_loads(s.g, s.found))
                if self.ended:
                    return
                yield
                for b, (scan, share) in enumerate(SCANS):
                    if widths[b] > MOST_WIDTH:
                        continue
                    masks = s.beam(widths[b], PER_NODE, self._seconds(span * share), scan)
                    capped[b] = capped[b] or s.beam_capped
                    if masks is not None:
                        self._take(_to_loads(s.g, masks))
                        if self.best <= self.stop_at:
                            self.ended = True
                            return
                    yield
            span *= 2
            widths = [w if cap else 2 * w for w, cap in zip(widths, capped, strict=True)]


def _stations_search(
    graphs: tuple[LineGraph, LineGraph],
    cycle: int,
    best: int,
    deadline: float | None,
    stop_at: int,
) -> tuple[tuple[tuple[int, ...], ...] | None, bool]:
    """:class:`_StationsSearch` run once: the line found and whether the search ended."""
    s = _StationsSearch(graphs, cycle, best, stop_at)
    ended = s.run(deadline)
    return s.found, ended


FIRST_SLICE = 0.25
"""Seconds of the compiled search's first turn in each direction (each next turn twice)."""

FIRST_WIDTH, MOST_WIDTH, PER_NODE = 64, 4096, 8
"""The beam search's first width (each next turn twice, up to the most), and the loads
it takes of each node."""

SCANS = ((PER_NODE, 1.0), (512, 0.25))
"""The beams of each turn: the loads of a node each chooses from, and its time as a share
of the turn's slice. The first takes a node's first ``PER_NODE`` loads (made one at a
time, they share most of their tasks); the second the fullest of its first 512 (each
station near Hoffmann's fullest load: on Arcus1 it finds lines at the optimum that the
first does not), with a quarter of the time, for scanning many loads a node costs the
large graphs' beams their width."""


def _python_search(
    graphs: tuple[LineGraph, LineGraph],
    cycle: int,
    best: int,
    deadline: float | None,
    stop_at: int,
) -> tuple[tuple[tuple[int, ...], ...] | None, bool]:
    found = None
    for backwards, g in zip((False, True), graphs, strict=True):
        share = deadline
        if deadline is not None and not backwards:
            share = time.monotonic() + (deadline - time.monotonic()) / 2
        s = _Search(g, cycle, best, share)
        s.stop_at = stop_at
        ended = s.run()
        if s.found is not None:
            masks = s.found[::-1] if backwards else s.found
            found, best = _to_loads(g, masks), s.best
        if ended or (deadline is not None and time.monotonic() > deadline):
            return found, ended
    return found, False


def min_stations(
    inst: SalbpInstance,
    cycle: int,
    most: int,
    deadline: float | None,
    workers: int | None = None,
) -> Balance | None:
    """SALBP-1: the fewest stations at ``cycle`` (at most ``most``). None: no line of at
    most ``most`` stations exists (proven); an error when time ran out before
    one was found (:class:`SolverError`)."""
    if max(inst.durations) > cycle:
        return None
    g = LineGraph(inst, False)
    graphs = (g, LineGraph(inst, True))  # the search's two directions, made once
    lower = max(station_bound(g.t, cycle), g.precedence_bound(cycle))
    if lower > most:
        return None
    heuristic = _to_loads(g, _greedy(g, cycle))
    best = heuristic if len(heuristic) <= most else None
    if best is not None and len(best) == lower:
        return Balance(best, cycle, True, lower, cycle)
    # the fewest stations first: each target refuted raises the bound, and a tight target
    # lets the search drop every load that leaves too much idle time
    ceiling = len(best) if best is not None else most + 1
    share = _share(deadline)
    ended = False
    target = lower
    while target < ceiling:
        found, ended = _stations_search(graphs, cycle, target + 1, share, target)
        if found is not None:
            best, ended = found, True  # every smaller target was refuted
            break
        if not ended:
            break
        lower = target = target + 1
    ended = ended and (best is None or len(best) <= lower)
    # the rest of the time: CP-SAT, one station fewer each time, until it says there is none
    while not ended and (best is None or len(best) > lower):
        if deadline is not None and time.monotonic() >= deadline:
            break
        target = len(best) - 1 if best is not None else most
        status, loads, _, _ = _cpsat(inst, target, cycle, cycle, cycle, deadline, workers)
        if status == "INFEASIBLE":
            ended = True
        elif loads is not None:
            best = loads
        else:
            break
    if best is None:
        if ended:
            return None
        raise SolverError(f"no line of at most {most} stations found in the time given")
    proven = ended or len(best) == lower
    return Balance(best, cycle, proven, len(best) if proven else lower, cycle)


def _share(deadline: float | None) -> float | None:
    """The branch and bound's deadline: :data:`SEARCH_SHARE` of the time left."""
    if deadline is None:
        return None
    return time.monotonic() + SEARCH_SHARE * max(0.0, deadline - time.monotonic())


SEARCH_SHARE = 0.75
"""Of an instance's time, what the branch and bound gets before CP-SAT takes over."""


def _windows(g: LineGraph, stations: int, cycle: int) -> list[tuple[int, int]] | None:
    """Each task's first and last station (from 0) in a line of ``stations`` stations at
    ``cycle``, from its head and tail times; None where a task has none."""
    out = []
    for k in range(g.n):
        first = -(-g.head_time[k] // cycle) - 1
        last = stations - -(-g.tail_time[k] // cycle)
        if first > last:
            return None
        out.append((first, last))
    return out


CPSAT_MOST = 2500
"""The most station-assignment booleans of a SALBP-2 line for which CP-SAT gets the last
quarter of the time; a larger model leaves all of it to the search. On the published set's
graphs the models are up to about 1,850 booleans (Barthold, Wee-mag, Arcus2 and smaller)
or from about 3,100 (Barthol2, Scholl); on the second kind CP-SAT's quarter of a minute
proved nothing and gave no shorter line than the search's alone, and the search needs
that time (docs/results.md)."""


def _assignment_size(g: LineGraph, stations: int, cycle: int) -> int:
    """The booleans of :func:`_cpsat`'s model of ``stations`` stations at ``cycle``."""
    windows = _windows(g, stations, cycle)
    return 0 if windows is None else sum(last - first + 1 for first, last in windows)


def _cpsat(
    inst: SalbpInstance,
    stations: int,
    cycle: int | None,
    ceiling: int,
    floor: int,
    deadline: float | None,
    workers: int | None,
) -> tuple[str, tuple[tuple[int, ...], ...] | None, int, int]:
    """A line of ``stations`` stations as a CP-SAT model: at the given ``cycle`` (is there
    one?), or, with ``cycle`` None, the least cycle in ``floor`` .. ``ceiling`` (ceiling:
    a cycle known to have a line). Each task may only go to the stations its head and tail
    bounds leave it (at ``ceiling``'s cycle, which holds for every shorter one).
    Returns (CP-SAT's status name, the line found, its cycle, the best lower bound on the
    cycle)."""
    from ortools.sat.python import cp_model

    from hrcd.planning.cpsat import cp_solver

    g = LineGraph(inst, False)
    widest = cycle if cycle is not None else ceiling
    n, m = g.n, stations
    windows = _windows(g, m, widest)
    if windows is None:
        return "INFEASIBLE", None, widest, widest + 1
    model = cp_model.CpModel()
    c = model.new_int_var(floor, widest, "cycle") if cycle is None else cycle
    x: dict[tuple[int, int], cp_model.IntVar] = {}
    at = []
    for k, (first, last) in enumerate(windows):
        for s in range(first, last + 1):
            x[k, s] = model.new_bool_var(f"x{k}_{s}")
        model.add_exactly_one(x[k, s] for s in range(first, last + 1))
        at.append(sum(s * x[k, s] for s in range(first, last + 1)))
    for k in range(n):
        for j in g.preds[k]:
            model.add(at[j] <= at[k])
    at_station: list[list[tuple[int, cp_model.IntVar]]] = [[] for _ in range(m)]
    for (k, s), var in x.items():
        at_station[s].append((g.t[k], var))
    for s in range(m):
        model.add(sum(t * var for t, var in at_station[s]) <= c)
    if cycle is None:
        model.minimize(c)
    left = None if deadline is None else max(0.01, deadline - time.monotonic())
    solver = cp_solver(left, workers, 0)
    status = solver.solve(model)
    name = solver.status_name(status)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        low = floor if cycle is None or status != cp_model.INFEASIBLE else widest + 1
        return name, None, widest, low
    masks = [0] * m
    for (k, s), var in x.items():
        if solver.boolean_value(var):
            masks[s] |= 1 << k
    loads = _to_loads(g, [mask for mask in masks if mask])
    found = max(sum(inst.durations[i] for i in load) for load in loads)
    low = (
        found
        if status == cp_model.OPTIMAL
        else max(floor, math.ceil(solver.best_objective_bound - 1e-9))
    )
    return name, loads, found, low


def min_cycle(
    inst: SalbpInstance, stations: int, deadline: float | None, workers: int | None = None
) -> Balance:
    """SALBP-2: the shortest cycle time of a line of at most ``stations`` stations (with a
    time limit, the best found and a proven lower bound on the cycle).

    A line at cycle c is also one at any longer cycle, so the search halves the range
    between the lower bound and the best line found: a line found lowers the best, a
    cycle refuted (the branch and bound ended without a line) raises the bound; a probe
    that runs out of its share of time is kept, and the round goes on nearer the best.
    When a round reaches the best with the range still open, the next starts again from
    the bound, each probe going on with the kept probe nearest its cycle. What is left
    of the range after the branch and bound's share of the time goes to CP-SAT, unless
    its model would be larger than :data:`CPSAT_MOST`."""
    n = len(inst.durations)
    stations = min(stations, n)
    g = LineGraph(inst, False)
    graphs = (g, LineGraph(inst, True))  # the search's two directions, made once

    def refuted(c: int) -> bool:
        return max(station_bound(g.t, c), g.precedence_bound(c)) > stations

    # an upper bound: the greedy line's shortest cycle of at most ``stations`` stations
    low = cycle_bound(inst.durations, stations)
    a, b = low, sum(inst.durations)
    while a < b:
        mid = (a + b) // 2
        if len(_greedy(g, mid)) <= stations:
            b = mid
        else:
            a = mid + 1
    best_cycle, best = a, _to_loads(g, _greedy(g, a))
    while low < best_cycle and refuted(low):
        low += 1
    cpsat = _assignment_size(g, stations, best_cycle) <= CPSAT_MOST
    share = _share(deadline) if cpsat else deadline
    probe_low = low
    # the probes that ran out of time, by cycle: a later round goes on with them
    probes: dict[int, _StationsSearch] = {}
    # once a probe outlasts the Python search's first half second, the instance is one
    # the compiled search is for, and the next probes go to it at once
    python_first = PYTHON_FIRST
    while low < best_cycle:
        now = time.monotonic()
        if share is not None and now > share:
            break
        if probe_low >= best_cycle:  # a round ended with cycles neither found nor refuted
            probe_low = low
        mid = (probe_low + best_cycle) // 2
        if refuted(mid):
            low = probe_low = mid + 1
            continue
        # of the cycles this round may probe, one that ran out of time before, nearest mid
        mid = min((c for c in probes if c >= probe_low), key=lambda c: abs(c - mid), default=mid)
        probe = None if share is None else min(share, now + max(0.5, (share - now) / 4))
        s = probes.pop(mid, None) or _StationsSearch(
            graphs, mid, stations + 1, stations, python_first
        )
        ended = s.run(probe)
        if time.monotonic() - now > python_first:
            python_first = 0.0
        if s.found is not None:
            best = s.found
            best_cycle = max(sum(inst.durations[i] for i in load) for load in best)
        elif ended:
            low = probe_low = max(low, mid + 1)
        else:
            probes[mid] = s
            probe_low = mid + 1  # not refuted in time: try nearer the best
        probes = {c: p for c, p in probes.items() if low <= c < best_cycle}
    if low >= best_cycle:
        return Balance(best, best_cycle, True, stations, best_cycle)
    if not cpsat:
        return Balance(best, best_cycle, False, stations, low)
    status, loads, found_cycle, bound = _cpsat(
        inst, stations, None, best_cycle - 1, low, deadline, workers
    )
    if status == "INFEASIBLE":  # nothing shorter than the best found
        return Balance(best, best_cycle, True, stations, best_cycle)
    if loads is not None:
        best, best_cycle = loads, found_cycle
    proven = status == "OPTIMAL"
    return Balance(best, best_cycle, proven, stations, best_cycle if proven else max(low, bound))
