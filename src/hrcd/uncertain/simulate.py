"""Strategies run on the same failure draws (common random numbers), and their statistics.

Every strategy sees the same ``(episodes, tasks)`` table of the unit each robot attempt
would fail on, so differences between strategies are not sampling noise between draws. A
strategy is deterministic given a draw, so each distinct draw is run once and its result
reused (small products repeat draws a lot: the paper module at ``fail_scale`` 4 has 21
distinct ones in 20,000).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from hrcd.basics.limits import TooLargeError
from hrcd.planning.plan import Plan
from hrcd.planning.solve import solve
from hrcd.product import Product
from hrcd.uncertain.dp import DEFAULT_MAX_STATES, ExpectedDP
from hrcd.uncertain.process import Model
from hrcd.uncertain.strategies import (
    Clairvoyant,
    Episode,
    OptimalPolicy,
    QueuePolicy,
    ReplanPolicy,
    Strategy,
    run_episode,
)

__all__ = [
    "BUILT_IN",
    "Outcomes",
    "Simulation",
    "StrategyStats",
    "simulate",
]

BUILT_IN = ("static", "replan", "optimal", "clairvoyant")

Outcomes = tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.int64]]
"""Per episode: J, makespan, takeovers."""
Runner = Callable[[Model, npt.NDArray[np.int64]], Outcomes]
"""A strategy from outside this package (a trained policy): the draws → its outcomes."""


@dataclass(frozen=True)
class StrategyStats:
    mean: float
    ci95: float
    """Half-width of the 95 % confidence interval of the mean (normal approximation)."""
    p50: float
    p95: float
    makespan_mean: float
    takeover_share: float
    """Share of episodes in which at least one robot attempt failed."""
    objectives: npt.NDArray[np.float64]
    """J of each episode (NaN where a learned policy did not finish)."""
    finished_share: float = 1.0
    """Share of episodes finished (below 1 only for a learned policy that stalls; the other
    numbers are over the finished ones, NaN if none)."""

    def to_json(self) -> dict[str, float | None]:
        def num(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "mean": num(self.mean),
            "ci95": num(self.ci95),
            "p50": num(self.p50),
            "p95": num(self.p95),
            "makespan_mean": num(self.makespan_mean),
            "takeover_share": self.takeover_share,
            "finished_share": self.finished_share,
        }


@dataclass(frozen=True)
class Simulation:
    product: str
    fail_scale: float
    episodes: int
    seed: int
    strategies: dict[str, StrategyStats]
    expected_optimum: float | None
    """E[J]* from the dynamic programme, where it was run."""
    deterministic_objective: float
    notes: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "product": self.product,
            "fail_scale": self.fail_scale,
            "episodes": self.episodes,
            "seed": self.seed,
            "expected_optimum": self.expected_optimum,
            "deterministic_objective": self.deterministic_objective,
            "strategies": {k: v.to_json() for k, v in self.strategies.items()},
            "notes": list(self.notes),
        }


def stats(outcomes: Outcomes) -> StrategyStats:
    j_all, span_all, takeovers = outcomes
    ok = np.isfinite(j_all)
    j, span, n = j_all[ok], span_all[ok], int(ok.sum())
    nan = math.nan
    sd = float(j.std(ddof=1)) if n > 1 else 0.0
    return StrategyStats(
        mean=float(j.mean()) if n else nan,
        ci95=1.96 * sd / math.sqrt(n) if n else nan,
        p50=float(np.percentile(j, 50)) if n else nan,
        p95=float(np.percentile(j, 95)) if n else nan,
        makespan_mean=float(span.mean()) if n else nan,
        takeover_share=float((takeovers > 0).mean()),
        objectives=j_all,
        finished_share=n / len(j_all),
    )


Progress = Callable[[str, int, int], None]
"""Called as (strategy, distinct draws done, distinct draws) while a strategy runs."""


def run_strategy(
    model: Model,
    strategy: Strategy,
    draws: npt.NDArray[np.int64],
    progress: Callable[[int, int], None] | None = None,
) -> Outcomes:
    """``strategy`` on every draw (each distinct draw once)."""
    return _per_draw(draws, lambda row: run_episode(model, strategy, row), progress)


def run_clairvoyant(
    model: Model,
    draws: npt.NDArray[np.int64],
    progress: Callable[[int, int], None] | None = None,
    notes: list[str] | None = None,
) -> Outcomes:
    bound = Clairvoyant(model)
    out = _per_draw(draws, bound.episode, progress)
    if bound.unproven and notes is not None:
        notes.append(
            f"clairvoyant: {bound.unproven:,} distinct draw(s) not proven optimal in "
            f"{bound.time_limit:g} s each count at CP-SAT's lower bound (still a bound)"
        )
    return out


def _per_draw(
    draws: npt.NDArray[np.int64],
    episode: Callable[[Any], Episode],
    progress: Callable[[int, int], None] | None,
) -> Outcomes:
    unique, inverse = np.unique(draws, axis=0, return_inverse=True)
    eps = []
    for i, row in enumerate(unique):
        eps.append(episode(row))
        if progress is not None and (i % 64 == 63 or i == len(unique) - 1):
            progress(i + 1, len(unique))
    inv = inverse.reshape(-1)
    j = np.array([e.objective for e in eps])[inv]
    span = np.array([e.makespan for e in eps], dtype=np.int64)[inv]
    take = np.array([e.takeovers for e in eps], dtype=np.int64)[inv]
    return j, span, take


def simulate(
    product: Product,
    strategies: Iterable[str] = ("static", "replan", "optimal"),
    *,
    episodes: int = 10_000,
    seed: int = 0,
    fail_scale: float = 1.0,
    runners: Mapping[str, Runner] | None = None,
    plan: Plan | None = None,
    max_states: int = DEFAULT_MAX_STATES,
    progress: Progress | None = None,
) -> Simulation:
    """Run ``strategies`` (built-in names) and ``runners`` (outside strategies by name) on
    the same ``episodes`` draws; ``clairvoyant`` is always added. ``plan`` is the
    deterministic optimum (solved if not given)."""
    model = Model(product, fail_scale)
    plan = plan or solve(model.product)
    draws = model.draw(episodes, seed)
    names = list(dict.fromkeys([*strategies, "clairvoyant"]))
    unknown = [x for x in names if x not in BUILT_IN]
    if unknown:
        raise ValueError(f"unknown strategy '{unknown[0]}' (built in: {', '.join(BUILT_IN)})")
    dp: ExpectedDP | None = None
    notes: list[str] = []
    if "optimal" in names:
        dp = ExpectedDP(model, max_states=max_states)
        try:
            dp.value()
        except TooLargeError:
            dp = None
            names.remove("optimal")
            notes.append(
                f"optimal left out: the exact policy needs more than {max_states:,} states "
                "(hrcd solve --expected gives a failure-aware plan instead)"
            )

    def tick(name: str) -> Callable[[int, int], None] | None:
        return None if progress is None else (lambda i, n: progress(name, i, n))

    out: dict[str, StrategyStats] = {}
    for name in names:
        if name == "clairvoyant":
            res = run_clairvoyant(model, draws, tick(name), notes)
        elif name == "static":
            res = run_strategy(model, QueuePolicy.of_plan(model, plan), draws, tick(name))
        elif name == "replan":
            res = run_strategy(model, ReplanPolicy(model, plan), draws, tick(name))
        else:
            assert dp is not None
            res = run_strategy(model, OptimalPolicy(dp), draws, tick(name))
        out[name] = stats(res)
    for name, runner in (runners or {}).items():
        if progress is not None:
            progress(name, 0, 1)
        out[name] = stats(runner(model, draws))
        if progress is not None:
            progress(name, 1, 1)
    return Simulation(
        product=product.name,
        fail_scale=fail_scale,
        episodes=episodes,
        seed=seed,
        strategies=out,
        expected_optimum=dp.value() if dp is not None else None,
        deterministic_objective=plan.objective,
        notes=tuple(notes),
    )
