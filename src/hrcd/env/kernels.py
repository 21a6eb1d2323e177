"""The grid world's rules as loops over environments, for numba to compile.

The same rules as :class:`~hrcd.env.core.Core`, for any team (the pair is a team of two),
written for ``nopython`` mode on the core's own state array (each environment stepped in
one pass while its row is in cache). They are plain Python functions until
:func:`compile_kernels` hands them to numba; :mod:`hrcd.env.compiled` binds them to a
product's tables. The float sums follow NumPy's order (``_pairwise_sum``), and every
float is computed by the same operations in the same order as the NumPy core's, so that
both backends agree bit for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hrcd.env import kernel_views
from hrcd.env.core import ACTIVE, DONE, DOWN, FAULTY, LEFT, PENDING, RIGHT, STAY
from hrcd.env.kernel_views import (
    F_BUSY,
    F_COL,
    F_FAIL_AT,
    F_JOB,
    F_JOB_FAILS,
    F_LAST_ACTION,
    F_REMAINING,
    F_ROW,
    F_START_T,
    F_STARTED_BY,
    F_STATUS,
    F_T,
    F_TOOL,
    F_WORKER,
    VIEW_KERNELS,
    _global_state,
    _observe,
    _potential,
)

__all__ = ["compile_kernels"]


def _zone_busy(S: Any, T: Any, b: int, k: int) -> bool:
    """Another task of ``k``'s zone is in progress (Core.zone_busy)."""
    z = T.zone[k]
    if z < 0:
        return False
    o_st = T.off[F_STATUS]
    for j in range(T.row_of.shape[0]):  # noqa: SIM110 (numba compiles loops, not any(...))
        if T.zone[j] == z and S[b, o_st + j] == ACTIVE:
            return True
    return False


def _startable(S: Any, T: Any, envs: Any, out: Any) -> None:
    """out (B, A, n) at rows ``envs``: the task is available to that agent right now."""
    o_st = T.off[F_STATUS]
    n = T.row_of.shape[0]
    A = T.is_human.shape[0]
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
            free = not (T.zoned and _zone_busy(S, T, b, k))  # a faulty task waits too
            for a in range(A):
                out[b, a, k] = free and (
                    (ok and T.can_do[a, k]) or (st == FAULTY and T.is_human[a])
                )


def _may_leave(S: Any, T: Any, b: int, me: int, rows: Any) -> bool:
    """Agent ``me`` may move down without stranding work (Core._may_leave), the agents at
    ``rows``: every unfinished task at or above my row is one another agent can and will
    finish — in progress by it, or pending or faulty with it at or above that row and able
    to do it alone; work a robot may fail on keeps a human at or above its row."""
    o_st, o_wk = T.off[F_STATUS], T.off[F_WORKER]
    A = T.is_human.shape[0]
    for k in range(T.row_of.shape[0]):
        if T.row_of[k] > rows[me]:
            continue
        st = S[b, o_st + k]
        if st == DONE:
            continue
        human_left = False
        for o in range(A):
            if o != me and T.is_human[o] and rows[o] <= T.row_of[k]:
                human_left = True
                break
        if st == ACTIVE:
            wk = S[b, o_wk + k]
            risky = wk >= 0 and T.can_fail[wk, k]
            if wk != me and (not risky or human_left):
                continue
            return False
        if st == FAULTY:
            if human_left:
                continue
            return False
        helped = False  # pending
        for o in range(A):
            if o == me or rows[o] > T.row_of[k] or not T.can_do[o, k]:
                continue
            alone = not T.can_fail[o, k] or T.is_human[o]
            if alone or human_left:
                helped = True
                break
        if not helped:
            return False
    return True


def _masks(S: Any, T: Any, envs: Any, startable: Any, out: Any) -> None:
    """out (B, A, 4) at rows ``envs``: the action masks; "stay" is always available."""
    o_st, o_row, o_col, o_busy = T.off[F_STATUS], T.off[F_ROW], T.off[F_COL], T.off[F_BUSY]
    H, W = T.height, T.width
    A = T.is_human.shape[0]
    rows = np.empty(A, dtype=np.int64)
    for b in envs:
        for a in range(A):
            rows[a] = S[b, o_row + a]
        for a in range(A):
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
                    ok = _may_leave(S, T, b, a, rows)
                out[b, a, act] = ok


