"""The one-worker line search of :mod:`hrcd.planning.salbp`, compiled with numba.

The same branch and bound with memory — a node is the set of tasks the stations so far
hold, its children the next station's maximal loads; the work, half and thirds bounds,
the head and tail bounds and the idle-time bound cut; a set reached before with no more
stations is cut — written as loops over bit sets (one uint64 word per 64 tasks) for
numba's ``nopython`` mode, from either end of the line: a search that fills the last
station first is the same loops over the tasks' order reversed, successors for
predecessors. Four things differ from the Python search:

- A node's loads are made one at a time, as the search needs them, not all at once and
  sorted: on large graphs a station has millions of maximal loads. Tasks join a load in a
  topological order that puts the longest ready task first (from the last station: that
  order backwards), so a node's first load is the greedy one. The loads that leave the
  station no more than its share of the node's idle time come first, then the others.
- A task that its head and tail bounds leave no other station must be in the next load:
  a partial load that passed over one is dropped at once.
- Jackson's dominance (Scholl and Klein, INFORMS Journal on Computing 9, 1997, after
  Jackson, Management Science 2, 1956): task i potentially dominates task j when i takes
  no less time and every task after j is after i (ties broken by time, then by the number
  of tasks after, then by the lower index); a load holding j is dropped when some
  unassigned i that dominates j could take j's place (i's predecessors assigned without
  j, and i fits in j's time and the station's idle time). Some line as good as any is made
  of undominated loads only: swap j for i, and i's later station takes j, which fits
  there and precedes what it must (everything after j is after i); each swap makes the
  station's load heavier or its tasks higher in that order, so swapping ends. From the
  last station, the same rule holds with the order reversed.
- Beside the exact search, a beam search (:func:`_beam`) looks for a line with the
  bound's stations: on instances with little idle time the depth-first search can spend
  its time under one early station's load, where the beam keeps many partial lines of
  the same length and the least time left.

The memory is a hash table of bit sets of fixed size; when full, new sets take the place
of old ones (forgetting a set costs pruning, never a line). The kernel runs a given number
of steps and returns, keeping its whole state in arrays
(:class:`hrcd.planning.salbp_compiled.CompiledSearch` holds them), so that the caller
reads the clock between two calls: numba's compiled code cannot.
"""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np

__all__ = [
    "ENDED",
    "GOOD_ENOUGH",
    "available",
    "beam_kernel",
    "kernel",
]

PROBES = 16
"""The slots of the memory a set may take, from its hash on."""

ENDED, BUDGET, GOOD_ENOUGH = 0, 1, 2


def available() -> bool:
    """Whether numba is installed (the ``fast`` extra)."""
    return importlib.util.find_spec("numba") is not None


