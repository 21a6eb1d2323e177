"""``hrcd solve --expected``: the minimum of E[J] and how its policy differs from the plan.

For products whose process fits the dynamic programme (about 12 tasks; the limit is its
state count), E[J]* is exact. Above that, hrcd gives a failure-aware *a-priori* plan: the
better, by simulated E[J] on common draws, of the deterministic optimum and the optimum of
the *expected-value product* (every robot task that can fail costs and takes what its
attempt plus the human's expected takeover cost and take), both run as ``static``. Its
E[J] is an estimate with a confidence interval and an upper bound on E[J]*, and is said to
be so.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from hrcd.basics.limits import TooLargeError
from hrcd.planning.plan import Plan, ScheduledTask
from hrcd.planning.solve import solve
from hrcd.product import Product, RoleSpec, Task
from hrcd.uncertain.dp import DEFAULT_MAX_STATES, ExpectedDP
from hrcd.uncertain.process import IDLE, Model
from hrcd.uncertain.simulate import run_strategy
from hrcd.uncertain.strategies import OptimalPolicy, QueuePolicy, run_episode

__all__ = ["Departure", "ExpectedResult", "expected_optimum"]

APRIORI_EPISODES = 4000


@dataclass(frozen=True)
class Departure:
    task: str
    plan: ScheduledTask
    policy: ScheduledTask


@dataclass(frozen=True)
class ExpectedResult:
    product: str
    fail_scale: float
    expected_objective: float
    deterministic_objective: float
    method: str
    """``dp`` (exact) or ``a-priori`` (a plan run as static, E[J] simulated)."""
    states: int | None
    first_decisions: dict[str, str | None]
    """What each agent (by id; the pair's: human, robot) starts at step 0 (None: waits)."""
    static_expected: float
    """E[J] of the deterministic optimum run as static (exact with ``dp``)."""
    ci95: float | None
    """Half-width of the confidence interval of a simulated E[J] (``a-priori``)."""
    nominal: tuple[ScheduledTask, ...]
    """What the policy does when nothing fails."""
    departures: tuple[Departure, ...]
    """Tasks the policy (when nothing fails) gives another role or start than the plan."""
    plan: Plan
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "product": self.product,
            "fail_scale": self.fail_scale,
            "expected_objective": self.expected_objective,
            "deterministic_objective": self.deterministic_objective,
            "method": self.method,
            "states": self.states,
            "first_decisions": self.first_decisions,
            "static_expected_objective": self.static_expected,
            "departures": [
                {
                    "task": d.task,
                    "plan": _entry(d.plan),
                    "policy": _entry(d.policy),
                }
                for d in self.departures
            ],
        }
        if self.ci95 is not None:
            out["ci95"] = self.ci95
        if self.note:
            out["note"] = self.note
        return out


def _entry(e: ScheduledTask) -> dict[str, Any]:
    return {"role": e.role} | ({"agent": e.agent} if e.agent else {}) | {"start": e.start}


def expected_optimum(
    product: Product,
    fail_scale: float = 1.0,
    *,
    max_states: int = DEFAULT_MAX_STATES,
    time_limit: float | None = None,
    seed: int = 0,
) -> ExpectedResult:
    model = Model(product, fail_scale)
    plan = solve(model.product, time_limit)
    static = QueuePolicy.of_plan(model, plan)
    dp = ExpectedDP(model, max_states=max_states)
    try:
        value = dp.value()
    except TooLargeError:
        return _a_priori(model, plan, fail_scale, max_states, time_limit, seed)
    static_value = ExpectedDP(model, policy=static).value()
    first = dp.decide(model.initial)
    trace: list[ScheduledTask] = []
    run_episode(model, OptimalPolicy(dp), model.never_fails(), trace)
    return ExpectedResult(
        product=product.name,
        fail_scale=fail_scale,
        expected_objective=value,
        deterministic_objective=plan.objective,
        method="dp",
        states=dp.states,
        first_decisions=_first_tasks(model, trace, dict(zip(model.agent_ids, first, strict=True))),
        static_expected=static_value,
        ci95=None,
        nominal=tuple(trace),
        departures=_departures(plan, trace),
        plan=plan,
    )


