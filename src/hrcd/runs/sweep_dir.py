"""Sweep directories: what ``hrcd sweep`` writes, read back without torch or Ray.

    DIR/sweep.yaml           the sweep file as given (``--resume`` reads it from here)
    DIR/products/NAME.yaml   every product of the sweep (generated ones written out)
    DIR/trials.json          every trial: its key, product, configuration, algorithm, seed
                             and settings; the configurations; J* of every product
    DIR/tune/                Ray Tune's experiment (what ``Tuner.restore`` resumes)
    DIR/runs/KEY/            one ordinary run directory per trial, as ``hrcd train`` writes it
    DIR/sweep.json           after a sweep: each trial's outcome (finished, stopped early by
                             ASHA, or failed with its error) and the Ray node it ran on
    DIR/table.csv, table.md  per product × configuration × algorithm: the Table 7 columns
                             (median [IQR] over seeds) and the best configuration per product

A trial's key is ``PRODUCT-CONFIG-ALGO-seedS``. :func:`read_sweep_dir` checks every file it reads
and raises :class:`SweepError` (one line naming the file and the problem).
"""

from __future__ import annotations

import csv
import io
import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hrcd.basics.files import write_atomic
from hrcd.planning.plan import at_optimum
from hrcd.runs.convergence import (
    TABLE7_COLUMNS,
    TABLE7_HEADER,
    RunSummary,
    summarize_run,
    table7,
    table7_cells,
)
from hrcd.runs.rundir import RunDir, RunError, read_json, write_json

__all__ = [
    "SWEEP_FILE",
    "TRIALS_FILE",
    "SweepData",
    "SweepError",
    "SweepTrial",
    "best_configurations",
    "best_line",
    "counted",
    "describe_data",
    "failed_trials",
    "markdown_sweep",
    "read_sweep_dir",
    "run_of",
    "settings_text",
    "sweep_cells",
    "trial_key",
    "write_outcomes",
    "write_sweep_tables",
    "write_trials",
]

SWEEP_FILE = "sweep.yaml"
TRIALS_FILE = "trials.json"
OUTCOMES_FILE = "sweep.json"


class SweepError(RunError):
    """A bad sweep file or a damaged sweep directory (one line, naming the file)."""


def counted(n: int, word: str) -> str:
    """``3 trials``, ``1 trial``."""
    return f"{n} {word}{'' if n == 1 else 's'}"


def trial_key(product: str, config: str, algo: str, seed: int) -> str:
    return f"{product}-{config}-{algo}-seed{seed}"


def settings_text(settings: Mapping[str, Any]) -> str:
    """A configuration's settings as one line (``defaults`` when it sets nothing)."""
    if not settings:
        return "defaults"
    return ", ".join(f"{k}={_short(v)}" for k, v in sorted(settings.items()))


def _short(v: Any) -> str:
    return format(v, ".4g") if isinstance(v, float) else str(v)


@dataclass(frozen=True)
class SweepTrial:
    """One trial: a product × configuration × algorithm × seed."""

    key: str
    product: str
    config: str
    algo: str
    seed: int
    settings: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {
            "key": self.key,
            "product": self.product,
            "config": self.config,
            "algo": self.algo,
            "seed": self.seed,
            "settings": dict(self.settings),
        }


def run_of(out: Path, key: str) -> RunDir:
    return RunDir(out / "runs" / key)


def write_trials(
    out: Path,
    trials: Sequence[SweepTrial],
    configs: Mapping[str, Mapping[str, Any]],
    optima: Mapping[str, float],
    budget: Mapping[str, Any],
) -> None:
    write_json(
        out / TRIALS_FILE,
        {
            "configs": {k: dict(v) for k, v in configs.items()},
            "optima": dict(optima),
            "budget": dict(budget),
            "trials": [t.to_dict() for t in trials],
        },
    )


def write_outcomes(out: Path, outcomes: Mapping[str, Mapping[str, Any]]) -> None:
    """``outcomes``: per trial key, ``status`` (finished, stopped, error), ``error`` (text or
    None) and ``node_id`` (the Ray node of its last attempt, or None)."""
    write_json(out / OUTCOMES_FILE, {"trials": {k: dict(v) for k, v in outcomes.items()}})


@dataclass(frozen=True)
class SweepData:
    """A sweep directory, read back."""

    out: Path
    configs: dict[str, dict[str, Any]]
    optima: dict[str, float]
    budget: dict[str, Any]
    trials: list[SweepTrial]
    outcomes: dict[str, dict[str, Any]]
    """Per trial key; empty for a sweep that has not ended."""
    summaries: dict[str, RunSummary]
    """Per trial key, for the trials whose run directory holds metrics."""
    table: list[dict[str, Any]]

    def run_dir(self, key: str) -> RunDir:
        return run_of(self.out, key)


