"""Acting: masked action selection, the time-out charge, demonstrations walked into the
replay, and plans read from several rollouts."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from hrcd import generate, load_product
from hrcd.learn import TrainConfig, Trainer, TrainSetup
from hrcd.learn.acting import collect, make_vec, select_actions
from hrcd.learn.buffer import EpisodeBuffer
from hrcd.learn.training import solve_setup

SMALL = generate(4, "layered", 2)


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


def test_random_moves_stand_only_where_no_move_is_allowed() -> None:
    rng = np.random.default_rng(0)
    avail = np.zeros((400, 2, 4), dtype=bool)
    avail[..., 3] = True
    avail[:200, :, 1] = True  # a move left in the first half, nothing but standing after
    q = torch.zeros(400, 2, 4)
    uniform = select_actions(q, avail, 1.0, rng, masked=True)
    moves = select_actions(q, avail, 1.0, rng, masked=True, moves=True)
    assert (uniform[:200] == 3).any() and (uniform[:200] == 1).any()
    assert (moves[:200] == 1).all() and (moves[200:] == 3).all()
    greedy = select_actions(q + torch.tensor([0, 0, 0, 1.0]), avail, 0.0, rng, True, True)
    assert (greedy == 3).all()  # the greedy action may stand: only exploring is steered


def test_timeout_charge_stores_a_time_out_as_terminal_with_the_bound_as_its_cost() -> None:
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


def test_self_imitation_keeps_the_best_plan_found_walked_in_the_replay(tmp_path: Path) -> None:
    """self_imitation=2: each better plan an evaluation reads is walked through the env and
    replaces the two reserved replay episodes, which the ring never overwrites; at the end
    they are the best rollout's actions, terminated at its last step, their unshaped cost
    its cost; a run restored from the checkpoint pins them again; with demonstrations it is
    refused."""
    cfg = TrainConfig(
        episodes=96,
        num_envs=16,
        buffer_size=20,
        batch_size=8,
        self_imitation=2,
        plan_samples=4,
        shaping=False,
        eval_interval=16,
        seed=1,
    )
    setup, _ = solve_setup(SMALL, cfg)
    tr = Trainer(SMALL, cfg, setup, checkpoint=tmp_path / "checkpoint.pt")
    tr.run()
    assert tr.best is not None
    best = tr.best[1]
    n = len(best.actions)
    want = torch.tensor(best.actions)

    def pinned_are_the_best(buf: EpisodeBuffer) -> None:
        assert buf.pinned == 2
        for i in range(2):
            assert int(buf.length[i]) == n and torch.equal(buf.actions[i, :n], want)
            assert bool(buf.terminated[i, n - 1]) and not buf.terminated[i, : n - 1].any()
            assert float(-buf.reward[i, :n].sum()) == pytest.approx(best.cost, abs=1e-4)

    pinned_are_the_best(tr.buffer)
    assert tr.buffer.size == 20  # the ring filled past the reserved slots and turned over
    restored = Trainer(SMALL, cfg, setup)
    assert restored.buffer.pinned == 0
    restored.load_state_dict(torch.load(tmp_path / "checkpoint.pt", weights_only=True))
    pinned_are_the_best(restored.buffer)
    with pytest.raises(ValueError, match="set one of them"):
        TrainConfig(demonstrations=4, self_imitation=4)
    TrainConfig(self_imitation=4, demonstration_margin=1.0)  # the margin applies to them
    with pytest.raises(ValueError, match="needs demonstrations or self_imitation"):
        TrainConfig(demonstration_margin=1.0)


def test_refund_walking_stores_a_finished_episode_as_its_retimed_plans_cost() -> None:
    """refund_walking: each finished random episode's stored return (shaping off) is −J of
    its plan retimed without walking, the plan a greedy rollout of the same actions reads;
    the returns reported stay the env's own, above it by the walking and waiting; episodes
    cut off keep their own return. Refused with failures on, and on an env without
    retime."""
    from hrcd.env.replay import replay

    product = generate(8, "dag", 1)
    cfg = TrainConfig(refund_walking=True, shaping=False, num_envs=32, episode_limit=40)
    setup, _ = solve_setup(product, cfg)
    tr = Trainer(product, cfg, setup)
    batch, returns, lengths = collect(
        tr.vec,
        tr.agent,
        1.0,
        np.random.default_rng(0),
        masked=True,
        device=torch.device("cpu"),
        refund_walking=True,
    )
    finished = batch.terminated.any(dim=1).numpy()
    assert 0 < finished.sum() < len(finished)  # some finish, some are cut off
    stored = -batch.reward.sum(dim=1).double().numpy()
    for b in np.nonzero(finished)[0]:
        actions = [tuple(int(x) for x in a) for a in batch.actions[b, : lengths[b]]]
        plan = replay(product, actions, max_steps=40).plan
        assert plan is not None
        assert stored[b] == pytest.approx(plan.objective, abs=1e-3)
        assert -returns[b] >= plan.objective - 1e-9
    assert (-returns[finished] - stored[finished]).sum() > 0  # the env charges walking too
    assert np.allclose(stored[~finished], -returns[~finished], atol=1e-3)
    with pytest.raises(ValueError, match="refund_walking needs the deterministic env"):
        TrainConfig(refund_walking=True, train_failures=True)
    with pytest.raises(ValueError, match="needs an env made with retime"):
        collect(
            make_vec(product, TrainConfig(), setup, 2, 0, True),
            tr.agent,
            1.0,
            np.random.default_rng(0),
            masked=True,
            device=torch.device("cpu"),
            refund_walking=True,
        )
