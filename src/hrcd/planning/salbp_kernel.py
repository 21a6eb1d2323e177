"""The one-worker line search of :mod:`hrcd.planning.salbp`, compiled with numba.

The same branch and bound with memory — a node is the set of tasks the stations so far
hold, its children the next station's maximal loads; the work, half and thirds bounds,
the tail bound and the idle-time bound cut; a set reached before with no more stations
is cut — written as loops over bit sets (one uint64 word per 64 tasks) for numba's
``nopython`` mode. Three things differ from the Python search:

- A node's loads are made one at a time, as the search needs them, not all at once and
  sorted: on large graphs a station has millions of maximal loads. Tasks join a load in a
  topological order that puts the longest ready task first, so a node's first load is the
  greedy one.
- A task whose tail bound leaves it no station later than the next must be in the next
  load: a partial load that passed over one is dropped at once.
- Jackson's dominance (Scholl and Klein, INFORMS Journal on Computing 9, 1997, after
  Jackson, Management Science 2, 1956): task i potentially dominates task j when i takes
  no less time and every task after j is after i (ties broken by time, then by the number
  of tasks after, then by the lower index); a load holding j is dropped when some
  unassigned i that dominates j could take j's place (i's predecessors assigned without
  j, and i fits in j's time and the station's idle time). Some line as good as any is made
  of undominated loads only: swap j for i, and i's later station takes j, which fits
  there and precedes what it must (everything after j is after i); each swap makes the
  station's load heavier or its tasks higher in that order, so swapping ends.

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

__all__ = ["ENDED", "GOOD_ENOUGH", "available", "kernel"]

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


def _open(
    g: tuple[Any, ...], done: Any, stations: int, best: int, chain: Any, later: Any, lv: Any
) -> bool:
    """Readies a node's enumeration of the next station's loads (False: the tail bound
    cuts the node). ``lv``: the node's enumeration state, (mask, candidates, load, last,
    bin sums, cursor, the tasks the load must hold) per depth of the enumeration. A task
    whose tail bound leaves it no later station than the next must be in the next load."""
    t, predw, pred_ptr, pred_idx = g[0], g[1], g[2], g[3]
    tail, cycle = g[9], g[10]
    imask, icands, iload, ilast, iused, must = lv[0], lv[1], lv[2], lv[3], lv[4], lv[6]
    n, nw = t.shape[0], done.shape[0]
    most_tail = 0
    must[:] = 0
    for k in range(n):
        if not _has(done, k) and stations + tail[k] >= best - 1:
            must[k >> 6] |= np.uint64(1) << np.uint64(k & 63)
    icands[0, :] = 0
    for k in range(n):
        if _has(done, k):
            continue
        ready = True
        for w in range(nw):
            if predw[k, w] & ~done[w]:
                ready = False
                break
        if ready:
            icands[0, k >> 6] |= np.uint64(1) << np.uint64(k & 63)
            most_tail = max(most_tail, tail[k])
    if stations + most_tail >= best:
        return False
    # a task joins this station only with the chain of its unassigned predecessors
    for k in range(n):
        chain[k] = 0
        if not _has(done, k):
            c = 0
            for q in range(pred_ptr[k], pred_ptr[k + 1]):
                c = max(c, chain[pred_idx[q]])
            chain[k] = t[k] + c
    later[n] = 0  # the time of the tasks that may still join, from index k on
    for k in range(n - 1, -1, -1):
        joins = not _has(done, k) and chain[k] <= cycle
        later[k] = later[k + 1] + (t[k] if joins else 0)
    imask[0, :] = 0
    iload[0], ilast[0] = 0, -1
    iused[0, :] = 0
    return True


def _next(
    g: tuple[Any, ...],
    done: Any,
    least: int,
    use_dom: bool,
    later: Any,
    lv: Any,
    at: Any,
    cap: int,
) -> tuple[int, int]:
    """Resumes a node's enumeration until its next maximal load of at least ``least``
    (code 1: at depth ``at[0]``), its end (0) or ``cap`` steps (2); and the steps taken.
    Tasks join in increasing index, so each load comes once; a load is maximal when no
    candidate fits beside it. ``at``: (depth, entering)."""
    t, predw, succ_ptr, succ_idx, w3, cycle = g[0], g[1], g[4], g[5], g[8], g[10]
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
            if iload[d] + later[ilast[d] + 1] < least or _skipped(imask[d], must, ilast[d]):
                d -= 1
                continue
            full = _fits_from(icands[d], t, room, 0, n) == n
            if full and iload[d] >= least and not _skipped(imask[d], must, n - 1):
                icur[d] = n
                if not (use_dom and _dominated(g, done, imask[d], room)):
                    at[0], at[1] = d, 0
                    return 1, steps
                continue
        k = _fits_from(icands[d], t, room, icur[d], n)
        if k >= n:
            d -= 1
            continue
        icur[d] = k + 1
        c = d + 1
        bit = np.uint64(1) << np.uint64(k & 63)
        imask[c, :] = imask[d]
        imask[c, k >> 6] |= bit
        icands[c, :] = icands[d]
        icands[c, k >> 6] &= ~bit
        for q in range(succ_ptr[k], succ_ptr[k + 1]):
            j = succ_idx[q]
            ready = True
            for w in range(nw):
                if predw[j, w] & ~(done[w] | imask[c, w]):
                    ready = False
                    break
            if ready:
                icands[c, j >> 6] |= np.uint64(1) << np.uint64(j & 63)
        iload[c] = iload[d] + t[k]
        ilast[c] = k
        for b in range(3):
            iused[c, b] = iused[d, b] + w3[k, b]
        d = c
        entering = True
    at[0], at[1] = -1, 0
    return 0, steps


def _skipped(mask: Any, must: Any, last: int) -> bool:
    """Whether a task the load must hold, of index ``last`` or less, is not in it."""
    if last < 0:
        return False
    top = last >> 6
    for w in range(top + 1):
        missing = must[w] & ~mask[w]
        if w == top and (last & 63) != 63:
            missing &= (np.uint64(1) << np.uint64((last & 63) + 1)) - np.uint64(1)
        if missing:
            return True
    return False


def _fits_from(cands: Any, t: Any, room: int, k: int, n: int) -> int:
    """The first candidate from index ``k`` on that fits in ``room`` (``n``: none)."""
    while k < n:
        word = cands[k >> 6] >> np.uint64(k & 63)
        if word == 0:
            k = (k | 63) + 1
            continue
        if word & np.uint64(1) and t[k] <= room:
            return k
        k += 1
    return n


def _dominated(g: tuple[Any, ...], done: Any, mask: Any, room: int) -> bool:
    """Whether an unassigned task that dominates one of the load's could take its place."""
    t, predw, dom_ptr, dom_idx = g[0], g[1], g[6], g[7]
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
            if predw[i, jw] & jb:
                continue
            ready = True
            for w in range(nw):
                if predw[i, w] & ~(done[w] | mask[w]):
                    ready = False
                    break
            if ready:
                return True
    return False


