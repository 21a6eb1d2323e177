"""The grid world's rules as loops over environments, for numba to compile.

The same rules as :class:`~hrcd.env.core.Core`, written for ``nopython`` mode on the core's
own state array (each environment stepped in one pass while its row is in cache). They are
plain Python functions until :func:`compile_kernels` hands them to numba;
:mod:`hrcd.env.compiled` binds them to a product's tables. The float sums follow NumPy's
order (:func:`_pairwise_sum`), so that both backends agree bit for bit.
"""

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
    DOWN,
    FAULTY,
    HUMAN,
    IN_PROGRESS,
    LEFT,
    N_ACTIONS,
    N_CELL,
    PENDING,
    RIGHT,
    ROBOT,
    STAY,
    VIEW_CELLS,
)
from hrcd.env.state import AGENT_FEATURES, ENV_FEATURES, FIELDS, TASK_STATES

__all__ = ["compile_kernels"]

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
# the global state's columns (GlobalLayout, two agents): each agent feature's block, then env
G_ROW, G_COL, G_BUSY = (2 * AGENT_FEATURES.index(f) for f in ("row", "col", "busy"))
G_LEVEL, G_TIME = (2 * len(AGENT_FEATURES) + ENV_FEATURES.index(f) for f in ("level", "time"))

assert TASK_STATES == ("pending", "active_human", "active_robot", "faulty", "done")


def _startable(S: Any, T: Any, envs: Any, out: Any) -> None:
    """out (B, 2, n) at rows ``envs``: the task is available to that agent right now."""
    o_st = T.off[F_STATUS]
    n = T.row_of.shape[0]
    for b in envs:
        for k in range(n):
            st = S[b, o_st + k]
            ok = False
            if st == PENDING:
                ok = True
                for j in range(T.pred_ptr[k], T.pred_ptr[k + 1]):
                    if S[b, o_st + T.pred_idx[j]] != DONE:
                        ok = False
                        break
            out[b, HUMAN, k] = (ok and T.can_do[HUMAN, k]) or st == FAULTY
            out[b, ROBOT, k] = ok and T.can_do[ROBOT, k]


def _may_leave(S: Any, T: Any, b: int, me: int, my_row: int, other_row: int) -> bool:
    """The agent may move down from ``my_row`` without stranding work (Core._may_leave)."""
    o_st, o_wk = T.off[F_STATUS], T.off[F_WORKER]
    other = 1 - me
    for k in range(T.row_of.shape[0]):
        if T.row_of[k] > my_row:
            continue
        st = S[b, o_st + k]
        if st == DONE:
            continue
        if st == ACTIVE and S[b, o_wk + k] == other and not T.keep_human[me, k]:
            continue
        alone = (st == PENDING and T.alone_pending[me, k]) or (
            st == FAULTY and T.alone_faulty[me, k]
        )
        if alone and other_row <= T.row_of[k]:
            continue
        return False
    return True


def _masks(S: Any, T: Any, envs: Any, startable: Any, out: Any) -> None:
    """out (B, 2, 4) at rows ``envs``: the action masks; "stay" is always available."""
    o_st, o_row, o_col, o_busy = T.off[F_STATUS], T.off[F_ROW], T.off[F_COL], T.off[F_BUSY]
    H, W = T.height, T.width
    for b in envs:
        for a in range(2):
            r, c = S[b, o_row + a], S[b, o_col + a]
            free = S[b, o_busy + a] == 0
            for act in range(4):
                if act == STAY:
                    out[b, a, act] = True
                    continue
                if not free:
                    out[b, a, act] = False
                    continue
                tr = r + 1 if act == DOWN else r
                tc = c - 1 if act == LEFT else (c + 1 if act == RIGHT else c)
                if tr >= H or tc < 0 or tc >= W:
                    out[b, a, act] = False
                    continue
                task = T.cell_task[tr, tc]
                ok = task < 0 or S[b, o_st + task] == DONE or startable[b, a, task]
                if ok and act == DOWN:
                    ok = _may_leave(S, T, b, a, r, S[b, o_row + 1 - a])
                out[b, a, act] = ok


