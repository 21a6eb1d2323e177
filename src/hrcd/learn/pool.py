"""Pools of products to train one policy on: a directory of product files (a fixed pool), or
a generator range that streams new products into the pool as training goes.

A generator range is written as comma-separated ``key=value``: ``tasks`` (N or LO-HI),
``modes`` (``dag``, ``layered`` or ``dag+layered``), ``fail`` (the robot's per-screw failure
probability, P or LO-HI), ``teams`` (the team compositions to draw from, HUMANS+ROBOTS
separated by ``/``, ``pair`` for the paper's human and robot: ``teams=pair/1+2/2+1``;
default: the pair alone), ``count`` (products held at once), ``new`` (episodes between two
new products; 0: a fixed pool) and ``seed``. Product k of a range is :func:`hrcd.generate`
with a task count, mode and failure probability drawn from ``(seed, k)`` and generator seed
1,000,000 + 100,000 × seed + k; its held-out set uses 2,000,000 + …, so that neither meets
the small seeds of the examples and benchmarks, nor a pool its own held-out set. With
``teams``, the product is then given a composition drawn from them, and
:func:`hrcd.product.generate.with_drawn_team` its tools, zones, specialists and tool change (seeded
by the same number).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hrcd.product import Product, ProductError, load_product
from hrcd.product.generate import PAIR, composition, generate, with_drawn_team

__all__ = ["HELD_OUT_COUNT", "PoolSpec", "held_out_products", "products_of"]

TRAIN_SEED_BASE, HELD_OUT_SEED_BASE, SEED_STRIDE = 1_000_000, 2_000_000, 100_000
HELD_OUT_COUNT = 10
"""Products in a run's default held-out set."""
Mode = Literal["layered", "dag"]


@dataclass(frozen=True)
class PoolSpec:
    """A generator range of products (see the module docstring)."""

    tasks: tuple[int, int] = (9, 12)
    modes: tuple[Mode, ...] = ("dag", "layered")
    fail: tuple[float, float] = (0.0, 0.0)
    count: int = 32
    new: int = 64
    seed: int = 0
    teams: tuple[tuple[int, int], ...] = ()
    """(humans, robots) compositions to draw from (:data:`hrcd.product.generate.PAIR` for the
    paper's pair); empty means the pair alone."""

    @classmethod
    def parse(cls, text: str) -> PoolSpec:
        """``tasks=9-12,modes=dag+layered,fail=0-0.2,count=32,new=64,seed=0`` (any subset)."""
        spec = cls()
        for item in filter(None, (s.strip() for s in text.split(","))):
            key, eq, value = item.partition("=")
            if not eq:
                raise ValueError(f"'{item}': expected KEY=VALUE")
            try:
                spec = spec._with(key.strip(), value.strip())
            except ValueError as exc:
                raise ValueError(f"'{item}': {exc}") from None
        return spec

    def _with(self, key: str, value: str) -> PoolSpec:
        if key == "tasks":
            lo, hi = _span(value, int)
            if not 2 <= lo <= hi <= 200:
                raise ValueError("task counts from 2 to 200, low to high")
            return replace(self, tasks=(lo, hi))
        if key == "modes":
            modes = tuple(value.split("+"))
            if not modes or any(m not in ("dag", "layered") for m in modes):
                raise ValueError("modes are dag, layered or dag+layered")
            return replace(self, modes=modes)  # type: ignore[arg-type]
        if key == "fail":
            a, b = _span(value, float)
            if not 0.0 <= a <= b < 1.0:
                raise ValueError("failure probabilities in [0, 1), low to high")
            return replace(self, fail=(a, b))
        if key == "teams":
            return replace(self, teams=tuple(composition(c) for c in value.split("/")))
        if key == "count":
            if (n := int(value)) < 1:
                raise ValueError("count must be positive")
            return replace(self, count=n)
        if key == "new":
            if (n := int(value)) < 0:
                raise ValueError("new must be >= 0 (0: a fixed pool)")
            return replace(self, new=n)
        if key == "seed":
            if (n := int(value)) < 0:
                raise ValueError("seed must be >= 0")
            return replace(self, seed=n)
        raise ValueError(f"unknown key '{key}' (tasks, modes, fail, teams, count, new, seed)")

    def products(self, *, held_out: bool = False, count: int | None = None) -> list[Product]:
        """The first ``count`` (default: the pool's) products of the range."""
        return [self.product(k, held_out=held_out) for k in range(count or self.count)]

    def product(self, k: int, *, held_out: bool = False) -> Product:
        """Product k of the range (of its held-out set with ``held_out``)."""
        base = (HELD_OUT_SEED_BASE if held_out else TRAIN_SEED_BASE) + SEED_STRIDE * self.seed
        rng = np.random.default_rng([self.seed, k, int(held_out)])
        n = int(rng.integers(self.tasks[0], self.tasks[1] + 1))
        fail = float(rng.uniform(*self.fail)) if self.fail[1] > 0 else 0.0
        mode = self.modes[k % len(self.modes)]
        product = generate(n, mode, base + k, fail_prob=round(fail, 3))
        if not self.teams:
            return product
        humans, robots = self.teams[int(rng.integers(len(self.teams)))]
        if (humans, robots) == PAIR:
            return product
        return with_drawn_team(product, humans, robots, base + k)


def _span(value: str, kind: Callable[[str], Any]) -> tuple[Any, Any]:
    lo, _, hi = value.partition("-")
    return kind(lo), kind(hi or lo)


def products_of(spec: str) -> tuple[list[Product], PoolSpec]:
    """The first pool of a SPEC (a directory of product files or a generator range), and
    the generator range its later products and its held-out set are drawn from (a
    directory's streams nothing: ``new`` = 0)."""
    path = Path(spec)
    if path.is_dir():
        files = sorted(f for f in path.iterdir() if f.suffix in (".yaml", ".yml", ".json"))
        if not files:
            raise ProductError(f"{path}: no product files (*.yaml, *.yml, *.json) in it")
        products = [load_product(f) for f in files]
        sizes = [len(p.tasks) for p in products]
        return products, PoolSpec(tasks=(max(2, min(sizes)), max(sizes)), new=0)
    if "=" not in spec:
        raise ProductError(
            f"--products {spec}: not a directory of product files, nor a generator range "
            "(KEY=VALUE,…: tasks, modes, fail, count, new, seed)"
        )
    try:
        pool = PoolSpec.parse(spec)
    except ValueError as exc:
        raise ProductError(f"--products {spec}: {exc}") from None
    return pool.products(), pool


def held_out_products(spec: str | None, pool: PoolSpec) -> list[Product]:
    """A run's held-out set: ``spec`` (a directory, or a range whose held-out seeds are
    used, never a pool's whatever the two specs' seeds), else HELD_OUT_COUNT products of
    the pool's own range that the pool never draws."""
    if spec is None:
        return pool.products(held_out=True, count=HELD_OUT_COUNT)
    if Path(spec).is_dir():
        return products_of(spec)[0]
    return products_of(spec)[1].products(held_out=True)
