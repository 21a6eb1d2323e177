"""Team sizes compared on one product: the optimum with one, two ... humans and robots
(``hrcd solve PRODUCT --compare-teams``), which is what a plant asks before it buys a
second robot or staffs a second operator."""

from __future__ import annotations

from dataclasses import dataclass, replace

from hrcd.planning.plan import Plan
from hrcd.planning.solve import solve
from hrcd.product import DEFAULT_TEAM, Agent, Product

__all__ = ["TeamRow", "compare_teams", "compositions"]


@dataclass(frozen=True)
class TeamRow:
    """One team composition of a product and its optimum."""

    label: str
    """``1H+2R``: its humans and robots."""
    agents: tuple[str, ...]
    plan: Plan | None
    """None where some task has nobody in this composition who can do it."""
    why: str = ""


def compositions(product: Product) -> list[tuple[str, tuple[Agent, ...]]]:
    """The team sizes a plant compares: every count of humans and of robots up to the
    product's own team, taking its agents in file order (1H+1R is its first human and first
    robot). A product of the human-robot pair is compared with copies of its two agents,
    up to two of each (``human2``, ``robot2``)."""
    humans = [a for a in product.team if a.kind == "human"]
    robots = [a for a in product.team if a.kind == "robot"]
    if product.team == DEFAULT_TEAM:
        humans.append(replace(humans[0], id="human2"))
        robots.append(replace(robots[0], id="robot2"))
    out = []
    for h in range(1 if humans else 0, len(humans) + 1):
        for r in range(1 if robots else 0, len(robots) + 1):
            if h + r:
                out.append((f"{h}H+{r}R", (*humans[:h], *robots[:r])))
    return out


def compare_teams(
    product: Product, time_limit: float | None = None, *, workers: int = 8
) -> list[TeamRow]:
    """The optimum of ``product`` with each composition of :func:`compositions`."""
    rows = []
    for label, team in compositions(product):
        ids = {a.id for a in team}
        # per-agent specs of agents not in this composition drop out with them
        tasks = tuple(
            replace(t, by=tuple((who, s) for who, s in t.by if who in ids)) for t in product.tasks
        )
        variant = replace(product, team=team, tasks=tasks)
        nobody = next(
            (t.id for t in tasks if all(variant.spec_of(t, a) is None for a in team)), None
        )
        if nobody is not None:
            rows.append(TeamRow(label, tuple(ids), None, f"nobody can do '{nobody}'"))
            continue
        plan = solve(variant, time_limit, workers=workers)
        rows.append(TeamRow(label, tuple(a.id for a in team), plan))
    return rows
