"""Seeded random products of a given size and mode, for tests, benchmarks and training.

The distributions are chosen to look like module-level disassembly: a few tasks per layer,
base costs of a few units to a few tens, screw tasks the robot is good at, and a minority of
tasks that only one role can do.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from hrcd.product import Product, parse_product

__all__ = [
    "MAX_TEAM",
    "PAIR",
    "TOOLS",
    "composition",
    "generate",
    "series",
    "with_drawn_team",
    "with_team",
]

PAIR = (0, 0)
"""The paper's human and robot as a composition (``pair``): no team, tools or zones."""
MAX_TEAM = 6
"""The largest team a composition names (the grid world's tests cover 2 to 6 agents)."""


def generate(
    n_tasks: int,
    mode: Literal["layered", "dag"] = "layered",
    seed: int = 0,
    *,
    fail_prob: float = 0.0,
    fail_screwless: bool = False,
    max_verify: int = 0,
    single_role_share: float = 0.15,
    max_duration: int = 5,
    edge_prob: float | None = None,
) -> Product:
    """A random valid product with ``n_tasks`` tasks.

    Layered mode draws about two tasks per level; DAG mode links each task to each earlier
    one with ``edge_prob`` (default ``min(0.5, 2 / n_tasks)``). ``fail_prob`` is given to the
    robot on every screw task it can do (with ``fail_screwless``, on every task both roles can
    do); each task that can fail gets a human verification of 0 to ``max_verify`` steps, at a
    cost of up to half its base cost. About ``single_role_share`` of the tasks can be done by
    only one role. The options added later draw their numbers after the others, so a product
    without them is the same as before they existed.
    """
    if n_tasks < 1:
        raise ValueError("n_tasks must be >= 1")
    rng = np.random.default_rng(seed)
    p_edge = edge_prob if edge_prob is not None else min(0.5, 2.0 / max(n_tasks, 1))
    n_levels = max(1, int(np.ceil(n_tasks / 2)))
    tasks: list[dict[str, Any]] = []
    for i in range(n_tasks):
        screws = int(rng.choice([0, 0, 0, 1, 2, 4]))
        t: dict[str, Any] = {
            "id": f"t{i:02d}",
            "base_cost": float(round(rng.uniform(1.0, 20.0), 1)),
            "screws": screws,
        }
        if mode == "layered":
            t["level"] = int(rng.integers(1, n_levels + 1)) if i else 1
        else:
            t["after"] = [f"t{j:02d}" for j in range(i) if rng.random() < p_edge]
        # The robot is cheap on screw tasks and dear on handling, as in Table 5.
        beta = int(rng.integers(2, 6)) if screws else int(rng.integers(1, 3))
        alpha = int(rng.integers(1, 3)) if screws else int(rng.integers(1, 6))
        h_dur = int(rng.integers(1, max_duration + 1))
        r_dur = int(rng.integers(1, max_duration + 1))
        human: dict[str, Any] | None = {"beta": beta, "duration": h_dur}
        robot: dict[str, Any] | None = {"alpha": alpha, "duration": r_dur}
        if rng.random() < single_role_share:
            if rng.random() < 0.5:
                robot = None
            else:
                human = None
        if robot is not None and human is not None and (screws or fail_screwless) and fail_prob:
            robot["fail_prob"] = fail_prob
            if max_verify:
                human["verify"] = int(rng.integers(0, max_verify + 1))
                human["verify_cost"] = float(round(rng.uniform(0, 0.5) * t["base_cost"], 1))
        t["human"], t["robot"] = human, robot
        tasks.append(t)
    name = f"generated-{mode}-{n_tasks}-seed{seed}"
    data = {
        "name": name,
        "time_cost": float(rng.choice([0.5, 1.0, 2.0])),
        "tasks": tasks,
    }
    return parse_product(data, source=name)