def _start(S: Any, T: Any, b: int, agent: int, k: int) -> float:
    """Put ``agent`` to work on task ``k`` in env ``b``; return what it costs (Core._start)."""
    off = T.off
    st = S[b, off[F_STATUS] + k]
    s = T.units[k]
    extra = 0.0
    if agent == HUMAN:
        if st == FAULTY:
            rem = S[b, off[F_REMAINING] + k]
            share = rem / s
            extra = T.verify_cost[k]
            dur = T.verify[k] + max(1, -(-rem * T.dur[HUMAN, k] // s))
        else:
            share = 1.0
            dur = T.dur[HUMAN, k]
        fails = 0
    else:
        f = S[b, off[F_FAIL_AT] + k]
        fails = 1 if f < s else 0
        fi = min(f, T.max_screws - 1)
        if fails == 1:
            share = T.fail_share[k, fi]
            dur = T.fail_dur[k, fi]
            S[b, off[F_REMAINING] + k] = s - f
        else:
            share = 1.0
            dur = T.dur[ROBOT, k]
            S[b, off[F_REMAINING] + k] = 0
    if st == PENDING:
        S[b, off[F_STARTED_BY] + k] = agent
        S[b, off[F_START_T] + k] = S[b, off[F_T]]
    S[b, off[F_STATUS] + k] = ACTIVE
    S[b, off[F_WORKER] + k] = agent
    S[b, off[F_JOB] + agent] = k
    S[b, off[F_BUSY] + agent] = dur
    S[b, off[F_JOB_FAILS] + agent] = fails
    return float(extra + share * T.cost[agent, k])


def _step(
    S: Any,
    T: Any,
    actions: Any,
    startable: Any,
    mask: Any,
    reward: Any,
    terminated: Any,
    truncated: Any,
    invalid: Any,
) -> None:
    """Advance every env one time step (Core.step, same order of every float operation)."""
    off = T.off
    o_st, o_row, o_col = off[F_STATUS], off[F_ROW], off[F_COL]
    n = T.row_of.shape[0]
    new_r = np.empty(2, dtype=np.int64)
    new_c = np.empty(2, dtype=np.int64)
    task = np.empty(2, dtype=np.int64)
    starts = np.empty(2, dtype=np.bool_)
    moved = np.empty(2, dtype=np.bool_)
    for b in range(S.shape[0]):
        n_invalid = 0
        for a in range(2):
            act = actions[b, a]
            ok = mask[b, a, act]
            invalid[b, a] = not ok
            if not ok:
                n_invalid += 1
                act = STAY
            r, c = S[b, o_row + a], S[b, o_col + a]
            new_r[a] = r + 1 if act == DOWN else r
            new_c[a] = c - 1 if act == LEFT else (c + 1 if act == RIGHT else c)
            task[a] = T.cell_task[new_r[a], new_c[a]]
            moved[a] = act != STAY
            starts[a] = moved[a] and task[a] >= 0 and startable[b, a, max(task[a], 0)]
        if starts[HUMAN] and starts[ROBOT] and task[HUMAN] == task[ROBOT]:  # a clash
            starts[HUMAN] = starts[ROBOT] = False
            moved[HUMAN] = moved[ROBOT] = False
        if (
            moved[HUMAN]
            and moved[ROBOT]
            and (actions[b, HUMAN] if mask[b, HUMAN, actions[b, HUMAN]] else STAY) == DOWN
            and (actions[b, ROBOT] if mask[b, ROBOT, actions[b, ROBOT]] else STAY) == DOWN
            and not _may_leave(S, T, b, ROBOT, S[b, o_row + ROBOT], new_r[HUMAN])
        ):
            starts[ROBOT] = False
            moved[ROBOT] = False
        for a in range(2):
            if moved[a]:
                S[b, o_row + a] = new_r[a]
                S[b, o_col + a] = new_c[a]
            S[b, off[F_LAST_ACTION] + a] = actions[b, a]
        rw = -T.time_cost
        rw -= T.invalid_penalty * n_invalid
        for a in range(2):
            if starts[a]:
                rw -= _start(S, T, b, a, task[a])
        reward[b] = rw
        # time passes for everyone at work
        for a in range(2):
            k = S[b, off[F_JOB] + a]
            if k >= 0:
                S[b, off[F_BUSY] + a] -= 1
                if S[b, off[F_BUSY] + a] == 0:
                    S[b, o_st + k] = FAULTY if S[b, off[F_JOB_FAILS] + a] == 1 else DONE
                    S[b, off[F_WORKER] + k] = -1
                    S[b, off[F_JOB] + a] = -1
                    S[b, off[F_JOB_FAILS] + a] = 0
            else:
                S[b, off[F_BUSY] + a] = 0
        S[b, off[F_T]] += 1
        all_done = True
        for k in range(n):
            if S[b, o_st + k] != DONE:
                all_done = False
                break
        terminated[b] = all_done
        truncated[b] = (not all_done) and S[b, off[F_T]] >= T.max_steps


def _observe(S: Any, T: Any, envs: Any, startable: Any, out: Any) -> None:
    """out (B, 2, obs_size) at rows ``envs``: the 3×3 view one-hot, other-agent bit, busy,
    options."""
    off = T.off
    o_st, o_row, o_col = off[F_STATUS], off[F_ROW], off[F_COL]
    for b in envs:
        out[b] = 0.0
        pos0 = (S[b, o_row] + 1) * T.pad_w + S[b, o_col] + 1
        pos1 = (S[b, o_row + 1] + 1) * T.pad_w + S[b, o_col + 1] + 1
        for a in range(2):
            me = pos0 if a == 0 else pos1
            them = pos1 if a == 0 else pos0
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
                    elif startable[b, 1 - a, k]:
                        code = AVAIL_OTHER
                    else:
                        code = BLOCK_PENDING
                else:
                    code = T.pad_base[cell]
                out[b, a, v * CELL_FEATURES + code] = 1.0
                if cell == them:
                    out[b, a, v * CELL_FEATURES + N_CELL] = 1.0
            at = VIEW_CELLS * CELL_FEATURES
            out[b, a, at] = 1.0 if S[b, off[F_BUSY] + a] > 0 else 0.0
            at += 1
            if T.agent_id:
                out[b, a, at + a] = 1.0
                at += 2
            if T.last_action:
                out[b, a, at + S[b, off[F_LAST_ACTION] + a]] = 1.0
                at += N_ACTIONS
            F = T.view_table.shape[2]
            for v in range(VIEW_CELLS):
                k = T.pad_task[me + T.view_offsets[v]]
                if k >= 0:
                    for f in range(F):
                        out[b, a, at + v * F + f] = T.view_table[a, k, f]


def _global_state(S: Any, T: Any, envs: Any, out: Any) -> None:
    """out (B, state_size) at rows ``envs``: per-task status one-hot, agents' row/col/busy,
    layer, time."""
    off = T.off
    o_st, o_wk = off[F_STATUS], off[F_WORKER]
    n = T.row_of.shape[0]
    H, W = T.height, T.width
    for b in envs:
        level = H
        for k in range(n):
            st, wk = S[b, o_st + k], S[b, o_wk + k]
            at = N_TASK_STATES * k  # in TASK_STATES order (GlobalLayout)
            out[b, at + 0] = 1.0 if st == PENDING else 0.0
            out[b, at + 1] = 1.0 if st == ACTIVE and wk == HUMAN else 0.0
            out[b, at + 2] = 1.0 if st == ACTIVE and wk == ROBOT else 0.0
            out[b, at + 3] = 1.0 if st == FAULTY else 0.0
            out[b, at + 4] = 1.0 if st == DONE else 0.0
            if st != DONE and T.row_of[k] < level:
                level = T.row_of[k]
        at = N_TASK_STATES * n
        for a in range(2):
            out[b, at + G_ROW + a] = S[b, off[F_ROW] + a] / max(1, H - 1)
            out[b, at + G_COL + a] = S[b, off[F_COL] + a] / max(1, W - 1)
            out[b, at + G_BUSY + a] = S[b, off[F_BUSY] + a] / max(1, T.dur_max)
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
            elif st == FAULTY:
                c = T.verify_cost[k] + T.cost[HUMAN, k] * rem / s
                d = T.verify[k] + max(1, -(-rem * T.dur[HUMAN, k] // s))
            cost[k], left[k] = c, d
            if st in (PENDING, FAULTY):
                not_started += 1
            if st != DONE and T.row_of[k] < frontier:
                frontier = T.row_of[k]
        for a in range(2):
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
            for a in range(2):
                lag += max(0, frontier - S[b, off[F_ROW] + a])
            phi -= lag_weight * T.time_cost * lag
        out[b] = phi


def _fill(
    S: Any,
    T: Any,
    envs: Any,
    lag_weight: float,
    walk_weight: float,
    with_potential: bool,
    startable: Any,
    avail: Any,
    obs: Any,
    state: Any,
    potential: Any,
) -> None:
    """Everything an agent or the trainer sees of ``envs``, in one call (a call into numba
    costs a few microseconds of argument checks: at B = 16 that was most of a step)."""
    _startable(S, T, envs, startable)
    _masks(S, T, envs, startable, avail)
    _observe(S, T, envs, startable, obs)
    _global_state(S, T, envs, state)
    if with_potential:
        _potential(S, T, envs, lag_weight, walk_weight, potential)


_COMPILED: dict[str, Any] = {}


def compile_kernels() -> dict[str, Any]:
    """The kernels compiled by numba (once per process; cached on disk across processes)."""
    if not _COMPILED:
        import numba

        jit = numba.njit(cache=True, nogil=True)
        names: tuple[str, ...] = ("_startable", "_may_leave", "_masks", "_start", "_step")
        names += ("_observe", "_global_state", "_block_sum", "_pairwise_sum", "_potential")
        names += ("_fill",)
        g = globals()
        # the kernels call each other by their global names: compile callees first and
        # rebind the names, so numba resolves the calls to compiled functions
        for name in names:
            g[name] = jit(g[name])
            _COMPILED[name] = g[name]
    return _COMPILED
