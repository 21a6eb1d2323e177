from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers.fuzzing import _paths
from hrcd.product import ProductError, load_product, parse_product

PAPER = Path(__file__).resolve().parents[1] / "examples" / "ms372p5s_module.yaml"

BASE: dict[str, Any] = {
    "name": "p",
    "tasks": [
        {"id": "a", "level": 1, "base_cost": 2},
        {
            "id": "b",
            "level": 2,
            "base_cost": 3,
            "screws": 2,
            "robot": {"alpha": 1, "fail_prob": 0.1},
        },
        {"id": "c", "level": 2, "base_cost": 1, "human": None},
    ],
}


def mutated(**changes: Any) -> dict[str, Any]:
    d = copy.deepcopy(BASE)
    d.update(changes)
    return d


def with_task(i: int, **changes: Any) -> dict[str, Any]:
    d = copy.deepcopy(BASE)
    d["tasks"][i].update(changes)
    return d


def test_defaults_and_costs() -> None:
    p = parse_product(BASE, "f.yaml")
    a, b, c = p.tasks
    assert p.mode == "layered" and p.time_cost == 1.0 and p.step_seconds == 1.0
    assert a.human is not None and a.human.cost == 2 and a.human.duration == 1
    assert b.robot is not None and b.robot.duration == 2 and b.robot.fail_prob == 0.1
    assert c.human is None and c.roles == ("robot",)
    assert b.after == ("a",) and c.after == ("a",)
    assert p.levels == ((0,), (1, 2))


def test_explicit_cost_overrides_multiplier() -> None:
    p = parse_product(with_task(0, human={"beta": 3, "cost": 1.5}, robot={"alpha": 2}))
    assert p.tasks[0].human is not None and p.tasks[0].human.cost == 1.5
    assert p.tasks[0].robot is not None and p.tasks[0].robot.cost == 4


def test_levels_are_ranked_not_contiguous() -> None:
    p = parse_product(
        mutated(
            tasks=[
                {"id": "x", "level": 10, "base_cost": 1},
                {"id": "y", "level": 3, "base_cost": 1},
                {"id": "z", "level": 7, "base_cost": 1},
            ]
        )
    )
    assert [t.level for t in p.tasks] == [2, 0, 1]
    assert p.task("x").after == ("z",) and p.task("y").after == ()


def test_alpha_99_means_robot_cannot() -> None:
    p = parse_product(with_task(0, robot={"alpha": 99}))
    assert p.tasks[0].robot is None


def test_dag_mode_longest_path_layers() -> None:
    p = parse_product(
        {
            "name": "d",
            "tasks": [
                {"id": "a", "base_cost": 1},
                {"id": "b", "after": ["a"], "base_cost": 1},
                {"id": "c", "after": ["a", "b"], "base_cost": 1},
                {"id": "d", "base_cost": 1},
            ],
        }
    )
    assert p.mode == "dag"
    assert [t.level for t in p.tasks] == [0, 1, 2, 0]


