"""hrcd compare on a real local Ray (the ``ray`` extra): the same runs as the process pool."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hrcd import generate


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in row.items() if k != "wall_seconds"} for row in csv.DictReader(f)]


@pytest.mark.slow
def test_compare_on_ray_gives_the_pool_s_rows(tmp_path: Path) -> None:
    product = tmp_path / "p.yaml"
    product.write_text(yaml.safe_dump(generate(4, "layered", 2).to_dict()))
    # one algorithm: what is proven is the engine, not the learner (each runs in both)
    common = ["--algos", "qmix", "--seeds", "2", "--episodes", "48", "--jobs", "2"]
    for engine in ("local", "ray"):
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "hrcd",
                "compare",
                str(product),
                *common,
                "--engine",
                engine,
                "--out",
                str(tmp_path / engine),
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert r.returncode == 0, r.stderr
        assert "| qmix |" in r.stdout
    for seed in (0, 1):
        run = f"runs/qmix-seed{seed}/metrics.csv"
        local, ray = _rows(tmp_path / "local" / run), _rows(tmp_path / "ray" / run)
        assert local and local == ray, seed  # same seed, same rows (not wall time)
    meta = (tmp_path / "ray" / "compare.json").read_text()
    assert '"engine": "ray"' in meta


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
