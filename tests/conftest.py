from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from helpers.ray_cluster import Cluster

# Two xdist workers on two cores: one thread each for torch (and MKL) here and in every
# process a test starts. With more threads than cores, OpenMP's waiting threads spin
# against the other worker's work: training tests ran 10–40× slower beside the Ray tests.
# Set before any test module imports torch, which reads it once.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def pytest_configure(config: pytest.Config) -> None:
    """Fill numba's on-disk cache of the grid world's kernels and of the line search once,
    before the xdist workers start: on a fresh clone every process that uses them before
    the cache exists compiles them itself (many seconds of CPU each), and the suite's
    first minute starts many such processes at once."""
    if hasattr(config, "workerinput"):  # an xdist worker: the controller did it
        return
    from hrcd.env.compiled import available

    if not available():
        return
    import numpy as np

    from hrcd import load_product
    from hrcd.env import VecEnv

    for example in ("ms372p5s_module.yaml", "ms372p5s_team.yaml"):
        vec = VecEnv(load_product(EXAMPLES / example), 2, backend="numba", lag_weight=1.0)
        avail = vec.reset()[2]
        for _ in range(4):
            avail = vec.step(np.argmax(avail, axis=-1)).avail
    from hrcd.planning.linebounds import LineGraph, SalbpInstance
    from hrcd.planning.salbp_compiled import CompiledSearch

    inst = SalbpInstance([2, 1, 1], [[], [0], [0]])
    search = CompiledSearch((LineGraph(inst, False), LineGraph(inst, True)), 2, 3, None)
    search.run()
    search.beam(1, 1, 1.0)


@pytest.fixture
def paper_path() -> Path:
    return EXAMPLES / "ms372p5s_module.yaml"


@pytest.fixture
def cover_path() -> Path:
    return EXAMPLES / "pack_top_cover.yaml"


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small finished training run directory (4 tasks, 32 episodes), shared by the tests
    that read run directories; copy it before changing it."""
    import yaml

    from hrcd import generate, load_product
    from hrcd.learn.training import run_training

    tmp = tmp_path_factory.mktemp("finished")
    product = tmp / "p.yaml"
    product.write_text(yaml.safe_dump(generate(4, "layered", 2).to_dict()))
    run = tmp / "run"
    run_training(load_product(product), product, run, episodes=32, num_envs=8, eval_interval=8)
    return run


@pytest.fixture(scope="session")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """One two-node Ray cluster for the tests of the ``ray-cluster`` xdist group, which run
    on one worker in collection order: tests/test_sweep.py's node-kill test comes last, since
    it takes the worker node away."""
    from helpers.ray_cluster import two_node_cluster

    with two_node_cluster(tmp_path_factory.mktemp("ray-cluster")) as running:
        yield running
