"""benchmarks/peers.py: BenchMARL (the ``peers`` extra) drives hrcd's PettingZoo env through
TorchRL, and the plans its greedy evaluations take are read as hrcd reads its own."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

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


def test_the_grid_world_passes_torchrl_s_spec_check_with_a_team() -> None:
    from torchrl.envs.utils import check_env_specs

    peers = _peers()
    task = peers.GridTask("team", {"product": str(TEAM), "step_limit": 69})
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