def _bound(left: int, b0: int, b1: int, b2: int, cycle: int) -> int:
    if left == 0:
        return 0
    return max((left + cycle - 1) // cycle, b0 + (b1 + 1) // 2, (b2 + 5) // 6)


def _hash(words: Any, mask: Any) -> Any:
    h = np.uint64(0x9E3779B97F4A7C15)
    for w in range(words.shape[0]):
        h = (h ^ words[w]) * np.uint64(0xBF58476D1CE4E5B9)
        h = h ^ (h >> np.uint64(31))
    return np.int64(h & np.uint64(mask))


def _remember(keys: Any, vals: Any, used: Any, words: Any, stations: int) -> bool:
    """False when ``words`` was reached before with no more stations; else records it.
    A set is looked for in the :data:`PROBES` slots from its hash; when all are taken by
    other sets, one of them (chosen by the hash) gives way: forgetting a set only costs
    pruning, never a line."""
    cap = np.int64(keys.shape[0])
    home = _hash(words, cap - 1)
    for p in range(PROBES):
        slot = (home + p) & (cap - 1)
        if vals[slot] == 0:
            keys[slot, :] = words
            vals[slot] = stations + 1
            used[0] += 1
            return True
        same = True
        for w in range(words.shape[0]):
            if keys[slot, w] != words[w]:
                same = False
                break
        if same:
            if vals[slot] - 1 <= stations:
                return False
            vals[slot] = stations + 1
            return True
    slot = (home + (home >> 20) % PROBES) & (cap - 1)
    keys[slot, :] = words
    vals[slot] = stations + 1
    return True


def _has(words: Any, k: int) -> bool:
    return bool((words[k >> 6] >> np.uint64(k & 63)) & np.uint64(1) != 0)


def _set(words: Any, k: int) -> None:
    words[k >> 6] |= np.uint64(1) << np.uint64(k & 63)


def _task(p: int, n: int, back: bool) -> int:
    """The task at position ``p`` of a load's order (a last station's: backwards)."""
    return n - 1 - p if back else p


def _open(
    g: tuple[Any, ...],
    done: Any,
    stations: int,
    best: int,
    back: bool,
    chain: Any,
    later: Any,
    lv: Any,
) -> bool:
    """Readies a node's enumeration of the next station's loads, the first station left
    (``back`` False) or the last; False: the head and tail bounds leave some task no
    station. ``stations``: those made so far (at that end). ``lv``: the node's
    enumeration state, (mask, candidates, load, last position, bin sums, cursor, the tasks
    the load must hold) per depth of the enumeration."""
    t, cycle, tail, head = g[0], g[10], g[9], g[14]
    ready_w = g[11] if back else g[1]
    before_ptr, before_idx = (g[4], g[5]) if back else (g[2], g[3])
    imask, icands, iload, ilast, iused, must = lv[0], lv[1], lv[2], lv[3], lv[4], lv[6]
    n, nw = t.shape[0], done.shape[0]
    m = best - 1  # the stations of the line looked for
    firsts, lasts = (0, stations) if back else (stations, 0)
    must[:] = 0
    icands[0, :] = 0
    for k in range(n):
        if _has(done, k):
            continue
        earliest = max(firsts + 1, head[k])
        latest = min(m - lasts, m + 1 - tail[k])
        if earliest > latest:
            return False
        if (earliest >= m - lasts) if back else (latest <= firsts + 1):
            _set(must, k)
        ready = True
        for w in range(nw):
            if ready_w[k, w] & ~done[w]:
                ready = False
                break
        if ready:
            _set(icands[0], k)
    # a task joins this station only with the chain of its unassigned predecessors (of a
    # last station: successors)
    for p in range(n):
        k = _task(p, n, back)
        chain[k] = 0
        if not _has(done, k):
            c = 0
            for q in range(before_ptr[k], before_ptr[k + 1]):
                c = max(c, chain[before_idx[q]])
            chain[k] = t[k] + c
    later[n] = 0  # the time of the tasks that may still join, from position p on
    for p in range(n - 1, -1, -1):
        k = _task(p, n, back)
        joins = not _has(done, k) and chain[k] <= cycle
        later[p] = later[p + 1] + (t[k] if joins else 0)
    imask[0, :] = 0
    iload[0], ilast[0] = 0, -1
    iused[0, :] = 0
    return True


def _next(
    g: tuple[Any, ...],
    done: Any,
    least: int,
    most: int,
    use_dom: bool,
    back: bool,
    later: Any,
    lv: Any,
    at: Any,
    cap: int,
) -> tuple[int, int]:
    """Resumes a node's enumeration until its next maximal load of ``least`` .. ``most``
    (code 1: at depth ``at[0]``), its end (0) or ``cap`` steps (2); and the steps taken.
    Tasks join in increasing position, so each load comes once; a load is maximal when no
    candidate fits beside it. ``at``: (depth, entering)."""
    t, w3, cycle = g[0], g[8], g[10]
    ready_w = g[11] if back else g[1]
    after_ptr, after_idx = (g[2], g[3]) if back else (g[4], g[5])
    imask, icands, iload, ilast, iused, icur = lv[0], lv[1], lv[2], lv[3], lv[4], lv[5]
    must = lv[6]
    n, nw = t.shape[0], done.shape[0]
    d, entering = at[0], at[1] == 1
    steps = 0
    while d >= 0:
        if steps >= cap:
            at[0], at[1] = d, 1 if entering else 0
            return 2, steps
        steps += 1
        room = cycle - iload[d]
        if entering:
            entering = False
            icur[d] = ilast[d] + 1
            if (
                iload[d] > most
                or iload[d] + later[ilast[d] + 1] < least
                or _skipped(imask[d], must, ilast[d], n, back)
            ):
                d -= 1
                continue
            full = _fits_from(icands[d], t, room, 0, n, back) == n
            if full and iload[d] >= least and not _skipped(imask[d], must, n - 1, n, back):
                icur[d] = n
                if not (use_dom and _dominated(g, done, imask[d], room, back)):
                    at[0], at[1] = d, 0
                    return 1, steps
                continue
        p = _fits_from(icands[d], t, room, icur[d], n, back)
        if p >= n:
            d -= 1
            continue
        icur[d] = p + 1
        k = _task(p, n, back)
        c = d + 1
        bit = np.uint64(1) << np.uint64(k & 63)
        imask[c, :] = imask[d]
        imask[c, k >> 6] |= bit
        icands[c, :] = icands[d]
        icands[c, k >> 6] &= ~bit
        for q in range(after_ptr[k], after_ptr[k + 1]):
            j = after_idx[q]
            ready = True
            for w in range(nw):
                if ready_w[j, w] & ~(done[w] | imask[c, w]):
                    ready = False
                    break
            if ready:
                _set(icands[c], j)
        iload[c] = iload[d] + t[k]
        ilast[c] = p
        for b in range(3):
            iused[c, b] = iused[d, b] + w3[k, b]
        d = c
        entering = True
    at[0], at[1] = -1, 0
    return 0, steps


def _skipped(mask: Any, must: Any, last: int, n: int, back: bool) -> bool:
    """Whether a task the load must hold, at position ``last`` or before, is not in it."""
    if last < 0:
        return False
    lo, hi = (n - 1 - last, n - 1) if back else (0, last)
    for w in range(lo >> 6, (hi >> 6) + 1):
        missing = must[w] & ~mask[w]
        if w == hi >> 6 and (hi & 63) != 63:
            missing &= (np.uint64(1) << np.uint64((hi & 63) + 1)) - np.uint64(1)
        if w == lo >> 6 and (lo & 63) != 0:
            missing &= ~((np.uint64(1) << np.uint64(lo & 63)) - np.uint64(1))
        if missing:
            return True
    return False


def _fits_from(cands: Any, t: Any, room: int, p: int, n: int, back: bool) -> int:
    """The first candidate's position from ``p`` on that fits in ``room`` (``n``: none)."""
    while p < n:
        k = _task(p, n, back)
        word = cands[k >> 6]
        if back:
            rest = word << np.uint64(63 - (k & 63))  # task k and the lower ones of its word
            if rest == 0:
                p += (k & 63) + 1
                continue
        elif word >> np.uint64(k & 63) == 0:
            p = (p | 63) + 1
            continue
        if (word >> np.uint64(k & 63)) & np.uint64(1) and t[k] <= room:
            return p
        p += 1
    return n


def _dominated(g: tuple[Any, ...], done: Any, mask: Any, room: int, back: bool) -> bool:
    """Whether an unassigned task that dominates one of the load's could take its place."""
    t = g[0]
    ready_w = g[11] if back else g[1]
    dom_ptr, dom_idx = (g[12], g[13]) if back else (g[6], g[7])
    n, nw = t.shape[0], done.shape[0]
    for j in range(n):
        if not _has(mask, j):
            continue
        jw, jb = j >> 6, np.uint64(1) << np.uint64(j & 63)
        for q in range(dom_ptr[j], dom_ptr[j + 1]):
            i = dom_idx[q]
            if t[i] - t[j] > room:
                break  # the list is by increasing time
            if _has(done, i) or _has(mask, i):
                continue
            if ready_w[i, jw] & jb:
                continue
            ready = True
            for w in range(nw):
                if ready_w[i, w] & ~(done[w] | mask[w]):
                    ready = False
                    break
            if ready:
                return True
    return False


def _start(
    g: tuple[Any, ...],
    d: int,
    best: int,
    back: bool,
    node: tuple[Any, ...],
    enum: tuple[Any, ...],
    chain: Any,
) -> bool:
    """Opens the node at depth ``d`` and readies its loads (False: the bounds cut it)."""
    done, left = node[0], node[1]
    imask, icands, iload, ilast, iused, icur, at, later, must = enum
    lv = (imask[d], icands[d], iload[d], ilast[d], iused[d], icur[d], must[d])
    if not _open(g, done[d], d, best, back, chain, later[d], lv):
        return False
    at[d, 0], at[d, 1], at[d, 2], at[d, 3] = 0, 1, 0, _share(g[10], best - 1 - d, left[d])
    return True


def _share(cycle: int, stations: int, left: int) -> int:
    """The least load that leaves a station no more than its share of the idle time left
    (over ``stations`` stations): such loads come first, for on instances with little
    idle time the lines are among them."""
    return cycle - (stations * cycle - left) // max(stations, 1)


def _run(
    g: tuple[Any, ...],
    st: Any,
    node: tuple[Any, ...],
    enum: tuple[Any, ...],
    sol: Any,
    mem: tuple[Any, Any, Any],
    chain: Any,
    budget: int,
    use_dom: bool,
    back: bool,
) -> int:
    """Runs up to ``budget`` steps, filling the line from its first station (``back``
    False) or its last. ``st``: [depth, best, stop_at, nodes, found, steps]; ``node``:
    each depth's tasks done, time left, bin sums and chosen load; ``enum``: each depth's
    enumeration state and its position."""
    cycle = g[10]
    done, left, bins, chosen = node
    imask, icands, iload, ilast, iused, icur, at, later, must = enum
    keys, vals, used = mem
    n, nw = sol.shape[0], done.shape[1]
    d, best, stop_at = st[0], st[1], st[2]
    work = 0
    if d < 0:  # the root
        _remember(keys, vals, used, done[0], 0)
        if not _start(g, 0, best, back, node, enum, chain):
            st[0] = -1
            return ENDED
        d = 0
    code = BUDGET
    while work < budget:
        if d + _bound(left[d], bins[d, 0], bins[d, 1], bins[d, 2], cycle) >= best:
            d -= 1
            if d < 0:
                code = ENDED
                break
            continue
        lv = (imask[d], icands[d], iload[d], ilast[d], iused[d], icur[d], must[d])
        least = left[d] - (best - 2 - d) * cycle
        if at[d, 2] == 0:  # the loads that leave no more than their share of idle time
            lo, hi = max(least, at[d, 3]), cycle
        else:  # then the others
            lo, hi = least, at[d, 3] - 1
        got, steps = _next(g, done[d], lo, hi, use_dom, back, later[d], lv, at[d], budget - work)
        work += steps
        if got == 2:
            break
        if got == 0 and at[d, 2] == 0 and at[d, 3] > least:
            at[d, 0], at[d, 1], at[d, 2] = 0, 1, 1
            continue
        if got == 0:
            d -= 1
            if d < 0:
                code = ENDED
                break
            continue
        e = at[d, 0]
        nl = left[d] - iload[d, e]
        b0 = bins[d, 0] - iused[d, e, 0]
        b1 = bins[d, 1] - iused[d, e, 1]
        b2 = bins[d, 2] - iused[d, e, 2]
        if d + 1 + _bound(nl, b0, b1, b2, cycle) >= best:
            continue
        st[3] += 1
        c = d + 1
        chosen[d, :] = imask[d, e]
        for w in range(nw):
            done[c, w] = done[d, w] | imask[d, e, w]
        left[c] = nl
        bins[c, 0], bins[c, 1], bins[c, 2] = b0, b1, b2
        if nl == 0:
            best = c
            st[4] = 1
            for k in range(n):
                sol[k] = -1
                for s in range(c):
                    if _has(chosen[s], k):
                        sol[k] = c - 1 - s if back else s
            if best <= stop_at:
                code = GOOD_ENOUGH
                break
            continue
        if not _remember(keys, vals, used, done[c], c):
            continue
        if not _start(g, c, best, back, node, enum, chain):
            continue
        d = c
    st[0], st[1], st[5] = d, best, st[5] + work
    return code


def _beam(
    g: tuple[Any, ...],
    best: int,
    per_node: int,
    scan: int,
    back: bool,
    use_dom: bool,
    cap: int,
    beam: tuple[Any, ...],
    cands: tuple[Any, ...],
    hist: tuple[Any, Any],
    spare: tuple[Any, ...],
    chain: Any,
    sol: Any,
    spent: Any,
) -> int:
    """A beam search for a line of fewer than ``best`` stations: station by station from
    one end, of each node's first ``scan`` loads (those within the node's share of idle
    time first) the ``per_node`` fullest, of all children the ones with the least time
    left kept (as many as the beam holds; ties by the hash of the set, which spreads the
    beam). A node's loads made one at a time share most of their tasks, the fullest of
    many do not: with ``scan`` large the beam of width one is Hoffmann's heuristic (each
    station the fullest load; Hoffmann, Management Science 9, 1963). Returns the line's
    stations (each task's station in ``sol``), 0 when the beam died out, -1 past ``cap``
    steps (the steps taken: in ``spent[0]``). It proves nothing: where the line it finds
    has the lower bound's stations, the bound proves it."""
    cycle = g[10]
    done, left, bins = beam
    c_done, c_left, c_bins, c_parent, c_load, c_key = cands
    h_parent, h_load = hist
    lv, at, later = (*spare[:6], spare[8]), spare[6], spare[7]
    n, nw, width = sol.shape[0], done.shape[1], done.shape[0]
    m = best - 1
    count, steps = 1, 0
    for d in range(m):
        nc = 0
        for i in range(count):
            if not _open(g, done[i], d, best, back, chain, later, lv):
                continue
            least = left[i] - (best - 2 - d) * cycle
            share = _share(cycle, m - d, left[i])
            made, seen, base = 0, 0, nc
            for phase in range(2):
                lo, hi = (max(least, share), cycle) if phase == 0 else (least, share - 1)
                at[0], at[1] = 0, 1
                while lo <= hi and seen < scan:
                    got, taken = _next(
                        g, done[i], lo, hi, use_dom, back, later, lv, at, cap - steps
                    )
                    steps += taken
                    spent[0] = steps
                    if got == 2:
                        return -1
                    if got == 0:
                        break
                    e = at[0]
                    nl = left[i] - lv[2][e]
                    u = lv[4][e]
                    b0, b1, b2 = bins[i, 0] - u[0], bins[i, 1] - u[1], bins[i, 2] - u[2]
                    if d + 1 + _bound(nl, b0, b1, b2, cycle) >= best:
                        continue
                    seen += 1
                    slot = base + made
                    if made == per_node:  # full: the new load replaces the emptiest kept
                        slot = base
                        for q in range(base + 1, base + made):
                            if c_left[q] > c_left[slot]:
                                slot = q
                        if nl >= c_left[slot]:
                            continue
                    for w in range(nw):
                        c_done[slot, w] = done[i, w] | lv[0][e, w]
                        c_load[slot, w] = lv[0][e, w]
                    c_left[slot], c_parent[slot] = nl, i
                    c_bins[slot, 0], c_bins[slot, 1], c_bins[slot, 2] = b0, b1, b2
                    if nl == 0:  # a line of d + 1 stations: read it back up the beam
                        stations = d + 1
                        load, parent = c_load[slot], i
                        for level in range(d, -1, -1):
                            at_station = stations - 1 - level if back else level
                            for k in range(n):
                                if _has(load, k):
                                    sol[k] = at_station
                            if level > 0:
                                load = h_load[level - 1, parent]
                                parent = h_parent[level - 1, parent]
                        return stations
                    bnd = min(_bound(nl, b0, b1, b2, cycle), 255)
                    c_key[slot] = (((nl << 8) | bnd) << 24) | _hash(
                        c_done[slot], np.int64(0xFFFFFF)
                    )
                    if made < per_node:
                        made += 1
            nc += made
        if nc == 0:
            return 0
        order = np.argsort(c_key[:nc])
        count, last = 0, -1
        for q in range(nc):
            j = order[q]
            if count == width:
                break
            if count > 0 and c_key[j] == c_key[last]:
                same = True
                for w in range(nw):
                    if c_done[j, w] != c_done[last, w]:
                        same = False
                        break
                if same:
                    continue
            done[count, :] = c_done[j]
            left[count] = c_left[j]
            bins[count, :] = c_bins[j]
            h_parent[d, count] = c_parent[j]
            h_load[d, count, :] = c_load[j]
            count += 1
            last = j
    return 0


_COMPILED: dict[str, Any] = {}


def kernel() -> Any:
    """``_run`` compiled (once per process; cached on disk across processes)."""
    if not _COMPILED:
        import numba

        jit = numba.njit(cache=True, nogil=True)
        g = globals()
        # callees first, so that numba resolves each call to a compiled function
        for name in (
            "_bound",
            "_hash",
            "_remember",
            "_has",
            "_set",
            "_task",
            "_skipped",
            "_fits_from",
            "_dominated",
            "_open",
            "_next",
            "_share",
            "_start",
            "_run",
            "_beam",
        ):
            g[name] = jit(g[name])
        _COMPILED["run"], _COMPILED["beam"] = g["_run"], g["_beam"]
    return _COMPILED["run"]


def beam_kernel() -> Any:
    """``_beam`` compiled."""
    kernel()
    return _COMPILED["beam"]
