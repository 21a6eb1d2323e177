"""Table 7 analogue: convergence metrics of training runs against the exact optimum J*.

Definitions (docs/reproduction.md repeats them):

- **converged at**: the first evaluation from which the greedy plan's J equals J* at every
  later evaluation of the run; reported in training episodes, env steps and wall seconds.
  A run that never gets there has not converged (it counts against the success rate).
- **stability**: mean |J_episode − J*| over the training episodes after convergence, where
  J_episode is the cost (−return, unshaped) of an ε-greedy training episode in the env. The
  metrics rows carry it per evaluation window (``train_deviation``: the mean over that
  window's episodes; the windows hold equally many episodes), so the stability is the mean
  of the rows after the converged one. An episode cut off by the step limit counts with the
  cost it ran up.
- **late deviation**: the same mean over the last quarter of a run's training episodes,
  whether or not it converged, so that runs which never reach J* can be compared too.
- **final gap**: (J_plan − J*) / J* of the greedy plan at the end of the run; inf when the
  greedy rollout does not finish.

Over seeds we report the median and the inter-quartile range (25th–75th percentile).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hrcd.basics.files import write_atomic
from hrcd.planning.plan import at_optimum, gap

__all__ = [
    "TABLE7_HEADER",
    "RunSummary",
    "converged_episode",
    "markdown_table7",
    "summarize_run",
    "table7",
    "table7_cells",
    "write_table7",
]


@dataclass(frozen=True)
class RunSummary:
    """One training run, reduced to the Table 7 quantities."""

    algo: str
    seed: int
    converged: bool
    episodes: float
    """Training episodes until convergence (NaN if not converged)."""
    env_steps: float
    seconds: float
    stability: float
    """Mean |J_episode − J*| after convergence (NaN if not converged or nothing after)."""
    late_deviation: float
    """Mean |J_episode − J*| over the last quarter of the run's episodes, converged or not."""
    final_objective: float
    """J of the run's plan, its best evaluated policy's (inf if no rollout finished)."""
    final_gap: float
    episodes_run: int
    seconds_run: float

    def to_dict(self) -> dict[str, float | int | str | bool]:
        return asdict(self)


def converged_episode(metrics: Sequence[dict[str, float]], optimum: float) -> int | None:
    """The episode of the first evaluation from which every later plan is at J*."""
    first: int | None = None
    for row in metrics:
        j = row["plan_objective"]
        at_opt = at_optimum(j, optimum)
        if at_opt and first is None:
            first = int(row["episode"])
        elif not at_opt:
            first = None
    return first


def _mean_deviation(rows: Sequence[dict[str, float]]) -> float:
    vals = [r.get("train_deviation", math.nan) for r in rows]
    vals = [v for v in vals if not math.isnan(v)]
    return float(np.mean(vals)) if vals else math.nan


def summarize_run(
    algo: str,
    seed: int,
    metrics: Sequence[dict[str, float]],
    optimum: float,
    final_objective: float | None,
) -> RunSummary:
    ep = converged_episode(metrics, optimum)
    nan = math.nan
    final = math.inf if final_objective is None else final_objective
    last = metrics[-1] if metrics else {"episode": 0, "wall_seconds": 0.0}
    at = next((r for r in metrics if r["episode"] == ep), None)
    late_from = 0.75 * last["episode"]
    return RunSummary(
        algo,
        seed,
        converged=at is not None,
        episodes=nan if at is None else at["episode"],
        env_steps=nan if at is None else at["env_steps"],
        seconds=nan if at is None else at["wall_seconds"],
        stability=nan if ep is None else _mean_deviation([r for r in metrics if r["episode"] > ep]),
        late_deviation=_mean_deviation([r for r in metrics if r["episode"] > late_from]),
        final_objective=final,
        final_gap=gap(final, optimum),
        episodes_run=int(last["episode"]),
        seconds_run=float(last["wall_seconds"]),
    )


def _quartiles(xs: Sequence[float]) -> tuple[float, float, float]:
    vals = [x for x in xs if not math.isnan(x)]
    if not vals:
        return math.nan, math.nan, math.nan
    q1, med, q3 = np.percentile(vals, [25, 50, 75])
    return float(med), float(q1), float(q3)


