"""The partially observable multi-agent HRC disassembly grid world (paper section 4.1).

| Import             | ``hrcd.make_env(product, deterministic=False, seed=None)``                |
|--------------------|---------------------------------------------------------------------------|
| API                | PettingZoo ``ParallelEnv`` (also ``hrcd.env.PyMARLEnv``, ``VecEnv``)      |
| Agents             | ``human``, ``robot``; a team product: its agents' ids, in its order      |
| Actions            | ``Discrete(4)``: 0 down, 1 left, 2 right, 3 stay                          |
| Observation        | ``Dict(observation=Box(0, 1, (91 [+2] [+4],)), action_mask=(4,) 0/1)`` |
| State              | ``Box(0, 1, (5·n + 8,))`` via ``state()`` (for the mixer only)            |
| Reward             | shared: −(cost of tasks started) − time_cost per step (− invalid penalty) |
| Termination        | every task done; truncation at ``max_steps`` (bootstrap, not terminal)    |
| Version            | ``hrcd_v0``                                                               |

**Layout** (:mod:`hrcd.env.layout`). Row 0 is an entry row where the agents start, human at
(0, 0) and robot at (0, 1). Row k (k = 1..L) holds the task blocks of layer k, left-aligned
in file order (layers are the ranked levels, or the longest-path layers of a DAG). The last
column is the waiting area. A finished block becomes floor. Agents may share a cell.

**Moving.** ``left``/``right`` within the row, ``down`` to the same column of the next row.
An agent enters a cell that is floor, waiting area, a done block, or a block available to it;
walking onto an available block starts that task (paper: "walking represents the execution
of tasks"). A block is *available* to an agent when all its predecessors are done and the
agent can do it; a *faulty* block is available to the human only. While working, only
``stay`` is available. ``down`` is also refused while leaving would strand work: every
unfinished task in the agent's row or above must be one the other agent is doing, or can do
alone from where it is; the human never leaves the robot alone on a task it may fail. This
rule makes every reachable state able to finish (tested exhaustively), and lets an agent go
ahead to the next layer while the other finishes. If both walk onto the same block in the
same step, neither gets it and both stay where they were (a clash costs both a step, so each
can learn to leave a block to the other). If both go down at once and the robot's leaving
would then strand work, the human's move is settled first and the robot stays.

**Observation.** For each of the 3×3 cells around the agent (row-major, the agent in the
middle), a one-hot of {outside, floor, waiting area, block pending, block available to me,
block available to the other only, in progress, done, faulty} and a bit for the other agent
being there; then the agent's own busy flag. Options as in PyMARL: ``agent_id`` appends a
one-hot agent id, ``last_action`` the one-hot previous action. ``task_view`` (not in the
paper) appends, for each of the 9 cells, the block's :data:`hrcd.env.features.VIEW_FEATURES`
(its costs and durations for me and for the other role over the product's largest, who can do
it, the robot's failure probability, screws, the work that must follow it; zeros off the
blocks): what an agent needs to act on a product it was not trained on. ``capabilities``
(not in the paper; for a policy across teams, used without ``agent_id``) appends the team
fields even for the pair (the agent's kind, which viewed blocks need a tool change) and the
agent's :data:`hrcd.env.features.MEMBER_FEATURES` (what share of the tasks it can do, at
what mean cost and duration, its tools): agents told apart by what they are, not by their
place in the team.

**State.** Per task one-hot {pending, in progress by the human, in progress by the robot,
faulty, done}; each agent's row, column and busy timer (normalised); the current layer (the
first with unfinished work); time / max_steps.

**Reward.** A task's cost is charged when it starts; each step costs ``time_cost`` until the
last task is done. With no failures an episode's return is −J of the schedule it executed
(walking makes it longer than the retimed plan). An action outside the mask is a no-op that
costs ``invalid_penalty`` (for baselines that ignore the mask).

**Screws and failures.** A task with n screws is n sub-tasks in a row (a task without
screws is one). The robot fails sub-task j with the task's ``fail_prob``; it is then released
at the end of that sub-task and the task becomes *faulty*: the human first verifies it
(``human.verify`` steps, ``human.verify_cost``) and then completes the remaining n − j
sub-tasks, at that share of its cost and duration (at least one step). The robot is charged
for the sub-tasks it worked (the failed one included). Failures are drawn at reset from the
env's seeded generator; ``deterministic=True`` turns them off.

**Teams.** A product with a ``team`` (several humans and robots, end-effectors, zones) has
one agent per member, named by its id, each with its own position, view and moves; agent a
starts at (0, min(a, W)). The rules above hold with "the other" read as "any other agent":
a block is available to an agent that can do it (its kind's spec, its ``by`` override, a
robot's tools) while no task of the block's zone is in progress; a faulty block is
available to every human, and the human that takes it verifies and finishes it with its
own spec. A robot walking onto a block whose tool it has not mounted changes end-effector
there first (``tool_change`` steps and ``tool_change_cost`` before the task's work; the
block, and its zone, are held meanwhile — the plan model lets a change happen outside the
zone, so a zone-bound change can make the env's best episode a little longer). Robots draw
their failures from one number per screw, each against its own probability. Two agents
claiming one block, or two blocks of one zone, in one step: none of them gets it. Several
going down at once are settled in the team's order. ``down`` keeps a human at or above
work a robot may fail on. The observation gains, after the options, the agent's kind
(human, robot) and, per viewed cell, whether taking that block would need a tool change;
``task_view``'s "other" is the best other agent. The state's blocks hold one column per
agent; "in progress by the human/robot" reads by any human/robot.

Version history: v0 — first release; teams added without changing the pair's env.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from pettingzoo import ParallelEnv

from hrcd.env.core import ACTIONS, Core
from hrcd.env.options import DEFAULT_OPTIONS, EnvOptions
from hrcd.env.render import render_ansi, render_rgb
from hrcd.product import Product

__all__ = ["HRCEnv", "make_env"]


class HRCEnv(ParallelEnv[str, dict[str, npt.NDArray[Any]], int]):  # type: ignore[misc]
    """PettingZoo parallel env over a one-environment :class:`~hrcd.env.core.Core`."""

    metadata: ClassVar[dict[str, Any]] = {
        "name": "hrcd_v0",
        "render_modes": ["ansi", "rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        product: Product,
        options: EnvOptions = DEFAULT_OPTIONS,
        *,
        seed: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.product = product
        self.core = Core(product, 1, options)
        self.possible_agents: list[str] = list(self.core.agent_ids)
        self.agents: list[str] = []
        self.render_mode = render_mode
        self._rng = np.random.default_rng(seed)
        obs_space = spaces.Dict(
            {
                "observation": spaces.Box(0.0, 1.0, (self.core.obs_size,), np.float32),
                "action_mask": spaces.Box(0, 1, (len(ACTIONS),), np.int8),
            }
        )
        self.observation_spaces = dict.fromkeys(self.possible_agents, obs_space)
        self.action_spaces = {a: spaces.Discrete(len(ACTIONS)) for a in self.possible_agents}
        self.state_space = spaces.Box(0.0, 1.0, (self.core.state_size,), np.float32)
        self._mask = np.ones((1, self.core.n_agents, len(ACTIONS)), dtype=bool)

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self.action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, npt.NDArray[Any]]], dict[str, dict[str, Any]]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.core.reset(np.array([0]), [self._rng])
        self.agents = list(self.possible_agents)
        return self._observations(), {a: {} for a in self.agents}

    def _observations(self) -> dict[str, dict[str, npt.NDArray[Any]]]:
        startable = self.core.startable()
        obs = self.core.observe(startable)[0]
        self._mask = self.core.avail_actions(startable)
        mask = self._mask[0].astype(np.int8)
        return {
            a: {"observation": obs[i], "action_mask": mask[i]}
            for i, a in enumerate(self.possible_agents)
        }

    def step(
        self, actions: dict[str, int]
    ) -> tuple[
        dict[str, dict[str, npt.NDArray[Any]]],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        joint = np.array([[int(actions.get(a, 3)) for a in self.possible_agents]])
        out = self.core.step(joint)
        obs = self._observations()
        r = float(out.reward[0])
        term, trunc = bool(out.terminated[0]), bool(out.truncated[0])
        infos = {
            a: {"invalid_action": bool(out.invalid[0, i])}
            for i, a in enumerate(self.possible_agents)
        }
        agents = self.agents
        if term or trunc:
            self.agents = []
        return (
            {a: obs[a] for a in agents},
            dict.fromkeys(agents, r),
            dict.fromkeys(agents, term),
            dict.fromkeys(agents, trunc),
            {a: infos[a] for a in agents},
        )

    def state(self) -> npt.NDArray[np.float32]:
        return np.asarray(self.core.global_state()[0], dtype=np.float32)

    def render(self) -> Any:
        if self.render_mode == "rgb_array":
            return render_rgb(self.core)
        return render_ansi(self.core)

    def close(self) -> None:
        pass


def make_env(
    product: Product,
    deterministic: bool = False,
    seed: int | None = None,
    render_mode: str | None = None,
    **options: Any,
) -> HRCEnv:
    """The PettingZoo ``ParallelEnv`` of a product (see this module's docstring); the other
    keywords are :class:`~hrcd.env.options.EnvOptions` fields."""
    return HRCEnv(
        product,
        EnvOptions(deterministic=deterministic, **options),
        seed=seed,
        render_mode=render_mode,
    )
