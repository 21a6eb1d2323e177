"""The commands of products and their grid worlds: ``generate`` and ``render``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import typer
import yaml

from hrcd.basics.files import atomic_path, write_atomic
from hrcd.basics.limits import (
    MAX_SEED,
)
from hrcd.cli.app import (
    ProductArg,
    UserError,
    app,
    err_console,
)
from hrcd.env.options import EnvOptions
from hrcd.product import MAX_TASKS, load_product, refuse_line
from hrcd.product.generate import PAIR, composition, with_drawn_team
from hrcd.product.generate import generate as generate_product


@app.command()
def generate(
    n_tasks: Annotated[int, typer.Argument(min=1, max=MAX_TASKS, help="number of tasks")],
    mode: Annotated[str, typer.Option(help="layered or dag")] = "layered",
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="random seed")] = 0,
    fail_prob: Annotated[float, typer.Option(min=0.0, max=0.99, help="robot per-screw")] = 0.0,
    out: Annotated[Path | None, typer.Option(help="write the YAML here")] = None,
    team: Annotated[
        str,
        typer.Option(
            help="pair, or HUMANS+ROBOTS: the product in such a cell, its tools, zones, "
            "specialists and tool change drawn from the seed (as a training pool draws them)"
        ),
    ] = "pair",
) -> None:
    """Write a seeded random product file (for tests, benchmarks, training)."""
    if mode not in ("layered", "dag"):
        raise UserError(f"--mode: expected 'layered' or 'dag', got '{mode}'")
    try:
        humans, robots = composition(team)
    except ValueError as exc:
        raise UserError(f"--team: {exc}") from None
    m: Literal["layered", "dag"] = "layered" if mode == "layered" else "dag"
    p = generate_product(n_tasks, m, seed, fail_prob=fail_prob)
    if (humans, robots) != PAIR:
        p = with_drawn_team(p, humans, robots, seed)
    text = yaml.safe_dump(p.to_dict(), sort_keys=False)
    if out is None:
        typer.echo(text, nl=False)
    else:
        write_atomic(out, text)
        err_console.print(f"wrote {out}")


@app.command()
def render(
    product: ProductArg,
    out: Annotated[Path | None, typer.Option(help="write a PNG picture here")] = None,
) -> None:
    """Show the grid world of a product: text, or a labelled PNG with --out."""
    from hrcd.env import Core
    from hrcd.env.render import render_ansi, save_figure

    p = load_product(product)
    refuse_line(p, "the grid world")
    core = Core(p, 1, EnvOptions(deterministic=True))
    core.reset(np.array([0]), [np.random.default_rng(0)])
    if out is None:
        typer.echo(render_ansi(core))
        return
    if out.suffix.lower() != ".png":
        raise UserError(f"--out {out}: the picture is written as PNG (name it .png)")
    with atomic_path(out) as tmp:
        save_figure(core, str(tmp))
    err_console.print(f"wrote {out}")
