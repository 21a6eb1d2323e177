"""Text and image renderings of a grid-world state (kept out of the env module itself)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from hrcd.env.core import ACTIVE, DONE, FAULTY, HUMAN, ROBOT, Core

__all__ = ["render_ansi", "render_rgb", "save_figure"]

_STATUS_CHAR = {0: " ", ACTIVE: "*", FAULTY: "!", DONE: "."}
_COLOURS = {
    "floor": (235, 235, 235),
    "waiting": (200, 220, 245),
    "pending": (150, 150, 150),
    "ready": (250, 200, 90),
    "active": (240, 130, 60),
    "faulty": (210, 50, 50),
    "done": (225, 240, 220),
    "human": (40, 110, 200),
    "robot": (60, 160, 80),
}


def render_ansi(core: Core, b: int = 0) -> str:
    """A text picture: ``[i s]`` task block i with status (' ' pending, * active, ! faulty,
    . done), ``~`` waiting area, ``H``/``R`` the agents by kind (``B`` both of the pair;
    in a team, the number of agents sharing a cell)."""
    lay = core.layout
    lines = [f"t={int(core.t[b])}  {core.product.name}"]
    for r in range(lay.height):
        cells = []
        for c in range(lay.width):
            k = int(lay.cell_task[r, c])
            here = [a for a in range(core.n_agents) if core.row[b, a] == r and core.col[b, a] == c]
            if len(here) > 1:
                who = "B" if core.n_agents == 2 else str(min(len(here), 9))
            else:
                who = ("H" if core.is_human[here[0]] else "R") if here else " "
            if k >= 0:
                cells.append(f"[{k:>2}{_STATUS_CHAR[int(core.status[b, k])]}{who}]")
            else:
                ground = "~~" if c == lay.waiting_col else " ."
                cells.append(f" {ground}{who}  ")
        lines.append(f"{r:>2} " + "".join(cells))
    return "\n".join(lines)


MAX_PIXELS = 4096
"""The longer side of a rendered grid at most (cells shrink to fit, down to 4 px)."""
MAX_LABELLED_TASKS = 150
"""Above this many tasks the PNG leaves out the per-block ids and the legend."""


def cell_size(core: Core, largest: int = 32) -> int:
    """Pixels per cell: ``largest``, or less so that the grid fits in MAX_PIXELS."""
    lay = core.layout
    return max(4, min(largest, MAX_PIXELS // max(lay.height, lay.width)))


def render_rgb(core: Core, b: int = 0, cell: int | None = None) -> npt.NDArray[np.uint8]:
    """An RGB image (H·cell, W·cell, 3): blocks coloured by status, agents as squares.
    ``cell`` defaults to :func:`cell_size` (large grids render smaller)."""
    cell = cell_size(core) if cell is None else cell
    lay = core.layout
    img = np.zeros((lay.height * cell, lay.width * cell, 3), dtype=np.uint8)
    ready = core.startable()[b].any(axis=0)
    for r in range(lay.height):
        for c in range(lay.width):
            k = int(lay.cell_task[r, c])
            if k < 0:
                colour = _COLOURS["waiting" if c == lay.waiting_col else "floor"]
            else:
                st = int(core.status[b, k])
                colour = _COLOURS[
                    {ACTIVE: "active", FAULTY: "faulty", DONE: "done"}.get(
                        st, "ready" if ready[k] else "pending"
                    )
                ]
            img[r * cell + 1 : (r + 1) * cell - 1, c * cell + 1 : (c + 1) * cell - 1] = colour
    q = cell // 4
    for a, name, dx in _marks(core, cell):
        r0, c0 = int(core.row[b, a]) * cell + q, int(core.col[b, a]) * cell + dx + cell // 8
        img[r0 : r0 + 2 * q, c0 : c0 + q + q // 2] = _COLOURS[name]
    return img


def _marks(core: Core, cell: int) -> list[tuple[int, str, int]]:
    """Each agent's (index, kind, x offset in its cell): the pair side by side, a team's
    agents spread across the cell."""
    if core.n_agents == 2:
        return [(HUMAN, "human", 0), (ROBOT, "robot", cell // 2)]
    step = max(1, (cell * 3 // 4) // core.n_agents)
    return [(a, "human" if core.is_human[a] else "robot", a * step) for a in range(core.n_agents)]


def save_figure(core: Core, path: str, b: int = 0, title: str | None = None) -> None:
    """A labelled picture of the grid (task ids on their blocks) written as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lay = core.layout
    cell = cell_size(core)
    img = render_rgb(core, b, cell)
    labelled = core.n <= MAX_LABELLED_TASKS
    size = (min(24.0, 4.5 + 0.45 * lay.width), min(24.0, 1.2 + 0.45 * lay.height))
    fig, ax = plt.subplots(figsize=size, dpi=120)
    ax.imshow(img)
    for k in range(core.n if labelled else 0):
        r, c = int(lay.task_row[k]), int(lay.task_col[k])
        ax.text(
            c * cell + cell / 2, r * cell + cell / 2, str(k), ha="center", va="center", fontsize=8
        )
    legend = "\n".join(f"{k:>2}  {t.id}" for k, t in enumerate(core.product.tasks))
    if not labelled:
        legend = f"{core.n} tasks:\nids left out\n(hrcd render\nwithout --out\nlists them)"
    ax.text(lay.width * cell + 10, 0, legend, ha="left", va="top", fontsize=7, family="monospace")
    for r in range(lay.height if labelled else 0):
        ax.text(
            -6,
            r * cell + cell / 2,
            "entry" if r == 0 else f"layer {r}",
            ha="right",
            va="center",
            fontsize=7,
        )
    ax.text(
        lay.waiting_col * cell + cell / 2,
        lay.height * cell + 2,
        "waiting\narea",
        ha="center",
        va="top",
        fontsize=7,
    )
    q = cell // 4
    for a, kind, dx in _marks(core, cell):
        name = "H" if kind == "human" else "R"
        x = int(core.col[b, a]) * cell + dx + cell // 8 + 3 * q / 4
        y = int(core.row[b, a]) * cell + 2 * q
        ax.text(x, y, name, color="white", ha="center", va="center", fontsize=7, fontweight="bold")
    ax.set_xlim(-60, lay.width * cell + 190)
    ax.set_ylim(lay.height * cell + 26, -4)
    ax.set_axis_off()
    ax.set_title(title or core.product.name, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
