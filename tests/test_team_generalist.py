"""One policy across team compositions: agents told apart by what they are (their kind and
capabilities, not an id), a mixer over any number of agents, pools that draw teams, and
plans of teams the policy never saw, checked by the plan checker."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from helpers.command import hrcd
from hrcd import generate, load_product, parse_product
from hrcd.env import VecEnv
from hrcd.env.core import Core
from hrcd.env.features import MEMBER_FEATURES, member_features, task_features
from hrcd.env.options import EnvOptions
from hrcd.learn.modules import AttentionMixer
from hrcd.learn.pool import PoolSpec, products_of
from hrcd.planning.plan import make_plan, plan_from_json
from hrcd.product import ProductError
from hrcd.product.generate import with_drawn_team, with_team

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TEAM = EXAMPLES / "ms372p5s_team.yaml"
CAPABILITIES = EnvOptions(last_action=True, task_view=True, capabilities=True)


def _teams() -> list:
    base = generate(9, "dag", 4, fail_prob=0.2)
    return [base, *(with_team(base, h, r, seed=2) for h, r in ((1, 2), (2, 1), (2, 2), (2, 4)))]


def test_the_capability_observation_has_one_size_for_every_team() -> None:
    """With ``capabilities`` the agents' input is the same length for the pair and teams
    of 3 to 6; each agent's last numbers are its member features; what comes before them
    is the team-field observation without the agent id."""
    sizes = set()
    for product in _teams():
        env = VecEnv(product, 3, CAPABILITIES, seed=1, backend="numpy")
        obs = env.reset()[0]
        sizes.add(env.obs_size)
        m = len(MEMBER_FEATURES)
        assert np.array_equal(
            obs[..., -m:], np.broadcast_to(member_features(product), (3, *obs.shape[1:2], m))
        )
        kinds = obs[..., -m - 11 : -m - 9]  # the team fields: kind (2), tool changes (9)
        assert np.array_equal(kinds[..., 0], np.broadcast_to(env.core.is_human, kinds.shape[:2]))
    assert len(sizes) == 1


def test_member_features_describe_what_each_agent_can_do() -> None:
    """Kind, the share of tasks it can do, its tools; free of the product's cost scale."""
    product = load_product(TEAM)
    f = member_features(product)
    col = {name: f[:, i] for i, name in enumerate(MEMBER_FEATURES)}
    assert f.min() >= 0.0 and f.max() <= 1.0
    for a, agent in enumerate(product.team):
        assert col["human"][a] == (agent.kind == "human")
        can = sum(product.spec_of(t, agent) is not None for t in product.tasks)
        assert col["can_share"][a] == pytest.approx(can / len(product.tasks))
        assert col["team_share"][a] == pytest.approx(1 / len(product.team))
    data = product.to_dict()
    for task in data["tasks"]:
        for role in ("human", "robot"):
            if task.get(role):
                task[role]["cost"] *= 3
        for spec in (task.get("by") or {}).values():
            if "cost" in spec:
                spec["cost"] *= 3
    assert np.allclose(member_features(parse_product(data)), f)


def test_a_capability_mixer_mixes_any_team_monotonically_and_by_what_agents_are() -> None:
    """The same weights mix teams of 2, 3 and 6 agents; ∂Q_tot/∂Q_a ≥ 0; and reordering a
    team (its agents' Q-values, state columns and features together) leaves Q_tot as it
    was: an agent counts for what it is, not for its place."""
    torch.manual_seed(0)
    products = _teams()
    first = products[0]
    mixer = AttentionMixer(
        2,
        torch.from_numpy(task_features(first)),
        16,
        torch.from_numpy(member_features(first)),
    )
    for product in products:
        mixer.set_tasks(
            torch.from_numpy(task_features(product)), torch.from_numpy(member_features(product))
        )
        core = Core(product, 8)
        core.reset(np.arange(8), [np.random.default_rng(k) for k in range(8)])
        states = torch.from_numpy(core.global_state()) + torch.rand(8, core.state_size) * 0.1
        A = core.n_agents
        qs = (torch.randn(8, A) * 5).requires_grad_(True)
        total = mixer(qs, states)
        total.sum().backward()  # type: ignore[no-untyped-call]
        assert qs.grad is not None and bool((qs.grad >= 0).all())
        perm = torch.arange(A - 1, -1, -1)
        g = core.global_layout
        swapped = states.clone()
        for name in ("row", "col", "busy"):
            at = g.agent_at(name)
            swapped[:, at : at + A] = states[:, at : at + A][:, perm]
        mixer.set_tasks(
            torch.from_numpy(task_features(product)),
            torch.from_numpy(member_features(product))[perm],
        )
        assert torch.allclose(mixer(qs.detach()[:, perm], swapped), total.detach(), atol=1e-5)
    assert "agent_id" not in dict(mixer.named_parameters())


