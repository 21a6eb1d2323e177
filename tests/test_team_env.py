"""The grid world with a team: one agent per member, tools, zones, failures to any human."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from hrcd import generate, load_product, solve
from hrcd.env import PyMARLEnv, VecEnv, env_optimum, make_env
from hrcd.env.core import ACTIVE, DONE, Core
from hrcd.env.options import EnvOptions
from hrcd.env.replay import plan_of, replay
from hrcd.planning.plan import make_plan
from hrcd.product import Product
from hrcd.product.generate import with_team

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TEAM_EXAMPLE = load_product(EXAMPLES / "ms372p5s_team.yaml")

TEAMS = [(1, 1), (1, 2), (2, 2), (2, 3), (2, 4)]
"""(humans, robots): teams of 2 to 6 agents."""


def team_product(humans: int, robots: int, seed: int = 0, tasks: int = 7) -> Product:
    base = generate(tasks, "dag" if seed % 2 else "layered", 40 + seed, fail_prob=0.3)
    return with_team(base, humans, robots, seed=seed)


@pytest.mark.parametrize("team", TEAMS, ids=lambda t: f"{t[0]}+{t[1]}")
def test_pettingzoo_api_and_seed_with_a_team(team: tuple[int, int]) -> None:
    product = team_product(*team)
    env = make_env(product, seed=0)
    assert env.possible_agents == [a.id for a in product.team]
    parallel_api_test(env, num_cycles=300)
    parallel_seed_test(lambda: make_env(product))


def test_the_team_example_has_its_agents_and_says_who_each_is() -> None:
    env = make_env(TEAM_EXAMPLE, seed=0)
    obs, _ = env.reset()
    assert env.possible_agents == ["operator", "nutrunner_arm", "gripper_arm"]
    core = env.core
    kind = 9 * 10 + 1  # after the cells and the busy flag: human, robot
    assert [obs[a]["observation"][kind : kind + 2].tolist() for a in env.possible_agents] == [
        [1, 0],
        [0, 1],
        [0, 1],
    ]
    assert core.obs_size == 9 * 10 + 1 + 2 + 9 and env.state().shape == (core.state_size,)
    assert core.state_size == 5 * core.n + 3 * 3 + 2
    pym = PyMARLEnv(TEAM_EXAMPLE, seed=0)
    pym.reset()
    assert pym.get_env_info()["n_agents"] == 3 and len(pym.get_avail_actions()) == 3


@pytest.mark.parametrize("team", [(1, 2), (2, 3)], ids=lambda t: f"{t[0]}+{t[1]}")
def test_vector_equals_single_with_a_team(team: tuple[int, int]) -> None:
    product = team_product(*team, seed=3, tasks=8)
    B, seed = 4, 7
    vec = VecEnv(product, B, EnvOptions(agent_id=True, last_action=True, task_view=True), seed=seed)
    singles = [
        make_env(product, seed=seed + i, agent_id=True, last_action=True, task_view=True)
        for i in range(B)
    ]
    names = singles[0].possible_agents
    v_obs, v_state, v_avail = vec.reset()
    s_obs = [env.reset()[0] for env in singles]
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(600):
        for i, env in enumerate(singles):
            for j, a in enumerate(names):
                assert np.array_equal(s_obs[i][a]["observation"], v_obs[i, j])
                assert np.array_equal(s_obs[i][a]["action_mask"].astype(bool), v_avail[i, j])
            assert np.array_equal(env.state(), v_state[i])
        legal = np.array([[rng.choice(np.flatnonzero(m)) for m in v_avail[i]] for i in range(B)])
        actions = np.where(rng.random(legal.shape) < 0.1, rng.integers(0, 4, legal.shape), legal)
        out = vec.step(actions)
        for i, env in enumerate(singles):
            obs, rew, term, trunc, _ = env.step(dict(zip(names, actions[i].tolist(), strict=True)))
            assert rew[names[0]] == out.reward[i]
            assert term[names[0]] == out.terminated[i] and trunc[names[0]] == out.truncated[i]
            if term[names[0]] or trunc[names[0]]:
                episodes += 1
                obs, _ = env.reset()
            s_obs[i] = obs
        v_obs, v_state, v_avail = out.obs, out.state, out.avail
    assert episodes >= B


def test_zones_hold_one_task_at_a_time_and_rollouts_read_as_checked_plans() -> None:
    """Random masked rollouts: two tasks of one zone are never in progress together, every
    agent works only tasks it can do, and each finished deterministic episode's plan passes
    the plan checker with the env's tool changes in it."""
    product = team_product(2, 3, seed=5, tasks=9)
    zoned = [t.zone for t in product.tasks]
    assert len({z for z in zoned if z}) >= 1
    core = Core(product, 16, EnvOptions(deterministic=True))
    core.reset(np.arange(16), [np.random.default_rng(i) for i in range(16)])
    rng = np.random.default_rng(1)
    finished = np.zeros(16, dtype=bool)
    while not finished.all():
        mask = core.avail_actions()
        acts = np.array([[rng.choice(np.flatnonzero(m)) for m in env_mask] for env_mask in mask])
        acts[finished] = 3
        out = core.step(acts)
        for b in range(16):
            active = [k for k in range(core.n) if core.status[b, k] == ACTIVE]
            zones = [zoned[k] for k in active if zoned[k]]
            assert len(zones) == len(set(zones)), (b, zones)
            for k in active:
                assert core.can_do[core.worker[b, k], k]
        finished |= out.terminated
    changes, star = 0, solve(product).objective
    for b in range(16):
        assert (core.status[b] == DONE).all()
        plan = plan_of(core, b)
        assert plan is not None
        again = make_plan(product, plan.schedule, plan.tool_changes)
        assert again.objective == pytest.approx(plan.objective)
        assert plan.objective >= star - 1e-9
        changes += len(plan.tool_changes or ())
    assert changes > 0  # the robots did change tools


