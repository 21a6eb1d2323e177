"""Run directories: the files ``hrcd train`` writes and ``hrcd plan`` / ``hrcd report`` read.

    DIR/config.json       the training configuration, and the product file it trained on
    DIR/product.yaml      a copy of that product (so the directory stands alone)
    DIR/optimum.json      the exact optimum (CP-SAT) as plan JSON: J* of every gap
    DIR/metrics.csv       one row per evaluation (columns: METRICS)
    DIR/checkpoint.pt     weights (the last policy's and the best evaluated one's),
                          optimiser, counters, RNG states (loads with weights_only)
    DIR/plan.json         the run's result: the plan of the best policy any evaluation saw
                          (its episode is in result.json; a run can end on a worse policy)
    DIR/last_plan.json    the last policy's plan, when its rollout finishes
    DIR/rollout.json      the result's rollout: its joint actions in the grid world, so the
                          report can replay it without the policy
    DIR/result.json       J*, where the greedy plan converged, the result's J and gap and
                          its episode, the last plan's J and gap, counters
    DIR/curve.png         the Fig. 9-style learning curve
    DIR/tb/               TensorBoard events (with ``--tensorboard``)
    DIR/.lock             held by the process writing the run (its pid inside)

This module owns the format: it reads and writes every file (atomically), and turns a
missing or damaged file into one :class:`RunError` line naming the file and the problem.
It needs neither torch nor the learner.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hrcd.basics.files import LockedError, append_csv_row, hold_lock, write_atomic
from hrcd.planning.plan import Plan, ScheduleError, plan_from_json
from hrcd.product import Product, ProductError, load_product

__all__ = [
    "METRICS",
    "POLICY_FILE",
    "POOL_FILE",
    "RESULT_KEYS",
    "ZERO_SHOT",
    "ZERO_SHOT_FILE",
    "Rollout",
    "RunDir",
    "RunError",
    "read_json",
]

METRICS = (
    "episode",
    "env_steps",
    "wall_seconds",
    "train_return",
    "train_deviation",
    "plan_objective",
    "gap",
    "epsilon",
    "loss",
)
"""metrics.csv columns. ``train_return``: the mean env return of the training episodes since
the last evaluation; ``train_deviation``: their mean |cost − J*|; ``plan_objective``: J of
the greedy plan (NaN when its rollout did not finish)."""

_INT_COLUMNS = ("episode", "env_steps")

POLICY_FILE = "policy.pt"
"""A run's learned policy on its own (:mod:`hrcd.learn.policy`): what ``--init`` and
``hrcd plan --product`` read."""
POOL_FILE = "products.json"
"""What a run on many products (``hrcd train --products``) trained and evaluated on."""
ZERO_SHOT_FILE = "zero_shot.csv"
ZERO_SHOT = ("episode", "wall_seconds", "epsilon", "loss", "finished", "median_gap", "worst_gap")
"""The columns of a run on many products' zero_shot.csv: one row per evaluation."""

RESULT_KEYS: dict[str, tuple[type, ...]] = {
    "algo": (str,),
    "seed": (int,),
    "optimum": (int, float),
    "converged_episode": (int, type(None)),
    "plan_objective": (int, float, type(None)),
    "gap": (int, float, type(None)),
    "best_episode": (int, type(None)),
    "episodes": (int,),
    "env_steps": (int,),
    "updates": (int,),
    "wall_seconds": (int, float),
}
"""result.json: each key and the JSON types its value may have. ``plan_objective`` and
``gap`` are the run's result, the best evaluated policy's plan (from ``best_episode``)."""

LAST_RESULT_KEYS: dict[str, tuple[type, ...]] = {
    "last_plan_objective": (int, float, type(None)),
    "last_gap": (int, float, type(None)),
}
"""result.json: the last policy's plan, where the run wrote it (older run directories,
whose result was the last policy's, have none)."""


class RunError(ValueError):
    """A run or comparison directory is missing a file or has a damaged one (one line)."""


