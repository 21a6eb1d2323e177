"""What each task of a product is, as numbers on a product-free scale: costs and durations
over the product's largest, the roles that can do it, the robot's failure probability, its
layer and the work that must follow it. A network that reads these instead of task indices
can be given a product of any size."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from hrcd.product import Product, RoleSpec

__all__ = [
    "MEMBER_FEATURES",
    "TASK_FEATURES",
    "VIEW_FEATURES",
    "member_features",
    "task_features",
    "view_features",
]

TASK_FEATURES = (
    "human_cost",
    "human_duration",
    "robot_cost",
    "robot_duration",
    "human_can",
    "robot_can",
    "robot_fail_prob",
    "layer",
    "tail",
)
"""Columns of :func:`task_features`. A role that cannot do a task has cost and duration 0
there (its ``*_can`` column says so); ``tail`` is the longest chain of work from the task
to the end (its own and its successors' shorter durations) over the product's longest."""


VIEW_FEATURES = (
    "my_cost",
    "my_duration",
    "other_cost",
    "other_duration",
    "i_can",
    "other_can",
    "robot_fail_prob",
    "screws",
    "tail",
    "step_cost",
)
"""Columns of :func:`view_features`: a task block as one agent sees it, its own role first.
``step_cost`` is the product's cost of one step of makespan over its largest task cost (at
most 1): what trading time for cost is worth, which the costs alone do not say."""


MEMBER_FEATURES = (
    "human",
    "robot",
    "can_share",
    "mean_cost",
    "mean_duration",
    "mean_fail_prob",
    "tool_share",
    "tool_change",
    "team_share",
)
"""Columns of :func:`member_features`: what one member of the team is, on a product-free
scale. ``can_share`` is the share of the tasks it can do; ``mean_*`` its own cost, duration
and failure probability averaged over those tasks (cost and duration over the product's
largest); ``tool_share`` the share of the product's tools it carries; ``tool_change`` its
tool change's steps over the largest duration; ``team_share`` one over the team's size."""


def member_features(product: Product) -> npt.NDArray[np.float32]:
    """(agents, len(MEMBER_FEATURES)): each team member described by what it can do rather
    than by its place in the team, so that one network can act for, and one mixer mix, a
    team it never saw (capability-conditioned, as CASH does for unseen robots: Fu et al.,
    CoRL 2025)."""
    team, tasks = product.team, product.tasks
    specs, top_cost, top_duration = _team_specs(product)
    tools = {x for a in team for x in a.tools}
    out = np.zeros((len(team), len(MEMBER_FEATURES)), dtype=np.float64)
    for me, (agent, row) in enumerate(zip(team, specs, strict=True)):
        mine = [s for s in row if s is not None]
        out[me, 0] = agent.kind == "human"
        out[me, 1] = agent.kind == "robot"
        out[me, 2] = len(mine) / len(tasks)
        if mine:
            out[me, 3] = np.mean([s.cost for s in mine]) / top_cost
            out[me, 4] = np.mean([s.duration for s in mine]) / top_duration
            out[me, 5] = np.mean([s.fail_prob for s in mine]) if agent.kind == "robot" else 0.0
        out[me, 6] = len(agent.tools) / len(tools) if tools else 0.0
        out[me, 7] = min(1.0, agent.tool_change / top_duration)
        out[me, 8] = 1.0 / len(team)
    return out.astype(np.float32)


def task_features(product: Product) -> npt.NDArray[np.float32]:
    """(tasks, len(TASK_FEATURES)): every column in [0, 1], scaled within the product."""
    n = len(product.tasks)
    out = np.zeros((n, len(TASK_FEATURES)), dtype=np.float64)
    specs = [(t.human, t.robot) for t in product.tasks]
    costs = [s.cost for pair in specs for s in pair if s is not None]
    durations = [s.duration for pair in specs for s in pair if s is not None]
    top_cost, top_duration = max(max(costs), 1e-9), max(max(durations), 1)
    for k, pair in enumerate(specs):
        for r, spec in enumerate(pair):
            if spec is not None:
                out[k, 2 * r] = spec.cost / top_cost
                out[k, 2 * r + 1] = spec.duration / top_duration
                out[k, 4 + r] = 1.0
        robot = pair[1]
        out[k, 6] = robot.fail_prob if robot is not None else 0.0
    out[:, 7] = [t.level / max(1, product.n_levels - 1) for t in product.tasks]
    # longest chain of (shortest) work from each task to the end, successors first
    shortest = [min(s.duration for s in pair if s is not None) for pair in specs]
    successors: list[list[int]] = [[] for _ in range(n)]
    for k, preds in enumerate(product.predecessors):
        for p in preds:
            successors[p].append(k)
    tail = np.zeros(n)
    for k in sorted(range(n), key=lambda i: -product.tasks[i].level):
        tail[k] = shortest[k] + max((tail[s] for s in successors[k]), default=0.0)
    out[:, 8] = tail / max(tail.max(), 1e-9)
    return out.astype(np.float32)


def view_features(product: Product) -> npt.NDArray[np.float32]:
    """(agents, tasks, len(VIEW_FEATURES)): how each agent of the team sees each task (the
    pair: row 0 the human, row 1 the robot). The same scaling as :func:`task_features`;
    screws over the product's most. In a team, "other" is the best of the other agents that
    can do it (the cheapest cost, the shortest duration), and a human's failure probability
    is the riskiest robot's that can do the task (what it may have to take over)."""
    if not product.is_pair:
        return _team_view(product)
    f = task_features(product)
    col = {name: k for k, name in enumerate(TASK_FEATURES)}
    top_screws = max(1, max(t.screws for t in product.tasks))
    screws = np.array([t.screws / top_screws for t in product.tasks], dtype=np.float32)
    out = np.zeros((2, len(product.tasks), len(VIEW_FEATURES)), dtype=np.float32)
    for me, (mine, theirs) in enumerate((("human", "robot"), ("robot", "human"))):
        out[me, :, 0] = f[:, col[f"{mine}_cost"]]
        out[me, :, 1] = f[:, col[f"{mine}_duration"]]
        out[me, :, 2] = f[:, col[f"{theirs}_cost"]]
        out[me, :, 3] = f[:, col[f"{theirs}_duration"]]
        out[me, :, 4] = f[:, col[f"{mine}_can"]]
        out[me, :, 5] = f[:, col[f"{theirs}_can"]]
    out[:, :, 6] = f[:, col["robot_fail_prob"]]
    out[:, :, 7] = screws
    out[:, :, 8] = f[:, col["tail"]]
    top_cost = max(s.cost for t in product.tasks for s in (t.human, t.robot) if s is not None)
    out[:, :, 9] = min(1.0, product.time_cost / max(top_cost, 1e-9))
    return out


