"""The online learner (pqn-qmix, pqn-vdn): its Q(λ) targets against a plain recursion, its
passes over a round, its settings, seeds and resume, its refusals, and pure RL to J* on the
paper module."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from helpers.command import hrcd
from hrcd import generate, load_product
from hrcd.basics.algorithms import PQN_DEFAULTS
from hrcd.env.core import N_ACTIONS
from hrcd.learn import TrainConfig, train
from hrcd.learn.acting import collect, make_vec
from hrcd.learn.buffer import EpisodeBatch
from hrcd.learn.learner import build_agent, build_mixer
from hrcd.learn.online import OnlineLearner
from hrcd.learn.setup import solve_setup
from hrcd.learn.training import run_config

SMALL = generate(4, "layered", 2)


def _round(algo: str, envs: int = 6) -> tuple[OnlineLearner, EpisodeBatch, TrainConfig]:
    """An online learner of ``algo`` and one round of ε-greedy episodes of a small product."""
    cfg = run_config(overrides={"algo": algo, "num_envs": envs})
    setup, _ = solve_setup(SMALL, cfg)
    vec = make_vec(SMALL, cfg, setup, envs, 0, True)
    agent = build_agent(cfg, vec.obs_size, N_ACTIONS)
    learner = OnlineLearner(cfg, agent, build_mixer(cfg, vec.state_size), setup.gamma)
    batch, _, _ = collect(
        vec, learner.agent, 0.5, np.random.default_rng(0), masked=True, device=learner.device
    )
    return learner, batch, cfg


@pytest.mark.parametrize("algo", ["pqn-qmix", "pqn-vdn"])
def test_the_targets_are_q_lambda_returns_of_the_online_networks(algo: str) -> None:
    """Each step's target is r + γ[(1 − λ) max_a Q_tot(next) + λ · target(next)], with the
    one-step target where the episode ends (no bootstrap after termination), computed here
    by a plain loop over each episode from the networks' own values."""
    learner, batch, cfg = _round(algo)
    y = learner.targets(batch).numpy()
    n = batch.actions.shape[-1]
    with torch.no_grad():
        seqs = batch.obs.transpose(0, 1).reshape(batch.obs.shape[1], -1, batch.obs.shape[-1])
        q, _ = learner.agent.forward_seq(seqs)
        q = q.view(q.shape[0], -1, n, q.shape[-1]).transpose(0, 1)  # (B, T+1, N, A)
        best = q.masked_fill(~batch.avail, -math.inf).max(-1).values
        best = torch.nan_to_num(best, neginf=0.0)
        v = learner.mixer(best, batch.state).numpy()  # (B, T+1): the value after each step
    gamma, lam = learner.gamma, cfg.td_lambda
    for b in range(batch.actions.shape[0]):
        steps = int(batch.filled[b].sum())
        g = 0.0
        for t in range(steps - 1, -1, -1):
            r = float(batch.reward[b, t])
            if bool(batch.terminated[b, t]):
                g = r
            elif t == steps - 1:  # a time-out: bootstrap on the value after it
                g = r + gamma * float(v[b, t + 1])
            else:
                g = r + gamma * ((1 - lam) * float(v[b, t + 1]) + lam * g)
            assert y[b, t] == pytest.approx(g, rel=1e-4, abs=1e-4), (b, t)


def test_a_pass_steps_once_per_minibatch_and_moves_every_weight_group() -> None:
    learner, batch, cfg = _round("pqn-qmix", envs=10)
    before = {k: v.clone() for k, v in learner.agent.state_dict().items()}
    learner.begin_round(batch)
    loss = learner.update(np.random.default_rng(0))
    assert math.isfinite(loss)
    assert learner.updates == math.ceil(10 / cfg.batch_size)
    after = learner.agent.state_dict()
    assert all(not torch.equal(before[k], after[k]) for k in ("fc1.weight", "norm_in.weight"))


def test_the_online_algorithms_start_from_their_own_settings() -> None:
    cfg = run_config(overrides={"algo": "pqn-qmix"})
    assert {k: getattr(cfg, k) for k, _ in PQN_DEFAULTS} == dict(PQN_DEFAULTS)
    given = run_config(overrides={"algo": "pqn-qmix", "num_envs": 64})
    assert given.num_envs == 64 and given.batch_size == dict(PQN_DEFAULTS)["batch_size"]
    assert run_config(overrides={"algo": "qmix"}) == TrainConfig(algo="qmix")  # unchanged


def test_same_seed_same_rows_and_a_run_killed_mid_way_resumes(
    tmp_path: Path, paper_path: Path
) -> None:
    kw = {"episodes": 256, "num_envs": 32, "batch_size": 16}
    kw |= {"eval_interval": 32, "stop_after_optimal": 0}
    a = train(SMALL, "pqn-qmix", seed=5, **kw)  # type: ignore[arg-type]
    b = train(SMALL, "pqn-qmix", seed=5, **kw)  # type: ignore[arg-type]

    def rows(metrics: list[dict[str, float]]) -> str:
        return repr([{k: v for k, v in m.items() if k != "wall_seconds"} for m in metrics])

    assert rows(a.metrics) == rows(b.metrics) and len(a.metrics) == 8
    # killed after its first checkpoint, resumed: the rows go on to the end of the budget
    run = tmp_path / "run"
    command = [sys.executable, "-m", "hrcd", "train", str(paper_path), "--algo", "pqn-vdn"]
    command += ["--episodes", "1024", "--checkpoint-interval", "256", "--out", str(run)]
    command += ["--set", "num_envs=64", "--set", "stop_after_optimal=0"]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not (run / "checkpoint.pt").exists():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    r = hrcd("train", "--resume", str(run))
    assert r.returncode == 0, r.stderr
    episodes = [int(x.split(",")[0]) for x in (run / "metrics.csv").read_text().splitlines()[1:]]
    assert episodes == sorted(set(episodes)) and episodes[-1] == 1024, episodes


def test_what_the_online_learner_does_not_take_is_refused_in_one_line(
    tmp_path: Path, paper_path: Path
) -> None:
    r = hrcd("train", str(paper_path), "--algo", "pqn-qmix", "--recipe", "demonstrations")
    assert r.returncode == 2 and "keeps no replay" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    pool = "tasks=6-7,modes=dag,count=2"
    r = hrcd("train", "--products", pool, "--algo", "pqn-qmix", "--out", str(tmp_path / "g"))
    assert r.returncode == 2 and "--products" in r.stderr, r.stderr
    assert not (tmp_path / "g").exists()


@pytest.mark.slow
def test_pqn_qmix_reaches_j_star_on_the_paper_module_by_pure_rl(paper_path: Path) -> None:
    """With its defaults, no recipe and no demonstrations: the plan at J*, checked by the
    plan checker (the run's plan is a checked Plan), in the default budget."""
    r = train(load_product(paper_path), "pqn-qmix", seed=1)
    assert r.plan is not None and r.gap is not None and r.gap < 1e-9, r.gap
    assert r.converged_episode is not None