def read_sweep_dir(out: Path) -> SweepData:
    path = out / TRIALS_FILE
    meta = read_json(path)
    try:
        configs = {str(k): dict(v) for k, v in meta["configs"].items()}
        optima = {str(k): float(v) for k, v in meta["optima"].items()}
        budget = dict(meta["budget"])
        trials = [
            SweepTrial(
                str(t["key"]),
                str(t["product"]),
                str(t["config"]),
                str(t["algo"]),
                int(t["seed"]),
                dict(t["settings"]),
            )
            for t in meta["trials"]
        ]
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise SweepError(f"{path}: damaged ({exc!r})") from None
    outcomes: dict[str, dict[str, Any]] = {}
    if (out / OUTCOMES_FILE).exists():
        try:
            outcomes = {
                str(k): dict(v) for k, v in read_json(out / OUTCOMES_FILE)["trials"].items()
            }
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise SweepError(f"{out / OUTCOMES_FILE}: damaged ({exc!r})") from None
    summaries: dict[str, RunSummary] = {}
    for t in trials:
        if t.product not in optima:
            raise SweepError(f"{path}: trial {t.key} names product '{t.product}' without J*")
        run = run_of(out, t.key)
        if not run.metrics_path.exists():
            continue
        rows = run.read_metrics()
        final = _final_objective(run, rows)
        summaries[t.key] = summarize_run(t.algo, t.seed, rows, optima[t.product], final)
    table = _table(trials, configs, outcomes, summaries)
    return SweepData(out, configs, optima, budget, trials, outcomes, summaries, table)


def _final_objective(run: RunDir, rows: Sequence[Mapping[str, float]]) -> float | None:
    """The run's plan J: from result.json (its best evaluated policy's), or (a trial stopped
    early) the best row so far."""
    if run.result_path.exists():
        value = run.read_result()["plan_objective"]
        return None if value is None else float(value)
    finished = [r["plan_objective"] for r in rows if not math.isnan(r["plan_objective"])]
    return min(finished) if finished else None


def _table(
    trials: Sequence[SweepTrial],
    configs: Mapping[str, Mapping[str, Any]],
    outcomes: Mapping[str, Mapping[str, Any]],
    summaries: Mapping[str, RunSummary],
) -> list[dict[str, Any]]:
    """One row per (product, configuration, algorithm), in the order the trials list them."""
    groups: dict[tuple[str, str, str], list[SweepTrial]] = {}
    for t in trials:
        groups.setdefault((t.product, t.config, t.algo), []).append(t)
    rows = []
    for (product, config, algo), members in groups.items():
        got = [summaries[t.key] for t in members if t.key in summaries]
        status = [str(outcomes.get(t.key, {}).get("status", "not run")) for t in members]
        row: dict[str, Any] = {
            "product": product,
            "config": config,
            "settings": settings_text(configs.get(config, {})),
            "trials": len(members),
            "finished": status.count("finished"),
            "stopped": status.count("stopped"),
            "errors": status.count("error"),
        }
        if got:
            row.update(table7(got)[0])
        row["algo"] = algo
        rows.append(row)
    return rows


SWEEP_COLUMNS = ["product", "config", "settings", "trials", "finished", "stopped", "errors"]


