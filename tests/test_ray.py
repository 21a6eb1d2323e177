"""hrcd compare on a real Ray cluster (the ``ray`` extra): the same runs as the process pool."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from helpers.ray_cluster import Cluster
from hrcd import generate


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in row.items() if k != "wall_seconds"} for row in csv.DictReader(f)]


@pytest.mark.slow
@pytest.mark.xdist_group("ray-cluster")
def test_compare_on_a_ray_cluster_gives_a_lone_run_s_rows(cluster: Cluster, tmp_path: Path) -> None:
    """On the two-node cluster (``--address``): the same rows as a run trained alone with a
    compare job's torch threads, which tests/test_report.py proves the process pool gives
    too. (A Ray started by the command itself: tests/test_sweep.py's SIGTERM test.)"""
    import torch

    from hrcd import load_product
    from hrcd.learn.training import run_training

    product = tmp_path / "p.yaml"
    product.write_text(yaml.safe_dump(generate(4, "layered", 2).to_dict()))
    # one algorithm: what is proven is the engine, not the learner (each runs in both)
    r = subprocess.run(
        [
            sys.executable, "-m", "hrcd", "compare", str(product), "--algos", "qmix",
            "--seeds", "2", "--episodes", "48", "--jobs", "2", "--engine", "ray",
            "--address", cluster.address, "--out", str(tmp_path / "ray"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "| qmix |" in r.stdout
    meta = json.loads((tmp_path / "ray" / "compare.json").read_text())
    budget = meta["budget"]
    assert budget["engine"] == "ray"
    threads = torch.get_num_threads()
    torch.set_num_threads(budget["threads_per_job"])
    try:
        for seed in (0, 1):
            lone = tmp_path / f"lone{seed}"
            run_training(load_product(product), product, lone, algo="qmix", seed=seed, episodes=48)
            ray = _rows(tmp_path / "ray" / f"runs/qmix-seed{seed}/metrics.csv")
            assert ray and ray == _rows(lone / "metrics.csv"), seed  # not wall time
    finally:
        torch.set_num_threads(threads)


def test_engine_and_address_are_checked(tmp_path: Path) -> None:
    product = tmp_path / "p.yaml"
    product.write_text(yaml.safe_dump(generate(3, "layered", 1).to_dict()))
    for args, needle in (
        (["--engine", "spark"], "expected 'local' or 'ray'"),
        (["--address", "auto"], "only with --engine ray"),
    ):
        r = subprocess.run(
            [sys.executable, "-m", "hrcd", "compare", str(product), *args],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 2 and needle in r.stderr and r.stderr.count("\n") == 1
