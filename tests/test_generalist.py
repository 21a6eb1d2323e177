"""Policies that see what the blocks cost (obs="features") and plan products they were not
trained on."""

from __future__ import annotations

import copy
import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from helpers.command import hrcd
from hrcd import generate
from hrcd.env import VecEnv
from hrcd.env.features import VIEW_FEATURES
from hrcd.env.options import EnvOptions
from hrcd.learn.config import obs_options
from hrcd.product import Product, parse_product


def _scaled(product: Product, factor: float, *, time_too: bool) -> Product:
    """The product with every cost (and, with ``time_too``, the cost of time) × factor."""
    d: dict[str, Any] = copy.deepcopy(product.to_dict())
    for t in d["tasks"]:
        t["base_cost"] = round(t["base_cost"] * factor, 6)
        for role in ("human", "robot"):
            if t.get(role):
                t[role]["cost"] = round(t[role]["cost"] * factor, 6)
    if time_too:
        d["time_cost"] *= factor
    return parse_product(d)


def _observations(product: Product, steps: int = 60) -> np.ndarray:
    env = VecEnv(product, 4, EnvOptions(agent_id=True, last_action=True, task_view=True), seed=1)
    obs, _, avail = env.reset()
    rng, seen = np.random.default_rng(0), [obs]
    for _ in range(steps):
        out = env.step(np.argmax(rng.random(avail.shape) * avail, axis=-1))
        seen.append(out.obs)
        avail = out.avail
    return np.stack(seen)


def test_the_features_are_free_of_the_products_scale() -> None:
    """Costs and the cost of time ×3 leave every observation as it was (the features are
    scaled within the product); costs ×3 alone change the step-cost column, and only it."""
    product = generate(9, "dag", 4, fail_prob=0.2)
    base = _observations(product)
    assert np.array_equal(base, _observations(_scaled(product, 3.0, time_too=True)))
    cheaper_time = _observations(_scaled(product, 3.0, time_too=False))
    differ = np.flatnonzero((base != cheaper_time).any(axis=(0, 1, 2)))
    paper_size = base.shape[-1] - 9 * len(VIEW_FEATURES)
    step_cost = VIEW_FEATURES.index("step_cost")
    assert differ.size and all(
        i >= paper_size and (i - paper_size) % len(VIEW_FEATURES) == step_cost for i in differ
    )


@pytest.fixture(scope="module")
def feature_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Product]:
    """A short obs=features run on a 6-task product."""
    from hrcd.learn.training import run_training

    tmp = tmp_path_factory.mktemp("features")
    product = generate(6, "dag", 2)
    path = tmp / "p.yaml"
    path.write_text(yaml.safe_dump(product.to_dict(), sort_keys=False))
    kw: dict[str, Any] = {"obs": "features", "mixer": "attention", "num_envs": 8}
    run_training(product, path, tmp / "run", episodes=48, batch_size=8, eval_interval=16, **kw)
    return tmp / "run", product


@pytest.mark.xdist_group("feature-run")
def test_the_replay_keeps_the_features_exactly(feature_run: tuple[Path, Product]) -> None:
    """The paper's one-hot observations are stored as bytes; the features are fractions and
    must come back from the replay as the agents saw them."""
    from hrcd.learn import Trainer
    from hrcd.learn.acting import collect
    from hrcd.learn.config import TrainConfig
    from hrcd.learn.setup import TrainSetup

    state = torch.load(feature_run[0] / "checkpoint.pt", weights_only=True)
    cfg = TrainConfig.from_dict(state["config"])
    trainer = Trainer(feature_run[1], cfg, TrainSetup.from_dict(state["setup"]))
    batch, _, _ = collect(
        trainer.vec,
        trainer.agent,
        1.0,
        np.random.default_rng(0),
        masked=True,
        device=torch.device("cpu"),
    )
    assert ((batch.obs > 0) & (batch.obs < 1)).any()  # fractions are there to lose
    trainer.buffer.add(batch)
    n = batch.obs.shape[0]
    assert torch.equal(trainer.buffer.obs[:n, : batch.obs.shape[1]], batch.obs)


