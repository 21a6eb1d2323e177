"""Ray against the process pool: the same runs through each engine, side by side.

    python benchmarks/ray_engine.py [--seeds 10] [--episodes 400] [--repeats 1]

The runs are qmix and dqn × ``--seeds`` seeds on the paper module with a fixed episode
budget (``stop_after_optimal`` as configured: QMIX runs may stop early, the same way under
every engine), run as separate processes, in turn, each ``--repeats`` times: ``hrcd compare
--engine local`` (the process pool), ``hrcd compare --engine ray`` (Ray tasks) and
``hrcd sweep`` of a sweep file with the same algorithms, seeds and budget (Ray Tune trials).
Printed: wall seconds of the whole command (median over repeats), the sum of the runs' own
training seconds (from their result.json), the overhead per run = (wall × jobs − training)
/ runs, i.e. the CPU-seconds each run costs beyond its own training, and the wall time as a
ratio of the pool's. The metrics rows of every run are compared between the engines (all
columns but wall time).
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hrcd.basics.limits import usable_cores

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"


def _compare(out: Path, engine: str, seeds: int, episodes: int, jobs: int) -> float:
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "hrcd", "compare", str(PAPER), "--algos", "qmix,dqn"]
    cmd += ["--seeds", str(seeds), "--episodes", str(episodes), "--jobs", str(jobs)]
    cmd += ["--engine", engine, "--out", str(out), "--overwrite"]
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - t0


def _sweep(out: Path, seeds: int, episodes: int, jobs: int) -> float:
    spec = out.parent / "sweep.yaml"
    spec.write_text(
        f"products: [{PAPER}]\nalgos: [qmix, dqn]\nseeds: {seeds}\nepisodes: {episodes}\n"
    )
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "hrcd", "sweep", str(spec), "--out", str(out), "--overwrite"]
    subprocess.run([*cmd, "--jobs", str(jobs)], check=True, capture_output=True)
    return time.perf_counter() - t0


def _training_seconds(out: Path) -> float:
    return sum(
        float(json.loads(p.read_text())["wall_seconds"]) for p in out.glob("runs/*/result.json")
    )


def _rows(out: Path) -> dict[str, list[dict[str, str]]]:
    got = {}
    for path in sorted(out.glob("runs/*/metrics.csv")):
        with path.open() as f:
            rows = [{k: v for k, v in r.items() if k != "wall_seconds"} for r in csv.DictReader(f)]
        got[path.parent.name] = rows
    return got


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args()
    jobs = usable_cores()
    runs = 2 * args.seeds
    engines = ("local", "ray", "tune")
    wall: dict[str, list[float]] = {e: [] for e in engines}
    train: dict[str, list[float]] = {e: [] for e in engines}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for engine in engines:
                out = Path(tmp) / engine
                if engine == "tune":
                    wall[engine].append(_sweep(out, args.seeds, args.episodes, jobs))
                else:
                    wall[engine].append(_compare(out, engine, args.seeds, args.episodes, jobs))
                train[engine].append(_training_seconds(out))
        local = _rows(Path(tmp) / "local")
        same = local == _rows(Path(tmp) / "ray")
        # a sweep names its run directories PRODUCT-CONFIG-ALGO-seedS
        swept = {k.split("-c00-")[1]: v for k, v in _rows(Path(tmp) / "tune").items()}
        same_tune = local == swept
    print(
        f"{runs} runs (qmix, dqn × {args.seeds} seeds), {args.episodes} episodes each, "
        f"{jobs} at a time, {args.repeats} repeat(s); medians"
    )
    print(f"{'engine':<8}{'wall s':>9}{'training s':>12}{'overhead s/run':>16}{'vs local':>10}")
    base = statistics.median(wall["local"])
    for engine in engines:
        w, t = statistics.median(wall[engine]), statistics.median(train[engine])
        print(f"{engine:<8}{w:>9.1f}{t:>12.1f}{(w * jobs - t) / runs:>16.2f}{w / base:>10.3f}")
    print(f"same metrics rows, local and ray: {'yes' if same else 'NO'}")
    print(f"same metrics rows, local and tune: {'yes' if same_tune else 'NO'}")


if __name__ == "__main__":
    main()
