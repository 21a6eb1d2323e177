"""The pair's outputs (tests/data/pair_outputs.json): ``validate`` and ``solve`` as printed,
the plan JSON and the product's file form, for the shipped examples and three generated
products. A product without a team must give these exactly, whatever teams add (the file
holds the pair's outputs as they were stored once, by a version without teams).

    python tests/helpers/pair_golden.py [--write]   # prints the outputs (or rewrites the file)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[2]
FILE = Path(__file__).parents[1] / "data" / "pair_outputs.json"
GENERATED = ((8, "dag", 3), (12, "layered", 5), (20, "dag", 1))


def _run(*args: str) -> str:
    # a wide terminal: the tables never wrap, so a path's length changes nothing else
    env = {**os.environ, "COLUMNS": "1000"}
    r = subprocess.run(
        [sys.executable, "-m", "hrcd", *args], capture_output=True, text=True, env=env, check=True
    )
    return r.stdout


def outputs() -> dict[str, Any]:
    from hrcd import generate, load_product, solve

    tmp = Path(tempfile.mkdtemp())
    files = [ROOT / "examples" / "ms372p5s_module.yaml", ROOT / "examples" / "pack_top_cover.yaml"]
    for n, mode, seed in GENERATED:
        f = tmp / f"gen-{mode}-{n}-{seed}.yaml"
        product = generate(n, mode, seed, fail_prob=0.1)  # type: ignore[arg-type]
        f.write_text(yaml.safe_dump(product.to_dict(), sort_keys=False))
        files.append(f)
    cases = {}
    for f in files:
        p = load_product(f)
        cases[f.name] = {
            "to_dict": p.to_dict(),
            "plan": solve(p).to_json(),
            "validate": _run("validate", str(f)).replace(str(f), "FILE"),
            "solve": _run("solve", str(f)).replace(str(f), "FILE"),
        }
    return json.loads(json.dumps(cases, sort_keys=True))  # as the file holds them


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src"))
    if sys.argv[1:] == ["--write"]:
        FILE.write_text(json.dumps(outputs(), indent=1, sort_keys=True) + "\n")
    else:
        print(json.dumps(outputs(), indent=1, sort_keys=True))