def _team_specs(product: Product) -> tuple[list[list[RoleSpec | None]], float, int]:
    """Each member's spec of each task ([agent][task], None where it cannot do it), and
    the largest cost and duration of them all: the team's scale."""
    specs = [[product.spec_of(t, a) for t in product.tasks] for a in product.team]
    given = [s for row in specs for s in row if s is not None]
    return specs, max(max(s.cost for s in given), 1e-9), max(max(s.duration for s in given), 1)


def _team_view(product: Product) -> npt.NDArray[np.float32]:
    team, tasks = product.team, product.tasks
    specs, top_cost, top_duration = _team_specs(product)
    top_screws = max(1, max(t.screws for t in tasks))
    tail = task_features(product)[:, TASK_FEATURES.index("tail")]
    out = np.zeros((len(team), len(tasks), len(VIEW_FEATURES)), dtype=np.float32)
    for k in range(len(tasks)):
        column = [row[k] for row in specs]
        risks = [s.fail_prob for a, s in zip(team, column, strict=True) if s and a.kind == "robot"]
        for me, agent in enumerate(team):
            mine = column[me]
            theirs = [s for o, s in enumerate(column) if o != me and s is not None]
            if mine is not None:
                out[me, k, 0:2] = mine.cost / top_cost, mine.duration / top_duration
                out[me, k, 4] = 1.0
            if theirs:
                out[me, k, 2] = min(s.cost for s in theirs) / top_cost
                out[me, k, 3] = min(s.duration for s in theirs) / top_duration
                out[me, k, 5] = 1.0
            if agent.kind == "robot":
                out[me, k, 6] = mine.fail_prob if mine is not None else 0.0
            else:
                out[me, k, 6] = max(risks, default=0.0)
    out[:, :, 7] = [t.screws / top_screws for t in tasks]
    out[:, :, 8] = tail
    out[:, :, 9] = min(1.0, product.time_cost / top_cost)
    return out
