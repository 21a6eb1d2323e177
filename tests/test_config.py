"""Training settings: Table 6's defaults, the ε schedule, budgets that grow with the product,
--set overrides and recipes."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from hrcd import generate, load_product
from hrcd.learn import TrainConfig, Trainer, TrainSetup
from hrcd.learn.training import solve_setup

SMALL = generate(4, "layered", 2)


def test_epsilon_anneals_linearly() -> None:
    cfg = TrainConfig(episodes=8, epsilon_anneal_episodes=100)
    tr = Trainer(SMALL, cfg, solve_setup(SMALL, cfg)[0])
    tr.episode = 50
    assert tr.epsilon() == pytest.approx(1.0 + 0.5 * (0.05 - 1.0))
    tr.episode = 1000
    assert tr.epsilon() == pytest.approx(0.05)


def test_the_default_budget_grows_with_the_product_and_a_given_one_is_kept() -> None:
    from hrcd.learn.setup import describe_setup

    paper = load_product(Path(__file__).parents[1] / "examples" / "ms372p5s_module.yaml")
    large = generate(25, "dag", 3)
    budgets = {}
    for product in (SMALL, paper, large):
        setup, plan = solve_setup(product, TrainConfig())
        budgets[len(product.tasks)] = (
            setup.episodes,
            setup.epsilon_anneal_episodes,
            setup.eval_interval,
        )
    # up to 10 tasks the paper module's budget; 25 tasks: 2.5 times it
    assert budgets == {4: (4000, 2000, 16), 10: (4000, 2000, 16), 25: (10000, 5000, 40)}
    line = describe_setup(TrainConfig(), setup, plan.makespan, 10, 25)
    assert "budget 10,000 episodes (25 tasks: 2.5 × the budget of a 10-task product)" in line
    assert "over 5,000 episodes; evaluated every 40 episodes" in line
    given = TrainConfig(episodes=600, epsilon_anneal_episodes=300, eval_interval=8)
    setup = solve_setup(large, given)[0]
    assert (setup.episodes, setup.epsilon_anneal_episodes, setup.eval_interval) == (600, 300, 8)
    assert "(25 tasks" not in describe_setup(given, setup, plan.makespan, 10, 25)
    assert TrainSetup.from_dict(setup.to_dict()) == setup  # as a checkpoint stores it
    # the trainer runs the setup's budget: 48 episodes, an evaluation every 16
    cfg = TrainConfig(episodes=48, num_envs=8, eval_interval=16, stop_after_optimal=0)
    result = Trainer(SMALL, cfg, solve_setup(SMALL, cfg)[0]).run()
    assert [row["episode"] for row in result.metrics] == [16, 32, 48]


def test_config_defaults_follow_table6() -> None:
    c = TrainConfig()
    assert (
        c.batch_size,
        c.buffer_size,
        c.hidden_dim,
        c.mixing_embed_dim,
        c.hypernet_layers,
        c.rnn,
    ) == (32, 500, 64, 32, 1, "lstm")
    # the documented deviations (docs/learning.md): Table 6 says 5000 episodes, 200 and 5e-4
    assert (c.target_update_interval, c.lr, c.updates_per_iteration) == (8, 2e-3, 8)
    assert replace(c, algo="dqn").masked is False and c.masked is True


def test_parse_overrides_reads_json_values_and_names_bad_fields() -> None:
    from hrcd.learn.config import parse_overrides

    got = parse_overrides(["lr=0.002", "rnn=gru", "gamma=null", "shaping=false"])
    assert got == {"lr": 0.002, "rnn": "gru", "gamma": None, "shaping": False}
    with pytest.raises(ValueError, match="'epsilon=1'"):
        parse_overrides(["epsilon=1"])
    with pytest.raises(ValueError, match="FIELD=VALUE"):
        parse_overrides(["lr"])


def test_a_recipe_s_fields_give_way_to_overrides_and_not_to_a_policy_s_return() -> None:
    """``train(recipe=...)`` and ``hrcd train --recipe`` build their config here: the
    recipe's fields over the base, the caller's overrides over those; the default recipe
    is the base itself; a fine-tuning run refuses any other."""
    from hrcd.learn import RECIPES, with_recipe

    base = TrainConfig(seed=3)
    assert with_recipe(base, "pure-rl", {}) == base
    assert with_recipe(base, "pure-rl", {}, fine_tuning=True) == base
    cfg = with_recipe(base, "demonstrations", {"plan_samples": 8})
    assert cfg.seed == 3 and cfg.plan_samples == 8
    assert cfg.demonstrations == RECIPES["demonstrations"]["demonstrations"] > 0
    assert cfg.reward_scale == 100.0 and cfg.timeout_charge and cfg.demonstration_margin > 0
    with pytest.raises(ValueError, match="from random weights"):
        with_recipe(base, "demonstrations", {}, fine_tuning=True)
    with pytest.raises(
        ValueError, match="no recipe 'dqfd': expected one of pure-rl, thorough, large, demo"
    ):
        with_recipe(base, "dqfd", {})


def test_the_budget_factor_grows_the_default_budget_and_epsilon_not_the_evaluations() -> None:
    """``budget_factor`` (the ``thorough`` recipe's 1.5) multiplies the product-derived
    budget and ε schedule; given values stay, the evaluation interval stays, and the run's
    line says why its budget is what it is."""
    from hrcd.learn import with_recipe
    from hrcd.learn.config import run_budget
    from hrcd.learn.setup import describe_setup

    thorough = with_recipe(TrainConfig(), "thorough", {})
    assert (thorough.budget_factor, thorough.plan_samples) == (1.5, 16)
    budget = run_budget(thorough, 10)
    assert budget == {"episodes": 6000, "epsilon_anneal_episodes": 3000, "eval_interval": 16}
    assert run_budget(thorough, 20)["episodes"] == 12000
    assert run_budget(replace(thorough, episodes=500), 20)["episodes"] == 500
    assert run_budget(TrainConfig(), 10)["episodes"] == 4000
    tiny = run_budget(TrainConfig(budget_factor=1e-9), 10)
    assert (tiny["episodes"], tiny["epsilon_anneal_episodes"]) == (1, 1)
    setup, plan = solve_setup(SMALL, thorough)
    line = describe_setup(thorough, setup, plan.makespan, 6, len(SMALL.tasks))
    assert "6,000 episodes (× 1.5: budget_factor)" in line and "over 3,000 episodes" in line
    assert "the best plan of 16 rollouts" in line


def test_the_large_recipe_doubles_the_step_limit_and_charges_a_time_out() -> None:
    from hrcd.learn import with_recipe
    from hrcd.learn.config import run_budget
    from hrcd.learn.setup import describe_setup, grid_walk

    large = with_recipe(TrainConfig(), "large", {})
    assert (large.budget_factor, large.plan_samples) == (2.0, 16)
    budget = run_budget(large, 20)  # twice a 20-task product's usual budget and ε schedule
    assert (budget["episodes"], budget["epsilon_anneal_episodes"]) == (16000, 8000)
    assert large.timeout_charge and large.shaping_walk == 1.0
    setup, plan = solve_setup(SMALL, large)
    usual, _ = solve_setup(SMALL, TrainConfig())
    grid = grid_walk(SMALL)
    assert setup.step_limit == int(5 * plan.makespan + grid) > usual.step_limit
    assert usual.step_limit == int(2.5 * plan.makespan + grid)
    line = describe_setup(large, setup, plan.makespan, grid, len(SMALL.tasks))
    assert f"step limit {setup.step_limit} = 5 × the optimal makespan" in line
    assert with_recipe(TrainConfig(), "large", {"episode_limit_makespans": 3.0}).timeout_charge


def test_a_setting_the_run_would_ignore_is_refused(tmp_path: Path) -> None:
    """policy_average only means something for a run on many products, reward_scale and
    self_imitation only for a run on one: each is refused where it would be silently
    ignored."""
    from helpers.command import hrcd
    from hrcd.learn.generalist import GeneralistTrainer
    from hrcd.learn.training import run_config

    with pytest.raises(ValueError, match="policy_average averages the weights"):
        run_config(overrides={"policy_average": 0.5})
    assert run_config(overrides={"policy_average": 0.0}).policy_average == 0.0
    config = TrainConfig(obs="features", mixer="attention", reward_scale=10.0)
    with pytest.raises(ValueError, match="reward_scale is for a run on one product"):
        GeneralistTrainer([SMALL], [], config)
    config = TrainConfig(obs="features", mixer="attention", self_imitation=4)
    with pytest.raises(ValueError, match="self_imitation is for a run on one product"):
        GeneralistTrainer([SMALL], [], config)
    many = ("train", "--products", "tasks=5-6,count=2", "--out", str(tmp_path / "m"))
    r = hrcd(*many, "--set", "reward_scale=10")
    assert r.returncode == 2 and "reward_scale is for a run on one product" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "m").exists()


def test_a_team_s_budget_grows_by_half_per_agent_and_its_plans_are_sampled() -> None:
    from hrcd.learn.config import TEAM_PLAN_SAMPLES, run_budget
    from hrcd.learn.setup import describe_setup
    from hrcd.learn.training import run_config

    team = load_product(Path(__file__).parents[1] / "examples" / "ms372p5s_team.yaml")
    setup, plan = solve_setup(team, TrainConfig())
    assert (setup.episodes, setup.epsilon_anneal_episodes, setup.eval_interval) == (6000, 3000, 24)
    assert run_budget(TrainConfig(), 25, 4)["episodes"] == 20000  # 2.5 × 2
    line = describe_setup(TrainConfig(), setup, plan.makespan, 10, 9, 3)
    assert "(9 tasks, 3 agents: 1.5 × the budget of a 10-task product with two agents)" in line
    # the plans of a team's run come from several rollouts unless asked otherwise
    assert run_config(tasks=9, agents=3).plan_samples == TEAM_PLAN_SAMPLES
    assert run_config(tasks=9, agents=2).plan_samples == 1
    assert run_config(overrides={"plan_samples": 1}, tasks=9, agents=3).plan_samples == 1
    assert run_config("demonstrations", tasks=9, agents=3).plan_samples == 64


def test_train_with_demonstrations_says_so_and_a_plan_it_cannot_walk_is_one_line(
    tmp_path: Path, paper_path: Path
) -> None:
    """``--recipe demonstrations`` puts the recipe table's fields in the run's config, an
    explicit ``--set`` wins over the recipe, and the run says it learns from
    demonstrations. A plan it cannot walk, a recipe it does not know, a recipe for a
    fine-tuning run, a setting out of range and settings for a resumed run are one-line
    refusals."""
    from helpers.command import hrcd
    from hrcd.basics.recipes import RECIPES

    run = tmp_path / "run"
    args = ("train", str(paper_path), "--episodes", "16", "--out", str(run))
    r = hrcd(
        *args, "--recipe", "demonstrations", "--set", "demonstrations=4",
        "--set", "epsilon_start=0.2",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    said = " ".join(r.stdout.split())
    assert "learns from demonstrations, not pure RL: 4 copies of the solver's plan" in said
    assert "(29 steps)" in said
    assert "rewards × 100 / J* in the replay" in said and "ε 0.2 → 0.05" in said
    config = json.loads((run / "config.json").read_text())
    wanted = dict(RECIPES["demonstrations"]) | {"demonstrations": 4, "epsilon_start": 0.2}
    assert {key: config[key] for key in wanted} == wanted
    assert wanted["demonstration_margin"] > 0 and wanted["reward_scale"] == 100.0
    bad = tmp_path / "bad"
    r = hrcd(*args[:-1], str(bad), "--set", "demonstrations=4", "--set", "episode_limit=10")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "do not finish in the grid world within 10 steps" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert sorted(f.name for f in bad.iterdir()) == [".lock"]  # nothing else written
    for extra, says in (
        (
            ("--recipe", "fast"),
            "no recipe 'fast': expected one of pure-rl, thorough, large, demonstrations",
        ),
        (("--recipe", "demonstrations", "--init", "generalist"), "from random weights"),
        (("--set", "plan_samples=0"), "plan_samples must be an integer from 1 to 4,096, got 0"),
    ):
        r = hrcd("train", str(paper_path), "--out", str(tmp_path / "refused"), *extra)
        assert r.returncode == 2 and says in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "refused").exists()
    r = hrcd("train", "--resume", str(run), "--set", "lr=0.01")
    assert r.returncode == 2 and "give no --set or --recipe" in r.stderr
