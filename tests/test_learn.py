"""QMIX-HRC and its baselines: the parts that go wrong in QMIX implementations, and runs."""

from __future__ import annotations

import csv
import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from helpers import golden
from hrcd import generate, load_product
from hrcd.learn import TrainConfig, Trainer, TrainSetup, train
from hrcd.learn.acting import select_actions
from hrcd.learn.buffer import EpisodeBatch, EpisodeBuffer
from hrcd.learn.learner import lambda_targets, td_loss, time_major, unroll
from hrcd.learn.modules import MLPAgent, QMixer, RNNAgent, VDNMixer
from hrcd.learn.parallel import threads_per_job
from hrcd.learn.training import load_run, run_training, solve_setup
from hrcd.limits import usable_cores
from hrcd.runs import converged_episode
from hrcd.schedule import at_optimum

SMALL = generate(4, "layered", 2)


@pytest.mark.parametrize("layers", [1, 2])
def test_mixer_is_monotonic(layers: int) -> None:
    torch.manual_seed(0)
    mixer = QMixer(2, 7, 32, hyper_layers=layers)
    qs = torch.randn(256, 2, requires_grad=True)
    states = torch.randn(256, 7)
    mixer(qs, states).sum().backward()
    assert qs.grad is not None and (qs.grad >= 0).all()
    assert VDNMixer()(qs, states).shape == (256,)


def test_mixer_computes_the_qmix_formula() -> None:
    """Q_tot = elu(q · |W1(s)| + b1(s)) · |Wf(s)| + V(s), written out one sample at a time."""
    torch.manual_seed(0)
    mixer = QMixer(2, 7, 8)
    qs, states = torch.randn(5, 3, 2), torch.randn(5, 3, 7)
    with torch.no_grad():
        out = mixer(qs, states)
    assert out.shape == (5, 3)
    for i in range(5):
        for j in range(3):
            s, q = states[i, j], qs[i, j]
            w1 = mixer.hyper_w1(s).abs().view(2, 8)
            hidden = torch.nn.functional.elu(q @ w1 + mixer.hyper_b1(s))
            y = (hidden @ mixer.hyper_wf(s).abs() + mixer.v(s)[0]).detach()
            assert float(out[i, j]) == pytest.approx(float(y), abs=1e-5)


def test_lambda_targets_one_step_termination_and_truncation() -> None:
    r = torch.tensor([[-1.0, -2.0, -3.0, 0.0]])
    nv = torch.tensor([[10.0, 20.0, 30.0, 99.0]])
    filled = torch.tensor([[True, True, True, False]])
    term = torch.tensor([[False, False, True, False]])
    g = 0.5
    one = lambda_targets(r, term, filled, nv, g, 0.0)
    assert torch.allclose(one[0, :3], torch.tensor([-1 + g * 10, -2 + g * 20, -3.0]))
    # a time-out instead of termination bootstraps from the next state's value
    trunc = lambda_targets(r, torch.zeros_like(term), filled, nv, g, 0.0)
    assert trunc[0, 2] == pytest.approx(-3 + g * 30)
    # λ = 1 is the Monte-Carlo return of the episode
    mc = lambda_targets(r, term, filled, nv, g, 1.0)
    assert mc[0, 0] == pytest.approx(-1 + g * (-2 + g * -3))


