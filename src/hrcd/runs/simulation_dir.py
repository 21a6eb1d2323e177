"""The files ``hrcd simulate --out DIR`` writes, which ``hrcd report DIR`` shows.

- ``simulation.json``: the simulation's JSON (product, fail_scale, episodes, seed,
  expected_optimum, deterministic_objective, strategies: {name: mean, ci95, p50, p95,
  makespan_mean, takeover_share});
- ``simulation.png``: a histogram of J per strategy;
- ``product.yaml``: a copy of the product file (so the directory stands alone);
- ``fail_sweep.json`` / ``fail_sweep.png`` (with ``--sweep-fail-scale``): E[J] per
  strategy at each failure scale, and manual-only.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from hrcd.product import Product, ProductError, load_product
from hrcd.runs.rundir import RunError, read_json

__all__ = [
    "SIMULATION_FIGURE",
    "SIMULATION_FILE",
    "SIMULATION_PRODUCT",
    "SWEEP_FIGURE",
    "SWEEP_FILE",
    "read_simulation",
    "read_simulation_product",
    "read_sweep",
]

SIMULATION_FILE, SIMULATION_FIGURE = "simulation.json", "simulation.png"
SIMULATION_PRODUCT = "product.yaml"
SWEEP_FILE, SWEEP_FIGURE = "fail_sweep.json", "fail_sweep.png"
_STATS = ("mean", "ci95", "p50", "p95", "makespan_mean")
"""null where a learned policy finished no episode."""


def _number(path: Path, where: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RunError(f"{path}: '{where}' must be a finite number, found {value!r}")
    return float(value)


def read_simulation(directory: Path) -> dict[str, Any] | None:
    """The directory's simulation, checked; None if there is none."""
    path = directory / SIMULATION_FILE
    if not path.exists():
        return None
    data = read_json(path)
    strategies = data.get("strategies")
    if not isinstance(strategies, dict) or not strategies:
        raise RunError(f"{path}: 'strategies' must be a non-empty object")
    for name, stats in strategies.items():
        if not isinstance(stats, dict):
            raise RunError(f"{path}: strategy '{name}' must be an object")
        for key in _STATS:
            if stats.get(key) is not None:
                _number(path, f"{name}.{key}", stats.get(key))
        _number(path, f"{name}.takeover_share", stats.get("takeover_share"))
        stats.setdefault("finished_share", 1.0)
        _number(path, f"{name}.finished_share", stats["finished_share"])
    for key in ("fail_scale", "episodes", "deterministic_objective"):
        _number(path, key, data.get(key))
    return data


def read_sweep(directory: Path) -> dict[str, Any] | None:
    path = directory / SWEEP_FILE
    if not path.exists():
        return None
    data = read_json(path)
    scales = data.get("fail_scales")
    means = data.get("means")
    if not isinstance(scales, list) or not isinstance(means, dict):
        raise RunError(f"{path}: expected 'fail_scales' (a list) and 'means' (an object)")
    for i, k in enumerate(scales):
        _number(path, f"fail_scales[{i}]", k)
    for name, ys in means.items():
        if not isinstance(ys, list) or len(ys) != len(scales):
            raise RunError(f"{path}: 'means.{name}' must list one E[J] per failure scale")
        for i, y in enumerate(ys):
            _number(path, f"means.{name}[{i}]", y)
    _number(path, "manual", data.get("manual"))
    return data


def read_simulation_product(directory: Path) -> Product | None:
    """The product a simulation directory holds a copy of (None for one without)."""
    path = directory / SIMULATION_PRODUCT
    if not path.exists():
        return None
    try:
        return load_product(path)
    except ProductError as exc:
        raise RunError(str(exc)) from None