def test_a_tool_change_takes_its_steps_and_cost_before_the_task() -> None:
    """The nutrunner arm of the team example starts the upper cover (gripper) with the
    nutrunner mounted: 2 change steps, then the task's 2; the change's cost 1 on top."""
    core = Core(TEAM_EXAMPLE, 1, EnvOptions(deterministic=True))
    core.reset(np.array([0]), [np.random.default_rng(0)])
    arm = core.agent_ids.index("nutrunner_arm")
    k = TEAM_EXAMPLE.index["remove_upper_cover"]
    # the arm starts at (0, 1); the cover's block is (1, 0): left, then down onto it
    core.step(np.array([[3, 1, 3]]))
    out = core.step(np.array([[3, 0, 3]]))
    assert core.worker[0, k] == arm and core.busy[0, arm] == 2 + 2 - 1
    assert out.reward[0] == pytest.approx(-TEAM_EXAMPLE.time_cost - (1.0 + core.cost[arm, k]))
    assert core.tools[core.tool[0, arm]] == "gripper"
    assert core.start_t[0, k] == 1 + 2  # its work begins after the change


def test_the_team_example_s_env_optimum_reads_as_its_optimal_plan() -> None:
    """The exact search over the env's own dynamics: its best episode replays to its
    return, walking only adds to the plan's J, and that plan is J* here."""
    best = env_optimum(TEAM_EXAMPLE)
    star = solve(TEAM_EXAMPLE).objective
    assert best.best_return <= -star + 1e-9
    assert best.plan.objective == pytest.approx(star)
    again = replay(TEAM_EXAMPLE, best.actions)
    assert again.cost == pytest.approx(-best.best_return)
    assert again.plan is not None and again.plan.objective == pytest.approx(best.plan.objective)


@pytest.mark.parametrize("seed", range(2))
def test_env_optimum_with_a_team_is_exact(seed: int) -> None:
    product = with_team(
        generate(3 + seed, "layered" if seed % 2 else "dag", 90 + seed, max_duration=3),
        1,
        2,
        seed=seed,
        tool_change=1,
    )
    best = env_optimum(product)
    plain = env_optimum(product, heuristic=False)
    assert best.best_return == pytest.approx(plain.best_return)
    star = solve(product).objective
    assert -star + 1e-9 >= -best.plan.objective >= best.best_return - 1e-9
    make_plan(product, best.plan.schedule, best.plan.tool_changes)  # a checked plan


def test_a_failure_goes_to_whichever_human_takes_it() -> None:
    """A robot's faulty task is available to every human of the team and to no robot."""
    product = team_product(2, 2, seed=2)
    core = Core(product, 1)
    core.reset(np.array([0]), [np.random.default_rng(0)])
    core.status[0, 0] = 2  # FAULTY
    core.remaining[0, 0] = max(1, product.tasks[0].units)
    ok = core.startable()[0, :, 0]
    assert ok.tolist() == [a.kind == "human" for a in product.team]


@pytest.mark.parametrize(
    "product",
    [
        generate(8, "dag", 21, fail_prob=0.4, fail_screwless=True, max_verify=3),
        with_team(generate(8, "layered", 22, fail_prob=0.4, max_verify=2), 2, 2, seed=1),
    ],
    ids=["pair", "team"],
)
def test_the_env_s_takeover_is_the_planners(product: Product) -> None:
    """A human finishing a faulty task in the grid world pays and takes what
    ``hrcd.planning.midstate.takeover`` says (the rule the planners and the station use), for every
    human, task and count of screws left. The compiled kernels equal the core bit for bit
    (tests/test_vector.py), so all three agree."""
    from hrcd.planning.midstate import takeover

    core = Core(product, 1)
    checked = 0
    for h in core.humans:
        human = product.team[h]
        for k, t in enumerate(product.tasks):
            spec = product.spec_of(t, human)
            if not t.may_fail or spec is None:
                continue
            for left in range(1, t.units + 1):
                core.reset(np.array([0]), [np.random.default_rng(0)])
                core.status[0, k], core.remaining[0, k] = 2, left  # FAULTY
                cost = core._start(np.array([0]), int(h), np.array([k]))
                want = takeover(product, t.id, left, spec)
                assert cost[0] == pytest.approx(want.cost) and core.busy[0, h] == want.duration
                checked += 1
    assert checked >= 4


def test_a_team_s_optimal_plan_walks_in_the_grid_world() -> None:
    """The plan walk (the trainer's demonstrations) carries out each agent's orders: on the
    team example at J*, on generated team products as a checked plan no better than J*."""
    from hrcd.env.walk import demonstration_walk, walk_plan

    best = solve(TEAM_EXAMPLE)
    walk = walk_plan(TEAM_EXAMPLE, best.agent_orders())
    assert walk.plan.objective == pytest.approx(best.objective)
    assert replay(TEAM_EXAMPLE, walk.actions).cost == pytest.approx(walk.cost)
    for seed in range(3):
        product = with_team(
            generate(9, "dag" if seed % 2 else "layered", 60 + seed), 1, 2, seed=seed
        )
        star = solve(product)
        demo = demonstration_walk(product, star)
        assert demo.plan.objective >= star.objective - 1e-9
        make_plan(product, demo.plan.schedule, demo.plan.tool_changes)
        assert len(demo.actions[0]) == 3
