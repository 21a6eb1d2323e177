"""The precedence graph of a product as a picture (``hrcd graph``, and in ``hrcd report``).

Tasks are boxes in columns by precedence level, left to right in the order they can be
done; each box names the task and who can do it, or, with a plan, who does it and when,
coloured by that agent. Layered products draw no task-to-task arrows (every task of a level
comes after every task of the level before: one arrow between the columns says it); DAG
products draw the transitive reduction of ``after`` (an arrow implied by two others is left
out: the same precedence with fewer lines).

The graph and its reduction are networkx's, the columns its multipartite layout; the order
of the boxes within a column is the barycenter heuristic of layered graph drawing (each box
moves to the mean height of its neighbours in the columns beside it, sweeping down and up),
which networkx does not do and which keeps arrows short and crossings few at 70 tasks.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path

from hrcd.basics.files import atomic_path
from hrcd.basics.numbers import fmt_num
from hrcd.planning.line import LinePlan
from hrcd.planning.plan import Plan, ScheduledTask, names_agents
from hrcd.product import Product, Task

__all__ = ["agent_colors", "column_order", "precedence_graph"]

_HUMANS = ("#f2a541", "#e5703b", "#c9512a", "#f5c26b")
_ROBOTS = ("#3c8dbc", "#2ca58d", "#7a68c9", "#1f5f8b", "#5fb3e0", "#4f9d4a", "#a05195")
_COL = 3.4
"""Column pitch in box heights' units: a box is 2.1 wide, the rest is room for the arrows."""
_STATIONS = (
    "#8dd3c7",
    "#ffffb3",
    "#bebada",
    "#fb8072",
    "#80b1d3",
    "#fdb462",
    "#b3de69",
    "#fccde5",
    "#d9d9d9",
    "#bc80bd",
)
"""A colour per station of a line plan (repeating after ten)."""
_SWEEPS = 6
"""Down-and-up barycenter sweeps: the order settles after a few on products up to 100 tasks."""


def agent_colors(product: Product) -> dict[str, str]:
    """A colour per agent: oranges for humans, blues and greens for robots (as in the Gantt)."""
    humans = [a.id for a in product.team if a.kind == "human"]
    robots = [a.id for a in product.team if a.kind == "robot"]
    out = {h: _HUMANS[k % len(_HUMANS)] for k, h in enumerate(humans)}
    return out | {r: _ROBOTS[k % len(_ROBOTS)] for k, r in enumerate(robots)}


def _edges(product: Product) -> list[tuple[str, str]]:
    """The arrows to draw: none for layered products, the transitive reduction for DAGs."""
    if product.mode == "layered":
        return []
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(t.id for t in product.tasks)
    g.add_edges_from((p, t.id) for t in product.tasks for p in t.after)
    reduced = nx.transitive_reduction(g)
    return [(str(a), str(b)) for a, b in reduced.edges()]


def column_order(product: Product, edges: Sequence[tuple[str, str]]) -> list[list[str]]:
    """The task ids of each level, ordered to keep arrows short (barycenter sweeps)."""
    columns = [[product.tasks[i].id for i in level] for level in product.levels]
    preds: dict[str, list[str]] = {t.id: [] for t in product.tasks}
    succs: dict[str, list[str]] = {t.id: [] for t in product.tasks}
    for a, b in edges:
        preds[b].append(a)
        succs[a].append(b)

    def height() -> dict[str, float]:
        return {tid: k - (len(col) - 1) / 2 for col in columns for k, tid in enumerate(col)}

    def sweep(order: Sequence[int], neighbours: Mapping[str, list[str]]) -> None:
        for k in order:
            y = height()

            def key(item: tuple[int, str], y: dict[str, float] = y) -> tuple[float, int]:
                k_old, tid = item
                near = neighbours[tid]
                return (sum(y[n] for n in near) / len(near) if near else y[tid], k_old)

            columns[k] = [tid for _, tid in sorted(enumerate(columns[k]), key=key)]

    def length() -> float:
        y = height()
        return sum(abs(y[a] - y[b]) for a, b in edges)

    best, best_length = [list(c) for c in columns], length()
    for _ in range(_SWEEPS if edges else 0):
        sweep(range(1, len(columns)), preds)
        sweep(range(len(columns) - 2, -1, -1), succs)
        if (now := length()) < best_length:  # a sweep can undo a gain: keep the best seen
            best, best_length = [list(c) for c in columns], now
    return best


def _unit(values: Sequence[float]) -> float | None:
    """The smallest distance between two of ``values``, or ``None``."""
    ordered = sorted(values)
    steps = [b - a for a, b in itertools.pairwise(ordered) if b - a > 1e-9]
    return min(steps) if steps else None


def _who_can(product: Product, task: Task) -> str:
    if not names_agents(product):
        return " ".join(r[0].upper() for r in task.roles)
    able = [a.id for a in product.team if product.spec_of(task, a) is not None]
    text = "all" if len(able) == len(product.team) else " ".join(able)
    if task.tool is not None:
        text += f" [{task.tool}]"
    return text


