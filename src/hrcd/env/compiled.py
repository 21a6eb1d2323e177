"""The grid world's step, masks, observations, state and potential compiled with numba.

The same rules as :class:`~hrcd.env.core.Core`, for any team, written as loops over
environments that numba compiles (``nopython`` mode) and run on the core's own state
array, so one can take over from the other at any step. The NumPy core stays the
reference: the tests step both side by side and require identical observations, states,
masks, rewards, dones and potentials (bit for bit: the float sums follow NumPy's order).
The kernels themselves are :mod:`hrcd.env.kernels`'s and :mod:`hrcd.env.kernel_views`'s.

NumPy's vectorized core makes about ten passes over its arrays per step; here each
environment is stepped in one pass while its row is in cache. ``benchmarks/env.py`` prints
both side by side. numba is the ``fast`` extra: :func:`available` says whether it is there.
"""

from __future__ import annotations

import importlib.util
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from hrcd.env.core import Core
from hrcd.env.kernels import compile_kernels
from hrcd.env.state import FIELDS

__all__ = ["Kernels", "available"]

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


def available() -> bool:
    """Whether numba is installed (``pip install -e '.[fast]'``)."""
    return importlib.util.find_spec("numba") is not None


class Tables(NamedTuple):
    """The static tables of one product, as the kernels read them ([agent, task] where a
    table has an agent axis)."""

    off: npt.NDArray[np.int64]
    is_human: npt.NDArray[np.bool_]
    robot_of: npt.NDArray[np.int64]
    can_do: npt.NDArray[np.bool_]
    can_fail: npt.NDArray[np.bool_]
    cost: npt.NDArray[np.float64]
    dur: npt.NDArray[np.int64]
    units: npt.NDArray[np.int64]
    verify: npt.NDArray[np.int64]
    verify_cost: npt.NDArray[np.float64]
    pred_ptr: npt.NDArray[np.int64]
    pred_idx: npt.NDArray[np.int64]
    row_of: npt.NDArray[np.int64]
    fail_dur: npt.NDArray[np.int64]
    fail_share: npt.NDArray[np.float64]
    task_tool: npt.NDArray[np.int64]
    change_steps: npt.NDArray[np.int64]
    change_cost: npt.NDArray[np.float64]
    zone: npt.NDArray[np.int64]
    cell_task: npt.NDArray[np.int64]
    pad_task: npt.NDArray[np.int64]
    pad_base: npt.NDArray[np.int64]
    view_offsets: npt.NDArray[np.int64]
    min_cost: npt.NDArray[np.float64]
    min_dur: npt.NDArray[np.int64]
    topo: npt.NDArray[np.int64]
    height: int
    width: int
    pad_w: int
    max_steps: int
    max_screws: int
    time_cost: float
    invalid_penalty: float
    obs_size: int
    agent_id: bool
    last_action: bool
    with_team: bool
    tooled: bool
    zoned: bool
    view_table: npt.NDArray[np.float32]
    member_table: npt.NDArray[np.float32]
    dur_max: int
    walk_steps: float


def tables_of(core: Core) -> Tables:
    lay = core.layout
    counts = [len(ix) for ix in core.bound_tables.pred_idx]
    ptr = np.zeros(core.n + 1, dtype=np.int64)
    ptr[1:] = np.cumsum(counts)
    idx = (
        np.concatenate([np.asarray(ix, dtype=np.int64) for ix in core.bound_tables.pred_idx])
        if ptr[-1]
        else np.zeros(1, dtype=np.int64)
    )
    b = np.ascontiguousarray
    # a product without robots still hands the kernels a (1, n, screws) table
    fail_dur = core.fail_dur if len(core.robots) else np.ones((1, core.n, core.max_screws))
    return Tables(
        off=np.array([core.state_layout.offset[f.name] for f in FIELDS], dtype=np.int64),
        is_human=b(core.is_human),
        robot_of=b(core.robot_of, dtype=np.int64),
        can_do=b(core.can_do),
        can_fail=b(core.can_fail_agent),
        cost=b(core.cost, dtype=np.float64),
        dur=b(core.dur),
        units=b(core.units),
        verify=b(core.verify, dtype=np.int64),
        verify_cost=b(core.verify_cost, dtype=np.float64),
        pred_ptr=ptr,
        pred_idx=idx,
        row_of=b(core.row_of),
        fail_dur=b(fail_dur, dtype=np.int64),
        fail_share=b(core.fail_share, dtype=np.float64),
        task_tool=b(core.task_tool, dtype=np.int64),
        change_steps=b(core.change_steps, dtype=np.int64),
        change_cost=b(core.change_cost, dtype=np.float64),
        zone=b(core.task_zone, dtype=np.int64),
        cell_task=b(lay.cell_task),
        pad_task=b(core.pad_task),
        pad_base=b(core.pad_base),
        view_offsets=b(core.view, dtype=np.int64),
        min_cost=b(core.bound_tables.min_cost, dtype=np.float64),
        min_dur=b(core.bound_tables.min_dur, dtype=np.int64),
        topo=b(core.bound_tables.topo, dtype=np.int64),
        height=int(lay.height),
        width=int(lay.width),
        pad_w=int(core.pad_w),
        max_steps=int(core.max_steps),
        max_screws=int(core.max_screws),
        time_cost=float(core.product.time_cost),
        invalid_penalty=float(core.invalid_penalty),
        obs_size=int(core.obs_size),
        agent_id=bool(core.with_agent_id),
        last_action=bool(core.with_last_action),
        with_team=bool(core.with_team),
        tooled=bool(core.tooled),
        zoned=bool(core.zoned),
        view_table=b(core.view_table, dtype=np.float32),
        member_table=b(core.member_table, dtype=np.float32),
        dur_max=int(core.dur.max()),
        walk_steps=float(core.walk_steps),
    )


class Kernels:
    """The compiled rules bound to one core's tables and state array. Each method works on
    the environments ``envs`` (int64 indices) and writes into the given arrays."""

    def __init__(self, core: Core) -> None:
        if not available():
            raise RuntimeError("the compiled env needs numba: pip install -e '.[fast]'")
        self.core = core
        self.tables = tables_of(core)
        self.k = compile_kernels()

    def fill(
        self,
        envs: IntArray,
        lag_weight: float | None,
        walk_weight: float,
        startable: BoolArray,
        avail: BoolArray,
        obs: npt.NDArray[np.float32],
        state: npt.NDArray[np.float32],
        potential: npt.NDArray[np.float64],
    ) -> None:
        """startable, masks, observations, states and (with ``lag_weight``) potentials."""
        self.k["_fill"](
            self.core.S,
            self.tables,
            envs,
            0.0 if lag_weight is None else lag_weight,
            walk_weight,
            lag_weight is not None,
            startable,
            avail,
            obs,
            state,
            potential,
        )

    def step(
        self,
        actions: IntArray,
        startable: BoolArray,
        mask: BoolArray,
        reward: npt.NDArray[np.float64],
        terminated: BoolArray,
        truncated: BoolArray,
        invalid: BoolArray,
    ) -> None:
        """Every environment one time step (writes reward, terminated, truncated, invalid)."""
        self.k["_step"](
            self.core.S,
            self.tables,
            actions,
            startable,
            mask,
            reward,
            terminated,
            truncated,
            invalid,
        )
