"""The rules of the HRC grid world, for B environments at once: the reference the compiled
kernels (:mod:`hrcd.env.compiled`) are tested against bit for bit.

The single PettingZoo env is this core with B = 1, the vectorized env is it with B > 1 plus
auto-reset, and the env-optimum search steps it too, so the three cannot drift apart. What
the agents see is :mod:`hrcd.env.observation`'s, the bounds on what is left
:mod:`hrcd.env.bounds`'s; the core calls both.

All mutable state of environment ``b`` lives in one integer row ``S[b]``, laid out by
:mod:`hrcd.env.state`; the named arrays below are column views into it, and
:meth:`Core.snapshot` / :meth:`Core.restore` copy whole rows for the searches.

Time: step ``t`` goes from time t to t + 1. An agent that walks onto an available task block
at step t starts the task at t and is busy until t + duration; it is free again at step
t + duration, and so are the tasks that needed this one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.env import bounds, observation
from hrcd.env.bounds import BoundTables
from hrcd.env.features import member_features, view_features
from hrcd.env.layout import Layout
from hrcd.env.observation import (
    AVAIL_ME,
    AVAIL_OTHER,
    BLOCK_DONE,
    BLOCK_FAULTY,
    BLOCK_PENDING,
    CELL_FEATURES,
    FLOOR,
    IN_PROGRESS,
    N_CELL,
    OUTSIDE,
    VIEW_CELLS,
    WAITING,
)
from hrcd.env.options import DEFAULT_OPTIONS, EnvOptions
from hrcd.env.state import ACTIVE, DONE, FAULTY, PENDING, GlobalLayout, StateLayout
from hrcd.product import ROLES, Product, refuse_line

# the cells' codes (hrcd.env.observation) and the task states (hrcd.env.state) are named
# here too: the core is where the env's users and the compiled kernels look for them
__all__ = [
    "ACTIONS",
    "ACTIVE",
    "AVAIL_ME",
    "AVAIL_OTHER",
    "BLOCK_DONE",
    "BLOCK_FAULTY",
    "BLOCK_PENDING",
    "CELL_FEATURES",
    "DONE",
    "DOWN",
    "FAULTY",
    "FLOOR",
    "HUMAN",
    "IN_PROGRESS",
    "LEFT",
    "N_ACTIONS",
    "N_CELL",
    "OUTSIDE",
    "PENDING",
    "RIGHT",
    "ROBOT",
    "STAY",
    "VIEW_CELLS",
    "WAITING",
    "Core",
    "StepOut",
]

ACTIONS = ("down", "left", "right", "stay")
N_ACTIONS = len(ACTIONS)
DOWN, LEFT, RIGHT, STAY = range(4)
HUMAN, ROBOT = 0, 1


IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float32]


@dataclass
class StepOut:
    reward: npt.NDArray[np.float64]
    terminated: BoolArray
    truncated: BoolArray
    invalid: BoolArray
    """(B, A): the agent's action was not available (treated as stay, penalised)."""


