"""The commands of the evidence: ``compare``, ``sweep`` and ``report``."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Annotated

import typer

from hrcd.basics.algorithms import ALGOS
from hrcd.basics.limits import (
    MAX_EPISODES,
    MAX_JOBS,
    MAX_SECONDS,
    MAX_SEEDS,
)
from hrcd.basics.numbers import fmt_num
from hrcd.basics.recipes import DEFAULT_RECIPE
from hrcd.cli.app import (
    ProductArg,
    RecipeOpt,
    SettingsOpt,
    UserError,
    app,
    console,
)
from hrcd.product import load_product, refuse_line


@app.command()
def compare(
    product: ProductArg,
    algos: Annotated[str, typer.Option(help="comma-separated: qmix, dqn, vdn, iql")] = "qmix,dqn",
    seeds: Annotated[
        int, typer.Option(min=1, max=MAX_SEEDS, help="seeds 0..N-1 per algorithm")
    ] = 10,
    out: Annotated[Path | None, typer.Option(help="comparison directory")] = None,
    episodes: Annotated[
        int | None, typer.Option(min=1, max=MAX_EPISODES, help="episode budget per run")
    ] = None,
    seconds: Annotated[
        float | None, typer.Option(min=0.0, max=MAX_SECONDS, help="wall budget per run")
    ] = None,
    jobs: Annotated[
        int | None, typer.Option(min=1, max=MAX_JOBS, help="parallel runs (default: cores)")
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="start afresh in an existing --out")
    ] = False,
    engine: Annotated[
        str, typer.Option(help="local (process pool) or ray (the ray extra)")
    ] = "local",
    address: Annotated[
        str | None, typer.Option(help="with --engine ray: a running cluster ('auto')")
    ] = None,
    settings: SettingsOpt = None,
    recipe: RecipeOpt = DEFAULT_RECIPE,
) -> None:
    """Table 7 analogue over seeds (CSV + markdown) and Fig. 9 curves with IQR bands.

    Every run has the same settings (--recipe, --set), its own algorithm and seed. Into an
    existing comparison directory, finished runs are kept and interrupted ones resumed
    (same product, budget and settings), unless --overwrite."""
    names = [a.strip() for a in algos.split(",") if a.strip()]
    bad = [a for a in names if a not in ALGOS]
    if bad or not names:
        raise UserError(f"--algos: expected some of {', '.join(ALGOS)}, got '{algos}'")
    if len(set(names)) != len(names):
        raise UserError(f"--algos: '{algos}' names an algorithm twice")
    _check_engine(engine, address)
    from hrcd.experiments.compare import comparison_settings, run_comparison
    from hrcd.learn.config import parse_overrides

    try:
        overrides = parse_overrides(settings or [])
    except ValueError as exc:
        raise UserError(f"--set {exc}") from None
    for flag, given in (("--recipe", {}), ("--set", overrides)):
        try:
            comparison_settings(recipe, given)
        except ValueError as exc:
            raise UserError(f"{flag}: {exc}") from None
    refuse_line(load_product(product), "hrcd compare")  # a bad file fails here, first

    out_dir = out or Path("runs") / f"{product.stem}-compare"
    comp = run_comparison(
        product,
        out_dir,
        names,
        seeds,
        episodes=episodes,
        seconds=seconds,
        jobs=jobs,
        console=console,
        overwrite=overwrite,
        engine=engine,
        address=address,
        recipe=recipe,
        overrides=overrides,
    )
    typer.echo((out_dir / "table7.md").read_text(), nl=False)  # markdown: never re-wrapped
    console.print(f"J* = {fmt_num(comp.optimum)}; wrote table7.csv, table7.md, curves.png")
    console.print(f"comparison directory: {out_dir}  (hrcd report {out_dir} for the HTML page)")


@app.command()
def sweep(
    sweep_file: Annotated[
        Path | None, typer.Argument(help="a sweep file (YAML); none with --resume")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="sweep directory")] = None,
    engine: Annotated[
        str, typer.Option(help="ray (Ray Tune: retries, ASHA, clusters) or local (processes)")
    ] = "ray",
    address: Annotated[
        str | None,
        typer.Option(help="with --engine ray: a running Ray cluster ('auto'); default a local Ray"),
    ] = None,
    jobs: Annotated[
        int | None, typer.Option(min=1, max=MAX_JOBS, help="trials at once (default: CPUs)")
    ] = None,
    resume: Annotated[
        Path | None, typer.Option(help="finish the interrupted sweep in this directory")
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="start afresh in an existing --out")
    ] = False,
    check: Annotated[
        bool,
        typer.Option("--check", help="check the sweep file, say what it would run, start nothing"),
    ] = False,
) -> None:
    """Products × settings × algorithms × seeds on Ray Tune or in local processes.

    Every trial is an ordinary run directory under DIR/runs; DIR/table.md holds the Table 7
    columns per product, configuration and algorithm and the best configuration of each."""
    _check_engine(engine, address)
    if (sweep_file is None) == (resume is None):
        raise UserError("give a sweep file, or --resume DIR (not both)")
    if resume is not None and (out is not None or overwrite or check):
        raise UserError("--resume DIR: the sweep's own directory; no --out, --overwrite or --check")
    from hrcd.experiments.sweep import run_sweep
    from hrcd.experiments.sweep_file import describe, load_sweep

    if sweep_file is not None:
        spec = load_sweep(sweep_file)  # a bad file fails here, before Ray starts
        console.print(f"{sweep_file}: {describe(spec)}")
        if check:
            return
        out_dir = out or Path("runs") / f"{sweep_file.stem}-sweep"
    else:
        assert resume is not None
        out_dir = resume
    data = run_sweep(
        sweep_file,
        out_dir,
        engine="local" if engine == "local" else "ray",
        address=address,
        jobs=jobs,
        console=console,
        resume=resume is not None,
        overwrite=overwrite,
    )
    typer.echo((data.out / "table.md").read_text(), nl=False)
    console.print(f"sweep directory: {out_dir}  (hrcd report {out_dir} for the HTML page)")


@app.command()
def report(
    directory: Annotated[
        Path, typer.Argument(help="a run (hrcd train), comparison, sweep or simulation directory")
    ],
    out: Annotated[Path | None, typer.Option(help="HTML file (default DIR/report.html)")] = None,
) -> None:
    """One self-contained HTML report of a run or a comparison (figures embedded)."""
    from hrcd.report.html import write_report

    if not directory.is_dir():
        raise UserError(f"{directory}: not a directory")
    console.print(f"wrote {write_report(directory, out)}")


def _check_engine(engine: str, address: str | None) -> None:
    """``--engine`` and ``--address`` as ``hrcd compare`` and ``hrcd sweep`` take them."""
    if engine not in ("local", "ray"):
        raise UserError(f"--engine: expected 'local' or 'ray', got '{engine}'")
    if address is not None and engine != "ray":
        raise UserError("--address: only with --engine ray")
    if engine == "ray" and importlib.util.find_spec("ray") is None:
        raise UserError("--engine ray needs the extra: pip install -e '.[ray]'")
