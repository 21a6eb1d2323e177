"""The schedule-level decision process of a disassembly with robot failures, for any team.

No grid and no walking: at every time step each free agent either starts something it may
start or waits; a task's cost is paid when it is settled and every step costs ``time_cost``
until the last task is done, so a run's total is its J.

A robot attempt on a task of ``u`` units (its screws, or the task as one unit) fails on
unit ``f`` (0-based) with probability ``p (1 - p)^f`` and succeeds with ``(1 - p)^u``. On a
failure the robot is released after ``max(1, ceil((f + 1) d / u))`` steps, is charged
``(f + 1) / u`` of its cost, and the task becomes *faulty* with ``u - f`` units left; only
a human completes it, by the takeover rule with that human's spec
(:func:`hrcd.planning.midstate.takeover`). The policy sees the state below and learns an attempt's
outcome when the robot is released (still being busy after a step at which a failure would
have released it is seen too: it is part of the state).

A robot that changes end-effectors at a cost in time or money carries its mounted tool in
the state. With ``tool_change`` steps > 0 a change is a job of its own (the robot decides
to change to a tool, is busy for those steps and pays ``tool_change_cost``); the robot is
then *fresh*: its next task must be one that needs the new tool, so that a change always
comes right before a task that needs it (between the robot's previous task and that one),
as in the exact optimum's rules. A fresh robot may change again only when no task needing
its tool is left to it, which keeps every run free of cycles. A change takes up no zone.
With ``tool_change`` 0 the change is part of starting the task.

A state is ``(done, faulty, job_0, count_0, ..., job_N-1, count_N-1, mount...)`` with the
agents in team order: ``done`` a bit mask, ``faulty`` the units left of each faulty task
packed in one integer (mixed radix), ``job`` a task index, ``IDLE`` or a tool change
(``change_job``), ``count`` a human's steps left, a robot's elapsed steps of an attempt, or
a change's steps left; then, for each robot that changes tools at a cost, its mounted tool
× 2 + fresh. The human-robot pair's state is ``(done, faulty, human_task, human_left,
robot_task, robot_elapsed)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.planning.midstate import ActiveTask, DisassemblyState, FaultyTask, takeover
from hrcd.planning.plan import entry_agent
from hrcd.product import Product, RoleSpec, scale_failures

__all__ = ["IDLE", "Model", "Release", "State", "change_job"]

IDLE = -1
State = tuple[int, ...]
"""(done, faulty, job and count per agent, mounted tool per tool-changing robot)."""


def change_job(tool: int) -> int:
    """The job (and decision) code of a change to the robot's tool number ``tool``."""
    return -2 - tool


@dataclass(frozen=True)
class Release:
    """The robot is released after ``elapsed`` steps with this conditional probability,
    leaving ``units_left`` (0: success) and charging ``cost``."""

    prob: float
    units_left: int
    cost: float


Attempt = list[tuple[float, int, int, float]]
"""Every outcome of a robot attempt: (probability, duration, units left, cost)."""