def test_a_pool_draws_teams_and_the_pair_s_stream_is_unchanged() -> None:
    """``teams=`` draws each product's composition (``pair`` for the paper's two); a pool
    without it, or with the pair alone, draws the very products it always did."""
    plain = [p.name for p in PoolSpec.parse("tasks=6-9,count=6").products()]
    assert [p.name for p in PoolSpec.parse("tasks=6-9,count=6,teams=pair").products()] == plain
    spec = PoolSpec.parse("tasks=6-9,count=12,teams=pair/1+2/2+1")
    drawn = spec.products()
    seen = {
        (sum(a.kind == "human" for a in p.team), sum(a.kind == "robot" for a in p.team))
        for p in drawn
    }
    assert seen == {(1, 1), (1, 2), (2, 1)}
    assert any(p.is_pair for p in drawn) and not all(p.is_pair for p in drawn)
    assert [p.to_dict() for p in spec.products()] == [p.to_dict() for p in drawn]
    k = next(i for i, p in enumerate(drawn) if not p.is_pair)
    n = drawn[k]
    assert (
        n.to_dict()
        == with_drawn_team(
            PoolSpec.parse("tasks=6-9").product(k),
            sum(a.kind == "human" for a in n.team),
            sum(a.kind == "robot" for a in n.team),
            1_000_000 + k,
        ).to_dict()
    )
    for bad, said in (
        ("teams=0+2", "at least one human"),
        ("teams=3+4", "6 at most"),
        ("teams=two", "pair or HUMANS+ROBOTS"),
    ):
        with pytest.raises(ProductError, match=re.escape(said)):
            products_of(bad)


def test_an_agent_id_policy_refuses_a_team_of_another_size(tmp_path: Path) -> None:
    """The shipped generalist (the pair, agent ids) asked to plan a team: one line that says
    why and what plans any team, exit status 2."""
    from hrcd.learn.policy import generalist_path

    r = hrcd("plan", str(generalist_path()), "--product", str(TEAM))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "team of 3" in r.stderr and "obs=capabilities" in r.stderr


TEAM_RUN = (
    "train",
    "--products",
    "tasks=5-6,teams=pair/1+2/2+1,count=3,new=32",
    "--held-out",
    "tasks=5-6,teams=2+2,count=2",
    "--episodes",
    "64",
    "--seed",
    "1",
    *("--set", "eval_interval=32", "--set", "num_envs=8", "--set", "batch_size=8"),
    *("--set", "demonstrations=2"),
)