def test_priority_matrix_form() -> None:
    tasks = [{"id": x, "base_cost": 1} for x in "abc"]
    p = parse_product({"name": "m", "tasks": tasks, "M_p": [[0, 1, 1], [0, 0, 1], [0, 0, 0]]})
    q = parse_product(
        {
            "name": "m",
            "tasks": [
                {"id": "a", "base_cost": 1},
                {"id": "b", "after": ["a"], "base_cost": 1},
                {"id": "c", "after": ["a", "b"], "base_cost": 1},
            ],
        }
    )
    assert [t.after for t in p.tasks] == [t.after for t in q.tasks]
    assert p.mode == "dag"


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (mutated(colour="red"), "field 'colour': unknown key"),
        (with_task(1, colour="red"), "task 'b' field 'colour': unknown key"),
        (with_task(1, human={"beta": 2, "speed": 3}), "task 'b' field 'human.speed': unknown key"),
        ({"tasks": BASE["tasks"]}, "field 'name': required field is missing"),
        (mutated(tasks=[{"id": "a", "level": 1}]), "task 'a' field 'base_cost': required"),
        (mutated(tasks=[]), "field 'tasks'"),
        (
            mutated(
                tasks=[
                    {"id": "a", "level": 1, "base_cost": 1},
                    {"id": "a", "level": 2, "base_cost": 1},
                ]
            ),
            "task 'a' field 'id': duplicate task id",
        ),
        (
            {"name": "d", "tasks": [{"id": "a", "base_cost": 1, "after": ["zz"]}]},
            "task 'a' field 'after': unknown predecessor 'zz'",
        ),
        (
            {
                "name": "d",
                "tasks": [
                    {"id": "a", "base_cost": 1, "after": ["c"]},
                    {"id": "b", "base_cost": 1, "after": ["a"]},
                    {"id": "c", "base_cost": 1, "after": ["b"]},
                ],
            },
            "precedence cycle: ",
        ),
        (
            mutated(
                tasks=[
                    {"id": "a", "level": 1, "base_cost": 1},
                    {"id": "b", "after": ["a"], "base_cost": 1},
                ]
            ),
            "mixes modes",
        ),
        (with_task(0, base_cost=-1), "task 'a' field 'base_cost': Input should be greater"),
        (with_task(0, human={"beta": 6}), "task 'a' field 'human.beta'"),
        (with_task(0, robot={"alpha": 0.5}), "task 'a' field 'robot.alpha'"),
        (with_task(0, robot={"fail_prob": 1.0}), "task 'a' field 'robot.fail_prob'"),
        (with_task(0, human={"duration": 0}), "task 'a' field 'human.duration'"),
        (mutated(time_cost=-2), "field 'time_cost'"),
        (mutated(step_seconds=0), "field 'step_seconds'"),
        (with_task(0, human=None, robot=None), "task 'a' field 'human': nobody can do this task"),
        (with_task(0, human=None, robot={"alpha": 99}), "nobody can do this task"),
        (with_task(1, human=None), "task 'b' field 'robot.fail_prob': robot failures are referred"),
        (with_task(0, human={"verify": -1}), "task 'a' field 'human.verify'"),
        (with_task(0, human={"verify": 1.5}), "task 'a' field 'human.verify'"),
        (with_task(0, human={"verify_cost": -1}), "task 'a' field 'human.verify_cost'"),
        (with_task(0, robot={"verify": 1}), "task 'a' field 'robot.verify': unknown key"),
        (with_task(0, id="bad id!"), "field 'id': must be 1 to 64 letters"),
        (
            {"name": "m", "tasks": [{"id": "a", "base_cost": 1}], "M_p": [[0, 1]]},
            "task 'a' field 'M_p': row 1 has 2 entries",
        ),
        ({"name": "m", "tasks": [{"id": "a", "base_cost": 1}], "M_p": [[1]]}, "precede itself"),
        (
            {"name": "m", "tasks": [{"id": "a", "base_cost": 1, "level": 1}], "M_p": [[0]]},
            "use either M_p or level/after",
        ),
        ([1, 2], "must be a mapping"),
    ],
)
def test_bad_products_name_file_task_field(data: Any, expected: str) -> None:
    with pytest.raises(ProductError) as info:
        parse_product(data, "bad.yaml")
    msg = str(info.value)
    assert msg.startswith("bad.yaml:")
    assert expected in msg
    assert "\n" not in msg


def test_cycle_is_named_in_order() -> None:
    data = {
        "name": "d",
        "tasks": [
            {"id": "a", "base_cost": 1, "after": ["c"]},
            {"id": "b", "base_cost": 1, "after": ["a"]},
            {"id": "c", "base_cost": 1, "after": ["b"]},
        ],
    }
    with pytest.raises(ProductError, match=r"a -> b -> c -> a|b -> c -> a -> b|c -> a -> b -> c"):
        parse_product(data)


def test_yaml_syntax_error_has_line_number(tmp_path: Path) -> None:
    f = tmp_path / "broken.yaml"
    f.write_text("name: x\ntasks:\n  - id: a\n    base_cost: [1, 2\n")
    with pytest.raises(ProductError, match=r"broken.yaml: line \d+, column \d+: YAML syntax"):
        load_product(f)


def test_empty_file(tmp_path: Path) -> None:
    f = tmp_path / "empty.yaml"
    f.write_text("")
    with pytest.raises(ProductError, match=r"empty\.yaml: the file must be a mapping"):
        load_product(f)