class Model:
    """A product's tables for the process: per (agent, task) costs, durations and attempt
    outcomes, precedence, zones and tools."""

    def __init__(self, product: Product, fail_scale: float = 1.0) -> None:
        self.product = p = scale_failures(product, fail_scale)
        self.fail_scale = fail_scale
        self.n = n = len(p.tasks)
        self.ids = [t.id for t in p.tasks]
        self.all_done = (1 << n) - 1
        self.time_cost = p.time_cost
        self.pred_mask = [sum(1 << j for j in ps) for ps in p.predecessors]
        self.units = [t.units for t in p.tasks]
        self.team = p.team
        self.agent_ids = [a.id for a in p.team]
        self.kinds = [a.kind for a in p.team]
        self.is_human = [kind == "human" for kind in self.kinds]
        self.robots = [a for a, kind in enumerate(self.kinds) if kind == "robot"]
        self.humans = [a for a, kind in enumerate(self.kinds) if kind == "human"]
        self.specs: list[list[RoleSpec | None]] = [
            [p.spec_of(t, agent) for t in p.tasks] for agent in p.team
        ]
        self.can = [[s is not None for s in row] for row in self.specs]
        self.can_mask = [sum(1 << k for k, ok in enumerate(row) if ok) for row in self.can]
        self.cost = [[s.cost if s else 0.0 for s in row] for row in self.specs]
        self.dur = [[s.duration if s else 0 for s in row] for row in self.specs]
        zones = sorted({t.zone for t in p.tasks if t.zone is not None})
        self.zone = [zones.index(t.zone) if t.zone is not None else -1 for t in p.tasks]
        self.zoned = bool(zones)
        # the mounted tool is state only where a change costs time or money
        self.mount_at: list[int | None] = [None] * len(p.team)
        self.need: list[list[int]] = []
        self.initial_mount: list[int] = []
        width = 2 + 2 * len(p.team)
        for a, agent in enumerate(p.team):
            tools = {tool: j for j, tool in enumerate(agent.tools)}
            self.need.append([tools.get(t.tool, -1) if t.tool else -1 for t in p.tasks])
            if agent.changes_tools:
                assert agent.start_tool is not None
                self.mount_at[a] = width + len(self.initial_mount)
                self.initial_mount.append(2 * tools[agent.start_tool])
        self.initial: State = (0, 0, *([IDLE, 0] * len(p.team)), *self.initial_mount)
        # faulty units left, packed: left_k * radix[k], radix the product of (u_j + 1), j < k
        self.radix = [1] * n
        for k in range(1, n):
            self.radix[k] = self.radix[k - 1] * (self.units[k - 1] + 1)
        self.takeover = [
            [
                [(0.0, 0)] + [self._takeover(a, k, left) for left in range(1, self.units[k] + 1)]
                for k in range(n)
            ]
            for a in range(len(p.team))
        ]
        self.attempts = [[self._attempt(a, k) for k in range(n)] for a in range(len(p.team))]
        self.releases = [[_releases(at) for at in row] for row in self.attempts]
        # interchangeable agents: states that differ only by which of them does what have
        # one value, so the programme keeps one of them (:meth:`canonical`)
        groups: list[list[int]] = []
        for a, agent in enumerate(p.team):
            group = next((g for g in groups if p.interchangeable(p.team[g[0]], agent)), None)
            if group is None:
                groups.append([a])
            else:
                group.append(a)
        self.twins = [g for g in groups if len(g) > 1]
        self.may_fail = any(
            s is not None and s.fail_prob > 0 for a in self.robots for s in self.specs[a]
        )

    # ------------------------------------------------------------------ robot attempts
    def _takeover(self, a: int, k: int, left: int) -> tuple[float, int]:
        spec = self.specs[a][k]
        if self.kinds[a] != "human" or spec is None:
            return (0.0, 0)
        done = takeover(self.product, self.ids[k], left, spec)
        return done.cost, done.duration

    def _attempt(self, a: int, k: int) -> Attempt:
        """Every outcome of robot ``a``'s attempt on ``k``: failures first (by unit), then
        success."""
        spec = self.specs[a][k]
        if self.kinds[a] != "robot" or spec is None:
            return []
        u, d, c, q = self.units[k], spec.duration, spec.cost, spec.fail_prob
        out = []
        if q > 0:
            for f in range(u):
                dur = max(1, -(-(f + 1) * d // u))
                out.append((q * (1 - q) ** f, dur, u - f, c * (f + 1) / u))
        out.append(((1 - q) ** u if q > 0 else 1.0, d, 0, c))
        return out

    # -------------------------------------------------------------------------- state
    def job(self, s: State, a: int) -> int:
        return s[2 + 2 * a]

    def count(self, s: State, a: int) -> int:
        return s[3 + 2 * a]

    def nothing_runs(self, s: State) -> bool:
        return all(j == IDLE for j in s[2 : 2 + 2 * len(self.team) : 2])

    def mounted(self, s: State, a: int) -> tuple[int, bool]:
        """Robot ``a``'s mounted tool number and whether it is fresh (-1: not tracked)."""
        at = self.mount_at[a]
        if at is None:
            return -1, False
        return s[at] >> 1, bool(s[at] & 1)

    def canonical(self, s: State) -> State:
        """``s`` with the jobs (and mounted tools) of interchangeable agents in sorted order:
        the same state up to naming them."""
        if not self.twins:
            return s
        st = list(s)
        for group in self.twins:
            slots = sorted(
                (s[2 + 2 * a], s[3 + 2 * a], -1 if (at := self.mount_at[a]) is None else s[at])
                for a in group
            )
            for a, (job, count, mount) in zip(group, slots, strict=True):
                st[2 + 2 * a], st[3 + 2 * a] = job, count
                at = self.mount_at[a]
                if at is not None:
                    st[at] = mount
        return tuple(st)

    def faulty_left(self, faulty: int, k: int) -> int:
        return (faulty // self.radix[k]) % (self.units[k] + 1)

    def faulty_tasks(self, faulty: int) -> list[int]:
        out, k = [], 0
        while faulty:  # the mixed-radix digits, lowest first
            faulty, left = divmod(faulty, self.units[k] + 1)
            if left:
                out.append(k)
            k += 1
        return out

    def options(self, s: State) -> list[list[int]]:
        """What each agent may do now: ``[IDLE, tasks and changes...]``, or ``[]`` while it
        works. Two agents' options may exclude each other (one task, one zone):
        :meth:`joint` keeps the combinations that fit together."""
        done, faulty = s[0], s[1]
        jobs = s[2 : 2 + 2 * len(self.team) : 2]
        running = 0
        zones: set[int] = set()
        for j in jobs:
            if j >= 0:
                running |= 1 << j
                if self.zone[j] >= 0:
                    zones.add(self.zone[j])
        waiting = self.faulty_tasks(faulty) if faulty else []
        blocked = done | running
        for k in waiting:
            blocked |= 1 << k
        pred = self.pred_mask
        free = [
            k
            for k in range(self.n)
            if not blocked >> k & 1
            and pred[k] & done == pred[k]
            and not (zones and self.zone[k] in zones)
        ]
        if zones:
            waiting = [k for k in waiting if self.zone[k] not in zones]
        out: list[list[int]] = []
        for a, job in enumerate(jobs):
            if job != IDLE:
                out.append([])
                continue
            can = self.can_mask[a]
            if self.kinds[a] == "human":
                mine = [k for k in free if can >> k & 1]
                if waiting:
                    mine = sorted(mine + [k for k in waiting if can >> k & 1])
                out.append([IDLE, *mine])
                continue
            at = self.mount_at[a]
            if at is None:
                out.append([IDLE, *(k for k in free if can >> k & 1)])
                continue
            out.append(self._robot_options(a, s[at] >> 1, bool(s[at] & 1), free, blocked))
        return out

    def _robot_options(
        self, a: int, tool: int, fresh: bool, free: list[int], blocked: int
    ) -> list[int]:
        """A tool-changing robot's options: the free tasks its mounted tool allows (only
        those needing it while fresh), a task needing another tool when a change takes no
        time, and changes to the tools its remaining tasks need."""
        can, need = self.can_mask[a], self.need[a]
        slow = self.team[a].tool_change > 0
        mine = [IDLE]
        for k in free:
            if not can >> k & 1 or (fresh and need[k] != tool):
                continue
            if slow and need[k] >= 0 and need[k] != tool:
                continue
            mine.append(k)
        if slow:
            wanted = {need[k] for k in range(self.n) if can >> k & 1 and not blocked >> k & 1}
            wanted.discard(-1)
            if not (fresh and tool in wanted):
                mine += [change_job(x) for x in sorted(wanted - {tool})]
        return mine

    def joint(self, s: State) -> list[tuple[int, ...]]:
        """Every joint decision at ``s``: one option per agent (IDLE for a busy one), no task
        twice, no two new tasks of one zone, and not all waiting with nothing running."""
        options = self.options(s)
        all_free = all(options)
        out: list[tuple[int, ...]] = [()]
        for opts in options:
            if not opts:
                out = [(*d, IDLE) for d in out]
            elif len(out) == 1:
                out = [(*out[0], o) for o in opts]
            else:
                out = [(*d, o) for d in out for o in opts if o < 0 or o not in d]
        if self.zoned:
            out = [d for d in out if self._zones_apart(d)]
        return out[1:] if all_free else out  # every option list starts with IDLE

    def _zones_apart(self, d: tuple[int, ...]) -> bool:
        zones = [self.zone[k] for k in d if k >= 0 and self.zone[k] >= 0]
        return len(set(zones)) == len(zones)

    def start(self, s: State, decision: tuple[int, ...]) -> tuple[float, State]:
        """Start each free agent's decided task or change (``IDLE``: wait; ignored for a
        busy agent): the cost paid now and the state after the decision. A robot attempt's
        cost is paid when its outcome is known (:meth:`advance`)."""
        st = list(s)
        cost = 0.0
        for a, d in enumerate(decision):
            if d == IDLE or st[2 + 2 * a] != IDLE:
                continue
            at = self.mount_at[a]
            if self.kinds[a] == "human":
                left = self.faulty_left(st[1], d) if st[1] else 0
                if left:
                    c, dur = self.takeover[a][d][left]
                    st[1] -= left * self.radix[d]
                else:
                    c, dur = self.cost[a][d], self.dur[a][d]
                cost += c
                st[2 + 2 * a], st[3 + 2 * a] = d, dur
            elif d < IDLE:  # a tool change of its own
                assert at is not None
                cost += self.team[a].tool_change_cost
                st[2 + 2 * a], st[3 + 2 * a] = d, self.team[a].tool_change
                st[at] = 2 * (-2 - d) + 1
            else:
                if at is not None:
                    need = self.need[a][d]
                    if need >= 0 and need != st[at] >> 1:  # a change taking no time
                        cost += self.team[a].tool_change_cost
                    st[at] = 2 * need if need >= 0 else st[at] & ~1
                st[2 + 2 * a], st[3 + 2 * a] = d, 0
        return cost, tuple(st)

    def advance(self, s: State) -> list[tuple[float, float, State]]:
        """One time step after a decision: (probability, cost, next state) of each branch.
        The step's ``time_cost`` is not included."""
        base = list(s)
        ending: list[tuple[int, int, list[Release]]] = []  # attempts that may end now
        human = self.is_human
        for a in range(len(human)):
            i = 2 + 2 * a
            j = base[i]
            if j == IDLE:
                continue
            if j < IDLE or human[a]:
                base[i + 1] -= 1
                if base[i + 1] == 0:
                    if j >= 0:
                        base[0] |= 1 << j
                    base[i] = IDLE
            else:
                base[i + 1] += 1
                here = self.releases[a][j].get(base[i + 1])
                if here:
                    ending.append((a, j, here))
        if not ending:
            return [(1.0, 0.0, tuple(base))]
        out: list[tuple[float, float, list[int]]] = [(1.0, 0.0, base)]
        for a, k, here in ending:
            grown = []
            for prob, cost, st in out:
                for rel in here:
                    nxt = list(st)
                    if rel.units_left:
                        nxt[1] += rel.units_left * self.radix[k]
                    else:
                        nxt[0] |= 1 << k
                    nxt[2 + 2 * a], nxt[3 + 2 * a] = IDLE, 0
                    grown.append((prob * rel.prob, cost + rel.cost, nxt))
            rest = 1.0 - sum(rel.prob for rel in here)
            if rest > 1e-12:
                grown += [(prob * rest, cost, st) for prob, cost, st in out]
            out = grown
        return [(prob, cost, tuple(st)) for prob, cost, st in out]

    def outcome(self, a: int, k: int, fail_at: int) -> tuple[int, int, float]:
        """Robot ``a``'s attempt on ``k`` that fails on unit ``fail_at`` (``units``: never):
        (duration, units left, cost)."""
        u, d, c = self.units[k], self.dur[a][k], self.cost[a][k]
        if fail_at >= u:
            return d, 0, c
        return max(1, -(-(fail_at + 1) * d // u)), u - fail_at, c * (fail_at + 1) / u

    # --------------------------------------------------------------------- draws, states
    def draw(self, episodes: int, seed: int) -> npt.NDArray[np.int64]:
        """The unit each robot's attempt would fail on (``units``: never), the common
        random numbers every strategy is run on: (episodes, n) with one robot, (episodes,
        n, robots) with several (the same uniform numbers per unit, each robot failing
        where they fall below its own probability)."""
        rng = np.random.default_rng(seed)
        n, top = self.n, max(self.units)
        u = rng.random((episodes, n, top))
        fits = np.arange(top)[None, None, :] < np.array(self.units)[None, :, None]
        units = np.array(self.units)[None, :]
        per_robot = []
        for a in self.robots:
            q = np.array([s.fail_prob if s else 0.0 for s in self.specs[a]])[None, :, None]
            fails = (u < q) & fits
            per_robot.append(np.where(fails.any(axis=2), fails.argmax(axis=2), units))
        if len(per_robot) == 1:
            return per_robot[0].astype(np.int64)
        if not per_robot:
            return np.broadcast_to(units, (episodes, n)).astype(np.int64)
        return np.stack(per_robot, axis=2).astype(np.int64)

    def fail_unit(self, row: npt.NDArray[np.int64], a: int, k: int) -> int:
        """In one draw, the unit robot ``a``'s attempt on ``k`` fails on."""
        return int(row[k] if row.ndim == 1 else row[k, self.robots.index(a)])

    def never_fails(self) -> npt.NDArray[np.int64]:
        """The draw in which no attempt fails."""
        units = np.array(self.units, dtype=np.int64)
        if len(self.robots) <= 1:
            return units
        return np.repeat(units[:, None], len(self.robots), axis=1)

    def midstate(self, s: State, time: int, cost: float) -> DisassemblyState:
        """The disassembly state (:mod:`hrcd.planning.midstate`) of process state ``s`` at ``time``,
        for replanning. A running robot attempt is reported as if it will succeed; a tool
        change under way as finished (callers replan when none is)."""
        ids = self.ids
        active = []
        for a, kind in enumerate(self.kinds):
            j, c = self.job(s, a), self.count(s, a)
            if j < 0:
                continue
            left = c if kind == "human" else self.dur[a][j] - c
            active.append(
                ActiveTask(ids[j], kind, left, entry_agent(self.product, self.agent_ids[a]))
            )
        tools = []  # every robot with tools, as a state file read back lists them
        for a in self.robots:
            agent = self.team[a]
            tool, _ = self.mounted(s, a)
            j = self.job(s, a)
            if tool >= 0:
                tools.append((agent.id, agent.tools[tool]))
            elif j >= 0 and self.product.tasks[j].tool is not None:
                tools.append((agent.id, self.product.tasks[j].tool or ""))
            elif agent.start_tool is not None:  # one tool, or changes that cost nothing
                tools.append((agent.id, agent.start_tool))
        done, faulty = s[0], s[1]
        return DisassemblyState(
            time=time,
            cost=cost,
            done=tuple(ids[k] for k in range(self.n) if done >> k & 1),
            active=tuple(active),
            faulty=tuple(
                FaultyTask(ids[k], self.faulty_left(faulty, k)) for k in self.faulty_tasks(faulty)
            ),
            tools=tuple(tools),
        )


def _releases(attempt: Attempt) -> dict[int, list[Release]]:
    """For each elapsed step at which an attempt may end: the outcomes, with their
    probabilities given that the robot was still busy before that step."""
    by_step: dict[int, list[tuple[float, int, float]]] = {}
    for prob, dur, left, cost in attempt:
        if prob > 0:
            by_step.setdefault(dur, []).append((prob, left, cost))
    out: dict[int, list[Release]] = {}
    alive = 1.0
    for step in sorted(by_step):
        here = by_step[step]
        out[step] = [Release(prob / alive, left, cost) for prob, left, cost in here]
        alive -= sum(prob for prob, _, _ in here)
        alive = max(alive, 0.0)
    return out