@pytest.mark.xdist_group("feature-run")
def test_plan_another_product(feature_run: tuple[Path, Product], tmp_path: Path) -> None:
    """``hrcd plan RUN --product FILE`` plans from the file alone: the same product under
    another name gives the run's own answer (from as many rollouts), word for word; a
    larger product is a plan or one line, exit status 2."""
    run, product = feature_run
    own = hrcd("plan", str(run), "--json", "--samples", "8")
    renamed = {**product.to_dict(), "name": "the same module, renamed"}
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump(renamed, sort_keys=False))
    theirs = hrcd("plan", str(run), "--product", str(other), "--json", "--samples", "8")
    assert own.returncode == theirs.returncode and own.returncode in (0, 2), own.stderr
    if own.returncode == 0:
        assert json.loads(own.stdout) == json.loads(theirs.stdout)
    else:  # a 48-episode policy may stall: then it stalls in the same place
        assert own.stderr.split(": ", 1)[1] == theirs.stderr.split(": ", 1)[1]
    bigger = tmp_path / "bigger.yaml"
    bigger.write_text(yaml.safe_dump(generate(14, "layered", 3).to_dict(), sort_keys=False))
    r = hrcd("plan", str(run), "--product", str(bigger))
    assert r.returncode in (0, 2) and "Traceback" not in r.stderr
    if r.returncode == 0:
        assert "J*" in r.stdout  # a plan of all 14 tasks and its gap
    else:
        assert "14 tasks" in r.stderr or "tasks are left" in r.stderr


def test_a_paper_observation_run_refuses_another_product(tmp_path: Path) -> None:
    from hrcd.learn.training import run_training

    product = generate(5, "dag", 1)
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(product.to_dict(), sort_keys=False))
    run_training(product, path, tmp_path / "run", episodes=16, num_envs=8, batch_size=8)
    r = hrcd("plan", str(tmp_path / "run"), "--product", str(path))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "obs=features" in r.stderr and "Traceback" not in r.stderr


def test_a_pool_spec_is_read_and_drawn_reproducibly() -> None:
    from hrcd.learn.pool import PoolSpec

    spec = PoolSpec.parse("tasks=7-9, modes=dag+layered, fail=0.1-0.2, count=6, new=0, seed=3")
    assert spec == PoolSpec((7, 9), ("dag", "layered"), (0.1, 0.2), 6, 0, 3)
    pool, again = spec.products(), spec.products()
    assert [p.to_dict() for p in pool] == [p.to_dict() for p in again]
    assert all(7 <= len(p.tasks) <= 9 for p in pool)
    assert {p.mode for p in pool} == {"dag", "layered"}
    fails = {t.robot.fail_prob for p in pool for t in p.tasks if t.robot and t.robot.fail_prob}
    assert fails and all(0.1 <= f <= 0.2 for f in fails)
    held = spec.products(held_out=True)
    assert not {p.name for p in held} & {p.name for p in pool}  # never trained on
    # the small seeds of the examples and benchmarks are not in a pool
    assert all(int(p.name.rsplit("seed", 1)[1]) >= 1_000_000 for p in pool + held)
    for bad, why in [
        ("tasks=9-7", "low to high"),
        ("modes=tree", "modes are"),
        ("count=0", "positive"),
        ("new=-1", "fixed pool"),
        ("size=9", "unknown key"),
        ("tasks", "KEY=VALUE"),
        ("fail=1.5", "[0, 1)"),
    ]:
        with pytest.raises(ValueError, match=re_escape(why)):
            PoolSpec.parse(bad)


def re_escape(text: str) -> str:
    import re

    return re.escape(text)