@pytest.mark.parametrize("case", ["unknown", "cycle", "syntax", "missing"])
def test_cli_bad_file_one_line_exit_2(tmp_path: Path, case: str) -> None:
    f = tmp_path / f"{case}.yaml"
    texts = {
        "unknown": "name: x\ntasks:\n  - {id: a, base_cost: 1, colour: red}\n",
        "cycle": "name: x\ntasks:\n  - {id: a, base_cost: 1, after: [b]}\n"
        "  - {id: b, base_cost: 1, after: [a]}\n",
        "syntax": "name: x\ntasks: [\n",
    }
    if case in texts:
        f.write_text(texts[case])
    for cmd in ("validate", "solve"):
        r = subprocess.run(
            [sys.executable, "-m", "hrcd.cli", cmd, str(f)],
            capture_output=True,
            text=True,
            check=False,
        )
        assert r.returncode == 2, r.stderr
        assert r.stdout == ""
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("hrcd: error: ") and str(f) in lines[0]
        assert "Traceback" not in r.stderr


# Random mutations of a valid file: every outcome is a Product or a ProductError.
_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 200),
    st.floats(allow_nan=True),
    st.text(max_size=5),
    st.lists(st.integers(0, 2), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_random_mutations_never_traceback(data: st.DataObject) -> None:
    doc = yaml.safe_load(PAPER.read_text())
    for _ in range(data.draw(st.integers(1, 3))):
        paths = _paths(doc)[1:]
        path = data.draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        action = data.draw(st.sampled_from(["set", "delete", "add", "duplicate"]))
        key = path[-1]
        if action == "set":
            parent[key] = data.draw(_values)
        elif action == "delete":
            del parent[key]
        elif action == "add" and isinstance(parent, dict):
            parent[data.draw(st.text(min_size=1, max_size=4))] = data.draw(_values)
        elif action == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
    text = yaml.safe_dump(doc)
    if data.draw(st.booleans()):
        cut = data.draw(st.integers(0, len(text)))
        text = text[:cut] + data.draw(st.sampled_from(["", "[", ":", "\t", "- {"])) + text[cut:]
    try:
        doc2 = yaml.safe_load(text)
    except yaml.YAMLError:
        doc2 = None
    try:
        parse_product(doc2, "mut.yaml")
    except ProductError as exc:
        assert str(exc).startswith("mut.yaml:") and "\n" not in str(exc)


def test_verification_and_screwless_failures_are_read_and_written_back() -> None:
    data = {
        "name": "v",
        "tasks": [
            {
                "id": "lift",
                "base_cost": 4,
                "human": {"beta": 2, "duration": 3, "verify": 2, "verify_cost": 1.5},
                "robot": {"alpha": 1, "duration": 2, "fail_prob": 0.25},
            },
            {"id": "b", "base_cost": 1, "after": ["lift"]},
        ],
    }
    p = parse_product(data, "v.yaml")
    lift = p.task("lift")
    assert lift.screws == 0 and lift.units == 1 and lift.may_fail
    assert lift.human is not None and (lift.human.verify, lift.human.verify_cost) == (2, 1.5)
    assert not p.task("b").may_fail
    again = parse_product(p.to_dict(), "again")
    assert again.tasks == p.tasks


def test_fail_scale_multiplies_and_caps() -> None:
    from hrcd.product import scale_failures

    p = load_product(PAPER)
    probs = {t.id: t.robot.fail_prob for t in p.tasks if t.robot}
    assert any(probs.values())
    assert scale_failures(p, 1) is p
    zero = scale_failures(p, 0)
    assert all(t.robot is None or t.robot.fail_prob == 0 for t in zero.tasks)
    big = scale_failures(p, 1000)
    for t in big.tasks:
        if t.robot is not None:
            assert t.robot.fail_prob == (0.99 if probs[t.id] else 0.0)
    four = scale_failures(p, 4)
    for t in four.tasks:
        if t.robot is not None:
            assert t.robot.fail_prob == pytest.approx(min(0.99, 4 * probs[t.id]))
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ProductError, match="failure scale must be a finite number"):
            scale_failures(p, bad)


def test_the_benchmarks_generated_series_spreads_sizes_and_alternates_modes() -> None:
    """The benchmarks' generated set: both ends of the task range, an even spread between,
    layered first, one seed per product from the first one."""
    from hrcd.product.generate import series

    ten = series(10, 8, 12)
    assert [n for n, _, _ in ten] == [8, 8, 9, 9, 10, 10, 11, 11, 12, 12]
    assert [m for _, m, _ in ten] == ["layered", "dag"] * 5
    assert [k for _, _, k in ten] == list(range(10))
    assert series(3, 8, 12, first_seed=5) == [(8, "layered", 5), (10, "dag", 6), (12, "layered", 7)]
    assert series(1, 20, 20) == [(20, "layered", 0)]