def _start(S: Any, T: Any, b: int, agent: int, k: int) -> float:
    """Put ``agent`` to work on task ``k`` in env ``b``; return what it costs (Core._start)."""
    off = T.off
    n = T.row_of.shape[0]
    st = S[b, off[F_STATUS] + k]
    s = T.units[k]
    extra = 0.0
    setup = 0
    if T.is_human[agent]:
        if st == FAULTY:
            rem = S[b, off[F_REMAINING] + k]
            share = rem / s
            extra = T.verify_cost[agent, k]
            dur = T.verify[agent, k] + max(1, -(-rem * T.dur[agent, k] // s))
        else:
            share = 1.0
            dur = T.dur[agent, k]
        fails = 0
    else:
        r = T.robot_of[agent]
        f = S[b, off[F_FAIL_AT] + r * n + k]
        fails = 1 if f < s else 0
        fi = min(f, T.max_screws - 1)
        if fails == 1:
            share = T.fail_share[k, fi]
            dur = T.fail_dur[r, k, fi]
            S[b, off[F_REMAINING] + k] = s - f
        else:
            share = 1.0
            dur = T.dur[agent, k]
            S[b, off[F_REMAINING] + k] = 0
        if T.tooled:  # a task that needs another end-effector: change it first
            need = T.task_tool[k]
            if need >= 0 and need != S[b, off[F_TOOL] + agent]:
                setup = T.change_steps[agent]
                extra = T.change_cost[agent]
                S[b, off[F_TOOL] + agent] = need
                dur += setup
    if st == PENDING:
        S[b, off[F_STARTED_BY] + k] = agent
        S[b, off[F_START_T] + k] = S[b, off[F_T]] + setup
    S[b, off[F_STATUS] + k] = ACTIVE
    S[b, off[F_WORKER] + k] = agent
    S[b, off[F_JOB] + agent] = k
    S[b, off[F_BUSY] + agent] = dur
    S[b, off[F_JOB_FAILS] + agent] = fails
    return float(extra + share * T.cost[agent, k])


def _same_block(T: Any, j: int, k: int) -> bool:
    """Two claims clash: the same block, or two blocks of one zone."""
    return j == k or (T.zoned and T.zone[j] >= 0 and T.zone[j] == T.zone[k])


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
    A = T.is_human.shape[0]
    act = np.empty(A, dtype=np.int64)
    new_r = np.empty(A, dtype=np.int64)
    new_c = np.empty(A, dtype=np.int64)
    task = np.empty(A, dtype=np.int64)
    starts = np.empty(A, dtype=np.bool_)
    moved = np.empty(A, dtype=np.bool_)
    clash = np.empty(A, dtype=np.bool_)
    down = np.empty(A, dtype=np.bool_)
    settled = np.empty(A, dtype=np.int64)
    for b in range(S.shape[0]):
        n_invalid = 0
        for a in range(A):
            act[a] = actions[b, a]
            ok = mask[b, a, act[a]]
            invalid[b, a] = not ok
            if not ok:
                n_invalid += 1
                act[a] = STAY
            r, c = S[b, o_row + a], S[b, o_col + a]
            new_r[a] = r + 1 if act[a] == DOWN else r
            new_c[a] = c - 1 if act[a] == LEFT else (c + 1 if act[a] == RIGHT else c)
            task[a] = T.cell_task[new_r[a], new_c[a]]
            moved[a] = act[a] != STAY
            starts[a] = moved[a] and task[a] >= 0 and startable[b, a, max(task[a], 0)]
        # two agents claim one block (or two blocks of one zone): none of them gets it
        for a in range(A):
            clash[a] = False
            if starts[a]:
                for o in range(A):
                    if o != a and starts[o] and _same_block(T, task[a], task[o]):
                        clash[a] = True
                        break
        for a in range(A):
            if clash[a]:
                starts[a] = moved[a] = False
        # several go down at once: settled in agent order, each follower only if that
        # still leaves nobody's work stranded
        for a in range(A):
            down[a] = moved[a] and act[a] == DOWN
            settled[a] = S[b, o_row + a]
        for a in range(A):
            if down[a]:
                follow = False
                for o in range(a):
                    follow = follow or down[o]
                if follow and not _may_leave(S, T, b, a, settled):
                    starts[a] = moved[a] = down[a] = False
            if moved[a]:
                settled[a] = new_r[a]
        for a in range(A):
            if moved[a]:
                S[b, o_row + a] = new_r[a]
                S[b, o_col + a] = new_c[a]
            S[b, off[F_LAST_ACTION] + a] = actions[b, a]
        rw = -T.time_cost
        rw -= T.invalid_penalty * n_invalid
        for a in range(A):
            if starts[a]:
                rw -= _start(S, T, b, a, task[a])
        reward[b] = rw
        # time passes for everyone at work
        for a in range(A):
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
        names: tuple[str, ...] = ("_zone_busy", "_startable", "_may_leave", "_masks", "_start")
        names += ("_same_block", "_step", "_fill")
        # the kernels call each other by their global names: compile callees first and
        # rebind the names (in both modules), so numba resolves calls to compiled functions
        views, g = vars(kernel_views), globals()
        for name in VIEW_KERNELS:
            views[name] = _COMPILED[name] = jit(views[name])
            if name in g:
                g[name] = views[name]
        for name in names:
            g[name] = _COMPILED[name] = jit(g[name])
    return _COMPILED