def read_json(path: Path) -> dict[str, Any]:
    """A JSON object from ``path``; :class:`RunError` if it is missing, not JSON or no object."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RunError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunError(f"{path}: not readable JSON ({exc})") from None
    if not isinstance(data, dict):
        raise RunError(f"{path}: expected a JSON object, found {type(data).__name__}")
    return data


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    write_atomic(path, json.dumps(data, indent=2) + "\n")


@dataclass(frozen=True)
class Rollout:
    """A greedy rollout as stored in rollout.json."""

    actions: tuple[tuple[int, ...], ...]
    """Joint actions (one per agent: human, robot for the pair) from the reset state of the
    deterministic env."""
    cost: float
    """−return of the episode: the plan's J plus what walking and waiting added."""
    max_steps: int
    """The step limit it ran under."""


@dataclass(frozen=True)
class RunDir:
    """The files of one training run directory (see the module docstring)."""

    path: Path

    # --------------------------------------------------------------------------- paths
    @property
    def config_path(self) -> Path:
        return self.path / "config.json"

    @property
    def product_path(self) -> Path:
        return self.path / "product.yaml"

    @property
    def optimum_path(self) -> Path:
        return self.path / "optimum.json"

    @property
    def metrics_path(self) -> Path:
        return self.path / "metrics.csv"

    @property
    def checkpoint_path(self) -> Path:
        return self.path / "checkpoint.pt"

    @property
    def result_path(self) -> Path:
        return self.path / "result.json"

    @property
    def rollout_path(self) -> Path:
        return self.path / "rollout.json"

    @property
    def curve_path(self) -> Path:
        return self.path / "curve.png"

    @property
    def tensorboard_dir(self) -> Path:
        return self.path / "tb"

    def plan_path(self, last: bool = False) -> Path:
        """The run's result (the best evaluated policy's plan), or the last policy's."""
        return self.path / ("last_plan.json" if last else "plan.json")

    OUTPUTS = (
        "metrics.csv",
        "plan.json",
        "last_plan.json",
        "best_plan.json",  # written by earlier versions: cleared with the rest
        "rollout.json",
        "result.json",
        "curve.png",
    )
    """What a run produces as it trains (cleared before a fresh run into the directory)."""

    def clear_outputs(self) -> None:
        for name in self.OUTPUTS:
            (self.path / name).unlink(missing_ok=True)

    def is_generalist(self) -> bool:
        """Whether this is a run of ``hrcd train --products``: a pool of products, none its
        own."""
        return (self.path / POOL_FILE).is_file() and not self.product_path.exists()

    def require_checkpoint(self) -> Path:
        """The checkpoint's path; a ``RunError`` where there is none. Torch-free, so that
        the command line refuses a wrong directory before loading the learner."""
        if not self.checkpoint_path.exists():
            raise RunError(f"{self.path}: no checkpoint.pt (not a training run directory)")
        return self.checkpoint_path

    def has_run(self) -> bool:
        """Whether a run was trained here (finished or not)."""
        return any(
            (self.path / name).exists() for name in ("checkpoint.pt", "metrics.csv", "result.json")
        )

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the directory for one writer: a second process gets a :class:`RunError`
        with the first one's pid at once, rather than both writing into the same files."""
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            with hold_lock(self.path / ".lock"):
                yield
        except LockedError as exc:
            raise RunError(
                f"{self.path}: in use by process {exc.owner} (another hrcd writes this run)"
            ) from None

    # ------------------------------------------------------------------------- product
    def read_product(self) -> Product:
        if not self.product_path.exists():
            raise RunError(f"{self.path}: no product.yaml (not a run directory)")
        try:
            return load_product(self.product_path)
        except ProductError as exc:
            raise RunError(str(exc)) from None

    def write_product(self, source: Path, text: str | None = None) -> None:
        """A copy of the product file ``source``, or ``text`` in its place."""
        write_atomic(self.product_path, source.read_bytes() if text is None else text)

    # -------------------------------------------------------------------------- config
    def read_config(self) -> dict[str, Any]:
        return read_json(self.config_path)

    def write_config(self, product_file: Path, config: Mapping[str, Any]) -> None:
        write_json(self.config_path, {"product": str(product_file), **config})

    # -------------------------------------------------------------------------- optimum
    def read_optimum(self, product: Product) -> Plan | None:
        """The stored CP-SAT optimum (None for directories written before it was stored)."""
        if not self.optimum_path.exists():
            return None
        return _plan(self.optimum_path, product)

    def write_optimum(self, plan: Plan) -> None:
        write_json(self.optimum_path, plan.to_json())

    # -------------------------------------------------------------------------- metrics
    def read_metrics(self) -> list[dict[str, float]]:
        """The rows of metrics.csv (empty if there is none yet); a column added since a run
        started reads as NaN in its older rows."""
        return read_metrics_csv(self.metrics_path)

    def append_metrics(self, row: Mapping[str, float]) -> None:
        """One evaluation row, appended (the file keeps every earlier row if this is cut)."""
        append_csv_row(self.metrics_path, METRICS, _csv_row(row))

    def write_metrics(self, rows: Sequence[Mapping[str, float]]) -> None:
        """Replace metrics.csv with ``rows`` (resume keeps the rows up to its checkpoint)."""
        lines = [",".join(METRICS)]
        for r in rows:
            cells = _csv_row(r)
            lines.append(",".join(str(cells[k]) for k in METRICS))
        write_atomic(self.metrics_path, "\n".join(lines) + "\n")

    # --------------------------------------------------------------------------- plans
    def read_plan(self, product: Product, last: bool = False) -> Plan | None:
        path = self.plan_path(last)
        return _plan(path, product) if path.exists() else None

    def write_plan(self, plan: Plan, last: bool = False) -> None:
        write_json(self.plan_path(last), plan.to_json())

    # ------------------------------------------------------------------------- rollout
    def read_rollout(self) -> Rollout | None:
        if not self.rollout_path.exists():
            return None
        data = read_json(self.rollout_path)
        try:
            actions = tuple(tuple(int(x) for x in joint) for joint in data["actions"])
            rollout = Rollout(actions, float(data["cost"]), int(data["max_steps"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise RunError(f"{self.rollout_path}: damaged ({exc!r})") from None
        if len({len(joint) for joint in actions}) > 1 or any(len(j) < 2 for j in actions):
            raise RunError(f"{self.rollout_path}: damaged (joint actions of unequal sizes)")
        if any(not (0 <= a < 4) for pair in actions for a in pair):
            raise RunError(f"{self.rollout_path}: an action outside 0..3")
        return rollout

    def write_rollout(self, rollout: Rollout) -> None:
        write_json(
            self.rollout_path,
            {
                "actions": [list(a) for a in rollout.actions],
                "cost": rollout.cost,
                "max_steps": rollout.max_steps,
            },
        )

    # -------------------------------------------------------------------------- result
    def read_result(self) -> dict[str, Any]:
        """result.json, every key checked for its type."""
        if not self.result_path.exists():
            raise RunError(f"{self.path}: no result.json (not a finished training run)")
        data = read_json(self.result_path)
        for key, types in (RESULT_KEYS | LAST_RESULT_KEYS).items():
            if key not in data:
                if key in LAST_RESULT_KEYS:
                    continue
                raise RunError(f"{self.result_path}: no '{key}'")
            value = data[key]
            if isinstance(value, bool) or not isinstance(value, types):
                raise RunError(f"{self.result_path}: '{key}' has the wrong type ({value!r})")
        return data

    def write_result(self, result: Mapping[str, Any]) -> None:
        write_json(self.result_path, result)


def read_metrics_csv(path: Path, columns: Sequence[str] = METRICS) -> list[dict[str, float]]:
    """metrics.csv (or another table of ``columns``, each row an evaluation's) as float
    rows; :class:`RunError` naming the line for a damaged one."""
    if not path.exists():
        return []
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            if "episode" not in header:
                raise RunError(f"{path}: no 'episode' column (not a metrics file)")
            rows = []
            for line, r in enumerate(reader, 2):
                if None in r or any(v is None for v in r.values()):
                    raise RunError(f"{path}: line {line} has the wrong number of fields")
                try:
                    row = {k: float(v) for k, v in r.items() if k in columns}
                except ValueError as exc:
                    raise RunError(f"{path}: line {line}: {exc}") from None
                for k in columns:
                    row.setdefault(k, math.nan)
                rows.append(row)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise RunError(f"{path}: not readable ({exc})") from None
    return rows


def _csv_row(row: Mapping[str, float]) -> dict[str, float | int]:
    return {k: int(row[k]) if k in _INT_COLUMNS else row.get(k, math.nan) for k in METRICS}


def _plan(path: Path, product: Product) -> Plan:
    try:
        return plan_from_json(product, read_json(path))
    except ScheduleError as exc:
        raise RunError(f"{path}: {exc}") from None
