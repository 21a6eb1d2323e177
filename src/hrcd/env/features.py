"""What each task of a product is, as numbers on a product-free scale: costs and durations
over the product's largest, the roles that can do it, the robot's failure probability, its
layer and the work that must follow it. A network that reads these instead of task indices
can be given a product of any size."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from hrcd.product import Product

__all__ = ["TASK_FEATURES", "task_features"]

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