def test_lambda_targets_match_the_recursion_written_out() -> None:
    # the textbook backward loop over t, one step at a time, as an independent reference
    g = torch.Generator().manual_seed(1)
    B, T, gamma = 16, 40, 0.97
    lengths = torch.randint(1, T + 1, (B,), generator=g)
    filled = torch.arange(T)[None] < lengths[:, None]
    term = torch.zeros(B, T, dtype=torch.bool)
    term[::2][torch.arange(0, B, 2) // 2, lengths[::2] - 1] = True  # even rows end for real
    r = torch.randn(B, T, generator=g) * filled
    v = torch.randn(B, T, generator=g) * 10
    for lam in (0.0, 0.5, 1.0):
        ref = torch.zeros(B, T)
        for b in range(B):
            nxt = 0.0
            for t in reversed(range(T)):
                more = t + 1 < T and bool(filled[b, t + 1])
                boot = lam * nxt if more else 0.0
                boot += (1 - lam) * float(v[b, t]) if more else float(v[b, t])
                nxt = float(r[b, t]) + (0.0 if term[b, t] else gamma * boot)
                ref[b, t] = nxt
        got = lambda_targets(r, term, filled, v, gamma, lam)
        assert torch.allclose(got * filled, ref * filled, atol=1e-4)


def _batch(T: int = 6, B: int = 3, obs: int = 5, state: int = 4) -> EpisodeBatch:
    g = torch.Generator().manual_seed(0)
    filled = torch.zeros(B, T, dtype=torch.bool)
    lengths = [6, 3, 1]
    for i, n in enumerate(lengths):
        filled[i, :n] = True
    term = torch.zeros(B, T, dtype=torch.bool)
    term[1, 2] = True
    return EpisodeBatch(
        torch.randint(0, 2, (B, T + 1, 2, obs), generator=g).float(),
        torch.randn(B, T + 1, state, generator=g),
        torch.rand(B, T + 1, 2, 4, generator=g) > 0.3,
        torch.randint(0, 4, (B, T, 2), generator=g),
        torch.randn(B, T, generator=g) * filled,
        term,
        filled,
    )


@pytest.mark.parametrize("algo", ["qmix", "vdn", "iql", "dqn"])
def test_padding_does_not_reach_the_loss(algo: str) -> None:
    torch.manual_seed(0)
    b = _batch()
    agent = MLPAgent(5, 4, 16) if algo == "dqn" else RNNAgent(5, 4, 16)
    mixer = {"qmix": QMixer(2, 4, 8), "vdn": VDNMixer()}.get(algo)
    base = td_loss(
        b, agent, agent, mixer, mixer, gamma=0.9, double_q=True, masked=algo != "dqn", lam=0.5
    )
    pad = ~b.filled
    noisy = b._replace(
        reward=torch.where(pad, torch.full_like(b.reward, 1e6), b.reward),
        actions=torch.where(pad[..., None], 3 - b.actions, b.actions),
    )
    obs = b.obs.clone()
    obs[2, 3:] = 1.0  # after episode 2 ended (step 1 is the final obs, index 1)
    noisy = noisy._replace(obs=obs)
    again = td_loss(
        noisy, agent, agent, mixer, mixer, gamma=0.9, double_q=True, masked=algo != "dqn", lam=0.5
    )
    assert again.item() == pytest.approx(base.item(), rel=1e-6)


def test_unavailable_actions_never_enter_masked_targets() -> None:
    """A huge Q on an unavailable next action changes the target only without masks."""
    torch.manual_seed(0)
    b = _batch()
    agent = MLPAgent(5, 4, 16)
    with torch.no_grad():
        agent.net[-1].bias[:] = torch.tensor([0.0, 0.0, 0.0, 1e4])
    avail = b.avail.clone()
    avail[..., 3] = False
    avail[..., 0] = True
    b = b._replace(avail=avail, actions=torch.zeros_like(b.actions))  # chosen Q stays small
    masked = td_loss(b, agent, agent, None, None, gamma=0.9, double_q=True, masked=True)
    unmasked = td_loss(b, agent, agent, None, None, gamma=0.9, double_q=True, masked=False)
    assert masked.item() < unmasked.item() / 100


@pytest.mark.parametrize("algo", ["vdn", "iql"])
def test_hysteresis_scales_only_the_errors_of_estimates_above_target(algo: str) -> None:
    torch.manual_seed(0)
    b = _batch()
    agent = RNNAgent(5, 4, 16)
    mixer = VDNMixer() if algo == "vdn" else None

    def loss(h: float) -> float:
        return td_loss(
            b,
            agent,
            agent,
            mixer,
            mixer,
            gamma=0.9,
            double_q=True,
            masked=True,
            lam=0.5,
            hysteresis=h,
        ).item()

    mixed = loss(1.0), loss(0.0), loss(0.25)
    assert mixed[1] < mixed[0]  # some estimates are above their targets and count less
    # the loss is linear in the weight: L(h) = L(0) + h · (L(1) − L(0))
    assert mixed[2] == pytest.approx(mixed[1] + 0.25 * (mixed[0] - mixed[1]), rel=1e-5)
    with torch.no_grad():  # every Q = 100: every estimate is above r + 0.9 · 100
        agent.fc2.weight.zero_()
        agent.fc2.bias.fill_(100.0)
    assert loss(1.0) > 1.0 and loss(0.0) == 0.0


def test_step_and_sequence_forward_agree_and_hidden_resets() -> None:
    torch.manual_seed(0)
    for cell in ("lstm", "gru"):
        agent = RNNAgent(5, 4, 8, cell)
        obs = torch.randn(7, 3, 5)  # time-major
        seq, _ = agent.forward_seq(obs)
        h = agent.init_hidden(3, torch.device("cpu"))
        steps = []
        for t in range(7):
            q, h = agent(obs[t], h)
            steps.append(q)
        assert torch.allclose(seq, torch.stack(steps), atol=1e-6)


def test_unroll_keeps_episodes_and_agents_apart() -> None:
    """unroll over a batch = each (episode, agent) stepped alone from a fresh hidden state."""
    torch.manual_seed(0)
    agent = RNNAgent(5, 4, 8)
    obs = torch.randn(3, 6, 2, 5)  # (B, T, agents, obs)
    q = unroll(agent, time_major(obs))
    assert q.shape == (3, 6, 2, 4)
    for b in range(3):
        for i in range(2):
            h = agent.init_hidden(1, torch.device("cpu"))
            for t in range(6):
                step, h = agent(obs[b, t, i][None], h)
                assert torch.allclose(q[b, t, i], step[0], atol=1e-6)


def test_select_actions_respects_masks() -> None:
    rng = np.random.default_rng(0)
    avail = np.zeros((50, 2, 4), dtype=bool)
    avail[..., 3] = True
    avail[:25, :, 1] = True
    q = torch.randn(50, 2, 4) + torch.tensor([5.0, 0, 0, 0])
    for eps in (0.0, 0.5, 1.0):
        a = select_actions(q, avail, eps, rng, masked=True)
        assert avail[np.arange(50)[:, None], np.arange(2)[None], a].all()
    assert (select_actions(q, avail, 0.0, rng, masked=False) == 0).all()


def test_buffer_ring_and_trim() -> None:
    buf = EpisodeBuffer(2, 6, 5, 4, 4)
    b = _batch()
    buf.add(b)
    assert buf.size == 2 and buf.next == 1  # the third episode overwrote the first
    assert buf.length.tolist() == [1, 3]
    s = buf.sample(2, np.random.default_rng(0))
    assert s.actions.shape[1] == 3 and s.obs.shape[1] == 4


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


def test_timeout_charge_stores_a_time_out_as_terminal_with_the_bound_as_its_cost() -> None:
    import torch

    from hrcd.learn.acting import collect

    cfg = TrainConfig(episodes=8, num_envs=4)
    tr = Trainer(SMALL, cfg, TrainSetup(10.0, 0.99, 3))  # 3 steps: every episode times out
    got = {}
    for charge in (False, True):
        tr.vec.reset()
        batch, _, lengths = collect(
            tr.vec,
            tr.agent,
            1.0,
            np.random.default_rng(0),
            masked=True,
            device=torch.device("cpu"),
            shaping_gamma=0.99,
            timeout_charge=charge,
        )
        got[charge] = batch
        assert lengths.tolist() == [3, 3, 3, 3]
    assert not got[False].terminated.any()
    assert got[True].terminated[:, 2].all() and not got[True].terminated[:, :2].any()
    assert torch.equal(got[False].reward, got[True].reward)  # γΦ(s_T) is in the reward either way
    assert (got[True].reward.sum(dim=1) < 0).all()
    with pytest.raises(ValueError, match="timeout_charge needs shaping"):
        TrainConfig(timeout_charge=True, shaping=False)


def test_converged_episode_means_stays_at_optimum() -> None:
    rows = [
        {"episode": e, "plan_objective": j}
        for e, j in [(8, 12.0), (16, 10.0), (24, 11.0), (32, 10.0), (40, 10.0)]
    ]
    assert converged_episode(rows, 10.0) == 32  # type: ignore[arg-type]
    assert converged_episode(rows[:3], 10.0) is None  # type: ignore[arg-type]


def test_same_seed_same_metrics() -> None:
    kw = {"episodes": 48, "eval_interval": 8, "stop_after_optimal": 0}
    a = train(SMALL, "qmix", seed=3, **kw)
    b = train(SMALL, "qmix", seed=3, **kw)

    def strip(metrics: list[dict[str, float]]) -> str:  # NaN-safe comparison
        return repr([{k: v for k, v in m.items() if k != "wall_seconds"} for m in metrics])

    assert strip(a.metrics) == strip(b.metrics)
    c = train(SMALL, "qmix", seed=4, **kw)
    assert [m["loss"] for m in c.metrics] != [m["loss"] for m in a.metrics]


@pytest.mark.parametrize("algo", ["qmix", "vdn", "iql", "dqn"])
def test_run_directory(tmp_path: Path, algo: str, paper_path: Path) -> None:
    p = load_product(paper_path)
    run = tmp_path / algo
    result = run_training(
        p,
        paper_path,
        run,
        algo=algo,
        seed=0,
        episodes=40,
        eval_interval=8,
        checkpoint_interval=16,
        num_envs=8,
    )
    assert {f.name for f in run.iterdir()} >= {
        "config.json",
        "product.yaml",
        "metrics.csv",
        "checkpoint.pt",
        "curve.png",
    }
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [int(r["episode"]) for r in rows] == [8, 16, 24, 32, 40]
    assert json.loads((run / "config.json").read_text())["algo"] == algo
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert state["counters"]["episode"] == 40
    _, plan, optimum = load_run(run)
    assert optimum == pytest.approx(155.2)
    if result.plan is not None:
        assert plan is not None and plan.objective == pytest.approx(result.plan.objective)
        assert json.loads((run / "plan.json").read_text())["objective"] == result.plan.objective


def test_the_result_is_the_best_evaluated_policy_kept_saved_and_resumed(
    tmp_path: Path,
    paper_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A run that ends on a worse policy hands over the best policy it evaluated: its plan
    in plan.json and result.json, its weights in the checkpoint for hrcd plan; the last
    policy's plan beside it (--last)."""
    from hrcd.cli import main
    from hrcd.learn.acting import GreedyRollout
    from hrcd.learn.training import load_policy
    from hrcd.schedule import manual_plan
    from hrcd.solver import solve

    p = load_product(paper_path)
    best, worse = solve(p), manual_plan(p)
    # evaluations at episodes 8, 16, ...: unfinished, manual only, the optimum, worse again
    script = iter([None, worse, best, worse] + [None] * 10)
    weights: list[dict[str, torch.Tensor]] = []

    def evaluate(self: Trainer) -> GreedyRollout:
        weights.append({k: v.clone() for k, v in self.agent.state_dict().items()})
        return GreedyRollout(next(script), float(len(weights)), ((len(weights) % 4, 0),))

    monkeypatch.setattr(Trainer, "evaluate", evaluate)
    run = tmp_path / "run"
    result = run_training(
        p, paper_path, run, seed=0, episodes=40, eval_interval=8, num_envs=8, buffer_size=64
    )
    assert result.plan is not None and result.best_episode == 24
    assert result.plan.objective == pytest.approx(best.objective)
    assert result.last_plan is None  # the last evaluation did not finish
    assert result.rollout is not None and result.rollout.actions == ((3, 0),)  # the 3rd's
    saved = json.loads((run / "result.json").read_text())
    assert saved["best_episode"] == 24 and saved["gap"] == pytest.approx(0.0, abs=1e-9)
    assert saved["last_plan_objective"] is None and saved["last_gap"] is None
    assert json.loads((run / "plan.json").read_text())["objective"] == best.objective
    assert not (run / "last_plan.json").exists()
    assert json.loads((run / "rollout.json").read_text())["actions"] == [[3, 0]]
    # the best policy's weights (those evaluated at episode 24) against the last ones
    at_best, at_end = weights[2], weights[-1]
    assert any(not torch.equal(at_best[k], at_end[k]) for k in at_best)  # it trained on
    _, _, _, agent = load_policy(run)
    assert all(torch.equal(v, at_best[k]) for k, v in agent.state_dict().items())
    _, _, _, agent = load_policy(run, last=True)
    assert all(torch.equal(v, at_end[k]) for k, v in agent.state_dict().items())
    from hrcd.report.html import write_report

    page = write_report(run).read_text()
    assert "the best evaluated policy, episode 24" in page
    assert "The last policy's greedy rollout did not finish" in page
    # the checkpoint carries it: a trainer restored from it knows the best policy
    cfg = TrainConfig(num_envs=8, buffer_size=64)
    restored = Trainer(p, cfg, TrainSetup(best.objective, 0.99, 60))
    restored.load_state_dict(torch.load(run / "checkpoint.pt", weights_only=True))
    assert restored.best is not None and restored.best[0] == 24
    assert restored.best[1].plan is not None
    assert restored.best[1].plan.objective == pytest.approx(best.objective)
    assert restored.best[1].actions == ((3, 0),)
    assert restored.best_agent is not None
    assert all(torch.equal(v, at_best[k]) for k, v in restored.best_agent.items())
    # hrcd train heads with the result and says where the last policy's plan is
    script = iter([worse, best] + [None] * 10)
    monkeypatch.setattr(
        "sys.argv",
        ["hrcd", "train", str(paper_path), "--out", str(tmp_path / "cli"), "--episodes", "40"],
    )
    with pytest.raises(SystemExit) as done:
        main()
    out = " ".join(capsys.readouterr().out.split())
    assert done.value.code == 0 and "gap 0.00% (the policy of episode 32)" in out
    assert "the last policy is worse: its rollout does not finish" in out
    assert f"hrcd plan {tmp_path / 'cli'} --last" in out


def test_resume_keeps_rows_written_before_a_column_was_added(tmp_path: Path) -> None:
    from hrcd.learn.training import resume_training

    path = tmp_path / "p.yaml"
    path.write_text(json.dumps(SMALL.to_dict()))
    run = tmp_path / "run"
    kw = {"eval_interval": 8, "checkpoint_interval": 16, "num_envs": 8, "stop_after_optimal": 0}
    run_training(SMALL, path, run, episodes=16, **kw)  # type: ignore[arg-type]
    with (run / "metrics.csv").open() as f:  # the file as an older hrcd wrote it
        old = [{k: v for k, v in r.items() if k != "train_deviation"} for r in csv.DictReader(f)]
    with (run / "metrics.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(old[0]))
        w.writeheader()
        w.writerows(old)
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    state["setup"]["episodes"] = 32  # a larger budget, so the resumed run trains on
    torch.save(state, run / "checkpoint.pt")
    resume_training(run)
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [int(r["episode"]) for r in rows] == [8, 16, 24, 32]
    assert rows[0]["train_deviation"] == "nan" and rows[-1]["train_deviation"] != "nan"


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


def test_tensorboard_extra_logs_every_evaluation(tmp_path: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    result = train(
        SMALL,
        "vdn",
        seed=0,
        episodes=32,
        out=tmp_path,
        tensorboard=True,
        num_envs=8,
        eval_interval=8,
        stop_after_optimal=0,
    )
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    steps = [e.step for e in acc.Scalars("epsilon")]
    assert steps == [int(m["episode"]) for m in result.metrics] == [8, 16, 24, 32]


def test_parse_overrides_reads_json_values_and_names_bad_fields() -> None:
    from hrcd.learn.config import parse_overrides

    got = parse_overrides(["lr=0.002", "rnn=gru", "gamma=null", "shaping=false"])
    assert got == {"lr": 0.002, "rnn": "gru", "gamma": None, "shaping": False}
    with pytest.raises(ValueError, match="'epsilon=1'"):
        parse_overrides(["epsilon=1"])
    with pytest.raises(ValueError, match="FIELD=VALUE"):
        parse_overrides(["lr"])


@pytest.mark.slow
@pytest.mark.parametrize("case", golden.CASES)
def test_metrics_rows_equal_the_stored_golden_rows(case: str) -> None:
    """tests/data/golden_metrics.json holds the rows each case's seed gives: the same seed
    must give the very same rows (run in a process whose arithmetic is the same on any
    x86-64 machine; tests/helpers/golden.py says why)."""
    want = json.loads(golden.FILE.read_text())[case]
    got = golden.golden_rows(case)
    assert repr(got["rows"]) == repr(want["rows"])
    assert got["episode_cost"] == want["episode_cost"]


def test_a_run_solves_for_the_same_plan_on_a_one_core_and_a_four_core_machine(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """dag-40-seed2 has several optimal plans, and the solver's default worker count (the
    machine's cores) picks among them: a run's step limit and demonstration come from that
    plan, so the run solves with a fixed count."""
    import hrcd.cpsat
    import hrcd.solver

    product = generate(40, "dag", 2)
    cfg = TrainConfig()
    plans, setups = [], []
    for cores in (1, 4):
        monkeypatch.setattr(hrcd.cpsat, "usable_cores", lambda n=cores: n)
        plans.append(hrcd.solver.solve(product).schedule)
        setups.append(solve_setup(product, cfg))
    assert plans[0] != plans[1]  # what the default would do: another plan per machine
    (one, one_plan), (four, four_plan) = setups
    assert one_plan.schedule == four_plan.schedule
    assert one.step_limit == four.step_limit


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
    with pytest.raises(ValueError, match="no recipe 'dqfd': expected one of pure-rl, demo"):
        with_recipe(base, "dqfd", {})


def test_demonstrations_stay_pinned_in_the_replay_and_replay_the_walked_plan() -> None:
    """demonstrations=3: the solver's plan walked through the env takes the first three
    replay slots and keeps them while the ring turns over the rest many times; the stored
    episode is the walk's actions, ends terminated at its last step, and its unshaped
    cost is the walk's."""
    product = load_product(Path(__file__).resolve().parents[1] / "examples/ms372p5s_module.yaml")
    cfg = TrainConfig(
        episodes=96, num_envs=16, buffer_size=20, batch_size=8, demonstrations=3, shaping=False
    )
    setup, _ = solve_setup(product, cfg)
    assert setup.demonstration  # solve_setup walked the optimal plan
    tr = Trainer(product, cfg, setup)
    tr.run()
    buf = tr.buffer
    assert buf.pinned == 3 and buf.size == 20
    n = len(setup.demonstration)
    want = torch.tensor(setup.demonstration)
    for i in range(3):
        assert int(buf.length[i]) == n
        assert torch.equal(buf.actions[i, :n], want)
        assert bool(buf.terminated[i, n - 1]) and not buf.terminated[i, : n - 1].any()
    walked = float(-buf.reward[0, :n].sum())  # shaping off: the env's own rewards
    assert walked == pytest.approx(155.2 + 2 * 5, abs=1e-3)  # J* + five steps of walking
    assert not any(torch.equal(buf.actions[i, :n], want) for i in range(3, 20))
    with pytest.raises(ValueError, match="fewer than buffer_size"):
        TrainConfig(buffer_size=20, demonstrations=20)


def test_the_margin_loss_makes_the_demonstrated_actions_greedy() -> None:
    """The margin term equals a per-step loop over the Q-values (an independent sum), and
    updates on the demonstration alone make the greedy rollout walk it: the learned plan
    is the walked one (J* on the paper module)."""
    from hrcd.learn.learner import td_loss, unroll

    product = load_product(Path(__file__).resolve().parents[1] / "examples/ms372p5s_module.yaml")
    cfg = TrainConfig(
        demonstrations=4,
        demonstration_margin=2.0,
        buffer_size=40,  # more than the short run below collects: no update there
        num_envs=4,
        lr=0.01,
    )
    setup, best = solve_setup(product, cfg)
    tr = Trainer(product, cfg, setup)
    batch, marked = tr.buffer.sample_marked(4, np.random.default_rng(0))
    assert marked.all()
    lr = tr.learner
    args = (batch, lr.agent, lr.target_agent, lr.mixer, lr.target_mixer)
    kw = {"gamma": 0.99, "double_q": True, "masked": True, "lam": 0.5}
    with torch.no_grad():
        extra = td_loss(*args, **kw, demonstrated=marked, margin=2.0) - td_loss(*args, **kw)
        q = unroll(lr.agent, time_major(batch.obs))
    terms = []
    for b in range(4):
        for t in range(int(batch.filled[b].sum())):
            for a in range(2):
                taken = int(batch.actions[b, t, a])
                scores = [
                    float(q[b, t, a, u]) + (0.0 if u == taken else 2.0)
                    for u in range(4)
                    if batch.avail[b, t, a, u]
                ]
                terms.append(max(scores) - float(q[b, t, a, taken]))
    assert float(extra) == pytest.approx(float(np.mean(terms)), rel=1e-4)
    assert float(extra) > 0  # an untrained agent does not act as shown
    # beside longer episodes of its own the demonstration is padded: the term stays finite
    # and the same (the loss metrics.csv reports was NaN in every such run)
    tr.cfg = replace(cfg, episodes=8, epsilon_start=1.0)
    tr.setup = replace(setup, episodes=8)
    tr.run()
    mixed, marks = tr.buffer.sample_marked(12, np.random.default_rng(1))
    assert 0 < int(marks.sum()) < 12 and int(mixed.filled.sum(1).max()) > len(setup.demonstration)
    margs = (mixed, *args[1:])
    with torch.no_grad():
        loss = td_loss(*margs, **kw, demonstrated=marks, margin=2.0)
        assert torch.isfinite(loss)
        shown = mixed._replace(**{f: getattr(mixed, f)[marks] for f in mixed._fields})
        alone = (shown, *args[1:])
        assert float(
            td_loss(
                *alone, **kw, demonstrated=torch.ones(len(shown.obs), dtype=torch.bool), margin=2.0
            )
            - td_loss(*alone, **kw)
        ) == pytest.approx(float(extra), rel=1e-4)
    for _ in range(100):  # at lr 0.01 the greedy rollout walks it after some 80
        lr.update(batch, marked)
    plan = tr.evaluate().plan
    assert plan is not None and at_optimum(plan.objective, best.objective)
    assert tr.evaluate().actions == setup.demonstration
    with pytest.raises(ValueError, match="needs demonstrations"):
        TrainConfig(demonstration_margin=1.0)


def test_pinned_slots_survive_the_ring() -> None:
    buf = EpisodeBuffer(5, 3, 2, 1, 4)

    def batch(value: int, k: int) -> EpisodeBatch:
        return EpisodeBatch(
            torch.zeros(k, 4, 2, 2),
            torch.zeros(k, 4, 1),
            torch.ones(k, 4, 2, 4, dtype=torch.bool),
            torch.full((k, 3, 2), value),
            torch.zeros(k, 3),
            torch.zeros(k, 3, dtype=torch.bool),
            torch.ones(k, 3, dtype=torch.bool),
        )

    buf.pin(batch(9, 2))
    for v in range(7):
        buf.add(batch(v, 1))
    assert buf.actions[:, 0, 0].tolist() == [9, 9, 6, 4, 5]
    with pytest.raises(ValueError, match="pin before adding"):
        buf.pin(batch(9, 1))


def test_plan_samples_reads_the_best_of_several_rollouts() -> None:
    """``plan_samples=N``: each evaluation keeps the best finished plan of the greedy rollout
    and N − 1 sampled ones (the run says so), so it is never worse than the greedy plan of
    the same weights; 1 (the default) is the greedy rollout itself; 0 is refused."""
    from hrcd.learn.acting import greedy_rollout
    from hrcd.learn.setup import describe_setup

    product = generate(7, "dag", 4)
    cfg = TrainConfig(episodes=64, num_envs=16, plan_samples=16, stop_after_optimal=0)
    setup, optimum = solve_setup(product, cfg)
    said = describe_setup(cfg, setup, optimum.makespan, 10, 7)
    assert "(the best plan of 16 rollouts: the greedy one and 15 sampled)" in said
    trainer = Trainer(product, cfg, setup)
    trainer.run()
    greedy = greedy_rollout(product, trainer.agent, torch.device("cpu"), setup.step_limit)
    best = trainer.evaluate()
    assert best.plan is not None
    if greedy.plan is not None:
        assert best.plan.objective <= greedy.plan.objective
    one = Trainer(product, replace(cfg, plan_samples=1), setup)
    one.learner.start_from(trainer.agent.state_dict(), {})
    assert one.evaluate() == greedy
    with pytest.raises(ValueError, match="plan_samples"):
        TrainConfig(plan_samples=0)


def test_jobs_share_the_cores_this_process_may_run_on() -> None:
    # os.cpu_count() counts the machine's cores, also under taskset or a container's cpuset,
    # where two torch threads per job would then share one core
    cores = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {min(cores)})
        assert usable_cores() == 1 and threads_per_job(1) == 1
    finally:
        os.sched_setaffinity(0, cores)
    assert usable_cores() == len(cores) and threads_per_job(1) == len(cores)


def test_a_reward_scale_stores_the_rewards_in_its_units() -> None:
    """reward_scale=100: the replay holds each reward × 100 / J* (the demonstrations' too),
    the episodes themselves unchanged."""
    cfg = TrainConfig(episodes=16, num_envs=16, batch_size=32, demonstrations=2, seed=3)
    setup, _ = solve_setup(SMALL, cfg)
    plain = Trainer(SMALL, cfg, setup)
    plain.run()
    scaled = Trainer(SMALL, replace(cfg, reward_scale=100.0), setup)
    scaled.run()
    n = plain.buffer.size
    assert n == scaled.buffer.size == 18 and plain.learner.updates == 0  # no step taken
    ratio = 100.0 / setup.optimum
    assert torch.allclose(scaled.buffer.reward[:n], plain.buffer.reward[:n] * ratio)
    assert torch.equal(scaled.buffer.actions[:n], plain.buffer.actions[:n])
    assert plain.buffer.reward[:n].abs().sum() > 0
    with pytest.raises(ValueError, match="reward_scale"):
        TrainConfig(reward_scale=0.0)
