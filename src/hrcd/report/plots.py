"""Figures (PNG, via matplotlib's Agg backend): learning curves and the plan's Gantt chart."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hrcd.basics.algorithms import ALGORITHMS
from hrcd.basics.files import atomic_path
from hrcd.basics.numbers import fmt_num
from hrcd.planning.line import LinePlan
from hrcd.planning.plan import Plan
from hrcd.product import Product

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "comparison_curves",
    "fail_sweep",
    "frame_strip",
    "gantt_chart",
    "learning_curve",
    "objective_histogram",
    "station_loads",
    "zero_shot_curve",
]

ROLE_COLORS = {"human": "#f2a541", "robot": "#3c8dbc"}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Figure, path: Path) -> None:
    """Write atomically: a reader never sees half a PNG."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        _pyplot().close(fig)


def learning_curve(
    metrics: list[dict[str, float]], optimum: float, path: Path, title: str = ""
) -> None:
    """Cost per episode (−training return) and the greedy plan's J, with J* as a line."""
    plt = _pyplot()
    ep = [m["episode"] for m in metrics]
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    ax.plot(
        ep,
        [-m["train_return"] for m in metrics],
        color="0.6",
        lw=1,
        label="training episodes: cost (−return)",
    )
    plan = [m["plan_objective"] for m in metrics]
    ax.plot(
        ep,
        plan,  # NaN where the greedy rollout did not finish: a gap in the line
        color="tab:blue",
        lw=2,
        label="greedy plan J (walking removed)",
    )
    ax.axhline(optimum, color="tab:red", ls="--", lw=1.5, label=f"J* = {optimum:g} (CP-SAT)")
    ax.set_xlabel("training episode")
    ax.set_ylabel("cost")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def zero_shot_curve(
    rows: list[dict[str, float]], held_out: int, path: Path, title: str = ""
) -> None:
    """A run on many products: the held-out products' median and worst finished gap to J*
    (zero-shot) per evaluation, and how many of them finish."""
    plt = _pyplot()
    ep = [r["episode"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)

    def pct(key: str) -> list[float]:  # inf (half or more do not finish) as a gap in the line
        return [100 * r[key] if math.isfinite(r[key]) else math.nan for r in rows]

    ax.plot(ep, pct("median_gap"), color="tab:blue", lw=2, label="median gap to J*")
    ax.plot(ep, pct("worst_gap"), color="tab:orange", lw=1.2, label="worst finished gap")
    ax.set_xlabel("training episode")
    ax.set_ylabel("gap to J* (%)")
    done = ax.twinx()
    done.step(ep, [r["finished"] for r in rows], where="post", color="0.5", lw=1, ls=":")
    done.set_ylim(0, max(1, held_out) * 1.05)
    done.set_ylabel(f"held-out products finished (of {held_out})", color="0.4")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def _on_grid(
    runs: Sequence[Sequence[dict[str, float]]], key: str, sign: float
) -> tuple[np.ndarray, np.ndarray]:
    """The runs' ``key`` on the union of their evaluation episodes, a row per run.

    A run that stopped early (its plan stayed at J*) holds its last value; before a run's
    first evaluation, and where the greedy rollout did not finish, the value is NaN.
    """
    grid = np.array(sorted({r["episode"] for run in runs for r in run}))
    out = np.full((len(runs), len(grid)), np.nan)
    for i, run in enumerate(runs):
        if not run:
            continue
        ep = np.array([r["episode"] for r in run])
        val = np.array([sign * r[key] for r in run])
        at = np.searchsorted(ep, grid, side="right") - 1  # the latest evaluation so far
        ok = at >= 0
        out[i, ok] = val[at[ok]]
    return grid, out


def comparison_curves(
    metrics: Mapping[str, Sequence[Sequence[dict[str, float]]]],
    optimum: float,
    path: Path,
    title: str = "",
) -> None:
    """The Fig. 9 analogue over seeds: per algorithm the median and the IQR band of
    (left) the cost of the training episodes and (right) the greedy plan's J; J* as a line.
    Quantiles at an episode are over the runs that have a value there (NaN left out)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110, sharey=True)
    panels = (
        ("train_return", -1.0, "training episodes: cost (−return)"),
        ("plan_objective", 1.0, "greedy plan J (walking removed)"),
    )
    import warnings

    for ax, (key, sign, label) in zip(axes, panels, strict=True):
        for algo, runs in metrics.items():
            runs = [r for r in runs if r]
            if not runs:
                continue
            grid, vals = _on_grid(runs, key, sign)
            with warnings.catch_warnings():  # all-NaN columns: no runs there yet
                warnings.simplefilter("ignore", RuntimeWarning)
                q1, med, q3 = np.nanpercentile(vals, [25, 50, 75], axis=0)
            color = ALGORITHMS[algo].color if algo in ALGORITHMS else None
            ax.plot(grid, med, color=color, lw=1.8, label=f"{algo} median ({len(runs)} seeds)")
            ax.fill_between(grid, q1, q3, color=color, alpha=0.25, lw=0)
        ax.axhline(optimum, color="tab:red", ls="--", lw=1.3, label=f"J* = {optimum:g}")
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("training episode")
        ax.legend(loc="upper right", fontsize=8)
    axes[0].set_ylabel("cost (band: inter-quartile range over seeds)")
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def _boundaries(product: Product, plan: Plan) -> list[tuple[float, str]]:
    """(time, label): when the last task of each level (layered) or DAG layer ends."""
    ends: dict[int, int] = {}
    for e in plan.schedule:
        lvl = product.task(e.task).level
        ends[lvl] = max(ends.get(lvl, 0), e.end)
    word = "level" if product.mode == "layered" else "layer"
    return [(ends[k] * product.step_seconds, f"{word} {k + 1}") for k in sorted(ends)]


def gantt_chart(product: Product, plan: Plan, path: Path, title: str = "") -> None:
    """One lane per agent (the pair's: human and robot), one bar per task with its name, a
    robot's tool changes as grey bars, times in seconds, and a dashed line where each level
    (layered) or DAG layer is finished."""
    plt = _pyplot()
    s = product.step_seconds
    span = max(plan.makespan * s, s)
    lanes = [a.id for a in product.team]
    height = 1.6 + 0.9 * len(lanes)
    fig, ax = plt.subplots(figsize=(max(8.0, min(16.0, 0.35 * len(plan.schedule) + 6)), height))
    fig.set_dpi(110)

    def bar(lane: int, start: int, end: int, color: str, name: str, **style: Any) -> None:
        y = len(lanes) - 1 - lane
        x, w = start * s, (end - start) * s
        ax.broken_barh([(x, w)], (y - 0.38, 0.76), facecolor=color, edgecolor="k", **style)
        # a label that does not fit its bar is shortened rather than spilling over
        room = max(1, math.floor(w / span * fig.get_figwidth() * 10.5))
        text = name if len(name) <= room else name[: max(1, room - 1)] + "…"
        ax.text(x + w / 2, y, text, ha="center", va="center", fontsize=7)

    for e in plan.schedule:
        if e.who in lanes:
            bar(lanes.index(e.who), e.start, e.end, ROLE_COLORS[e.role], product.task(e.task).name)
    for c in plan.tool_changes or ():
        if c.end > c.start:
            bar(lanes.index(c.agent), c.start, c.end, "0.8", f"→ {c.tool}", hatch="//")
    for t, label in _boundaries(product, plan):
        ax.axvline(t, color="0.35", ls=":", lw=0.9)
        ax.text(t, len(lanes) - 0.45, label, rotation=90, fontsize=6, ha="right", va="top")
    ax.set_yticks(range(len(lanes)), list(reversed(lanes)))
    ax.set_ylim(-0.6, len(lanes) - 0.4)
    ax.set_xlim(0, span * 1.01)
    ax.set_xlabel("time (s)")
    ax.set_title(title or f"{product.name}: J = {plan.objective:g}, {plan.makespan * s:g} s")
    ax.grid(axis="x", color="0.9")
    ax.set_axisbelow(True)
    fig.tight_layout()
    _save(fig, path)


def station_loads(product: Product, plan: LinePlan, path: Path) -> None:
    """The balance of a line plan: per station, each agent's busy time and the station's
    makespan against the cycle time (dashed), the layout under each station."""
    plt = _pyplot()
    s = product.step_seconds
    fig, ax = plt.subplots(figsize=(max(6.0, min(16.0, 1.0 + 0.9 * len(plan.stations))), 3.6))
    fig.set_dpi(110)
    width = 0.8
    for k, st in enumerate(plan.stations):
        busy: dict[str, int] = {}
        for e in st.plan.schedule:
            busy[e.who] = busy.get(e.who, 0) + e.end - e.start
        lanes = sorted(busy)
        w = width / max(1, len(lanes))
        for j, who in enumerate(lanes):
            role = next(e.role for e in st.plan.schedule if e.who == who)
            x = k - width / 2 + w * (j + 0.5)
            ax.bar(x, busy[who] * s, w * 0.92, color=ROLE_COLORS[role], edgecolor="k", lw=0.5)
            if len(plan.stations) <= 16:
                ax.text(x, busy[who] * s, who, rotation=90, fontsize=6, ha="center", va="bottom")
        ax.plot([k - width / 2, k + width / 2], [st.makespan * s] * 2, color="k", lw=1.6)
    ax.axhline(plan.cycle_time * s, color="#b3261e", ls="--", lw=1.0)
    ax.text(
        len(plan.stations) - 0.5,
        plan.cycle_time * s,
        " cycle",
        color="#b3261e",
        fontsize=8,
        va="bottom",
        ha="right",
    )
    ax.set_xticks(
        range(len(plan.stations)),
        [f"{st.station}\n{st.layout}" for st in plan.stations],
        fontsize=7,
    )
    ax.set_ylabel("time (s)")
    ax.set_title(
        f"{len(plan.stations)} stations, cycle time {fmt_num(plan.cycle_time * s)} s, "
        f"J = {fmt_num(plan.objective)} (bars: each agent's work; black: the makespan)",
        fontsize=9,
    )
    ax.set_ylim(0, plan.cycle_time * s * 1.12)
    fig.tight_layout()
    _save(fig, path)


def frame_strip(
    frames: Sequence[np.ndarray], path: Path, title: str = "", max_frames: int = 12
) -> None:
    """Pictures of a grid-world rollout: the steps where the picture changed, at most
    ``max_frames`` of them evenly spread (always the first and the last), labelled by step.
    Colours: grey pending, yellow ready, orange active, red faulty, pale green done; the
    human is the blue square, the robot the green one."""
    plt = _pyplot()
    changed = [
        t for t in range(len(frames)) if t == 0 or not np.array_equal(frames[t], frames[t - 1])
    ]
    if len(changed) > max_frames:
        pick = np.linspace(0, len(changed) - 1, max_frames).round().astype(int)
        changed = [changed[i] for i in pick]
    cols = min(6, len(changed))
    rows = math.ceil(len(changed) / cols)
    h, w = frames[0].shape[:2]
    fig, axes = plt.subplots(
        rows, cols, figsize=(cols * (0.9 + w / 70), rows * (0.5 + h / 70)), dpi=110, squeeze=False
    )
    for ax in axes.flat:
        ax.set_axis_off()
    for ax, t in zip(axes.flat, changed, strict=False):
        ax.imshow(frames[t])
        ax.set_title(f"step {t}", fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)


STRATEGY_STYLE = {
    "static": ("#7f7f7f", "-"),
    "replan": ("#3c8dbc", "-"),
    "optimal": ("#2ca02c", "-"),
    "clairvoyant": ("#9467bd", ":"),
}


def fail_sweep(
    scales: Sequence[float],
    means: Mapping[str, Sequence[float]],
    manual: float,
    path: Path,
    title: str = "",
) -> None:
    """E[J] against the failure scale, one line per strategy, manual-only as a level line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for name, ys in means.items():
        color, style = STRATEGY_STYLE.get(name, (None, "--"))
        ax.plot(scales, ys, style, color=color, marker="o", ms=3, label=name)
    ax.axhline(manual, color="#d62728", lw=1, ls="--", label="manual only")
    ax.set_xlabel("failure scale K (every fail_prob × K, capped at 0.99)")
    ax.set_ylabel("E[J]")
    ax.set_title(title or "Expected J under robot failures")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)


def objective_histogram(objectives: Mapping[str, Any], path: Path, title: str = "") -> None:
    """Histogram of J per strategy over the simulated episodes."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    finite = {
        k: a[np.isfinite(a)] for k, v in objectives.items() if (a := np.asarray(v, float)).size
    }
    finite = {k: a for k, a in finite.items() if a.size}  # a policy that never finished: none
    lo = min((float(a.min()) for a in finite.values()), default=0.0)
    hi = max((float(a.max()) for a in finite.values()), default=1.0)
    bins = np.linspace(lo, hi if hi > lo else lo + 1, 40)
    for name, a in finite.items():
        color, _style = STRATEGY_STYLE.get(name, (None, "--"))
        ax.hist(a, bins=bins, histtype="step", color=color, label=name)
    ax.set_xlabel("J of an episode")
    ax.set_ylabel("episodes")
    ax.set_title(title or "J over the simulated episodes")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
