"""Settings side by side on generated products and several training seeds: the spread, not
only the median.

    python benchmarks/ablation.py --variant NAME=FIELD=VALUE[,FIELD=VALUE...] [--variant ...]
                                  [--products 10] [--tasks 8-12] [--seeds 3] [--seed 0]
                                  [--seconds 600] [--jobs 2] [--recipe NAME]
                                  [--set FIELD=VALUE ...]
                                  [--cache runs.jsonl] [--report] [--product FILE]

Every variant trains QMIX-HRC (pure RL unless a variant says otherwise) on the same products
as ``benchmarks/generated.py`` (``hrcd.generate(n, mode, i)``, n spread over the task range,
the modes alternating) with the same training seeds; ``--recipe`` and ``--set`` apply to
every variant (the recipe's fields, then ``--set``'s), a variant's own settings on top
(``base=`` with no settings is the config as they leave it); ``--product FILE`` trains on
that product file instead (its seeds as ``--seeds`` says). Prints, per variant: runs at J*
(and per training seed: the spread over seeds), the median gap with its quartiles and the
worst, runs without a plan and the median seconds a run; then each variant against the first
(more or fewer runs at J*, the median's difference, the time's ratio); then the products one
per row, each variant's runs at J* and median gap, where the spread over seeds shows.

A run that does not finish a plan counts as an infinite gap. With ``--cache`` every finished
run is appended to a JSON-lines file and a later call reuses the runs it finds there (same
product, seed and settings), so a variant can be added without training the others again;
each run records the commit it trained at, and a call says when cached runs come from other
commits (delete the file when the trainer changed). ``--report`` trains nothing and prints what the
cache holds (a variant's runs so far, while another call is still training).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import time
from pathlib import Path
from typing import Any

from hrcd import generate, load_product
from hrcd.basics.recipes import DEFAULT_RECIPE, RECIPES, recipe
from hrcd.experiments.parallel import run_parallel
from hrcd.learn import train
from hrcd.learn.config import parse_overrides
from hrcd.planning.plan import at_optimum
from hrcd.planning.plan import gap as relative_gap
from hrcd.product.generate import series

Job = tuple[str, int, float, dict[str, Any]]
"""(the product: a file, or ``generated:N:MODE:SEED``; training seed; seconds; settings)"""


def _one(job: Job) -> dict[str, Any]:
    source, seed, seconds, overrides = job
    if source.startswith("generated:"):
        _, n, mode, pseed = source.split(":")
        product = generate(int(n), mode, int(pseed))  # type: ignore[arg-type]
    else:
        product = load_product(source)
    t0 = time.perf_counter()
    r = train(product, "qmix", seed=seed, seconds=seconds, **overrides)
    plan = None if r.plan is None else r.plan.objective
    return {
        "key": _key(job),
        "product": product.name,
        "seed": seed,
        "optimum": r.optimum,
        "plan": plan,
        "at_optimum": plan is not None and at_optimum(plan, r.optimum),
        "gap": None if plan is None else max(0.0, relative_gap(plan, r.optimum)),
        "seconds": time.perf_counter() - t0,
        "commit": _commit(),
    }


def _commit() -> str | None:
    """The commit of the checkout this script runs from (None outside a git checkout)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            check=True,
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.stdout.strip() or None


def _key(job: Job) -> str:
    source, seed, _, overrides = job
    return json.dumps([source, seed, sorted(overrides.items())])


def _variant(text: str) -> tuple[str, dict[str, Any]]:
    name, _, settings = text.partition("=")
    if not name:
        raise SystemExit(f"--variant {text!r}: give it a name, e.g. long=episodes=6000")
    try:
        return name, parse_overrides([s for s in settings.split(",") if s])
    except ValueError as exc:
        raise SystemExit(f"--variant {name}: {exc}") from None


def _gaps(rows: list[dict[str, Any]]) -> list[float]:
    return sorted(math.inf if r["gap"] is None else r["gap"] for r in rows)


def _pct(x: float) -> str:
    return "no plan" if math.isinf(x) else f"{x:.2%}"


