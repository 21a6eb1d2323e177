"""The grid world: PettingZoo conformance, rules, locality, failures, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from hrcd import generate, load_product, make_plan, parse_product, solve
from hrcd.env import PyMARLEnv, make_env
from hrcd.env.core import ACTIVE, DONE, FAULTY, HUMAN, ROBOT, Core
from hrcd.env.options import EnvOptions
from hrcd.planning.plan import ScheduledTask
from hrcd.product import Product

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def products() -> list[Product]:
    return [
        load_product(EXAMPLES / "ms372p5s_module.yaml"),
        load_product(EXAMPLES / "pack_top_cover.yaml"),
        generate(6, "layered", 1, fail_prob=0.3),
        generate(7, "dag", 2, fail_prob=0.3),
    ]


@pytest.mark.parametrize("product", products(), ids=lambda p: p.name)
def test_pettingzoo_api_and_seed(product: Product) -> None:
    parallel_api_test(make_env(product, seed=0), num_cycles=300)
    parallel_seed_test(lambda: make_env(product))


def random_rollout(env, rng: np.random.Generator, masked: bool = True):  # type: ignore[no-untyped-def]
    obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
    trace = []
    while env.agents:
        acts = {}
        for a in env.agents:
            m = obs[a]["action_mask"]
            assert m.any() and m[3] == 1, "stay must always be available"
            acts[a] = int(rng.choice(np.flatnonzero(m))) if masked else int(rng.integers(4))
        obs, rew, term, trunc, _ = env.step(acts)
        trace.append((acts, rew.get("human"), term.get("human"), trunc.get("human")))
    return trace


def test_same_seed_same_trajectory() -> None:
    p = generate(8, "dag", 4, fail_prob=0.4)
    runs = []
    for _ in range(2):
        env = make_env(p, seed=7)
        env.reset(seed=7)
        rng = np.random.default_rng(3)
        trace = []
        for _ in range(3):
            trace.append(random_rollout(env, rng))
        runs.append(trace)
    assert runs[0] == runs[1]


@pytest.mark.parametrize("seed", range(6))
def test_return_is_minus_j_of_the_executed_schedule(seed: int) -> None:
    p = generate(7, "layered" if seed % 2 else "dag", seed)
    env = make_env(p, deterministic=True, seed=seed)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    ret, t = 0.0, 0
    while env.agents:
        acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        obs, rew, term, _, _ = env.step(acts)
        ret += rew["human"]
        t += 1
    if term["human"]:
        core = env.core
        sched = []
        for k, task in enumerate(p.tasks):
            role = ("human", "robot")[core.started_by[0, k]]
            spec = task.spec(role)
            assert spec is not None
            start = int(core.start_t[0, k])
            sched.append(ScheduledTask(task.id, role, start, start + spec.duration))
        plan = make_plan(p, sched)  # checks the executed schedule is feasible
        assert ret == pytest.approx(-(plan.total_cost + p.time_cost * t))
        assert t >= plan.makespan
        assert -ret >= solve(p).objective - 1e-9


def test_invalid_actions_are_penalised_no_ops() -> None:
    p = load_product(EXAMPLES / "ms372p5s_module.yaml")
    env = make_env(p, deterministic=True, invalid_penalty=5.0)
    env.reset()
    row, col = env.core.row.copy(), env.core.col.copy()
    # robot at (0, 1): "right" leads to the waiting cell (valid); "down" to floor (valid)
    # human at (0, 0): "left" is outside the grid
    _, rew, _, _, info = env.step({"human": 1, "robot": 3})
    assert info["human"]["invalid_action"] and not info["robot"]["invalid_action"]
    assert rew["human"] == pytest.approx(-p.time_cost - 5.0)
    assert (env.core.row == row).all() and (env.core.col == col).all()


def test_observation_is_local() -> None:
    """Changing cells outside the 3×3 view changes nothing the agent sees."""
    p = load_product(EXAMPLES / "ms372p5s_module.yaml")
    core = Core(p, 1, EnvOptions(deterministic=True))
    core.reset(np.array([0]), [np.random.default_rng(0)])
    core.row[0] = (3, 8)
    core.col[0] = (0, 2)
    base = core.observe()[0, HUMAN].copy()
    visible = {
        k for k in range(core.n) if abs(core.row_of[k] - 3) <= 1 and abs(core.col_of[k] - 0) <= 1
    }
    # a visible block's availability depends on its predecessors, wherever they are
    ancestors: set[int] = set()
    todo = list(visible)
    while todo:
        for j in np.nonzero(core.pred[:, todo.pop()])[0]:
            if int(j) not in ancestors:
                ancestors.add(int(j))
                todo.append(int(j))
    far = [k for k in range(core.n) if k not in visible | ancestors]
    assert len(far) >= 4
    for k in far:
        for status in (ACTIVE, DONE, FAULTY):
            saved = core.status[0, k]
            core.status[0, k] = status
            assert (core.observe()[0, HUMAN] == base).all()
            core.status[0, k] = saved
    core.row[0, ROBOT], core.col[0, ROBOT] = 7, 0  # the other agent far away: unseen
    assert (core.observe()[0, HUMAN] == base).all()
    core.row[0, ROBOT] = 4  # ... and next to the human: seen
    assert not (core.observe()[0, HUMAN] == base).all()
    core.row[0, ROBOT] = 8
    core.status[0, 2] = DONE  # task 2 sits at (3, 0): the human's own cell changes
    assert not (core.observe()[0, HUMAN] == base).all()


def test_down_waits_for_the_level_in_layered_mode() -> None:
    p = parse_product(
        {
            "name": "l",
            "tasks": [
                {"id": "a", "level": 1, "base_cost": 1, "human": {"duration": 4}, "robot": None},
                {"id": "b", "level": 2, "base_cost": 1, "human": None, "robot": {"duration": 1}},
            ],
        }
    )
    env = make_env(p, deterministic=True)
    obs, _ = env.reset()
    assert obs["human"]["action_mask"][0] == 1  # walk onto a: starts it
    obs, *_ = env.step({"human": 0, "robot": 3})
    assert env.core.status[0, 0] == ACTIVE
    # the robot (starting in the waiting column) walks ahead: rows 1 and 2, beside b
    obs, *_ = env.step({"human": 3, "robot": 0})
    assert obs["robot"]["action_mask"][1] == 0  # (1, 0) is a, in progress: no entry
    obs, *_ = env.step({"human": 3, "robot": 0})
    assert (env.core.row[0, ROBOT], env.core.col[0, ROBOT]) == (2, 1)
    assert obs["robot"]["action_mask"][1] == 0  # b waits for level 1 to finish
    obs, *_ = env.step({"human": 3, "robot": 3})
    assert env.core.status[0, 0] == DONE  # started at step 0, 4 steps: done from t = 4
    assert obs["robot"]["action_mask"][1] == 1


def test_robot_failure_is_referred_to_the_human() -> None:
    p = parse_product(
        {
            "name": "f",
            "time_cost": 0,
            "tasks": [
                {
                    "id": "s",
                    "level": 1,
                    "base_cost": 10,
                    "screws": 4,
                    "human": {"duration": 8},
                    "robot": {"duration": 4, "fail_prob": 0.99},
                }
            ],
        }
    )
    env = make_env(p, seed=0)
    env.reset(seed=0)
    core = env.core
    assert core.fail_at[0, 0] == 0  # fails on the first screw (p = 0.99)
    core.row[0] = (1, 1)
    core.col[0] = (1, 1)  # both in the waiting cell beside the block
    _, rew, *_ = env.step({"human": 3, "robot": 1})
    assert rew["human"] == pytest.approx(-10 * 1 / 4)  # one screw worked
    assert core.status[0, 0] == FAULTY  # released at the end of the failed (1-step) screw
    assert (core.row[0, ROBOT], core.col[0, ROBOT]) == (1, 0)
    obs, *_ = env.step({"human": 3, "robot": 3})
    assert obs["robot"]["action_mask"][1] == 0  # a faulty block is the human's
    _, rew, *_ = env.step({"human": 1, "robot": 3})
    # the human verifies and completes all 4 screws (the failed one included)
    assert rew["human"] == pytest.approx(-10.0)
    assert core.busy[0, HUMAN] == 8 - 1
    for _ in range(7):
        _, _, term, _, _ = env.step({"human": 3, "robot": 3})
    assert term["human"]


def test_a_screwless_failure_costs_the_whole_task_and_the_verification() -> None:
    p = parse_product(
        {
            "name": "f",
            "time_cost": 0,
            "tasks": [
                {
                    "id": "lift",
                    "level": 1,
                    "base_cost": 10,
                    "human": {"duration": 3, "verify": 2, "verify_cost": 1.5},
                    "robot": {"alpha": 2, "duration": 4, "fail_prob": 0.99},
                }
            ],
        }
    )
    env = make_env(p, seed=0)
    env.reset(seed=0)
    core = env.core
    assert core.fail_at[0, 0] == 0  # the one unit fails
    core.row[0] = (1, 1)
    core.col[0] = (1, 1)
    _, rew, *_ = env.step({"human": 3, "robot": 1})
    assert rew["human"] == pytest.approx(-20.0)  # the robot's whole cost
    assert core.busy[0, ROBOT] == 4 - 1  # and its whole duration
    for _ in range(3):
        env.step({"human": 3, "robot": 3})
    assert core.status[0, 0] == FAULTY and core.remaining[0, 0] == 1
    _, rew, *_ = env.step({"human": 1, "robot": 3})
    assert rew["human"] == pytest.approx(-(1.5 + 10.0))  # verification, then the whole task
    assert core.busy[0, HUMAN] == 2 + 3 - 1
    for _ in range(4):
        _, _, term, _, _ = env.step({"human": 3, "robot": 3})
    assert term["human"]


def test_deterministic_turns_failures_off() -> None:
    p = generate(6, "layered", 3, fail_prob=0.9)
    core = Core(p, 4, EnvOptions(deterministic=True))
    core.reset(np.arange(4), [np.random.default_rng(i) for i in range(4)])
    assert (core.fail_at == core.units).all()


def test_truncation_is_not_termination() -> None:
    p = load_product(EXAMPLES / "ms372p5s_module.yaml")
    env = make_env(p, deterministic=True, max_steps=5)
    env.reset()
    for _ in range(5):
        _, _, term, trunc, _ = env.step({"human": 3, "robot": 3})
    assert trunc["human"] and not term["human"] and env.agents == []


def test_pymarl_interface() -> None:
    p = generate(5, "dag", 0, fail_prob=0.2)
    env = PyMARLEnv(p, EnvOptions(agent_id=True, last_action=True), seed=0)
    info = env.get_env_info()
    obs, state = env.reset()
    assert info["n_agents"] == 2 and info["n_actions"] == 4
    assert len(obs) == 2 and obs[0].shape == (info["obs_shape"],) == (91 + 2 + 4,)
    assert state.shape == (info["state_shape"],)
    rng = np.random.default_rng(0)
    terminated, steps = False, 0
    while not terminated:
        avail = env.get_avail_actions()
        acts = [int(rng.choice(np.flatnonzero(avail[i]))) for i in range(2)]
        _, terminated, step_info = env.step(acts)
        steps += 1
    assert steps <= info["episode_limit"]
    assert step_info.get("episode_limit", False) == (steps == info["episode_limit"])


def test_render_modes() -> None:
    p = load_product(EXAMPLES / "ms372p5s_module.yaml")
    text = make_env(p, render_mode="ansi").render  # type: ignore[attr-defined]
    env = make_env(p, render_mode="ansi")
    env.reset()
    assert "H" in env.render() and "[ 9" in env.render()
    env = make_env(p, render_mode="rgb_array")
    env.reset()
    img = env.render()
    assert img.dtype == np.uint8 and img.shape == (9 * 32, 3 * 32, 3)
    assert text is not None


def test_stall_report_says_where_an_unfinished_episode_stands(paper_path: Path) -> None:
    from hrcd.env import env_optimum
    from hrcd.env.replay import stall_report

    p = load_product(paper_path)
    why = stall_report(p, [(3, 3)] * 20)  # both stay where they start
    assert why.startswith("after 20 steps 10 tasks are left")
    assert "'remove_upper_cover' available to the human and the robot" in why
    assert "9 waiting on predecessors" in why
    assert "the human has stood at the entry row, column 1 for 20 steps" in why
    assert why.endswith("the learned policy stalls: a task it could start is left")
    assert stall_report(p, env_optimum(p).actions) == "the episode finished"


def test_the_global_state_holds_what_its_layout_declares() -> None:
    """Each column of Core.global_state is where hrcd.env.state.GlobalLayout says: a task's
    status one-hot, each agent's row, column and timer, the lowest open layer and the time."""
    from hrcd.env.state import TASK_STATES

    product = generate(7, "dag", 4)
    core = Core(product, 3)
    rngs = [np.random.default_rng(s) for s in range(3)]
    core.reset(np.arange(3), rngs)
    rng = np.random.default_rng(0)
    for _ in range(12):  # legal moves: agents walk, start tasks, finish some
        avail = core.avail_actions()
        core.step(np.array([[rng.choice(np.flatnonzero(m)) for m in env] for env in avail]))
    g, lay, s = core.global_layout, core.layout, core.global_state()
    assert s.shape == (3, g.size)
    status = s[:, : g.status_width].reshape(3, core.n, len(TASK_STATES))
    assert np.array_equal(status[..., TASK_STATES.index("done")], core.status == DONE)
    active_robot = (core.status == ACTIVE) & (core.worker == ROBOT)
    assert np.array_equal(status[..., TASK_STATES.index("active_robot")], active_robot)
    assert (status.sum(axis=-1) == 1).all()
    for a in range(2):
        assert np.allclose(s[:, g.agent_at("row") + a], core.row[:, a] / (lay.height - 1))
        assert np.allclose(s[:, g.agent_at("col") + a], core.col[:, a] / max(1, lay.width - 1))
        assert np.allclose(s[:, g.agent_at("busy") + a], core.busy[:, a] / core.dur.max())
    assert np.allclose(s[:, g.env_at("time")], core.t / core.max_steps)
    assert g.env_at("time") == g.size - 1
