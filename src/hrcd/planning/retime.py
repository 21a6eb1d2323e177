"""Earliest-start retiming: the best schedule that keeps given task orders.

A learned rollout carries its plan as the order in which each agent started its tasks; its
walking time is not the plan's. Retiming starts every task as soon as its agent is free
(and, for a robot, has changed to the task's tool where it must), its predecessors have
ended and the last task of its zone so far has ended: any feasible schedule with the same
orders starts every task no earlier.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from hrcd.planning.plan import Plan, ScheduledTask, ScheduleError, entry_agent, make_plan
from hrcd.product import Product

__all__ = ["manual_plan", "retime", "retime_sequence"]


def retime(product: Product, orders: Mapping[str, Sequence[str]]) -> Plan:
    """The earliest-start schedule of per-agent task orders, by agent id (the pair's:
    ``human``, ``robot``). The agents take turns in team order, each starting its next task
    once that task's predecessors are placed; zones are entered in that order."""
    known = {a.id for a in product.team}
    stray = next((who for who in orders if who not in known), None)
    if stray is not None:
        raise ScheduleError(f"the task orders name '{stray}', who is not on the team")
    queues = {a.id: list(orders.get(a.id, ())) for a in product.team}
    listed = [t for q in queues.values() for t in q]
    if sorted(listed) != sorted(t.id for t in product.tasks):
        raise ScheduleError("the task orders must list every task exactly once")
    placed: set[str] = set()
    starts: list[tuple[str, str]] = []
    while any(queues.values()):
        progressed = False
        for who, q in queues.items():
            if q and all(p in placed for p in product.task(q[0]).after):
                placed.add(q[0])
                starts.append((q.pop(0), who))
                progressed = True
        if not progressed:
            heads = ", ".join(f"{who}: '{q[0]}'" for who, q in queues.items() if q)
            raise ScheduleError(f"the task orders wait on each other ({heads})")
    return retime_sequence(product, starts)


def retime_sequence(product: Product, starts: Sequence[tuple[str, str]]) -> Plan:
    """The earliest-start schedule of the tasks taken in the order ``starts`` lists them as
    (task, agent id). With one task order per agent and per zone this is the best schedule
    keeping those orders; each tool change sits right before its task."""
    if sorted(t for t, _ in starts) != sorted(t.id for t in product.tasks):
        raise ScheduleError("the task orders must list every task exactly once")
    team = {a.id: a for a in product.team}
    free = dict.fromkeys(team, 0)
    mounted = {a.id: a.start_tool for a in product.team}
    zone_free: dict[str, int] = {}
    end: dict[str, int] = {}
    out: list[ScheduledTask] = []
    for task_id, agent_id in starts:
        agent = team.get(agent_id)
        if agent is None:
            raise ScheduleError(f"task '{task_id}': '{agent_id}' is not on the team")
        task = product.task(task_id)
        spec = product.spec_of(task, agent)
        if spec is None:
            said = entry_agent(product, agent_id) or f"the {agent.kind}"
            raise ScheduleError(f"task '{task_id}': {said} cannot do it")
        missing = [p for p in task.after if p not in end]
        if missing:
            raise ScheduleError(f"task '{task_id}' is listed before '{missing[0]}' it needs")
        ready = free[agent_id]
        if agent.kind == "robot" and task.tool is not None and task.tool != mounted[agent_id]:
            ready += agent.tool_change
            mounted[agent_id] = task.tool
        start = max([ready, zone_free.get(task.zone or "", 0), *(end[p] for p in task.after)])
        end[task_id] = free[agent_id] = start + spec.duration
        if task.zone is not None:
            zone_free[task.zone] = end[task_id]
        out.append(
            ScheduledTask(task_id, agent.kind, start, end[task_id], entry_agent(product, agent_id))
        )
    return make_plan(product, out)


def manual_plan(product: Product) -> Plan:
    """Every task by the first human of the team, in a precedence-respecting order (the
    manual-only baseline)."""
    human = next((a for a in product.team if a.kind == "human"), None)
    if human is None:
        raise ScheduleError("the team has no human, no manual-only plan")
    tasks = sorted(product.tasks, key=lambda t: (t.level, product.index[t.id]))
    cannot = next((t.id for t in tasks if product.spec_of(t, human) is None), None)
    if cannot is not None:
        raise ScheduleError(f"task '{cannot}': the human cannot do it, no manual-only plan")
    return retime(product, {human.id: [t.id for t in tasks]})
