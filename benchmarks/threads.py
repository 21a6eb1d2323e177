"""How torch's waiting threads treat a training run that shares the machine.

    python benchmarks/threads.py [--product examples/ms372p5s_module.yaml] [--seconds 20]
                                 [--repeats 2] [--set FIELD=VALUE ...]

``hrcd train`` gives torch as many threads as the process has cores. Its OpenMP threads
(libgomp) spin for ``GOMP_SPINCOUNT`` iterations before they sleep; hrcd sets that to
``hrcd.basics.limits.SPIN_COUNT`` unless the environment does. For libgomp's own default (300,000)
and for hrcd's, side by side: the episodes per second of one ``hrcd train`` alone, and of
each of two started at once (two runs, twice the threads the cores have). Each run trains
for ``--seconds`` of its loop's wall clock (imports and the solver not counted); medians
over ``--repeats``, then the ratios hrcd's / libgomp's.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from hrcd.basics.limits import SPIN_COUNT, usable_cores

ROOT = Path(__file__).resolve().parents[1]
LIBGOMP_DEFAULT = "300000"


def _runs(product: str, n: int, spin: str, seconds: float, extra: list[str]) -> list[float]:
    """Episodes per second of each of ``n`` training runs started together."""
    env = {**os.environ, "GOMP_SPINCOUNT": spin}
    env.pop("OMP_NUM_THREADS", None)  # the threads hrcd chooses, as a user gets them
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / f"run{k}" for k in range(n)]
        cmd = [sys.executable, "-m", "hrcd", "train", product, "--seconds", str(seconds)]
        procs = [
            subprocess.Popen(
                [*cmd, "--seed", str(k), "--out", str(out), *extra],
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            for k, out in enumerate(outs)
        ]
        for p in procs:
            if p.wait() != 0:
                raise SystemExit(f"hrcd train exited with {p.returncode}")
        rates = []
        for out in outs:
            r = json.loads((out / "result.json").read_text())
            rates.append(r["episodes"] / r["wall_seconds"])
    return rates


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--product", default=str(ROOT / "examples" / "ms372p5s_module.yaml"))
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE config override")
    args = ap.parse_args()
    extra = [x for kv in args.set for x in ("--set", kv)]
    print(
        f"product: {Path(args.product).name}; {usable_cores()} cores; {args.seconds:g} s of "
        f"training per run; median of {args.repeats}; overrides {args.set or 'none'}"
    )
    table: dict[str, dict[str, float]] = {}
    for spin in (LIBGOMP_DEFAULT, SPIN_COUNT):
        alone, pair = [], []
        for _ in range(args.repeats):
            alone += _runs(args.product, 1, spin, args.seconds, extra)
            pair += _runs(args.product, 2, spin, args.seconds, extra)
        table[spin] = {"alone": statistics.median(alone), "pair": statistics.median(pair)}
    print(f"{'GOMP_SPINCOUNT':<22} {'episodes/s alone':>17} {'each of two at once':>20}")
    for spin, row in table.items():
        name = f"{spin} ({'libgomp' if spin == LIBGOMP_DEFAULT else 'hrcd'})"
        print(f"{name:<22} {row['alone']:>17.1f} {row['pair']:>20.1f}")
    old, new = table[LIBGOMP_DEFAULT], table[SPIN_COUNT]
    print(
        f"{'ratio hrcd / libgomp':<22} {new['alone'] / old['alone']:>16.2f}× "
        f"{new['pair'] / old['pair']:>19.2f}×"
    )


if __name__ == "__main__":
    main()
