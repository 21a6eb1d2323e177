"""The plan walker: the solver's plans carried out in the grid world."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hrcd import generate, load_product
from hrcd.env.replay import replay
from hrcd.env.walk import WalkError, demonstration_walk, reorder_walk, walk_plan
from hrcd.planning.plan import at_optimum
from hrcd.planning.solve import solve

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("name", ["ms372p5s_module.yaml", "pack_top_cover.yaml"])
def test_the_shipped_examples_walk_to_their_optimum(name: str) -> None:
    """The walked episode retimes to J* and its return is −(J* + the walking): replayed in
    the env (an independent stepping of the same actions) it gives the same plan and cost."""
    product = load_product(EXAMPLES / name)
    best = solve(product)
    walk = walk_plan(product, best.task_orders())
    assert at_optimum(walk.plan.objective, best.objective)
    again = replay(product, walk.actions)
    assert again.plan is not None and again.plan.objective == walk.plan.objective
    assert again.cost == pytest.approx(walk.cost)
    assert walk.cost >= walk.plan.objective  # walking only adds


def test_generated_products_walk_and_finish() -> None:
    """Layered products walk at J*; DAG products finish, near J* (a block can bar the way
    to the plan's next task, and the grid world has no move up)."""
    gaps = []
    for n, mode, seed in [
        (8, "layered", 1),
        (12, "layered", 2),
        (20, "layered", 0),
        (12, "dag", 1),
        (20, "dag", 3),
        (30, "dag", 3),
    ]:
        product = generate(n, mode=mode, seed=seed)  # type: ignore[arg-type]
        best = solve(product)
        walk = walk_plan(product, best.task_orders())
        assert replay(product, walk.actions).plan is not None
        g = (walk.plan.objective - best.objective) / best.objective
        assert g >= -1e-9
        if mode == "layered":
            assert at_optimum(walk.plan.objective, best.objective)
        gaps.append(g)
    assert float(np.median(gaps)) < 0.01


def test_a_walk_cut_by_the_step_limit_says_so() -> None:
    product = load_product(EXAMPLES / "ms372p5s_module.yaml")
    best = solve(product)
    with pytest.raises(WalkError, match="do not finish in the grid world within 10 steps"):
        walk_plan(product, best.task_orders(), max_steps=10)


def test_a_default_step_limit_gives_way_to_a_longer_demonstration() -> None:
    """Half a makespan plus the grid (24 steps on the paper module) is shorter than the
    walk (29): with demonstrations the run's limit becomes the walk's length, so the
    demonstration ends finished; a limit given as episode_limit stays and is refused."""
    from hrcd.learn.config import TrainConfig
    from hrcd.learn.setup import describe_setup
    from hrcd.learn.training import solve_setup

    product = load_product(EXAMPLES / "ms372p5s_module.yaml")
    short = {"episode_limit_makespans": 0.5}
    plain, plan = solve_setup(product, TrainConfig(**short))
    shown, _ = solve_setup(product, TrainConfig(demonstrations=4, **short))
    assert len(shown.demonstration) > plain.step_limit
    assert shown.step_limit == len(shown.demonstration)
    line = describe_setup(TrainConfig(demonstrations=4, **short), shown, plan.makespan, 12, 10)
    assert f"step limit {shown.step_limit}, the walked demonstration's length" in line
    with pytest.raises(WalkError, match=f"within {plain.step_limit} steps"):
        solve_setup(product, TrainConfig(demonstrations=4, episode_limit=plain.step_limit))


def test_the_demonstration_walks_the_better_of_two_optimal_plans() -> None:
    """On this 24-task DAG product the optimal plan has an agent go back up a level: walked
    in layer order its J is 3.7 % above J*. The solver's best plan in level order is also
    optimal and walks at J*; the demonstration is that walk, and replays to it."""
    product = generate(24, mode="dag", seed=0)
    best = solve(product)
    plain = walk_plan(product, best.task_orders())
    shown = demonstration_walk(product, best)
    assert plain.plan.objective > best.objective * 1.03
    assert at_optimum(shown.plan.objective, best.objective)
    again = replay(product, shown.actions)
    assert again.plan is not None and again.plan.objective == shown.plan.objective
    # a plan already in level order is walked as it is
    paper = load_product(EXAMPLES / "ms372p5s_module.yaml")
    optimum = solve(paper)
    assert demonstration_walk(paper, optimum) == walk_plan(paper, optimum.task_orders())


def test_reordering_a_role_s_tasks_brings_a_blocked_walk_to_j_star() -> None:
    """One of the optimal level-ordered plans of this 24-task DAG product (CP-SAT with one
    worker, so the same plan on any machine) walks 18 % above J*: blocks in a row bar the
    agents' way. The search that reorders each role's tasks finds a walk at J*, with the
    plan's allocation, and the same one every time."""
    product = generate(24, mode="dag", seed=7)
    best = solve(product)
    plan = solve(product, level_order=True, workers=1)
    assert at_optimum(plan.objective, best.objective)
    start = walk_plan(product, plan.task_orders())
    assert start.plan.objective > best.objective * 1.1
    found = reorder_walk(product, plan.task_orders(), best.objective)
    assert at_optimum(found.plan.objective, best.objective)
    assert found.plan.allocation() == plan.allocation()
    assert replay(product, found.actions).plan == found.plan
    assert reorder_walk(product, plan.task_orders(), best.objective) == found
    # with no walks to spare it is the plan's own walk
    assert reorder_walk(product, plan.task_orders(), best.objective, budget=0) == start
