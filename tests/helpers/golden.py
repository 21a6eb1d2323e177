"""The golden metrics rows (tests/data/golden_metrics.json): three short training runs whose
every row must stay the same while the code around them changes.

    python tests/helpers/golden.py [--write]   # prints the rows (or rewrites the file)

Bitwise-equal floats across machines need the same arithmetic on each: torch's own kernels
are vectorized for the CPU at hand (AVX2 or AVX-512) and MKL picks its code path by CPU,
which change the order of additions and so the last bits of a loss, and a few hundred
episodes later an action. So the runs are made in a process with one thread, ATen's
unvectorized kernels, MKL's processor-independent path and oneDNN below AVX
(:data:`ENV`): slower, and the same on any x86-64 machine. The rows were written under
these settings at commit 5f7b08a, by a trainer that gave the rows of the first stored file
exactly, so they stand for the same trainer.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
FILE = Path(__file__).parents[1] / "data" / "golden_metrics.json"
CASES = ("paper-qmix", "paper-dqn", "dag6-qmix-gru-failures")
ENV = {
    "MKL_CBWR": "COMPATIBLE",
    "ATEN_CPU_CAPABILITY": "default",
    "ONEDNN_MAX_CPU_ISA": "SSE41",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


def _run(case: str) -> dict[str, Any]:
    import torch

    from hrcd import generate, load_product
    from hrcd.learn import train

    torch.set_num_threads(1)
    product = (
        load_product(ROOT / "examples" / "ms372p5s_module.yaml")
        if case.startswith("paper")
        else generate(6, "dag", 3, fail_prob=0.2)
    )
    kw: dict[str, Any] = {
        "paper-qmix": {"episodes": 320},
        "paper-dqn": {"episodes": 160},
        "dag6-qmix-gru-failures": {"episodes": 160, "train_failures": True, "rnn": "gru"},
    }[case]
    result = train(product, case.split("-")[1], seed=1, **kw)
    rows = [{k: v for k, v in m.items() if k != "wall_seconds"} for m in result.metrics]
    # the last policy's greedy episode: what the file has held since it was first written
    # (a run's result is now its best evaluated policy, which can be an earlier one)
    last = result.last_rollout
    return {"rows": rows, "episode_cost": None if last is None else last.cost}


def golden_rows(case: str) -> dict[str, Any]:
    """The case's rows and episode cost as this code gives them, under :data:`ENV`."""
    out = subprocess.run(
        [sys.executable, __file__, case],
        capture_output=True,
        text=True,
        env={**os.environ, **ENV},
        check=True,
    )
    return dict(json.loads(out.stdout))


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        FILE.write_text(json.dumps({c: golden_rows(c) for c in CASES}, indent=1) + "\n")
    elif sys.argv[1:] and sys.argv[1] in CASES:
        print(json.dumps(_run(sys.argv[1])))
    else:
        print(json.dumps({c: golden_rows(c) for c in CASES}, indent=1))
