"""The grid of a product: one row per layer, task blocks left, the waiting area right.

    col:   0        1        ...   W-1      W
    row 0  floor    floor    ...   floor    waiting     <- entry row, agents start here
    row 1  [task]   floor    ...   floor    waiting     <- layer 1 (level 1)
    row 2  [task]   [task]   ...   floor    waiting     <- layer 2
    ...

``W`` is the largest number of tasks in one layer; the tasks of a layer fill its row from
the left in file order. Column ``W`` is the waiting area, so every row has a cell that is not
a task block. The human starts at (0, 0), the robot at (0, 1); in a team, agent a (in
the team's order) starts at (0, min(a, W)), so agents may share the waiting cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrcd.product import Product

__all__ = ["Layout"]


@dataclass(frozen=True)
class Layout:
    height: int
    width: int
    task_row: npt.NDArray[np.int64]
    task_col: npt.NDArray[np.int64]
    cell_task: npt.NDArray[np.int64]
    """(height, width): the task index of each cell, -1 where there is no block."""
    start_row: tuple[int, ...]
    start_col: tuple[int, ...]

    @classmethod
    def of(cls, product: Product) -> Layout:
        n_slots = max(len(level) for level in product.levels)
        height, width = product.n_levels + 1, n_slots + 1
        n = len(product.tasks)
        task_row = np.zeros(n, dtype=np.int64)
        task_col = np.zeros(n, dtype=np.int64)
        cell_task = np.full((height, width), -1, dtype=np.int64)
        for k, level in enumerate(product.levels):
            for c, i in enumerate(level):
                task_row[i], task_col[i] = k + 1, c
                cell_task[k + 1, c] = i
        agents = range(len(product.team))
        cols = tuple(min(a, width - 1) for a in agents)
        return cls(height, width, task_row, task_col, cell_task, tuple(0 for _ in agents), cols)

    @property
    def waiting_col(self) -> int:
        return self.width - 1