TABLE7_COLUMNS = (
    "algo",
    "seeds",
    "success_rate",
    "episodes_median",
    "episodes_q1",
    "episodes_q3",
    "env_steps_median",
    "env_steps_q1",
    "env_steps_q3",
    "seconds_median",
    "seconds_q1",
    "seconds_q3",
    "stability_median",
    "stability_q1",
    "stability_q3",
    "late_deviation_median",
    "late_deviation_q1",
    "late_deviation_q3",
    "final_gap_median",
    "final_gap_q1",
    "final_gap_q3",
)


def table7(summaries: Sequence[RunSummary]) -> list[dict[str, float | str | int]]:
    """One row per algorithm (in first-seen order): success rate and median/IQR over seeds.

    Episodes, env steps, seconds and stability are over the seeds that converged; the late
    deviation and the final gap over all seeds (an unfinished rollout: an infinite gap).
    """
    rows: list[dict[str, float | str | int]] = []
    for algo in dict.fromkeys(s.algo for s in summaries):
        runs = [s for s in summaries if s.algo == algo]
        row: dict[str, float | str | int] = {
            "algo": algo,
            "seeds": len(runs),
            "success_rate": sum(s.converged for s in runs) / len(runs),
        }
        for key in ("episodes", "env_steps", "seconds", "stability", "late_deviation", "final_gap"):
            vals = [float(getattr(s, key)) for s in runs]
            if key == "final_gap":  # percentiles of values that may be inf: sort, don't average
                med, q1, q3 = (_order_stat(vals, q) for q in (0.5, 0.25, 0.75))
            else:
                med, q1, q3 = _quartiles(vals)
            row[f"{key}_median"], row[f"{key}_q1"], row[f"{key}_q3"] = med, q1, q3
        rows.append(row)
    return rows


def _order_stat(vals: Sequence[float], q: float) -> float:
    """A percentile by the nearest-rank rule (well defined when some values are inf)."""
    s = sorted(vals)
    return s[min(len(s) - 1, max(0, math.ceil(q * len(s)) - 1))]


def _cell(med: float, q1: float, q3: float, fmt: str) -> str:
    if math.isnan(med):
        return "—"
    if math.isinf(med):
        return "unfinished"

    def f(x: float) -> str:
        # a J a rounding error below J* is at it: no "-0.00%"
        return "∞" if math.isinf(x) else format(x if round(x, 9) else 0.0, fmt)

    return f"{f(med)} [{f(q1)}–{f(q3)}]"


TABLE7_HEADER = (
    "algo",
    "reached J*",
    "episodes to J*",
    "env steps to J*",
    "seconds to J*",
    "stability: mean abs(J_ep − J*) after",
    "abs(J_ep − J*), last quarter",
    "final gap",
)


def table7_cells(rows: Sequence[dict[str, float | str | int]]) -> list[list[str]]:
    """The Table 7 rows as text cells (TABLE7_HEADER's columns): median [IQR] over seeds."""
    out = []
    for r in rows:

        def q(key: str, fmt: str, r: dict[str, float | str | int] = r) -> str:
            return _cell(
                float(r[f"{key}_median"]), float(r[f"{key}_q1"]), float(r[f"{key}_q3"]), fmt
            )

        n = int(r["seeds"])
        reached = round(float(r["success_rate"]) * n)
        out.append(
            [
                str(r["algo"]),
                f"{reached}/{n}",
                q("episodes", ",.0f"),
                q("env_steps", ",.0f"),
                q("seconds", ".1f"),
                q("stability", ".2f"),
                q("late_deviation", ".2f"),
                q("final_gap", ".2%"),
            ]
        )
    return out


def markdown_table7(rows: Sequence[dict[str, float | str | int]]) -> str:
    """The Table 7 analogue as a markdown table."""
    lines = ["| " + " | ".join(TABLE7_HEADER) + " |", "|" + "---|" * len(TABLE7_HEADER)]
    lines += ["| " + " | ".join(cells) + " |" for cells in table7_cells(rows)]
    return "\n".join(lines) + "\n"


def write_table7(
    rows: Sequence[dict[str, float | str | int]], csv_path: Path, md_path: Path
) -> None:
    text = io.StringIO()
    w = csv.DictWriter(text, fieldnames=TABLE7_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    write_atomic(csv_path, text.getvalue())
    write_atomic(md_path, markdown_table7(rows))
