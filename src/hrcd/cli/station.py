"""The commands of a live disassembly: ``station`` and ``robot-sim``."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Annotated

import typer

from hrcd.cli.app import (
    FailScale,
    UserError,
    app,
    console,
)
from hrcd.limits import (
    MAX_SEED,
)
from hrcd.product import load_product


@app.command()
def station(
    product: Annotated[Path | None, typer.Argument(help="product file (YAML)")] = None,
    db: Annotated[
        Path | None, typer.Option(help="SQLite file (default PRODUCT.station.db)")
    ] = None,
    host: Annotated[str, typer.Option(help="address to listen on")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=0, max=65535, help="port")] = 8000,
    token_file: Annotated[
        Path | None, typer.Option(help="the token: read if it exists, else written (0600)")
    ] = None,
    replay: Annotated[
        Path | None, typer.Option(help="print a station file's event log and its J, and stop")
    ] = None,
) -> None:
    """Serve a live disassembly: operator page, robot/PLC API, replanning, SQLite ledger.

    The operator page is at /, the JSON API for the robot or PLC under /api (OpenAPI at
    /docs); the rest is re-planned after every event, and every event is kept in SQLite."""
    _needs_station_extra()
    from hrcd.station.ledger import Ledger

    if replay is not None:
        if not replay.exists():
            raise UserError(f"--replay: {replay}: no such station file")
        from hrcd.station.replay import print_replay

        print_replay(console, Ledger(replay))
        return
    if product is None:
        raise UserError("give a PRODUCT file (or --replay DB)")
    import uvicorn

    from hrcd.station.app import create_app
    from hrcd.station.service import Service
    from hrcd.station.token import load_or_create_token

    p = load_product(product)
    db_path = db or product.with_suffix(".station.db")
    token_path = token_file or db_path.with_name(db_path.name + ".token")
    token = load_or_create_token(token_path)
    _check_port(host, port)
    from hrcd.files import LockedError, hold_lock

    try:
        with hold_lock(db_path.with_name(db_path.name + ".lock")):
            service = Service(p, db_path)
            url = f"http://{host}:{port}/"
            console.print(
                f"hrcd station — {p.name}: {url} (operator page; API docs {url}docs)\n"
                f"token: {token_path}   station file: {db_path} (pack {service.pack}, "
                f"{service.version} events so far)",
                highlight=False,
            )
            uvicorn.run(create_app(service, token), host=host, port=port, log_level="warning")
    except LockedError as exc:
        raise UserError(f"{db_path}: served by another station (process {exc.owner})") from None


@app.command(name="robot-sim")
def robot_sim(
    url: Annotated[str, typer.Argument(help="the station, e.g. http://127.0.0.1:8000")],
    token_file: Annotated[Path, typer.Option(help="the station's token file")],
    seconds_per_step: Annotated[
        float, typer.Option(min=0.0, max=3600.0, help="real seconds per step (0: flat out)")
    ] = 0.0,
    seed: Annotated[
        int, typer.Option(min=0, max=MAX_SEED, help="seed of the robot's failure draws")
    ] = 0,
    human_sim: Annotated[
        bool, typer.Option("--human-sim", help="simulate the operator too")
    ] = False,
    fail_scale: FailScale = 1.0,
    packs: Annotated[
        int, typer.Option(min=1, max=100_000, help="packs to work, one after another")
    ] = 1,
    agent: Annotated[
        list[str] | None,
        typer.Option("--agent", help="simulate only this team member (repeatable)"),
    ] = None,
) -> None:
    """Work a station's plan as the simulated robots (and operators) through its API.

    Every robot of the team (and the operators with --human-sim; with --agent, only the
    agents named) follows /api/next?agent=ID with the product's durations and failure
    model: one process for the whole team, or one per robot with --agent."""
    _needs_station_extra()
    from hrcd.station.sim import SimError, run_sim
    from hrcd.station.token import read_token

    try:
        r = run_sim(
            url,
            read_token(token_file),
            human=human_sim,
            seconds_per_step=seconds_per_step,
            seed=seed,
            fail_scale=fail_scale,
            packs=packs,
            agents=tuple(agent or ()),
        )
    except SimError as exc:
        raise UserError(str(exc)) from None
    console.print(
        f"finished at step {r.time}: J = {r.objective:.2f}; {r.events} events, "
        f"{r.failures} robot failure(s)",
        highlight=False,
    )


def _needs_station_extra() -> None:
    if importlib.util.find_spec("fastapi") is None or importlib.util.find_spec("httpx") is None:
        raise UserError("the station needs its extra: pip install -e '.[station]'")


def _check_port(host: str, port: int) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise UserError(
                f"--host {host} --port {port}: cannot listen there ({exc.strerror})"
            ) from None
