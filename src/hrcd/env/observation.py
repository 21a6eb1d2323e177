"""What the agents of the grid world see: each one's 3×3 view, its options, who it is; and
the float global state the mixer reads. Functions of a :class:`~hrcd.env.core.Core`, which
calls them (``core.observe``, ``core.global_state``); the cells' codes are declared here."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from hrcd.env.state import ACTIVE, DONE, FAULTY, PENDING, TASK_STATES
from hrcd.product import ROLES

if TYPE_CHECKING:
    from hrcd.env.core import Core

__all__ = ["CELL_FEATURES", "N_CELL", "VIEW_CELLS", "global_state", "observe", "task_codes"]

# what an observed cell holds (one-hot), plus a separate "other agent here" bit
(
    OUTSIDE,
    FLOOR,
    WAITING,
    BLOCK_PENDING,
    AVAIL_ME,
    AVAIL_OTHER,
    IN_PROGRESS,
    BLOCK_DONE,
    BLOCK_FAULTY,
) = range(9)
N_CELL = 9
CELL_FEATURES = N_CELL + 1
"""Per viewed cell: the one-hot of what it holds, and the other-agent bit."""
VIEW_CELLS = 9
"""The 3×3 cells around the agent, row-major."""

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float32]
ACTIONS = 4  # down, left, right, stay (hrcd.env.core.ACTIONS)


def task_codes(core: Core, startable: BoolArray) -> IntArray:
    """(B, A, n): each task block as each agent sees it."""
    st = core.status[:, None, :]
    pending = st == PENDING
    # a pending task startable by someone has its predecessors done: no need to recount
    if core.n_agents == 2:
        other_can = startable[:, ::-1, :] & pending
    else:
        anyone = startable.sum(axis=1, keepdims=True)
        other_can = (anyone - startable > 0) & pending
    code = np.select(
        [st == DONE, st == ACTIVE, st == FAULTY, startable & pending, other_can],
        [BLOCK_DONE, IN_PROGRESS, BLOCK_FAULTY, AVAIL_ME, AVAIL_OTHER],
        default=BLOCK_PENDING,
    )
    return np.asarray(code)


def observe(core: Core, startable: BoolArray) -> FloatArray:
    """(B, A, obs_size): the 3×3 cells around each agent, one-hot, + other-agent bit,
    busy (then the options: agent id, last action, task view, who the agent is, what it
    can do)."""
    ok = startable
    codes = task_codes(core, ok)
    A = core.n_agents
    flat_pos = (core.row + 1) * core.pad_w + (core.col + 1)  # (B, A) in the padded grid
    cells = flat_pos[..., None] + core.view  # (B, A, 9)
    task = core.pad_task[cells]
    b = np.arange(core.num_envs)[:, None, None]
    a = np.arange(A)[None, :, None]
    code = np.where(task >= 0, codes[b, a, np.maximum(task, 0)], core.pad_base[cells])
    B, size = core.num_envs, core.obs_size
    obs = np.zeros((B, A, size), dtype=np.float32)
    flat = obs.reshape(-1)  # one-hot by index: far cheaper than building eye(9)[code]
    flat[(core._obs_base + code.reshape(B * A, VIEW_CELLS)).ravel()] = 1.0
    if A == 2:
        other = cells == flat_pos[:, ::-1, None]
    else:
        here = cells[:, :, None, :] == flat_pos[:, None, :, None]  # (B, me, other, 9)
        other = (here & core._others[None, :, :, None]).any(axis=2)
    flat[(core._obs_base + N_CELL)[other.reshape(B * A, VIEW_CELLS)]] = 1.0
    at = VIEW_CELLS * CELL_FEATURES
    obs[..., at] = core.busy > 0
    at += 1
    if core.with_agent_id:  # PyMARL's obs_agent_id
        obs[:, np.arange(A), at + np.arange(A)] = 1.0
        at += A
    if core.with_last_action:  # PyMARL's obs_last_action
        b2 = np.arange(B)[:, None]
        obs[b2, np.arange(A)[None, :], at + core.last_action] = 1.0
        at += ACTIONS
    width = VIEW_CELLS * int(core.view_table.shape[2])
    if core.with_task_view:  # each viewed block's features, zero off the blocks
        seen = core.view_table[a, np.maximum(task, 0)] * (task >= 0)[..., None]
        obs[..., at : at + width] = seen.reshape(B, A, -1)
    at += width
    if core.with_team:  # who I am: my kind, and which viewed blocks need a tool change
        obs[..., at] = core.is_human[None, :]
        obs[..., at + 1] = ~core.is_human[None, :]
        at += len(ROLES)
        if core.tooled:
            need = core.task_tool[np.maximum(task, 0)]
            mounted = core.tool[:, :, None]
            robot = ~core.is_human[None, :, None]
            obs[..., at : at + VIEW_CELLS] = (task >= 0) & (need >= 0) & (need != mounted) & robot
        at += VIEW_CELLS
    members = core.member_table.shape[1]
    if members:  # what I am, in place of an id (the capabilities option)
        obs[..., at : at + members] = core.member_table[None]
    return obs


def global_state(core: Core) -> FloatArray:
    """(B, state_size) as :class:`~hrcd.env.state.GlobalLayout` declares it."""
    st, wk, lay, g = core.status, core.worker, core.layout, core.global_layout
    A = core.n_agents
    out = np.zeros((core.num_envs, g.size), dtype=np.float32)
    status = out[:, : g.status_width].reshape(core.num_envs, core.n, len(TASK_STATES))
    active = st == ACTIVE
    by_human = active & core.is_human[np.maximum(wk, 0)]
    ones = (st == PENDING, by_human, active & ~by_human, st == FAULTY)
    for i, on in enumerate((*ones, st == DONE)):  # in TASK_STATES order
        status[..., i] = on
    for name, value, scale in (
        ("row", core.row, lay.height - 1),
        ("col", core.col, lay.width - 1),
        ("busy", core.busy, int(core.dur.max())),
    ):
        at = g.agent_at(name)
        out[:, at : at + A] = value / max(1, scale)
    unfinished = st != DONE
    level = np.where(
        unfinished.any(axis=1),
        np.where(unfinished, core.row_of, lay.height).min(axis=1),
        lay.height,
    )
    out[:, g.env_at("level")] = level / lay.height
    out[:, g.env_at("time")] = core.t / core.max_steps
    return out
