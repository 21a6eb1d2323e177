"""The learner: QMIX's and VDN's mixers, λ-returns, the TD loss with its masks, padding,
hysteresis and margin, and the agent networks' forward passes."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from helpers.batches import episode_batch
from hrcd import generate, load_product
from hrcd.learn import TrainConfig, Trainer
from hrcd.learn.buffer import EpisodeBatch
from hrcd.learn.learner import lambda_targets, td_loss, time_major, unroll
from hrcd.learn.modules import MLPAgent, QMixer, RNNAgent, VDNMixer
from hrcd.learn.training import solve_setup
from hrcd.planning.plan import at_optimum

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


@pytest.mark.parametrize("algo", ["qmix", "vdn", "iql", "dqn"])
def test_padding_does_not_reach_the_loss(algo: str) -> None:
    torch.manual_seed(0)
    b = episode_batch()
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
    b = episode_batch()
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
    b = episode_batch()
    agent = RNNAgent(5, 4, 16)
    mixer = VDNMixer() if algo == "vdn" else None

    def loss(h: float) -> float:
        return _masked_loss(b, agent, agent, mixer, mixer, lam=0.5, hysteresis=h)

    mixed = loss(1.0), loss(0.0), loss(0.25)
    assert mixed[1] < mixed[0]  # some estimates are above their targets and count less
    # the loss is linear in the weight: L(h) = L(0) + h · (L(1) − L(0))
    assert mixed[2] == pytest.approx(mixed[1] + 0.25 * (mixed[0] - mixed[1]), rel=1e-5)
    with torch.no_grad():  # every Q = 100: every estimate is above r + 0.9 · 100
        agent.fc2.weight.zero_()
        agent.fc2.bias.fill_(100.0)
    assert loss(1.0) > 1.0 and loss(0.0) == 0.0


@pytest.mark.parametrize("algo", ["qmix", "vdn"])
def test_advantage_learning_lowers_each_target_by_alpha_times_the_target_nets_gap(
    algo: str,
) -> None:
    """With one-step targets, advantage learning is plain Q-learning on rewards lowered by
    α · (Q̄_tot(s, greedy) − Q̄_tot(s, a)), the target networks' gap at each step."""
    torch.manual_seed(0)
    b = episode_batch()
    agent, target = RNNAgent(5, 4, 16), RNNAgent(5, 4, 16)
    make: Callable[[], nn.Module] = (lambda: QMixer(2, 4, 8)) if algo == "qmix" else VDNMixer
    mixer, target_mixer = make(), make()

    def loss(batch: EpisodeBatch, alpha: float) -> float:
        return _masked_loss(batch, agent, target, mixer, target_mixer, lam=0.0, advantage=alpha)

    with torch.no_grad():
        q = unroll(target, time_major(b.obs), 2)[:, :-1]
        taken = q.gather(-1, b.actions.unsqueeze(-1)).squeeze(-1)
        avail = b.avail[:, :-1] | ~b.filled[..., None, None]
        greedy = q.masked_fill(~avail, -np.inf).max(-1).values
        gap = target_mixer(greedy, b.state[:, :-1]) - target_mixer(taken, b.state[:, :-1])
    assert (gap[b.filled] >= -1e-6).all() and (gap[b.filled] > 1e-3).any()
    lowered = b._replace(reward=b.reward - 0.6 * gap * b.filled)
    assert loss(b, 0.6) == pytest.approx(loss(lowered, 0.0), rel=1e-5)
    assert loss(b, 0.6) != pytest.approx(loss(b, 0.0), rel=1e-3)


def _masked_loss(
    batch: EpisodeBatch,
    agent: RNNAgent,
    target: RNNAgent,
    mixer: nn.Module | None,
    target_mixer: nn.Module | None,
    *,
    lam: float,
    hysteresis: float = 1.0,
    advantage: float = 0.0,
) -> float:
    """The TD loss with masks, γ = 0.9 and double-Q targets, as a number."""
    return td_loss(
        batch,
        agent,
        target,
        mixer,
        target_mixer,
        gamma=0.9,
        double_q=True,
        masked=True,
        lam=lam,
        hysteresis=hysteresis,
        advantage=advantage,
    ).item()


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