@pytest.fixture(scope="module")
def generalist_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``hrcd train --products`` on three 5–6-task products, briefly."""
    out = tmp_path_factory.mktemp("generalist") / "run"
    r = hrcd(*GENERALIST_ARGS, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "zero-shot on 4 held-out products" in r.stdout
    said = " ".join(r.stdout.split())
    assert "3 products at a time, a new one every 64 episodes" in said
    assert "budget 96 episodes, ε 1 → 0.05 over 48" in said
    return out


GENERALIST_ARGS = (
    "train",
    "--products",
    "tasks=5-6,count=3",
    "--held-out",
    "tasks=5-6,count=4,seed=1",
    "--episodes",
    "96",
    "--seed",
    "2",
    *("--set", "eval_interval=48", "--set", "num_envs=8", "--set", "batch_size=8"),
)


@pytest.mark.xdist_group("generalist-run")
def test_training_on_many_products(generalist_run: Path, tmp_path: Path) -> None:
    """The run writes its pool, a zero-shot row per evaluation and a policy file; the same
    seed gives the same rows; the policy plans a product from a file (or says in one line
    where its rollout stalls), and a product-less run asks for one."""
    import csv

    from hrcd.learn.policy import load_policy_file
    from hrcd.learn.pool import PoolSpec

    pool = json.loads((generalist_run / "products.json").read_text())
    # three to start with, and at episode 64 the stream's next one (new=64 by default)
    spec = PoolSpec.parse("tasks=5-6,count=3")
    assert pool["products"] == [spec.product(k).name for k in range(4)]
    assert pool["held_out"] == [
        p.name for p in PoolSpec.parse("tasks=5-6,count=4,seed=1").products(held_out=True)
    ]
    rows = list(csv.DictReader((generalist_run / "zero_shot.csv").open()))
    assert [int(r["episode"]) for r in rows] == [48, 96]
    assert all(0 <= int(r["finished"]) <= 4 for r in rows)
    policy = load_policy_file(generalist_run / "policy.pt")
    assert policy.config.obs == "features" and policy.config.mixer == "attention"
    assert (generalist_run / "policy.pt").stat().st_size < 1_000_000
    again = tmp_path / "again"
    assert hrcd(*GENERALIST_ARGS, "--out", str(again)).returncode == 0
    rows2 = list(csv.DictReader((again / "zero_shot.csv").open()))
    drop = ("wall_seconds",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in rows] == [
        {k: v for k, v in r.items() if k not in drop} for r in rows2
    ]
    product = tmp_path / "new.yaml"
    product.write_text(yaml.safe_dump(generate(7, "dag", 11).to_dict(), sort_keys=False))
    for args in (
        ("plan", str(generalist_run), "--product", str(product)),
        ("plan", str(generalist_run / "policy.pt"), "--product", str(product), "--json"),
    ):
        r = hrcd(*args)
        assert "Traceback" not in r.stderr
        if r.returncode == 0:
            assert "J*" in r.stdout or json.loads(r.stdout)["makespan"] > 0
        else:
            assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
            assert "none of its 64 rollouts finishes" in r.stderr
    r = hrcd("plan", str(generalist_run))
    assert r.returncode == 2 and "give the one to plan (--product)" in r.stderr


@pytest.mark.xdist_group("generalist-run")
def test_fine_tuning_starts_from_the_policy(generalist_run: Path, tmp_path: Path) -> None:
    """``--init RUN_DIR``: the new run's networks start as the policy's, and its config takes
    the policy's architecture, its reward scale and a lower starting ε, which it says (here
    no gradient step is taken: 8 episodes, batch 16)."""
    from hrcd.learn.policy import load_policy_file

    product = tmp_path / "p.yaml"
    product.write_text(yaml.safe_dump(generate(6, "layered", 5).to_dict(), sort_keys=False))
    out = tmp_path / "tuned"
    r = hrcd(
        "train", str(product), "--init", str(generalist_run), "--episodes", "8",
        "--set", "num_envs=8", "--set", "batch_size=16", "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "starting from the weights of" in r.stdout
    said = " ".join(r.stdout.split())
    assert "ε 0.2 → 0.05" in said and "rewards × 100 / J* in the replay" in said
    state = torch.load(out / "checkpoint.pt", weights_only=True)
    assert state["config"]["obs"] == "features" and state["config"]["mixer"] == "attention"
    assert state["config"]["epsilon_start"] == 0.2 and state["config"]["reward_scale"] == 100
    policy = load_policy_file(generalist_run / "policy.pt")
    for key, value in policy.agent.state_dict().items():
        assert torch.equal(state["agent"][key], value), key
    for key, value in policy.mixer.items():
        assert torch.equal(state["mixer"][key], value), key
    r = hrcd("train", str(product), "--init", str(tmp_path / "nothing.pt"), "--out", str(out))
    assert r.returncode == 2 and "no such policy file" in r.stderr


def test_fine_tuning_keeps_the_return_the_policy_learned() -> None:
    """The shipped generalist learned a return with the walk term, the time-out charge and
    rewards scaled to its units; a fine-tuning run must estimate the same one (otherwise
    its first updates pull every value towards another target), whatever the defaults."""
    from hrcd.learn import TrainConfig
    from hrcd.learn.config import RETURN_DEFINITION
    from hrcd.learn.policy import REWARD_SCALE, fine_tune_config, generalist_path, load_policy_file

    policy = load_policy_file(generalist_path())
    assert policy.config.timeout_charge and policy.config.shaping_walk == 1.0  # not defaults
    tuned = fine_tune_config(TrainConfig(), policy)
    for key in RETURN_DEFINITION:
        assert getattr(tuned, key) == getattr(policy.config, key), key
    assert tuned.reward_scale == REWARD_SCALE and TrainConfig().reward_scale is None


def test_damaged_policy_files_are_one_line_errors(tmp_path: Path) -> None:
    product = tmp_path / "p.yaml"
    product.write_text(yaml.safe_dump(generate(5, "dag", 1).to_dict(), sort_keys=False))
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a policy")
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    pickled = tmp_path / "pickled.pt"  # torch warns about the protocol before refusing it
    pickled.write_bytes(pickle.dumps({"code": print}, protocol=4))
    for path, why in (
        (junk, "not a readable policy file"),
        (foreign, "not an hrcd policy"),
        (pickled, "objects other than tensors"),
    ):
        r = hrcd("plan", str(path), "--product", str(product))
        assert r.returncode == 2 and why in r.stderr and "Traceback" not in r.stderr
        assert r.stderr.count("\n") == 1, r.stderr


def test_the_written_policy_is_a_moving_average_of_the_agent() -> None:
    """With policy_average = d, each gradient step moves the policy's weights d of the way
    to stay and 1 − d to the agent's new ones; without it the policy is the agent."""
    from hrcd.learn.config import TrainConfig
    from hrcd.learn.generalist import GeneralistTrainer

    pool = [generate(5, "dag", 1), generate(6, "layered", 2)]
    kw: dict[str, Any] = {"obs": "features", "mixer": "attention", "num_envs": 8}
    cfg = TrainConfig(batch_size=8, policy_average=0.25, **kw)
    trainer = GeneralistTrainer(pool, pool[:1], cfg)
    assert trainer.policy is not trainer.learner.agent
    m = trainer.members[1]
    trainer._collect(m)
    before = [p.detach().clone() for p in trainer.policy.parameters()]
    trainer._update(m)
    for avg, old, new in zip(
        trainer.policy.parameters(), before, trainer.learner.agent.parameters(), strict=True
    ):
        assert torch.allclose(avg, 0.25 * old + 0.75 * new, atol=1e-6)
    moved = zip(before, trainer.policy.parameters(), strict=True)
    assert not all(torch.equal(a, b) for a, b in moved)
    plain = GeneralistTrainer(pool, pool[:1], TrainConfig(batch_size=8, **kw))
    assert plain.policy is plain.learner.agent
    with pytest.raises(ValueError, match="policy_average"):
        TrainConfig(policy_average=1.0)


