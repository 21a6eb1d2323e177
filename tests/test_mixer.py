"""The entity mixer and the product-scaled task features it reads."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from hrcd import generate, load_product
from hrcd.env.core import Core
from hrcd.env.features import TASK_FEATURES, task_features
from hrcd.learn.modules import AttentionMixer

PAPER = Path(__file__).resolve().parents[1] / "examples" / "ms372p5s_module.yaml"


def test_task_features_are_scaled_within_the_product() -> None:
    product = load_product(PAPER)
    f = task_features(product)
    assert f.shape == (len(product.tasks), len(TASK_FEATURES))
    assert f.min() >= 0.0 and f.max() <= 1.0
    col = {name: f[:, i] for i, name in enumerate(TASK_FEATURES)}
    for k, t in enumerate(product.tasks):
        assert col["human_can"][k] == (t.human is not None)
        assert col["robot_can"][k] == (t.robot is not None)
        assert col["robot_fail_prob"][k] == pytest.approx(t.robot.fail_prob if t.robot else 0.0)
    assert col["tail"].max() == 1.0  # the first task of the longest chain
    assert col["tail"][[t.level for t in product.tasks].index(product.n_levels - 1)] < 1.0
    # a product's features do not depend on its scale: every cost and duration doubled
    data = product.to_dict()
    for task in data["tasks"]:
        for role in ("human", "robot"):
            if task.get(role):
                task[role]["cost"] *= 2
    from hrcd import parse_product

    assert np.allclose(task_features(parse_product(data)), f)


def _mixer(n_tasks: int, seed: int) -> tuple[AttentionMixer, int]:
    torch.manual_seed(seed)
    product = generate(n_tasks, "dag", seed)
    m = AttentionMixer(2, torch.from_numpy(task_features(product)), 16)
    return m, Core(product, 1).state_size


def test_the_attention_mixer_is_monotonic_in_every_agent_q() -> None:
    for seed in range(3):
        m, size = _mixer(12, seed)
        qs = (torch.randn(64, 2) * 10).requires_grad_(True)
        states = torch.rand(64, size)
        m(qs, states).sum().backward()  # type: ignore[no-untyped-call]
        assert qs.grad is not None and bool((qs.grad >= 0).all())
        assert float(qs.grad.abs().sum()) > 0


def test_the_attention_mixer_sees_tasks_as_a_set_of_any_size() -> None:
    m, size = _mixer(9, 0)
    n = 9
    qs, states = torch.randn(8, 2), torch.rand(8, size)
    perm = torch.randperm(n)
    status = states[:, : 5 * n].view(8, n, 5)[:, perm].reshape(8, -1)
    shuffled = torch.cat([status, states[:, 5 * n :]], dim=1)
    other = AttentionMixer(2, m.tasks[perm], 16)
    other.load_state_dict(m.state_dict())
    with torch.no_grad():
        assert torch.allclose(m(qs, states), other(qs, shuffled), atol=1e-5)
    # the same weights mix a product of 30 tasks: nothing in them depends on the size
    big = generate(30, "layered", 1)
    m.set_tasks(torch.from_numpy(task_features(big)))
    out = m(qs, torch.rand(8, Core(big, 1).state_size))
    assert out.shape == (8,) and bool(torch.isfinite(out).all())


def test_qmix_trains_and_resumes_with_the_attention_mixer(tmp_path: Path) -> None:
    """A run with the attention mixer trains and checkpoints; its mixer's weights load
    back exactly (the task features are rebuilt from the product, not stored), and the
    run resumes to its budget."""
    from hrcd.learn import Trainer
    from hrcd.learn.config import TrainConfig
    from hrcd.learn.setup import TrainSetup
    from hrcd.learn.training import resume_training, run_training

    product = generate(6, "dag", 2)
    path = tmp_path / "p.yaml"
    path.write_text(json.dumps(product.to_dict()))
    kw = {"mixer": "attention", "num_envs": 8, "batch_size": 8, "eval_interval": 8}
    first = run_training(product, path, tmp_path / "run", episodes=16, stop_after_optimal=0, **kw)  # type: ignore[arg-type]
    assert first.updates > 0 and not np.isnan(first.metrics[-1]["loss"])
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert not any(k.startswith("tasks") for k in state["mixer"])
    cfg = TrainConfig.from_dict(state["config"])
    again = Trainer(product, cfg, TrainSetup.from_dict(state["setup"]))
    again.load_state_dict(state)
    assert again.learner.mixer is not None
    for key, value in again.learner.mixer.state_dict().items():
        assert torch.equal(value, state["mixer"][key])
    state["setup"]["episodes"] = 32
    torch.save(state, tmp_path / "run" / "checkpoint.pt")
    resumed = resume_training(tmp_path / "run")
    assert [r["episode"] for r in resumed.metrics] == [8, 16, 24, 32]