def _quartiles(xs: list[float]) -> tuple[float, float]:
    if len(xs) < 2:
        return xs[0], xs[0]
    q = statistics.quantiles(xs, n=4, method="inclusive")
    return q[0], q[2]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=SETTINGS")
    ap.add_argument("--products", type=int, default=10)
    ap.add_argument("--tasks", default="8-12", help="task range, e.g. 8-12")
    ap.add_argument("--seeds", type=int, default=3, help="training seeds per product")
    ap.add_argument("--seed", type=int, default=0, help="the first training seed")
    ap.add_argument("--seconds", type=float, default=600.0, help="wall budget of one run")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE, every variant")
    ap.add_argument("--recipe", default=DEFAULT_RECIPE, help=f"one of {', '.join(RECIPES)}")
    ap.add_argument("--cache", type=Path, default=None, help="a JSON-lines file of runs")
    ap.add_argument("--product", type=Path, default=None, help="a product file instead")
    ap.add_argument("--report", action="store_true", help="print the cached runs, train none")
    args = ap.parse_args()
    if not args.variant:
        raise SystemExit("give at least one --variant, e.g. --variant base= --variant long=...")
    try:
        common = recipe(args.recipe) | parse_overrides(args.set)
    except ValueError as exc:
        raise SystemExit(f"--recipe/--set: {exc}") from None
    variants = [_variant(v) for v in args.variant]
    lo, hi = (int(x) for x in args.tasks.split("-"))
    if args.product is not None:
        sources = [str(args.product)]
    else:
        sources = [f"generated:{n}:{m}:{k}" for n, m, k in series(args.products, lo, hi)]
    seeds = range(args.seed, args.seed + args.seeds)
    plan: dict[str, list[Job]] = {
        name: [(src, s, args.seconds, common | own) for src in sources for s in seeds]
        for name, own in variants
    }
    done: dict[str, dict[str, Any]] = {}
    if args.cache is not None and args.cache.exists():
        for line in args.cache.read_text().splitlines():
            row = json.loads(line)
            done[row["key"]] = row
    todo = [] if args.report else [j for jobs in plan.values() for j in jobs if _key(j) not in done]
    here = _commit()
    wanted = {_key(j) for js in plan.values() for j in js}
    other = sorted({str(r.get("commit")) for k, r in done.items() if k in wanted} - {str(here)})
    if other:
        print(
            f"cached runs trained at other commits ({', '.join(other)}; here {here}): "
            "delete the cache if the trainer changed since",
            flush=True,
        )
    print(
        f"{len(variants)} variants × {len(sources)} products × {len(seeds)} seeds; "
        f"{len(todo)} runs to train, {sum(_key(j) in done for js in plan.values() for j in js)} "
        "cached; "
        f"every variant: {common or 'the defaults'}",
        flush=True,
    )

    def keep(_job: Job, row: dict[str, Any]) -> None:
        done[row["key"]] = row
        if args.cache is not None:
            with args.cache.open("a") as f:
                f.write(json.dumps(row) + "\n")

    run_parallel(_one, todo, args.jobs, on_done=keep)
    results = {
        name: [done[_key(j)] for j in jobs if _key(j) in done] for name, jobs in plan.items()
    }
    if not all(results.values()):
        raise SystemExit("no run of some variant is in the cache yet")
    _report(variants, results, list(seeds))


def _report(
    variants: list[tuple[str, dict[str, Any]]],
    results: dict[str, list[dict[str, Any]]],
    seeds: list[int],
) -> None:
    print(
        f"\n{'variant':<14} {'at J*':>6} {'per seed':>12} {'median':>7} {'quartiles':>15} "
        f"{'worst':>8} {'no plan':>7} {'s/run':>6}  settings"
    )
    summary: dict[str, tuple[int, float, float]] = {}
    for name, own in variants:
        rows = results[name]
        gaps = _gaps(rows)
        at = sum(r["at_optimum"] for r in rows)
        counts = [sum(r["at_optimum"] for r in rows if r["seed"] == s) for s in seeds]
        # each seed's runs at J*; with many seeds, the fewest and the most of them
        per_seed = (
            " / ".join(map(str, counts)) if len(counts) <= 4 else f"{min(counts)}–{max(counts)}"
        )
        q1, q3 = _quartiles(gaps)
        secs = statistics.median(r["seconds"] for r in rows)
        summary[name] = (at, statistics.median(gaps), secs)
        print(
            f"{name:<14} {at:>3}/{len(rows):<2} {per_seed:>12} {_pct(statistics.median(gaps)):>7} "
            f"{_pct(q1) + '–' + _pct(q3):>15} {_pct(gaps[-1]):>8} "
            f"{sum(r['plan'] is None for r in rows):>7} {secs:>6.0f}  "
            f"{','.join(f'{k}={v}' for k, v in own.items()) or '—'}"
        )
    first, (at0, med0, secs0) = variants[0][0], summary[variants[0][0]]
    for name, _ in variants[1:]:
        at, med, secs = summary[name]
        diff = "n/a" if math.isinf(med) or math.isinf(med0) else f"{(med - med0) * 100:+.2f} pt"
        print(
            f"{name} against {first}: {at - at0:+d} runs at J*, median gap {diff}, "
            f"time × {secs / secs0:.2f}"
        )
    print(f"\n{'product':<28}" + "".join(f" {name:>14}" for name, _ in variants))
    products = list(dict.fromkeys(r["product"] for r in results[variants[0][0]]))
    for p in products:
        cells = []
        for name, _ in variants:
            rows = [r for r in results[name] if r["product"] == p]
            at = sum(r["at_optimum"] for r in rows)
            median = _pct(statistics.median(_gaps(rows))) if rows else "—"
            cells.append(f"{at}/{len(rows)} {median}")
        print(f"{p:<28}" + "".join(f" {c:>14}" for c in cells))


if __name__ == "__main__":
    main()