def test_a_pool_too_large_for_memory_is_refused_before_anything_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "run"
    monkeypatch.setenv("HRCD_MEMORY_GIB", "0.01")
    r = hrcd("train", "--products", "tasks=9-12,count=64", "--out", str(out))
    assert r.returncode == 2 and "a pool of 64 products would need about" in r.stderr
    assert not any(f for f in out.iterdir() if f.name != ".lock")


def test_the_shipped_generalist_plans_products_it_never_saw(tmp_path: Path) -> None:
    """The packaged policy file loads, is small, and plans the paper module (which it never
    trained on: its pools are generated) at J*, and a generated product to a feasible plan
    of every task, from the command line; ``--samples 1`` is the greedy rollout alone."""
    from hrcd.learn.policy import generalist_path, load_policy_file

    path = generalist_path()
    assert path.stat().st_size < 2_000_000
    assert load_policy_file(path).config.obs == "features"
    paper = Path(__file__).resolve().parents[1] / "examples" / "ms372p5s_module.yaml"
    r = hrcd("plan", "--generalist", "--product", str(paper), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["objective"] == 155.2
    # its greedy rollout stalls on this one; the default best of 64 rollouts plans it
    stalled = generate(9, "layered", 2)
    product = tmp_path / "g9.yaml"
    product.write_text(yaml.safe_dump(stalled.to_dict(), sort_keys=False))
    r = hrcd("plan", "--generalist", "--product", str(product), "--json")
    assert r.returncode == 0, r.stderr
    plan = json.loads(r.stdout)
    assert sorted(e["task"] for e in plan["schedule"]) == sorted(t.id for t in stalled.tasks)
    r = hrcd("plan", "--generalist", "--product", str(product), "--samples", "1")
    assert r.returncode == 2 and "the greedy rollout does not finish" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_directory_of_product_files_is_a_fixed_pool(tmp_path: Path) -> None:
    """``--products DIR``: its files are the pool (no stream); an empty directory or a bad
    file in it is one line, exit status 2."""
    pool = tmp_path / "pool"
    pool.mkdir()
    r = hrcd("train", "--products", str(pool), "--out", str(tmp_path / "empty"))
    assert r.returncode == 2 and "no product files" in r.stderr
    for k, (n, mode) in enumerate([(5, "dag"), (6, "layered")]):
        p = generate(n, mode, 40 + k)  # type: ignore[arg-type]
        (pool / f"p{k}.yaml").write_text(yaml.safe_dump(p.to_dict(), sort_keys=False))
    out = tmp_path / "run"
    args = ("--episodes", "32", "--set", "num_envs=8", "--set", "batch_size=8")
    r = hrcd("train", "--products", str(pool), *args, "--out", str(out))
    assert r.returncode == 0, r.stderr
    drawn = json.loads((out / "products.json").read_text())["products"]
    assert drawn == ["generated-dag-5-seed40", "generated-layered-6-seed41"]
    (pool / "bad.yaml").write_text("name: x\ntasks: []\n")
    r = hrcd("train", "--products", str(pool), *args, "--out", str(tmp_path / "bad"))
    assert r.returncode == 2 and "bad.yaml" in r.stderr and "Traceback" not in r.stderr


def test_sampled_rollouts_keep_the_best_plan_and_replay_to_it() -> None:
    """Reading a plan from the best of N rollouts: on products the shipped generalist
    stalls on greedily, some sample finishes; the winner's actions, replayed in a fresh
    env, give the same plan and cost; it is never worse than the greedy plan; the same seed
    draws the same rollouts; and one sample is the greedy rollout itself."""
    from hrcd.env.replay import replay
    from hrcd.learn.acting import greedy_rollout
    from hrcd.learn.policy import generalist_path, load_policy_file
    from hrcd.planning.plan import make_plan

    policy = load_policy_file(generalist_path())
    rescued = 0
    for product in (generate(9, "layered", 2), generate(10, "dag", 5), generate(10, "dag", 7)):
        setup, greedy = policy.plan(product)
        _, best = policy.plan(product, 64, setup=setup)
        assert best.plan is not None
        make_plan(product, best.plan.schedule)  # precedence, roles, one at a time
        rescued += greedy.plan is None
        if greedy.plan is not None:
            assert best.plan.objective <= greedy.plan.objective + 1e-9
        again = replay(product, best.actions, max_steps=setup.step_limit)
        assert again.plan == best.plan
        assert again.cost == pytest.approx(best.cost)
        assert (
            policy.plan(product, 32, seed=3, setup=setup)[1]
            == policy.plan(product, 32, seed=3, setup=setup)[1]
        )
        one = greedy_rollout(
            product,
            policy.agent,
            torch.device("cpu"),
            setup.step_limit,
            options=obs_options(policy.config),
        )
        assert one == greedy
    assert rescued == 2  # the benchmark's products whose greedy rollouts stall
    with pytest.raises(ValueError, match="samples"):
        greedy_rollout(product, policy.agent, torch.device("cpu"), samples=0)


@pytest.mark.slow
def test_a_run_on_many_products_resumes_after_kill_9_and_reports(tmp_path: Path) -> None:
    """``hrcd train --products`` killed with SIGKILL after a checkpoint; ``--resume``
    continues from it with the pool it held then, to the end of the budget, and
    zero_shot.csv stays one evaluation every eval_interval episodes; ``hrcd report``
    renders the run."""
    import csv
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "many"
    args = [a if a != "96" else "240" for a in GENERALIST_ARGS]
    args += ["--set", "checkpoint_interval=32", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "hrcd", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / "zero_shot.csv").exists():  # a checkpoint came first (32 < 48)
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert (out / "checkpoint.pt").exists()
    r = hrcd("train", "--resume", str(out))
    assert r.returncode == 0, r.stderr
    assert "resuming at episode" in r.stdout
    rows = list(csv.DictReader((out / "zero_shot.csv").open()))
    assert [int(x["episode"]) for x in rows] == list(range(48, 241, 48))
    pool = json.loads((out / "products.json").read_text())
    assert len(pool["products"]) >= 3 + 3  # new ones at 64, 128 and 192: the stream went on
    # the report of such a run: its zero-shot curve and rows, what it trained and held out
    r = hrcd("report", str(out))
    assert r.returncode == 0, r.stderr
    page = (out / "report.html").read_text()
    assert "Zero-shot on the held-out products" in page and "data:image/png;base64," in page
    assert all(name in page for name in pool["held_out"] + pool["products"])
    assert page.count("<tr><td>") >= len(rows)
    r = hrcd("train", "--resume", str(tmp_path / "nothing"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
