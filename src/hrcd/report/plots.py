"""Figures: the Fig. 9-style learning curve of a run."""

from __future__ import annotations

from pathlib import Path

__all__ = ["learning_curve"]


def learning_curve(
    metrics: list[dict[str, float]], optimum: float, path: Path, title: str = ""
) -> None:
    """Cost per episode (−training return) and the greedy plan's J, with J* as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