class Core:
    """Batched dynamics, observations, state and masks of the HRC grid world."""

    def __init__(self, product: Product, num_envs: int, options: EnvOptions = DEFAULT_OPTIONS):
        refuse_line(product, "the grid world")
        self.product, self.options = product, options
        deterministic, max_steps = options.deterministic, options.max_steps
        capabilities = options.capabilities
        self.with_agent_id, self.with_last_action = options.agent_id, options.last_action
        self.with_task_view = options.task_view
        self.layout = lay = Layout.of(product)
        self.num_envs = B = num_envs
        self.n = n = len(product.tasks)
        self.deterministic = deterministic
        self.invalid_penalty = options.invalid_penalty
        tasks = product.tasks

        # the team: agent a is product.team[a]; the pair is (human, robot), so HUMAN and
        # ROBOT index it as they always did
        team = product.team
        self.agent_ids = tuple(a.id for a in team)
        self.n_agents = A = len(team)
        self.is_human = np.array([a.kind == "human" for a in team])
        self.humans = np.nonzero(self.is_human)[0]
        self.robots = np.nonzero(~self.is_human)[0]
        self.robot_of = np.full(A, -1, dtype=np.int64)  # robot a's index among the robots
        self.robot_of[self.robots] = np.arange(len(self.robots))
        # the agents see who they are (the pair: no, unless asked for the capabilities)
        self.with_team = capabilities or not product.is_pair

        # static task tables, indexed [agent, task]
        specs = [[product.spec_of(t, a) for t in tasks] for a in team]
        self.can_do = np.array([[s is not None for s in row] for row in specs])
        self.cost = np.array([[(s.cost if s else 0.0) for s in row] for row in specs])
        self.dur = np.array([[(s.duration if s else 1) for s in row] for row in specs], np.int64)
        self.screws = np.array([t.screws for t in tasks], dtype=np.int64)
        # what a robot attempt can fail on: each screw, or a task without screws as a whole
        self.units = np.array([t.units for t in tasks], dtype=np.int64)
        # a faulty task's verification by a human (steps, cost) before completing it
        self.verify = np.array([[(s.verify if s else 0) for s in row] for row in specs], np.int64)
        self.verify_cost = np.array([[(s.verify_cost if s else 0.0) for s in row] for row in specs])
        # [robot, task]: each robot's chance to fail one unit, and whether it can
        self.fail_prob = np.array(
            [[(s.fail_prob if s else 0.0) for s in specs[a]] for a in self.robots]
        ).reshape(len(self.robots), n)
        self.can_fail = (self.fail_prob > 0) & (not deterministic)
        self.can_fail_agent = np.zeros((A, n), dtype=bool)
        self.can_fail_agent[self.robots] = self.can_fail
        self.pred = np.zeros((n, n), dtype=np.float32)  # pred[j, i] = 1: j precedes i
        for i, ps in enumerate(product.predecessors):
            self.pred[list(ps), i] = 1.0
        self.n_pred = self.pred.sum(axis=0)
        self.row_of, self.col_of = lay.task_row, lay.task_col
        self.max_screws = int(self.units.max())
        # each robot's duration and cost share when it fails on unit f (0-based), per task
        screw = np.arange(self.max_screws)[None, None, :]
        per = self.units[None, :, None]
        robot_dur = self.dur[self.robots][:, :, None]
        self.fail_dur = np.maximum(1, -(-(screw + 1) * robot_dur // per))
        self.fail_share = (screw[0] + 1) / per[0]
        self._can_fail_screw = (screw < per) & self.can_fail[:, :, None]
        # end-effectors: the product's tools, each task's, what each agent carries and mounts
        self.tools = tuple(sorted({x for a in team for x in a.tools}))
        self.tooled = bool(self.tools)
        tool_index = {x: i for i, x in enumerate(self.tools)}
        self.task_tool = np.array(
            [tool_index[t.tool] if t.tool else -1 for t in tasks], dtype=np.int64
        )
        self.start_tool = np.array(
            [tool_index[a.start_tool] if a.start_tool else -1 for a in team], dtype=np.int64
        )
        self.change_steps = np.array([a.tool_change for a in team], dtype=np.int64)
        self.change_cost = np.array([a.tool_change_cost for a in team])
        zones = sorted({t.zone for t in tasks if t.zone})
        self.zoned = bool(zones)
        self.task_zone = np.array([zones.index(t.zone) if t.zone else -1 for t in tasks])
        zone = self.task_zone
        self._same_zone = (zone[:, None] == zone[None, :]) & (zone[:, None] >= 0)
        worst = self.dur.max(axis=0) + np.where(
            self.can_fail.any(axis=0),
            (self.dur + self.verify)[self.humans].max(axis=0, initial=0),
            0,
        )
        if self.tooled:
            worst = worst + np.where(self.task_tool >= 0, self.change_steps.max(), 0)
        self.max_steps = max_steps or int(2 * (worst.sum() + lay.height * lay.width))

        # observation geometry: the grid padded by one "outside" cell on each side
        H, W = lay.height, lay.width
        self.pad_w = W + 2
        pad_task = np.full((H + 2, W + 2), -1, dtype=np.int64)
        pad_task[1:-1, 1:-1] = lay.cell_task
        pad_base = np.full((H + 2, W + 2), OUTSIDE, dtype=np.int64)
        pad_base[1:-1, 1:-1] = FLOOR
        pad_base[1:-1, -2] = WAITING
        self.pad_task, self.pad_base = pad_task.ravel(), pad_base.ravel()
        self.view = np.array([dr * self.pad_w + dc for dr in (-1, 0, 1) for dc in (-1, 0, 1)])

        # the state: one int row per env (hrcd.env.state); the named arrays are views into it
        self.state_layout = StateLayout(n, A, len(self.robots), self.tooled)
        self.S = np.zeros((B, self.state_layout.row_width), dtype=np.int64)
        v = self.state_layout.views(self.S)
        self.status, self.worker = v["status"], v["worker"]
        self.fail_at = v["fail_at"].reshape(B, len(self.robots), n)
        self.remaining = v["remaining"]
        self.row, self.col, self.busy = v["row"], v["col"], v["busy"]
        self.job, self.job_fails, self.tool = v["job"], v["job_fails"], v["tool"]
        self.last_action, self.t = v["last_action"], v["t"][:, 0]
        self.started_by, self.start_t = v["started_by"], v["start_t"]
        self.last_worker = np.full((B, n), -1)  # who started each task's latest job; no state
        self.key_width = self.state_layout.key_width

        # per task, what each agent sees of it besides its status (view_features); kept even
        # without task_view, empty, so the compiled kernels take one type
        self.view_table = (
            view_features(product) if options.task_view else np.zeros((A, n, 0), np.float32)
        )
        self.team_size = (len(ROLES) + VIEW_CELLS) * self.with_team
        # what each member is (member_features), with ``capabilities``: in place of an id
        self.member_table = (
            member_features(product) if capabilities else np.zeros((A, 0), dtype=np.float32)
        )
        self.obs_size = (
            VIEW_CELLS * CELL_FEATURES
            + 1
            + A * self.with_agent_id
            + len(ACTIONS) * self.with_last_action
            + VIEW_CELLS * int(self.view_table.shape[2])
            + self.team_size
            + int(self.member_table.shape[1])
        )
        # offsets of each agent's 9 viewed cells in a flat (B, A, obs_size) buffer
        cells = np.arange(VIEW_CELLS) * CELL_FEATURES
        self._obs_base = (np.arange(B * A) * self.obs_size)[:, None] + cells
        self.bound_tables = BoundTables.of(self.can_do, self.cost, self.dur, self.row_of, self.pred)
        self._others = ~np.eye(A, dtype=bool)  # [me, other]
        self.global_layout = GlobalLayout(n, A)
        self.state_size = self.global_layout.size

    # ----------------------------------------------------------------------------- reset
    def reset(self, envs: IntArray, rngs: list[np.random.Generator]) -> None:
        """Start new episodes in ``envs``, drawing robot failures from each env's generator."""
        self.S[envs] = 0
        self.worker[envs] = -1
        self.job[envs] = -1
        self.last_action[envs] = STAY  # "no previous action" reads as stay
        self.started_by[envs] = -1
        if self.tooled:
            self.tool[envs] = self.start_tool
        lay = self.layout
        self.row[envs] = lay.start_row
        self.col[envs] = lay.start_col
        if self.can_fail.any():
            # the first unit (0-based) each robot would fail on; units = never. Each env
            # draws from its own generator, one number per unit that every robot compares
            # with its own probability; the comparisons run on all envs at once.
            u = np.stack([rng.random((self.n, self.max_screws)) for rng in rngs])
            fails = (u[:, None] < self.fail_prob[None, :, :, None]) & self._can_fail_screw[None]
            self.fail_at[envs] = np.where(fails.any(axis=3), fails.argmax(axis=3), self.units)
        else:
            self.fail_at[envs] = self.units

    def snapshot(self, b: int) -> IntArray:
        """A copy of environment ``b``'s whole state row."""
        return np.array(self.S[b])

    def restore(self, envs: IntArray | slice, rows: IntArray) -> None:
        """Set the state of ``envs`` to ``rows`` (one row, or one per env) from :meth:`snapshot`."""
        self.S[envs] = rows

    def key(self, b: int) -> bytes:
        """What decides environment ``b``'s future (its dynamics fields), as a hashable key."""
        return self.S[b, : self.key_width].tobytes()

    # ---------------------------------------------------------------------- derived views
    def preds_done(self) -> BoolArray:
        done = (self.status == DONE).astype(np.float32)
        return np.asarray(done @ self.pred >= self.n_pred)

    def zone_busy(self) -> BoolArray:
        """(B, n): another task of the task's zone is in progress."""
        active = (self.status == ACTIVE).astype(np.float32)
        return np.asarray(active @ self._same_zone.astype(np.float32) > 0)

    def startable(self, preds_done: BoolArray | None = None) -> BoolArray:
        """(B, A, n): the task is available to that agent right now."""
        pd = self.preds_done() if preds_done is None else preds_done
        pending = (self.status == PENDING) & pd
        out = pending[:, None, :] & self.can_do[None, :, :]
        out[:, self.humans] |= (self.status == FAULTY)[:, None, :]
        if self.zoned:
            out &= ~self.zone_busy()[:, None, :]
        return np.asarray(out)

    def _may_leave(self, row: IntArray | None = None) -> BoolArray:
        """(B, A): the agent may move down without leaving work nobody can finish.

        Every unfinished task in the agent's row or above must be one another agent can and
        will finish: in progress by it, or pending/faulty with it at or above that row and
        able to do it alone. Work a robot may fail on keeps a human at or above its row.
        """
        st, wk = self.status[:, None, :], self.worker  # (B, 1, n), (B, n)
        row = self.row if row is None else row
        above = row[:, :, None] <= self.row_of[None, None, :]  # (B, other, n)
        other_human = self._others[None, :, :, None] & self.is_human[None, None, :, None]
        human_left = (other_human & above[:, None]).any(axis=2)  # (B, me, n)
        # pending: another agent at or above it can do it, and finish what it may fail
        alone = self.can_do & (~self.can_fail_agent | self.is_human[:, None])  # (other, n)
        helper = self._others[None, :, :, None] & above[:, None] & self.can_do[None, None]
        helped = helper & (alone[None, None] | human_left[:, :, None])
        pending_ok = helped.any(axis=2)
        # in progress by another: fine unless that robot may fail and no human is left
        w = np.maximum(wk, 0)
        k = np.arange(self.n)[None, :]
        risky = (wk >= 0) & self.can_fail_agent[w, k]  # (B, n)
        active_ok = (wk[:, None, :] != np.arange(self.n_agents)[None, :, None]) & (
            ~risky[:, None, :] | human_left
        )
        ok = (
            (st == DONE)
            | ((st == ACTIVE) & active_ok)
            | ((st == PENDING) & pending_ok)
            | ((st == FAULTY) & human_left)
        )
        mine = self.row_of[None, None, :] <= row[:, :, None]
        return np.asarray(~(mine & ~ok).any(axis=-1))

    def _targets(self) -> tuple[IntArray, IntArray]:
        """(B, A, 4) row and column each action would lead to."""
        r = np.stack([self.row + 1, self.row, self.row, self.row], axis=-1)
        c = np.stack([self.col, self.col - 1, self.col + 1, self.col], axis=-1)
        return r, c

    def avail_actions(self, startable: BoolArray | None = None) -> BoolArray:
        """(B, A, 4) action mask; "stay" is always available."""
        lay = self.layout
        ok_start = self.startable() if startable is None else startable
        r, c = self._targets()
        inside = (r < lay.height) & (c >= 0) & (c < lay.width)
        task = lay.cell_task[np.minimum(r, lay.height - 1), np.clip(c, 0, lay.width - 1)]
        b = np.arange(self.num_envs)[:, None, None]
        a = np.arange(self.n_agents)[None, :, None]
        status = self.status[b, np.maximum(task, 0)]
        enter = (task < 0) | (status == DONE) | ok_start[b, a, np.maximum(task, 0)]
        mask = inside & enter
        mask[..., DOWN] &= self._may_leave()
        mask &= (self.busy == 0)[..., None]
        mask[..., STAY] = True
        return np.asarray(mask)

    # ------------------------------------------------------------------------------ step
    def step(
        self,
        actions: IntArray,
        startable: BoolArray | None = None,
        mask: BoolArray | None = None,
    ) -> StepOut:
        """Advance every env one time step with ``actions`` of shape (B, A).

        ``startable`` and ``mask`` may be passed when the caller computed them for the
        current state already (the vectorized env does, for the observation).
        """
        B, A = self.num_envs, self.n_agents
        b = np.arange(B)
        lay = self.layout
        ok_start = self.startable() if startable is None else startable
        mask = self.avail_actions(ok_start) if mask is None else mask
        actions = np.asarray(actions, dtype=np.int64)
        chosen = np.take_along_axis(mask, actions[..., None], axis=-1)[..., 0]
        invalid = ~chosen
        act = np.where(chosen, actions, STAY)
        r_all, c_all = self._targets()
        new_r = np.take_along_axis(r_all, act[..., None], axis=-1)[..., 0]
        new_c = np.take_along_axis(c_all, act[..., None], axis=-1)[..., 0]
        task = lay.cell_task[new_r, new_c]
        moved = act != STAY
        starts = moved & (task >= 0)
        starts &= ok_start[b[:, None], np.arange(A)[None, :], np.maximum(task, 0)]
        # Two agents claim one block (or two blocks of one zone): none of them gets it and
        # they stay put. (Giving it to one makes that agent's move pay off whatever the
        # other does, so the other could never learn to take the block: a bias no training
        # fixes.)
        same = task[:, :, None] == task[:, None, :]
        if self.zoned:
            same |= self._same_zone[np.maximum(task, 0)[:, :, None], np.maximum(task, 0)[:, None]]
        rival = starts[:, :, None] & starts[:, None, :] & same & self._others[None]
        clash = rival.any(axis=2)
        starts &= ~clash
        moved &= ~clash
        # several go down at once: the moves are settled in agent order, and an agent may
        # only follow if that still leaves nobody's work stranded
        down = moved & (act == DOWN)
        settled = self.row.copy()
        for agent in range(A):
            follow = down[:, agent] & down[:, :agent].any(axis=1)
            if follow.any():
                stranding = follow & ~self._may_leave(settled)[:, agent]
                starts[:, agent] &= ~stranding
                moved[:, agent] &= ~stranding
                down[:, agent] &= ~stranding
            settled[:, agent] = np.where(moved[:, agent], new_r[:, agent], settled[:, agent])
        self.row[:] = np.where(moved, new_r, self.row)
        self.col[:] = np.where(moved, new_c, self.col)
        self.last_action[:] = actions

        reward = np.full(B, -self.product.time_cost)
        reward -= self.invalid_penalty * invalid.sum(axis=1)
        for agent in range(A):
            envs = np.nonzero(starts[:, agent])[0]
            if len(envs):
                reward[envs] -= self._start(envs, agent, task[envs, agent])

        # time passes for everyone at work
        working = self.job >= 0
        self.busy[:] = np.where(working, self.busy - 1, 0)
        finished = working & (self.busy == 0)
        for agent in range(A):
            envs = np.nonzero(finished[:, agent])[0]
            if len(envs):
                k = self.job[envs, agent]
                self.status[envs, k] = np.where(self.job_fails[envs, agent] == 1, FAULTY, DONE)
                self.worker[envs, k] = -1
                self.job[envs, agent] = -1
                self.job_fails[envs, agent] = 0
        self.t += 1
        terminated = (self.status == DONE).all(axis=1)
        truncated = ~terminated & (self.t >= self.max_steps)
        return StepOut(reward, terminated, truncated, invalid)

    def _start(self, envs: IntArray, agent: int, k: IntArray) -> npt.NDArray[np.float64]:
        """Put ``agent`` to work on task ``k`` in ``envs``; return what it costs."""
        faulty = self.status[envs, k] == FAULTY
        s = self.units[k]
        extra = np.zeros(len(envs))
        setup = np.zeros(len(envs), dtype=np.int64)
        if self.is_human[agent]:  # a faulty task: verification, then the remaining share
            rem = self.remaining[envs, k]
            share = np.where(faulty, rem / s, 1.0)
            extra = np.where(faulty, self.verify_cost[agent, k], 0.0)
            dur = np.where(
                faulty,
                self.verify[agent, k] + np.maximum(1, -(-rem * self.dur[agent, k] // s)),
                self.dur[agent, k],
            )
            fails = np.zeros(len(envs), dtype=np.int64)
        else:
            r = self.robot_of[agent]
            f = self.fail_at[envs, r, k]
            fails = (f < s).astype(np.int64)
            fi = np.minimum(f, self.max_screws - 1)
            share = np.where(fails == 1, self.fail_share[k, fi], 1.0)
            dur = np.where(fails == 1, self.fail_dur[r, k, fi], self.dur[agent, k])
            self.remaining[envs, k] = np.where(fails == 1, s - f, 0)
            if self.tooled:  # a task that needs another end-effector: change it first
                need = self.task_tool[k]
                change = (need >= 0) & (need != self.tool[envs, agent])
                setup = np.where(change, self.change_steps[agent], 0)
                extra = np.where(change, self.change_cost[agent], 0.0)
                self.tool[envs, agent] = np.where(change, need, self.tool[envs, agent])
                dur = dur + setup
        fresh = self.status[envs, k] == PENDING
        self.started_by[envs[fresh], k[fresh]] = agent
        self.start_t[envs[fresh], k[fresh]] = (self.t[envs] + setup)[fresh]
        self.status[envs, k] = ACTIVE
        self.worker[envs, k] = self.last_worker[envs, k] = agent
        self.job[envs, agent] = k
        self.busy[envs, agent] = dur
        self.job_fails[envs, agent] = fails
        return np.asarray(extra + share * self.cost[agent, k], dtype=np.float64)

    def cost_to_go(self) -> npt.NDArray[np.float64]:
        """(B,) an admissible lower bound on the cost still to pay (:mod:`hrcd.env.bounds`)."""
        return bounds.cost_to_go(self)

    @property
    def walk_steps(self) -> float:
        """The walk the ``walk_weight`` term charges per task: half the grid's height + width."""
        return (self.layout.height + self.layout.width) / 2

    def potential(
        self, lag_weight: float = 0.0, walk_weight: float = 0.0
    ) -> npt.NDArray[np.float64]:
        """(B,) the shaping potential of :func:`hrcd.env.bounds.potential`."""
        return bounds.potential(self, lag_weight, walk_weight)

    # ------------------------------------------------------------------ what agents see

    def task_codes(self, startable: BoolArray) -> IntArray:
        """(B, A, n): each task block as each agent sees it."""
        return observation.task_codes(self, startable)

    def observe(self, startable: BoolArray | None = None) -> FloatArray:
        """(B, A, obs_size): the 3×3 cells around each agent, one-hot, + other-agent bit,
        busy (then the options: agent id, last action, task view, who the agent is)."""
        return observation.observe(self, self.startable() if startable is None else startable)

    def global_state(self) -> FloatArray:
        """(B, state_size) as :class:`~hrcd.env.state.GlobalLayout` declares it."""
        return observation.global_state(self)
