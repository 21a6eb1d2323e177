"""Sweep files: what ``hrcd sweep SWEEP.yaml`` runs (the format is in docs/sweeps.md).

A sweep is products × configurations × algorithms × seeds. Products are files (relative to
the sweep file) or generated ones; configurations are TrainConfig settings, every
combination of ``grid`` times ``random.samples`` draws from ``random.space``. The draws are
made here, once, from ``random.seed``: every seed and product of a configuration trains with
the same settings, and a resumed sweep with the very ones it started with. Every mistake is
a :class:`~hrcd.runs.sweep_dir.SweepError` naming the file and the item.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from hrcd.basics.algorithms import ALGOS
from hrcd.basics.limits import MAX_EPISODES, MAX_SEED, MAX_SEEDS
from hrcd.basics.recipes import RECIPES, recipe
from hrcd.learn.config import check_override
from hrcd.product import Product, ProductError, load_product, read_yaml, refuse_line
from hrcd.product.generate import generate, series, with_team
from hrcd.runs.rundir import POLICY_FILE
from hrcd.runs.sweep_dir import SweepError, SweepTrial, counted, trial_key

__all__ = ["SweepSpec", "load_sweep"]

TOP_KEYS = {
    "products",
    "recipe",
    "configs",
    "algos",
    "seeds",
    "episodes",
    "seconds",
    "grid",
    "random",
    "asha",
    "cpus_per_trial",
    "retries",
    "init",
}
BUDGET_FIELDS = {"algo", "seed", "episodes", "seconds"}  # set by the sweep's own keys
SPACES = ("uniform", "loguniform", "randint", "choice")
NAME = re.compile(r"^[A-Za-z0-9_.-]{1,48}$")
TEAM = re.compile(r"([1-9])\+([1-9])")


@dataclass(frozen=True)
class Asha:
    grace_episodes: int
    reduction_factor: int


@dataclass(frozen=True)
class SweepSpec:
    path: Path
    products: dict[str, Product]
    """By name (the file's stem, or ``gen-N-MODE-sS`` for a generated one), in order."""
    algos: list[str]
    seeds: list[int]
    episodes: int | None
    seconds: float | None
    configs: dict[str, dict[str, Any]]
    """By id (c00, c01, ...): the TrainConfig settings of each configuration."""
    asha: Asha | None = None
    cpus_per_trial: int = 1
    retries: int = 1
    trials: list[SweepTrial] = field(default_factory=list)
    init: str | None = None
    """The policy every trial starts from (``hrcd train --init``): ``generalist``,
    ``team-generalist``, or a policy file or run directory's absolute path."""


MAX_SWEEP_BYTES = 1024 * 1024
MAX_TRIALS = 10_000
"""Trials (and configurations) of one sweep."""


def load_sweep(path: Path) -> SweepSpec:
    """Read and check a sweep file (YAML 1.2, at most 1 MiB, as product files are read); a
    :class:`SweepError` of one line naming the file and the item otherwise."""
    try:
        data = read_yaml(path, MAX_SWEEP_BYTES, "a sweep file")
    except ValueError as exc:
        raise SweepError(str(exc)) from None
    return _parse(path, data)


def _parse(path: Path, data: object) -> SweepSpec:
    def fail(item: str, problem: str) -> SweepError:
        return SweepError(f"{path}: {item}: {problem}")

    if not isinstance(data, dict):
        raise SweepError(f"{path}: the file must be a mapping (products, algos, seeds, ...)")
    unknown = sorted(set(map(str, data)) - TOP_KEYS)
    if unknown:
        raise fail(unknown[0], f"unknown key (expected some of {', '.join(sorted(TOP_KEYS))})")
    products = _products(path, data.get("products"), fail)
    algos = data.get("algos", ["qmix"])
    if (
        not isinstance(algos, list)
        or not algos
        or any(a not in ALGOS for a in algos)
        or len(set(algos)) != len(algos)
    ):
        raise fail("algos", f"expected a list of distinct names from {', '.join(ALGOS)}")
    seeds = _seeds(data.get("seeds", 1), fail)
    episodes = _budget("episodes", data.get("episodes"), fail)
    seconds = _budget("seconds", data.get("seconds"), fail)
    if seconds == 0:
        raise fail("seconds", "expected seconds > 0, got 0")
    if "configs" in data:
        if "grid" in data or "random" in data:
            raise fail("configs", "name the configurations, or give grid and random: not both")
        configs = _named_configs(data["configs"], fail)
    else:
        configs = _configs(data.get("grid"), data.get("random"), fail)
    init = _init(path, data.get("init"), fail)
    if "recipe" in data:
        if init is not None:  # as hrcd train: a fine-tuning run learns the policy's return
            raise fail("recipe", "a recipe is for runs from random weights; not with init")
        base = _recipe(data["recipe"], fail)
        configs = {c: {**base, **settings} for c, settings in configs.items()}
    count = len(products) * len(configs) * len(algos) * len(seeds)
    if count > MAX_TRIALS:
        raise fail("the sweep", f"{count:,} trials; at most {MAX_TRIALS:,} in one sweep")
    asha = _asha(data.get("asha"), len(configs), fail)
    cpus = data.get("cpus_per_trial", 1)
    if type(cpus) is not int or not 1 <= cpus <= 256:
        raise fail("cpus_per_trial", f"expected a whole number from 1 to 256, got {cpus!r}")
    retries = data.get("retries", 1)
    if type(retries) is not int or not 0 <= retries <= 10:
        raise fail("retries", f"expected a whole number from 0 to 10, got {retries!r}")
    trials = [
        SweepTrial(trial_key(p, c, a, s), p, c, a, s, configs[c])
        for p, c, a, s in itertools.product(products, configs, algos, seeds)
    ]
    return SweepSpec(
        path,
        products,
        list(algos),
        seeds,
        episodes,
        None if seconds is None else float(seconds),
        configs,
        asha,
        cpus,
        retries,
        trials,
        init,
    )


def _products(path: Path, items: object, fail: Any) -> dict[str, Product]:
    if not isinstance(items, list) or not items:
        raise fail("products", "expected a list of product files and generate: entries")
    out: dict[str, Product] = {}
    for i, item in enumerate(items):
        where = f"products[{i}]"
        if isinstance(item, str):
            file = (path.parent / item) if not Path(item).is_absolute() else Path(item)
            try:
                named = {file.stem: load_product(file)}
                refuse_line(named[file.stem], "a sweep")
            except ProductError as exc:
                raise fail(where, str(exc)) from None
            if not NAME.match(file.stem):
                raise fail(where, f"'{file.stem}': name files with letters, digits and _ . -")
        elif isinstance(item, dict) and set(item) == {"generate"}:
            named = _generated(item["generate"], where, fail)
        elif isinstance(item, dict) and set(item) == {"series"}:
            named = _series(item["series"], where, fail)
        else:
            raise fail(
                where, "expected a file name, {generate: {tasks, mode, seeds}} or {series: ...}"
            )
        for name, product in named.items():
            if name in out:
                raise fail(where, f"a second product named '{name}'")
            out[name] = product
    return out


def _generated(spec: object, where: str, fail: Any) -> dict[str, Product]:
    keys = {"tasks", "mode", "seeds", "fail_prob"}
    if not isinstance(spec, dict) or not set(spec) <= keys or "tasks" not in spec:
        raise fail(
            where, f"generate: expected a mapping of {', '.join(sorted(keys))} (tasks needed)"
        )
    sizes = spec["tasks"] if isinstance(spec["tasks"], list) else [spec["tasks"]]
    if not sizes or any(type(n) is not int or not 1 <= n <= 200 for n in sizes):
        raise fail(where, "generate.tasks: expected whole numbers from 1 to 200")
    mode = spec.get("mode", "layered")
    if mode not in ("layered", "dag"):
        raise fail(where, f"generate.mode: expected 'layered' or 'dag', got {mode!r}")
    seeds = _seeds(
        spec.get("seeds", 1), lambda item, problem: fail(where, f"generate.{item}: {problem}")
    )
    p = spec.get("fail_prob", 0.0)
    if not isinstance(p, int | float) or isinstance(p, bool) or not 0 <= p <= 0.99:
        raise fail(where, f"generate.fail_prob: expected 0 to 0.99, got {p!r}")
    m: Literal["layered", "dag"] = "dag" if mode == "dag" else "layered"
    return {
        f"gen{n}-{mode}-s{s}": generate(n, m, s, fail_prob=float(p)) for n in sizes for s in seeds
    }


def _series(spec: object, where: str, fail: Any) -> dict[str, Product]:
    """The benchmarks' generated set (:func:`hrcd.product.generate.series`): ``count``
    products, task counts spread over ``tasks: [smallest, largest]``, the modes alternating
    from layered, seeds from ``first_seed``."""
    keys = {"count", "tasks", "first_seed", "fail_prob", "teams"}
    if not isinstance(spec, dict) or not set(spec) <= keys or not {"count", "tasks"} <= set(spec):
        raise fail(where, f"series: expected a mapping of {', '.join(sorted(keys))} (count, tasks)")
    count, tasks, first = spec["count"], spec["tasks"], spec.get("first_seed", 0)
    if type(count) is not int or not 1 <= count <= 1000:
        raise fail(where, f"series.count: expected a whole number from 1 to 1000, got {count!r}")
    if (
        not isinstance(tasks, list)
        or len(tasks) != 2
        or any(type(n) is not int or not 1 <= n <= 200 for n in tasks)
        or tasks[0] > tasks[1]
    ):
        raise fail(where, "series.tasks: expected [smallest, largest], whole numbers 1 to 200")
    if type(first) is not int or not 0 <= first <= MAX_SEED:
        raise fail(where, f"series.first_seed: expected a whole number from 0, got {first!r}")
    p = spec.get("fail_prob", 0.0)
    if not isinstance(p, int | float) or isinstance(p, bool) or not 0 <= p <= 0.99:
        raise fail(where, f"series.fail_prob: expected 0 to 0.99, got {p!r}")
    teams = _compositions(spec.get("teams"), where, fail)
    out = {}
    for i, (n, mode, seed) in enumerate(series(count, tasks[0], tasks[1], first)):
        product = generate(n, mode, seed, fail_prob=float(p))
        if not teams:
            out[f"gen{n}-{mode}-s{seed}"] = product
            continue
        humans, robots = teams[i % len(teams)]
        out[f"gen{n}-{mode}-s{seed}-{humans}+{robots}"] = with_team(
            product, humans, robots, seed=seed
        )
    return out


def _compositions(value: object, where: str, fail: Any) -> list[tuple[int, int]]:
    """``teams: [H+R, ...]``: product i of a series in the i-th cell, cycling (H operators
    and R robots, :func:`hrcd.product.generate.with_team`)."""
    if value is None:
        return []
    found = (
        [TEAM.fullmatch(c) if isinstance(c, str) else None for c in value]
        if isinstance(value, list) and value
        else [None]
    )
    if any(m is None for m in found):
        raise fail(where, "series.teams: expected a list of cells H+R, e.g. [1+2, 2+2]")
    cells = [(int(m.group(1)), int(m.group(2))) for m in found if m is not None]
    if any(not 1 <= h <= 4 or not 1 <= r <= 4 for h, r in cells):
        raise fail(where, "series.teams: 1 to 4 operators and 1 to 4 robots a cell")
    return cells


GENERALISTS = ("generalist", "team-generalist")
"""The shipped policies' names (:data:`hrcd.learn.policy.GENERALISTS`)."""


def _init(path: Path, value: object, fail: Any) -> str | None:
    if value is None:
        return None
    if value in GENERALISTS:
        return str(value)
    if not isinstance(value, str) or not value:
        raise fail("init", f"expected {' or '.join(GENERALISTS)} or a policy file, got {value!r}")
    start = (path.parent / value).resolve()
    if not (start.is_file() or (start / POLICY_FILE).is_file()):
        raise fail("init", f"{value}: no policy file or run directory with {POLICY_FILE} there")
    return str(start)


def _recipe(name: object, fail: Any) -> dict[str, Any]:
    if not isinstance(name, str) or name not in RECIPES:
        raise fail("recipe", f"expected one of {', '.join(RECIPES)}, got {name!r}")
    return recipe(name)


def _named_configs(value: object, fail: Any) -> dict[str, dict[str, Any]]:
    if not isinstance(value, dict) or not value or len(value) > MAX_TRIALS:
        raise fail("configs", "expected a mapping of names to TrainConfig settings")
    out = {}
    for name, settings in value.items():
        where = f"configs.{name}"
        if not isinstance(name, str) or not NAME.match(name):
            raise fail("configs", f"'{name}': name configurations with letters, digits and _ . -")
        if settings is None:
            settings = {}
        if not isinstance(settings, dict):
            raise fail(where, "expected a mapping of TrainConfig fields to values")
        out[name] = {k: _setting(k, v, fail, where) for k, v in settings.items()}
    return out


def _asha(value: object, n_configs: int, fail: Any) -> Asha | None:
    if value is None:
        return None
    if not isinstance(value, dict) or not set(value) <= {"grace_episodes", "reduction_factor"}:
        raise fail("asha", "expected a mapping of grace_episodes and reduction_factor")
    if n_configs < 2:
        # ASHA ranks configurations; with one, all it could do is drop unlucky seeds
        raise fail(
            "asha", "searches hyperparameters: give grid or random more than one configuration"
        )
    grace, factor = value.get("grace_episodes", 200), value.get("reduction_factor", 3)
    if type(grace) is not int or not 1 <= grace <= MAX_EPISODES:
        raise fail(
            "asha.grace_episodes",
            f"expected a whole number from 1 to {MAX_EPISODES:,}, got {grace!r}",
        )
    if type(factor) is not int or not 2 <= factor <= 100:
        raise fail(
            "asha.reduction_factor", f"expected a whole number from 2 to 100, got {factor!r}"
        )
    return Asha(grace, factor)


def _budget(key: str, value: object, fail: Any) -> Any:
    try:
        return check_override(key, value)
    except ValueError as exc:  # "episodes must be ...": the item is named once
        raise fail(key, str(exc).removeprefix(f"{key} ")) from None


def _seeds(value: object, fail: Any) -> list[int]:
    if type(value) is int and 1 <= value <= MAX_SEEDS:
        return list(range(value))
    if (
        isinstance(value, list)
        and 0 < len(value) <= MAX_SEEDS
        and all(type(s) is int and 0 <= s <= MAX_SEED for s in value)
        and len(set(value)) == len(value)
    ):
        return list(value)
    shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
    raise fail(
        "seeds",
        f"expected a count from 1 to {MAX_SEEDS} or a list of at most {MAX_SEEDS} distinct "
        f"seeds from 0 to {MAX_SEED:,}, got {shown}",
    )


def _setting(key: object, value: object, fail: Any, where: str) -> Any:
    if not isinstance(key, str) or key in BUDGET_FIELDS:
        raise fail(where, f"'{key}': set algos, seeds, episodes and seconds at the top instead")
    try:
        return check_override(key, value)
    except ValueError as exc:
        raise fail(where, str(exc)) from None


def _configs(grid: object, random: object, fail: Any) -> dict[str, dict[str, Any]]:
    points: list[dict[str, Any]] = [{}]
    if grid is not None:
        if not isinstance(grid, dict) or not grid:
            raise fail("grid", "expected a mapping of TrainConfig fields to lists of values")
        axes = []
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                raise fail("grid", f"{key}: expected a list of values")
            axes.append([(key, _setting(key, v, fail, "grid")) for v in values])
        count = math.prod(len(axis) for axis in axes)
        if count > MAX_TRIALS:  # before the combinations are made
            raise fail("grid", f"{count:,} combinations; at most {MAX_TRIALS:,}")
        points = [dict(combo) for combo in itertools.product(*axes)]
    draws: list[dict[str, Any]] = [{}]
    if random is not None:
        draws = _draws(random, fail)
        overlap = set(draws[0]) & set(points[0])
        if overlap:
            raise fail("random.space", f"{sorted(overlap)[0]}: also in grid")
    if len(points) * len(draws) > MAX_TRIALS:
        raise fail("random", f"{len(points) * len(draws):,} configurations; at most {MAX_TRIALS:,}")
    configs = [{**p, **d} for p in points for d in draws]
    return {f"c{i:02d}": c for i, c in enumerate(configs)}


def _draws(random: object, fail: Any) -> list[dict[str, Any]]:
    try:
        from ray import tune
    except ImportError:
        raise fail(
            "random", "draws from Ray Tune's distributions: pip install -e '.[ray]'"
        ) from None

    if not isinstance(random, dict) or not set(random) <= {"samples", "seed", "space"}:
        raise fail("random", "expected a mapping of samples, seed and space")
    samples, seed, space = random.get("samples"), random.get("seed", 0), random.get("space")
    if type(samples) is not int or not 1 <= samples <= 1000:
        raise fail("random.samples", f"expected a whole number from 1 to 1000, got {samples!r}")
    if type(seed) is not int or not 0 <= seed <= MAX_SEED:
        raise fail("random.seed", f"expected a whole number from 0 to {MAX_SEED:,}, got {seed!r}")
    if not isinstance(space, dict) or not space:
        raise fail("random.space", "expected a mapping of TrainConfig fields to distributions")
    domains = {}
    for key, dist in space.items():
        where = f"random.space.{key}"
        if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in SPACES:
            raise fail(where, f"expected one of {', '.join(SPACES)}: [...]")
        ((kind, args),) = dist.items()
        domains[key] = _domain(tune, kind, args, lambda p, w=where: fail(w, p))
    rng = np.random.RandomState(seed)  # Tune's domains sample from a NumPy RandomState
    out = []
    for _ in range(samples):
        draw = {}
        for key, dom in domains.items():
            value = dom.sample(random_state=rng)
            value = value.item() if isinstance(value, np.generic) else value
            draw[key] = _setting(key, value, fail, f"random.space.{key}")
        out.append(draw)
    return out


def _domain(tune: Any, kind: str, args: object, fail: Any) -> Any:
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise fail("choice: expected a list of values")
        return tune.choice(args)
    if (
        not isinstance(args, list)
        or len(args) != 2
        or not all(isinstance(a, int | float) and not isinstance(a, bool) for a in args)
        or not args[0] < args[1]
    ):
        raise fail(f"{kind}: expected [low, high] with low < high")
    if kind == "randint":
        if not all(type(a) is int for a in args):
            raise fail("randint: expected whole numbers [low, high) ")
        return tune.randint(args[0], args[1])
    if kind == "loguniform" and args[0] <= 0:
        raise fail("loguniform: expected low > 0")
    return getattr(tune, kind)(float(args[0]), float(args[1]))


def describe(spec: SweepSpec) -> str:
    """One line: how many trials and what varies."""
    return f"{counted(len(spec.trials), 'trial')}: " + " × ".join(
        [
            counted(len(spec.products), "product"),
            counted(len(spec.configs), "configuration"),
            counted(len(spec.algos), "algorithm"),
            counted(len(spec.seeds), "seed"),
        ]
    )


def product_texts(spec: SweepSpec) -> Mapping[str, str]:
    return {name: yaml.safe_dump(p.to_dict(), sort_keys=False) for name, p in spec.products.items()}