def test_a_run_across_teams_plans_teams_it_never_saw(tmp_path: Path) -> None:
    """A run on a pool of mixed teams defaults to the capability observation, trains on
    every composition it draws (each with its own replay) and evaluates held-out teams of
    another composition; its policy plans a pair product and a team of four, each plan
    checked by the plan checker, or says in one line where its rollout stalls; the same
    seed gives the same rows."""
    import csv

    from hrcd.learn.policy import load_policy_file

    out = tmp_path / "run"
    r = hrcd(*TEAM_RUN, "--out", str(out))
    assert r.returncode == 0, r.stderr
    policy = load_policy_file(out / "policy.pt")
    assert policy.config.obs == "capabilities" and policy.config.mixer == "attention"
    pool = json.loads((out / "products.json").read_text())
    assert len(pool["products"]) >= 4 and len(pool["held_out"]) == 2
    rows = list(csv.DictReader((out / "zero_shot.csv").open()))
    assert [int(x["episode"]) for x in rows] == [32, 64]
    again = tmp_path / "again"
    assert hrcd(*TEAM_RUN, "--out", str(again)).returncode == 0
    rows2 = list(csv.DictReader((again / "zero_shot.csv").open()))
    assert [{k: v for k, v in x.items() if k != "wall_seconds"} for x in rows] == [
        {k: v for k, v in x.items() if k != "wall_seconds"} for x in rows2
    ]
    four = with_drawn_team(generate(6, "layered", 8), 2, 2, 8)
    for product in (generate(6, "dag", 9), four):
        path = tmp_path / f"{product.name}.yaml"
        path.write_text(yaml.safe_dump(product.to_dict(), sort_keys=False))
        r = hrcd("plan", str(out), "--product", str(path), "--json")
        assert "Traceback" not in r.stderr
        if r.returncode == 0:
            plan = plan_from_json(product, json.loads(r.stdout))
            if not product.is_pair:
                again_plan = make_plan(product, plan.schedule, plan.tool_changes)
                assert again_plan.objective == pytest.approx(plan.objective)
            assert sorted(e.task for e in plan.schedule) == sorted(t.id for t in product.tasks)
        else:
            assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
            assert "rollouts finishes" in r.stderr


def test_the_shipped_team_generalist_plans_teams_it_never_saw(tmp_path: Path) -> None:
    """The packaged team generalist (capabilities) plans the team example at J* and a
    generated product in a cell of two operators and two robots (a composition it never
    trained on) within 15 % of J*, from the command line; each plan passes the plan checker;
    ``--generalist`` picks it for a team product, the pair's for the pair."""
    from hrcd.learn.policy import generalist_path, load_policy_file
    from hrcd.planning.solve import solve

    path = generalist_path(team=True)
    assert path.stat().st_size < 2_000_000
    assert load_policy_file(path).config.obs == "capabilities"
    unseen = with_drawn_team(generate(9, "dag", 1), 2, 2, 1)
    file = tmp_path / "unseen.yaml"
    file.write_text(yaml.safe_dump(unseen.to_dict(), sort_keys=False))
    for product, source, bound in ((load_product(TEAM), TEAM, 153.2), (unseen, file, None)):
        r = hrcd("plan", "--generalist", "--product", str(source), "--json")
        assert r.returncode == 0, r.stderr
        plan = plan_from_json(product, json.loads(r.stdout))
        checked = make_plan(product, plan.schedule, plan.tool_changes)
        assert checked.objective == pytest.approx(plan.objective)
        optimum = bound if bound is not None else solve(product).objective
        assert optimum - 1e-9 <= checked.objective <= optimum * 1.15
        if bound is not None:
            assert checked.objective == pytest.approx(bound)


def test_generate_writes_a_product_in_a_drawn_cell(tmp_path: Path) -> None:
    """``hrcd generate --team H+R`` writes the product a pool with that composition would
    hold (the same cell for the same seed); a composition out of range is one line."""
    out = tmp_path / "g.yaml"
    r = hrcd("generate", "7", "--mode", "dag", "--seed", "3", "--team", "2+2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    written = load_product(out)
    assert written.to_dict() == with_drawn_team(generate(7, "dag", 3), 2, 2, 3).to_dict()
    assert [a.kind for a in written.team] == ["human", "human", "robot", "robot"]
    r = hrcd("generate", "7", "--team", "pair", "--out", str(out))
    assert r.returncode == 0 and load_product(out).is_pair
    r = hrcd("generate", "7", "--team", "1+6", "--out", str(tmp_path / "no.yaml"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "--team" in r.stderr and not (tmp_path / "no.yaml").exists()