def best_configurations(table: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (product, algorithm), the configuration whose every trial ran its whole budget
    with the lowest median final gap, then the highest share at J*, then the fewest median
    episodes to J*. Groups with a trial stopped early or failed do not compete."""
    best: dict[tuple[str, str], dict[str, Any]] = {}

    def rank(r: Mapping[str, Any]) -> tuple[float, float, float]:
        eps = float(r["episodes_median"])
        return (
            float(r["final_gap_median"]),
            -float(r["success_rate"]),
            math.inf if math.isnan(eps) else eps,
        )

    for r in table:
        if r["finished"] != r["trials"] or "final_gap_median" not in r:
            continue
        k = (str(r["product"]), str(r["algo"]))
        if k not in best or rank(r) < rank(best[k]):
            best[k] = dict(r)
    return list(best.values())


def best_line(b: Mapping[str, Any]) -> str:
    """A best configuration (a row of :func:`best_configurations`) as one line of text."""
    reached = round(float(b["success_rate"]) * int(b["seeds"]))
    return (
        f"{b['product']}, {b['algo']}: {b['config']} ({b['settings']}) — {reached}/"
        f"{b['seeds']} seeds at J*, median final gap {_pct(float(b['final_gap_median']))}"
    )


def failed_trials(data: SweepData) -> list[tuple[str, str]]:
    """(trial key, its error) of every trial that failed, by key."""
    return [
        (k, str(o.get("error")))
        for k, o in sorted(data.outcomes.items())
        if o.get("status") == "error"
    ]


ACROSS_HEADER = ["config", "settings", "algo", "runs", "with a plan", "at J*", "median gap"]
ACROSS_HEADER += ["worst gap"]


def across_products(data: SweepData) -> list[list[str]]:
    """Per (configuration, algorithm), every product's runs together: how many have a plan
    and how many are at J*, and the median and worst gap of their plans to J* (a run
    without a plan counts as an infinite gap)."""
    groups: dict[tuple[str, str], list[tuple[RunSummary, float]]] = {}
    for t in data.trials:
        if t.key in data.summaries:
            run = (data.summaries[t.key], data.optima[t.product])
            groups.setdefault((t.config, t.algo), []).append(run)
    rows = []
    for (config, algo), runs in groups.items():
        gaps = sorted(max(0.0, r.final_gap) for r, _ in runs)
        planned = sum(math.isfinite(r.final_objective) for r, _ in runs)
        at = sum(at_optimum(r.final_objective, optimum) for r, optimum in runs)
        median = statistics.median(gaps)
        rows.append(
            [
                config,
                settings_text(data.configs.get(config, {})),
                algo,
                str(len(runs)),
                f"{planned}/{len(runs)}",
                f"{at}/{len(runs)}",
                _pct(median),
                _pct(gaps[-1]),
            ]
        )
    return rows


def markdown_sweep(data: SweepData) -> str:
    """The sweep table (Table 7 columns per configuration), every product's runs together
    per configuration, and the best configurations."""
    head = ["product", "config", "settings", "done", *TABLE7_HEADER]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in data.table:
        lines.append("| " + " | ".join(_cells(r)) + " |")
    lines += ["", "Across products:", ""]
    lines += ["| " + " | ".join(ACROSS_HEADER) + " |", "|" + "---|" * len(ACROSS_HEADER)]
    lines += ["| " + " | ".join(row) + " |" for row in across_products(data)]
    lines += ["", "Best configuration per product and algorithm:", ""]
    lines += [f"- {best_line(b)}" for b in best_configurations(data.table)]
    failed = failed_trials(data)
    if failed:
        lines += ["", "Failed trials:", ""]
        lines += [f"- {k}: {err}" for k, err in failed]
    return "\n".join(lines) + "\n"


def _pct(x: float) -> str:
    return "unfinished" if math.isinf(x) else f"{x if round(x, 9) else 0.0:.2%}"


def _cells(r: Mapping[str, Any]) -> list[str]:
    done = f"{r['finished']}/{r['trials']}"
    if r["stopped"]:
        done += f", {r['stopped']} stopped early"
    if r["errors"]:
        done += f", {r['errors']} failed"
    if "final_gap_median" not in r:
        cells = [str(r["algo"]), "—", *(["—"] * (len(TABLE7_HEADER) - 2))]
    else:
        cells = table7_cells([dict(r)])[0]
    return [str(r["product"]), str(r["config"]), str(r["settings"]), done, *cells]


def sweep_cells(data: SweepData) -> tuple[list[str], list[list[str]]]:
    """The sweep table as a header and text cells (for the HTML report)."""
    return ["product", "config", "settings", "done", *TABLE7_HEADER], [
        _cells(r) for r in data.table
    ]


def write_sweep_tables(data: SweepData) -> None:
    text = io.StringIO()
    columns = SWEEP_COLUMNS + [c for c in TABLE7_COLUMNS if c != "algo"]
    w = csv.DictWriter(
        text, fieldnames=["algo", *columns], lineterminator="\n", extrasaction="ignore"
    )
    w.writeheader()
    w.writerows(data.table)
    write_atomic(data.out / "table.csv", text.getvalue())
    write_atomic(data.out / "table.md", markdown_sweep(data))


def describe_data(data: SweepData) -> str:
    """The sweep in one line: its trials, products and configurations."""
    products = len({t.product for t in data.trials})
    return (
        f"{counted(len(data.trials), 'trial')} over {counted(products, 'product')} and "
        f"{counted(len(data.configs), 'configuration')}"
    )