def series(
    count: int, smallest: int, largest: int, first_seed: int = 0
) -> list[tuple[int, Literal["layered", "dag"], int]]:
    """The ``(n_tasks, mode, seed)`` of ``count`` products for :func:`generate`, the
    benchmarks' set of generated products: task counts spread evenly from ``smallest`` to
    ``largest`` (both ends included), the modes alternating from layered, seeds from
    ``first_seed``."""
    modes: tuple[Literal["layered", "dag"], ...] = ("layered", "dag")
    gaps = max(1, count - 1)
    return [
        (smallest + round(i * (largest - smallest) / gaps), modes[i % 2], first_seed + i)
        for i in range(count)
    ]


TOOLS = ("nutrunner", "gripper", "vacuum")
"""The end-effectors of generated teams: a nutrunner for screw tasks, a gripper or a vacuum
cup for handling tasks."""


def with_team(
    product: Product,
    humans: int = 1,
    robots: int = 2,
    *,
    seed: int = 0,
    tool_change: int = 2,
    tool_change_cost: float = 1.0,
    zones: int = 2,
) -> Product:
    """``product`` in a cell of ``humans`` operators and ``robots`` robots (ids ``op1``...,
    ``arm1``...). Screw tasks need the nutrunner, the others the gripper or the vacuum cup;
    the first robot carries every tool (and changes tools in ``tool_change`` steps at
    ``tool_change_cost``; 0 and 0: changes cost nothing), each other robot one tool at a
    time, cycling through them, and does its own tool's tasks 20 % faster (rounded up) at
    the robot's cost. About a third of the tasks share one of ``zones`` zones. Seeded."""
    rng = np.random.default_rng(seed)
    doc = product.to_dict()
    team: list[dict[str, Any]] = [{"id": f"op{k + 1}", "kind": "human"} for k in range(humans)]
    for k in range(robots):
        tools = list(TOOLS) if k == 0 else [TOOLS[k % len(TOOLS)]]
        arm: dict[str, Any] = {"id": f"arm{k + 1}", "kind": "robot", "tools": tools}
        if k == 0:
            arm |= {"tool_change": tool_change, "tool_change_cost": tool_change_cost}
        team.append(arm)
    doc["team"] = team
    for t in doc["tasks"]:
        t["tool"] = "nutrunner" if t["screws"] else str(rng.choice(TOOLS[1:]))
        if zones and rng.random() < 1 / 3:
            t["zone"] = f"zone{int(rng.integers(zones)) + 1}"
        r = t["robot"]
        specialists = [a["id"] for a in team[humans + 1 :] if t["tool"] in a["tools"]]
        if r is not None and specialists:
            faster = {"duration": max(1, -(-r["duration"] * 4 // 5))}
            t["by"] = dict.fromkeys(specialists, faster)
    return parse_product(doc, f"{product.source} with a team of {humans}+{robots}")


def with_drawn_team(product: Product, humans: int, robots: int, seed: int) -> Product:
    """:func:`with_team` with its cell's tool change (1–3 steps) and zones (0–2) drawn from
    ``seed`` too: the teams a pool of ``hrcd train --products`` and the zero-shot
    benchmark give generated products."""
    rng = np.random.default_rng([seed, humans, robots])
    change, zones = int(rng.integers(1, 4)), int(rng.integers(0, 3))
    return with_team(product, humans, robots, seed=seed, tool_change=change, zones=zones)


def composition(text: str) -> tuple[int, int]:
    """``pair`` (:data:`PAIR`) or HUMANS+ROBOTS, a team of 2 to :data:`MAX_TEAM` with at
    least one of each, as ``(humans, robots)``; anything else is a ``ValueError`` saying
    what a composition is."""
    if text.strip() == "pair":
        return PAIR
    humans, plus, robots = text.partition("+")
    try:
        h, r = int(humans), int(robots)
    except ValueError:
        raise ValueError(f"a team is pair or HUMANS+ROBOTS, e.g. 1+2; got '{text}'") from None
    if not plus or h < 1 or r < 1 or h + r > MAX_TEAM:
        raise ValueError(
            f"a team has at least one human and one robot, {MAX_TEAM} at most; got '{text}'"
        )
    return h, r