def _run(
    g: tuple[Any, ...],
    st: Any,
    node: tuple[Any, Any, Any, Any],
    enum: tuple[Any, ...],
    sol: Any,
    mem: tuple[Any, Any, Any],
    chain: Any,
    budget: int,
    use_dom: bool,
) -> int:
    """Runs up to ``budget`` steps. ``st``: [depth, best, stop_at, nodes, found, steps];
    ``node``: each depth's tasks done, time left, bin sums and chosen load; ``enum``: each
    depth's enumeration state and its position."""
    cycle = g[10]
    done, left, bins, chosen = node
    imask, icands, iload, ilast, iused, icur, at, later, must = enum
    keys, vals, used = mem
    n, nw = sol.shape[0], done.shape[1]
    d, best, stop_at = st[0], st[1], st[2]
    work = 0
    if d < 0:  # the root
        _remember(keys, vals, used, done[0], 0)
        lv0 = (imask[0], icands[0], iload[0], ilast[0], iused[0], icur[0], must[0])
        if not _open(g, done[0], 0, best, chain, later[0], lv0):
            st[0] = -1
            return ENDED
        at[0, 0], at[0, 1], d = 0, 1, 0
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
        got, steps = _next(g, done[d], least, use_dom, later[d], lv, at[d], budget - work)
        work += steps
        if got == 2:
            break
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
                        sol[k] = s
            if best <= stop_at:
                code = GOOD_ENOUGH
                break
            continue
        if not _remember(keys, vals, used, done[c], c):
            continue
        lvc = (imask[c], icands[c], iload[c], ilast[c], iused[c], icur[c], must[c])
        if not _open(g, done[c], c, best, chain, later[c], lvc):
            continue
        at[c, 0], at[c, 1] = 0, 1
        d = c
    st[0], st[1], st[5] = d, best, st[5] + work
    return code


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
            "_skipped",
            "_fits_from",
            "_dominated",
        ):
            g[name] = jit(g[name])
        for name in ("_open", "_next", "_run"):
            g[name] = jit(g[name])
        _COMPILED["run"] = g["_run"]
    return _COMPILED["run"]
