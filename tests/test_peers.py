"""benchmarks/peers.py: BenchMARL (the ``peers`` extra) drives hrcd's PettingZoo env through
TorchRL, and the plans its greedy evaluations take are read as hrcd reads its own."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
TEAM = ROOT / "examples" / "ms372p5s_team.yaml"


def _peers() -> ModuleType:
    """The benchmark script as a module, registered so that BenchMARL can pickle its task."""
    name = "benchmarks_peers"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "peers.py")
        assert spec is not None and spec.loader is not None
        sys.modules[name] = module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    return sys.modules[name]


@pytest.mark.parametrize("shaped", [False, True])
def test_the_grid_world_passes_torchrl_s_spec_check_with_a_team(shaped: bool) -> None:
    from torchrl.envs.utils import check_env_specs

    peers = _peers()
    config: dict[str, object] = {"product": str(TEAM), "step_limit": 69}
    if shaped:
        config |= {"gamma": 0.99, "lag_weight": 1.0}
    task = peers.GridTask("team", config)
    env = task.get_env_fun(1, False, 0, "cpu")()
    check_env_specs(env)  # reset and rollout agree with the declared specs
    assert task.group_map(env) == {"agents": ["operator", "nutrunner_arm", "gripper_arm"]}
    assert task.action_mask_spec(env) is not None and task.state_spec(env) is not None


@pytest.mark.slow
def test_a_peer_run_is_evaluated_and_read_as_a_plan() -> None:
    """A short BenchMARL MAPPO run on the team example: every iteration's greedy episode is
    replayed in hrcd's env; its best gap is a finite number or no finished plan at all."""
    peers = _peers()
    row = peers._peer(TEAM, "mappo", True, 0, 3.0)
    assert row["total_frames"] >= 640 and row["evals"] >= 1
    assert row["best"] >= 0.0
    if row["frames"] is not None:  # at J* within the budget: frames and seconds with it
        assert row["seconds"] is not None and row["frames"] <= row["total_frames"]


def test_the_shaped_rewards_are_the_env_s_plus_the_discounted_potential_difference() -> None:
    """Along one random episode, the shaped env's discounted return is the plain env's
    plus γ^T Φ(s_T) − Φ(s_0) (the shaping telescopes, so it leaves the optimal policies)."""
    from hrcd import load_product
    from hrcd.env.grid import HRCEnv

    peers = _peers()
    product, gamma = load_product(TEAM), 0.97
    plain = HRCEnv(product, seed=3)
    shaped = peers.ShapedGridEnv(product, plain.core.options, 3, gamma, 1.0)
    plain.reset(seed=3)
    shaped.reset(seed=3)
    phi0 = float(shaped.core.potential(1.0)[0])
    rng = np.random.default_rng(0)
    plain_return = shaped_return = 0.0
    for t in range(200):
        mask = plain._mask[0]
        actions = {a: int(rng.choice(np.flatnonzero(mask[i]))) for i, a in enumerate(plain.agents)}
        _, r, term, trunc, _ = plain.step(actions)
        _, r2, _, _, _ = shaped.step(actions)
        first = next(iter(r))
        plain_return += gamma**t * r[first]
        shaped_return += gamma**t * r2[first]
        if term[first] or trunc[first]:
            break
    phi_end = float(shaped.core.potential(1.0)[0])
    assert phi_end != phi0  # the episode moved the potential: the check is not vacuous
    assert shaped_return == pytest.approx(plain_return + gamma ** (t + 1) * phi_end - phi0)