def _short(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"


def precedence_graph(
    product: Product, path: Path, plan: Plan | None = None, line_plan: LinePlan | None = None
) -> None:
    """Draw the precedence graph to ``path`` (.svg or .png, by its suffix); with a line
    plan, each box coloured by its station and naming who does it there, and when."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import networkx as nx
    from matplotlib.patches import FancyArrowPatch, Patch, Rectangle

    edges = _edges(product)
    columns = column_order(product, edges)
    g = nx.Graph()
    for k, col in enumerate(columns):
        g.add_nodes_from(col, layer=k)
    tall = max(len(col) for col in columns)
    # multipartite_layout puts the columns one unit apart and each column's boxes one unit
    # apart, centred, in the order given, then scales it all by one factor: undone here, and
    # a column made 3.4 units wide for the labels and a box 0.9 high
    raw = nx.multipartite_layout(g, subset_key="layer", align="vertical")
    longest = max(columns, key=len)
    unit = _unit([float(p[0]) for p in raw.values()]) or _unit([float(raw[n][1]) for n in longest])
    unit = unit or 1.0
    pos = {str(n): (float(p[0]) / unit * _COL, float(p[1]) / unit * 0.9) for n, p in raw.items()}
    left = min(x for x, _ in pos.values())
    pos = {n: (x - left, y) for n, (x, y) in pos.items()}

    colors = agent_colors(product)
    done: dict[str, ScheduledTask] = {} if plan is None else {e.task: e for e in plan.schedule}
    station: dict[str, int] = {}
    if line_plan is not None:
        for s in line_plan.stations:
            for e in s.plan.schedule:
                done[e.task], station[e.task] = e, s.station
    fig_w = max(6.0, 2.4 * len(columns) + 0.6)
    fig_h = max(3.0, 0.42 * tall + 1.4)
    fig, ax = plt.subplots(figsize=(fig_w, fig_h), dpi=110)
    try:
        box_w, box_h = 2.1, 0.72
        for k, col in enumerate(columns):
            x = k * _COL
            top = (len(col) - 1) / 2 * 0.9 + 0.6
            ax.add_patch(
                Rectangle((x - 1.2, -top), 2.4, 2 * top, facecolor="0.96", edgecolor="none")
            )
            ax.text(x, tall / 2 * 0.9 + 0.5, f"level {k + 1}", ha="center", fontsize=8)
            if product.mode == "layered" and k + 1 < len(columns):
                ax.add_patch(
                    FancyArrowPatch(
                        (x + 1.25, 0), (x + _COL - 1.25, 0), arrowstyle="-|>", mutation_scale=14
                    )
                )
        for a, b in edges:
            (x0, y0), (x1, y1) = pos[a], pos[b]
            # an arrow over more than one column bends past the boxes between
            rad = 0.0 if x1 - x0 < _COL + 0.1 else 0.15
            ax.add_patch(
                FancyArrowPatch(
                    (x0 + box_w / 2, y0),
                    (x1 - box_w / 2, y1),
                    arrowstyle="-|>",
                    mutation_scale=8,
                    lw=0.6,
                    color="0.45",
                    connectionstyle=f"arc3,rad={rad}",
                    zorder=1,
                )
            )
        for t in product.tasks:
            x, y = pos[t.id]
            entry = done.get(t.id)
            if entry is not None and t.id in station:
                face = _STATIONS[(station[t.id] - 1) % len(_STATIONS)]
                second = f"S{station[t.id]} {entry.who} {fmt_num(entry.start)}–{fmt_num(entry.end)}"
            elif entry is not None:
                face = colors.get(entry.who, "white")
                second = f"{entry.who} {fmt_num(entry.start)}–{fmt_num(entry.end)}"
            else:
                face, second = "white", _who_can(product, t)
            ax.add_patch(
                Rectangle(
                    (x - box_w / 2, y - box_h / 2),
                    box_w,
                    box_h,
                    facecolor=face,
                    edgecolor="0.25",
                    lw=0.7,
                    zorder=2,
                )
            )
            ax.text(x, y + 0.13, _short(t.id, 28), ha="center", va="center", fontsize=6.5, zorder=3)
            ax.text(
                x, y - 0.17, _short(second, 36), ha="center", va="center", fontsize=5.5, zorder=3
            )
        title = f"{product.name}: {len(product.tasks)} tasks in {len(columns)} levels"
        if product.mode == "layered":
            title += " (each level after the whole level before)"
        if line_plan is not None:
            title += (
                f"; line J = {fmt_num(line_plan.objective)}, {len(line_plan.stations)} "
                f"stations, cycle time {line_plan.cycle_time}"
            )
            handles = [
                Patch(
                    facecolor=_STATIONS[(s.station - 1) % len(_STATIONS)],
                    edgecolor="0.25",
                    label=f"{s.station}: {s.layout}",
                )
                for s in line_plan.stations
            ]
            ax.legend(handles=handles, loc="upper right", fontsize=7, ncols=min(6, len(handles)))
        elif plan is not None:
            title += f"; plan J = {fmt_num(plan.objective)}, makespan {fmt_num(plan.makespan)}"
            used = sorted({e.who for e in plan.schedule}, key=list(colors).index)
            handles = [Patch(facecolor=colors[w], edgecolor="0.25", label=w) for w in used]
            ax.legend(handles=handles, loc="upper right", fontsize=7, ncols=min(6, len(used)))
        ax.set_title(_short(title, 160), fontsize=9)
        ax.set_xlim(-1.4, (len(columns) - 1) * _COL + 1.4)
        legend = plan is not None or line_plan is not None
        ax.set_ylim(-(tall / 2) * 0.9 - 0.8, (tall / 2) * 0.9 + 1.0 + (0.5 if legend else 0))
        ax.set_axis_off()
        fig.tight_layout()
        fmt = path.suffix.lower().lstrip(".")
        # text stays text in an SVG: a reader can search it for a task id
        with matplotlib.rc_context({"svg.fonttype": "none"}), atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=150 if fmt == "png" else None)
    finally:
        plt.close(fig)