def _first_tasks(
    model: Model, trace: list[ScheduledTask], decisions: dict[str, int] | None = None
) -> dict[str, str | None]:
    """What each agent does first: the task it starts at step 0, or the one a tool change
    at step 0 is the first step of (None: it waits). ``decisions`` are the policy's at the
    start (a task index, IDLE, or a tool change); without them the nominal ``trace`` says."""
    out: dict[str, str | None] = {}
    for aid in model.agent_ids:
        mine = sorted((e for e in trace if e.who == aid), key=lambda e: e.start)
        first = mine[0] if mine else None
        k = None if decisions is None else decisions[aid]
        if k is not None:
            if k >= 0:
                out[aid] = model.ids[k]
            else:  # waits, or changes tool for its next task
                out[aid] = None if k == IDLE or first is None else first.task
            continue
        agent = model.product.agent(aid)
        changes_first = (
            first is not None
            and agent.kind == "robot"
            and model.product.task(first.task).tool not in (None, agent.start_tool)
            and first.start == agent.tool_change
        )
        out[aid] = first.task if first and (first.start == 0 or changes_first) else None
    return out


def _departures(plan: Plan, trace: list[ScheduledTask]) -> tuple[Departure, ...]:
    at = {e.task: e for e in plan.schedule}
    return tuple(
        Departure(e.task, at[e.task], e)
        for e in sorted(trace, key=lambda e: (e.start, e.task))
        if (e.who, e.start) != (at[e.task].who, at[e.task].start)
    )


def expected_value_product(model: Model) -> Product:
    """The product in which each robot's attempt on a task that can fail costs and takes
    its expected attempt plus the expected takeover (by the team's cheapest human for that
    rest): no failures left."""
    p = model.product
    tasks: list[Task] = []
    for k, t in enumerate(p.tasks):
        robots = [a for a in model.robots if (s := model.specs[a][k]) and s.fail_prob > 0]
        if not robots:
            tasks.append(t)
            continue
        by = dict(t.by)
        for a in robots:
            cost = dur = 0.0
            for prob, d, left, c in model.attempts[a][k]:
                tc, td = min(
                    (model.takeover[h][k][left] for h in model.humans if model.can[h][k]),
                    default=(0.0, 0),
                )
                cost += prob * (c + tc)
                dur += prob * (d + td)
            spec = model.specs[a][k]
            assert spec is not None
            by[model.agent_ids[a]] = RoleSpec(cost, max(1, round(dur)), spec.multiplier)
        if p.is_pair:
            tasks.append(dataclasses.replace(t, robot=by["robot"]))
        else:
            tasks.append(dataclasses.replace(t, by=tuple(by.items())))
    return dataclasses.replace(p, tasks=tuple(tasks))


def _a_priori(
    model: Model,
    plan: Plan,
    fail_scale: float,
    max_states: int,
    time_limit: float | None,
    seed: int,
) -> ExpectedResult:
    aware = solve(expected_value_product(model), time_limit)
    draws = model.draw(APRIORI_EPISODES, seed)
    results = []
    for candidate in (plan, aware):
        j, _, _ = run_strategy(model, QueuePolicy.of_plan(model, candidate), draws)
        results.append((float(j.mean()), 1.96 * float(j.std(ddof=1)) / np.sqrt(len(j)), candidate))
    static_mean = results[0][0]
    mean, ci, best = min(results, key=lambda x: x[0])
    trace: list[ScheduledTask] = []
    run_episode(model, QueuePolicy.of_plan(model, best), model.never_fails(), trace)
    first = _first_tasks(model, trace)
    return ExpectedResult(
        product=model.product.name,
        fail_scale=fail_scale,
        expected_objective=mean,
        deterministic_objective=plan.objective,
        method="a-priori",
        states=None,
        first_decisions=first,
        static_expected=static_mean,
        ci95=ci,
        nominal=tuple(trace),
        departures=_departures(plan, trace),
        plan=plan,
        note=(
            f"the exact optimum needs more than {max_states:,} states; E[J] is that of a "
            f"fixed plan (the {'expected-value' if best is aware else 'deterministic'} "
            f"optimum, run as static), estimated on {APRIORI_EPISODES:,} draws: an upper "
            "bound on E[J]*"
        ),
    )
