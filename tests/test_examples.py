"""The shipped examples reproduce the paper's claims (Fig. 10, Table 8)."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from helpers import oracle
from hrcd import load_product, manual_plan, solve

FIG10_ROBOT = {"loosen_m6_screws", "loosen_m4_screws"}


def test_paper_optimum_is_fig10(paper_path: Path) -> None:
    p = load_product(paper_path)
    plan = solve(p)
    assert plan.optimal
    robot = {e.task for e in plan.schedule if e.role == "robot"}
    assert robot == FIG10_ROBOT
    at = {e.task: e for e in plan.schedule}
    # at level 5 the human removes the cells while the robot loosens the M4 screws
    assert at["remove_battery_cells"].role == "human"
    assert at["remove_battery_cells"].start == at["loosen_m4_screws"].start
    assert len(p.tasks) == 10 and p.n_levels == 8
    assert p.task("loosen_m6_screws").screws == 2 and p.task("loosen_m4_screws").screws == 6


def test_paper_optimum_is_unique(paper_path: Path) -> None:
    """Every other allocation's best schedule is strictly worse than J*."""
    p = load_product(paper_path)
    j_star = solve(p).objective
    best_other = float("inf")
    count = 0
    for roles in itertools.product(("human", "robot"), repeat=len(p.tasks)):
        alloc = {t.id: r for t, r in zip(p.tasks, roles, strict=True)}
        if any(t.spec(alloc[t.id]) is None for t in p.tasks):
            continue
        count += 1
        if {k for k, r in alloc.items() if r == "robot"} == FIG10_ROBOT:
            assert oracle.optimum(p, alloc) == pytest.approx(j_star)
            continue
        best_other = min(best_other, oracle.optimum(p, alloc))
    assert count == 2**8  # two tasks are human-only
    assert best_other > j_star + 1e-6


def test_top_cover_reproduces_table8_shape(cover_path: Path) -> None:
    p = load_product(cover_path)
    plan = solve(p)
    manual = manual_plan(p)
    s = p.step_seconds
    assert manual.makespan * s == pytest.approx(340, abs=10)
    assert plan.makespan * s == pytest.approx(280, abs=10)
    bolts = [t.id for t in p.tasks if t.id.startswith("loosen_bolt")]
    assert all(e.role == "robot" for e in plan.schedule if e.task in bolts)
    human_bolt_s = sum(p.task(b).human.duration for b in bolts) * s  # type: ignore[union-attr]
    robot_bolt_s = sum(p.task(b).robot.duration for b in bolts) * s  # type: ignore[union-attr]
    assert human_bolt_s == 120 and robot_bolt_s == pytest.approx(76, abs=5)


def test_the_pack_cell_example_is_planned_by_its_whole_team() -> None:
    """The 24-task pack in a cell of four: J* = 197 proven, every agent working, the
    high-voltage and coolant steps the operator's, no module lifted by the handling arm."""
    p = load_product(Path(__file__).resolve().parents[1] / "examples" / "pack_cell.yaml")
    plan = solve(p)
    assert plan.optimal and plan.objective == pytest.approx(197.0)
    by = {e.task: e.who for e in plan.schedule}
    assert set(by.values()) == {a.id for a in p.team}
    for task in ("disconnect_service_plug", "disconnect_hv_cable_1", "disconnect_coolant_lines"):
        assert by[task] == "operator"
    assert by["lift_module_1"] != "handling_arm" and by["lift_module_2"] != "handling_arm"
