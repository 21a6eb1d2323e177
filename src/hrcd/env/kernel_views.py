"""What the compiled grid world shows: each agent's observation, the global state and the
shaping potential, as loops over environments for numba (the rules' kernels, which call
these, are :mod:`hrcd.env.kernels`'s). Bit for bit the NumPy core's: the same operations in
the same order, and the potential's cost sum in NumPy's own pairwise order
(:func:`_pairwise_sum`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from hrcd.env.core import (
    ACTIVE,
    AVAIL_ME,
    AVAIL_OTHER,
    BLOCK_DONE,
    BLOCK_FAULTY,
    BLOCK_PENDING,
    CELL_FEATURES,
    DONE,
    FAULTY,
    IN_PROGRESS,
    N_ACTIONS,
    N_CELL,
    PENDING,
    VIEW_CELLS,
)
from hrcd.env.state import AGENT_FEATURES, ENV_FEATURES, FIELDS, TASK_STATES

__all__ = ["VIEW_KERNELS"]

# field positions in the offsets array handed to the kernels
(
    F_STATUS,
    F_WORKER,
    F_FAIL_AT,
    F_REMAINING,
    F_ROW,
    F_COL,
    F_BUSY,
    F_JOB,
    F_JOB_FAILS,
    F_TOOL,
    F_LAST_ACTION,
    F_STARTED_BY,
    F_START_T,
    F_T,
) = range(len(FIELDS))
assert [f.name for f in FIELDS][F_T] == "t" and [f.name for f in FIELDS][F_ROW] == "row"
N_TASK_STATES = len(TASK_STATES)
# the global state's columns (GlobalLayout): each agent feature's block of A columns, then env
G_ROW, G_COL, G_BUSY = (AGENT_FEATURES.index(f) for f in ("row", "col", "busy"))
G_LEVEL, G_TIME = (ENV_FEATURES.index(f) for f in ("level", "time"))
N_AGENT_FEATURES = len(AGENT_FEATURES)

assert TASK_STATES == ("pending", "active_human", "active_robot", "faulty", "done")


def _observe(S: Any, T: Any, envs: Any, startable: Any, out: Any) -> None:
    """out (B, A, obs_size) at rows ``envs``: the 3×3 view one-hot, other-agent bit, busy,
    options, who the agent is."""
    off = T.off
    o_st, o_row, o_col = off[F_STATUS], off[F_ROW], off[F_COL]
    A = T.is_human.shape[0]
    pos = np.empty(A, dtype=np.int64)
    for b in envs:
        out[b] = 0.0
        for a in range(A):
            pos[a] = (S[b, o_row + a] + 1) * T.pad_w + S[b, o_col + a] + 1
        for a in range(A):
            me = pos[a]
            for v in range(VIEW_CELLS):
                cell = me + T.view_offsets[v]
                k = T.pad_task[cell]
                if k >= 0:
                    st = S[b, o_st + k]
                    if st == DONE:
                        code = BLOCK_DONE
                    elif st == ACTIVE:
                        code = IN_PROGRESS
                    elif st == FAULTY:
                        code = BLOCK_FAULTY
                    elif startable[b, a, k]:
                        code = AVAIL_ME
                    else:
                        code = BLOCK_PENDING
                        for o in range(A):
                            if o != a and startable[b, o, k]:
                                code = AVAIL_OTHER
                                break
                else:
                    code = T.pad_base[cell]
                out[b, a, v * CELL_FEATURES + code] = 1.0
                for o in range(A):
                    if o != a and cell == pos[o]:
                        out[b, a, v * CELL_FEATURES + N_CELL] = 1.0
                        break
            at = VIEW_CELLS * CELL_FEATURES
            out[b, a, at] = 1.0 if S[b, off[F_BUSY] + a] > 0 else 0.0
            at += 1
            if T.agent_id:
                out[b, a, at + a] = 1.0
                at += A
            if T.last_action:
                out[b, a, at + S[b, off[F_LAST_ACTION] + a]] = 1.0
                at += N_ACTIONS
            width = T.view_table.shape[2]
            for v in range(VIEW_CELLS):
                k = T.pad_task[me + T.view_offsets[v]]
                if k >= 0:
                    for f in range(width):
                        out[b, a, at + v * width + f] = T.view_table[a, k, f]
            at += VIEW_CELLS * width
            if T.with_team:  # my kind, and which viewed blocks need a tool change
                out[b, a, at] = 1.0 if T.is_human[a] else 0.0
                out[b, a, at + 1] = 0.0 if T.is_human[a] else 1.0
                at += 2
                if T.tooled and not T.is_human[a]:
                    mounted = S[b, off[F_TOOL] + a]
                    for v in range(VIEW_CELLS):
                        k = T.pad_task[me + T.view_offsets[v]]
                        if k >= 0 and T.task_tool[k] >= 0 and T.task_tool[k] != mounted:
                            out[b, a, at + v] = 1.0
                at += VIEW_CELLS
            for f in range(T.member_table.shape[1]):  # what I am (capabilities)
                out[b, a, at + f] = T.member_table[a, f]


def _global_state(S: Any, T: Any, envs: Any, out: Any) -> None:
    """out (B, state_size) at rows ``envs``: per-task status one-hot, agents' row/col/busy,
    layer, time (GlobalLayout)."""
    off = T.off
    o_st, o_wk = off[F_STATUS], off[F_WORKER]
    n = T.row_of.shape[0]
    A = T.is_human.shape[0]
    H, W = T.height, T.width
    for b in envs:
        level = H
        for k in range(n):
            st, wk = S[b, o_st + k], S[b, o_wk + k]
            human = T.is_human[max(wk, 0)]
            at = N_TASK_STATES * k  # in TASK_STATES order
            out[b, at + 0] = 1.0 if st == PENDING else 0.0
            out[b, at + 1] = 1.0 if st == ACTIVE and human else 0.0
            out[b, at + 2] = 1.0 if st == ACTIVE and not human else 0.0
            out[b, at + 3] = 1.0 if st == FAULTY else 0.0
            out[b, at + 4] = 1.0 if st == DONE else 0.0
            if st != DONE and T.row_of[k] < level:
                level = T.row_of[k]
        at = N_TASK_STATES * n
        for a in range(A):
            out[b, at + G_ROW * A + a] = S[b, off[F_ROW] + a] / max(1, H - 1)
            out[b, at + G_COL * A + a] = S[b, off[F_COL] + a] / max(1, W - 1)
            out[b, at + G_BUSY * A + a] = S[b, off[F_BUSY] + a] / max(1, T.dur_max)
        at += N_AGENT_FEATURES * A
        out[b, at + G_LEVEL] = level / H
        out[b, at + G_TIME] = S[b, off[F_T]] / T.max_steps


def _block_sum(x: Any, lo: int, n: int) -> float:
    """x[lo:lo + n].sum() for n <= 128, in NumPy's order (8 accumulators)."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += x[i]
        return float(res)
    r0, r1, r2, r3 = x[lo], x[lo + 1], x[lo + 2], x[lo + 3]
    r4, r5, r6, r7 = x[lo + 4], x[lo + 5], x[lo + 6], x[lo + 7]
    i = 8
    while i < n - (n % 8):
        j = lo + i
        r0 += x[j]
        r1 += x[j + 1]
        r2 += x[j + 2]
        r3 += x[j + 3]
        r4 += x[j + 4]
        r5 += x[j + 5]
        r6 += x[j + 6]
        r7 += x[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += x[lo + i]
        i += 1
    return float(res)


def _pairwise_sum(x: Any, n: int) -> float:
    """x[:n].sum() in NumPy's own order, so that the compiled potential equals the NumPy
    core's to the last bit: blocks of up to 128 with 8 accumulators, longer runs split in
    halves (NumPy recurses; this walks the same tree with explicit stacks, since numba's
    on-disk cache cannot hold recursive functions)."""
    if n <= 128:
        return _block_sum(x, 0, n)
    los = np.empty(64, dtype=np.int64)
    ns = np.empty(64, dtype=np.int64)
    phase = np.zeros(64, dtype=np.int64)
    values = np.empty(64, dtype=np.float64)
    sp, vp = 0, 0
    los[0], ns[0] = 0, n
    while sp >= 0:
        lo, m = los[sp], ns[sp]
        if m <= 128:
            values[vp] = _block_sum(x, lo, m)
            vp += 1
            sp -= 1
            continue
        half = m // 2
        half -= half % 8
        if phase[sp] == 0:
            phase[sp] = 1
            sp += 1
            los[sp], ns[sp], phase[sp] = lo, half, 0
        elif phase[sp] == 1:
            phase[sp] = 2
            sp += 1
            los[sp], ns[sp], phase[sp] = lo + half, m - half, 0
        else:
            vp -= 1
            values[vp - 1] = values[vp - 1] + values[vp]
            sp -= 1
    return float(values[0])


def _potential(S: Any, T: Any, envs: Any, lag_weight: float, walk_weight: float, out: Any) -> None:
    """out (B,) at rows ``envs``: Core.potential(lag_weight, walk_weight) (−cost_to_go minus
    the walk and lag terms, in that order, as the NumPy core subtracts them)."""
    off = T.off
    o_st, o_rem = off[F_STATUS], off[F_REMAINING]
    n = T.row_of.shape[0]
    A = T.is_human.shape[0]
    cost = np.empty(n, dtype=np.float64)
    left = np.empty(n, dtype=np.int64)
    finish = np.empty(n, dtype=np.int64)
    for b in envs:
        frontier = T.height
        not_started = 0
        for k in range(n):
            st = S[b, o_st + k]
            s = T.units[k]
            rem = S[b, o_rem + k]
            c, d = 0.0, 0
            if st == PENDING:
                c, d = T.min_cost[k], T.min_dur[k]
            elif st == FAULTY:  # the cheapest and the quickest human's takeover
                first = True
                for h in range(A):
                    if not T.is_human[h]:
                        continue
                    ch = T.verify_cost[h, k] + T.cost[h, k] * rem / s
                    dh = T.verify[h, k] + max(1, -(-rem * T.dur[h, k] // s))
                    if first or ch < c:
                        c = ch
                    if first or dh < d:
                        d = dh
                    first = False
            cost[k], left[k] = c, d
            if st in (PENDING, FAULTY):
                not_started += 1
            if st != DONE and T.row_of[k] < frontier:
                frontier = T.row_of[k]
        for a in range(A):
            k = S[b, off[F_JOB] + a]
            if k >= 0:
                left[k] = S[b, off[F_BUSY] + a]
        longest = 0
        for i in range(n):
            k = T.topo[i]
            start = 0
            for j in range(T.pred_ptr[k], T.pred_ptr[k + 1]):
                start = max(start, finish[T.pred_idx[j]])
            finish[k] = start + left[k]
            longest = max(longest, finish[k])
        phi = -(_pairwise_sum(cost, n) + T.time_cost * longest)
        if walk_weight:
            phi -= walk_weight * T.time_cost * T.walk_steps * not_started
        if lag_weight:
            lag = 0
            for a in range(A):
                lag += max(0, frontier - S[b, off[F_ROW] + a])
            phi -= lag_weight * T.time_cost * lag
        out[b] = phi


VIEW_KERNELS = ("_block_sum", "_pairwise_sum", "_potential", "_observe", "_global_state")
"""This module's kernels, callees first (the order they are compiled in)."""
