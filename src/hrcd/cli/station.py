"""The commands of a live disassembly: ``station`` and ``robot-sim``."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Annotated, Any

import typer

from hrcd.basics.limits import (
    MAX_SEED,
)
from hrcd.cli.app import (
    FailScale,
    UserError,
    app,
    console,
)
from hrcd.product import MAX_TASKS, Product, load_product, parse_product, refuse_line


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
    csv_out: Annotated[
        Path | None,
        typer.Option("--csv", help="with --replay: the pack records as CSV, one row per event"),
    ] = None,
    json_out: Annotated[
        Path | None,
        typer.Option("--json", help="with --replay: the pack records as JSON, one per pack"),
    ] = None,
    opcua: Annotated[
        str | None,
        typer.Option(
            help="also serve OPC UA there, e.g. opc.tcp://127.0.0.1:4840 (the opcua extra)"
        ),
    ] = None,
    station_no: Annotated[
        int | None,
        typer.Option(
            "--station", min=1, max=MAX_TASKS, help="a line: serve this station of its plan"
        ),
    ] = None,
    line_plan: Annotated[
        Path | None,
        typer.Option(
            help="with --station: the line plan (hrcd solve LINE --json); default: solved"
        ),
    ] = None,
    tls: Annotated[
        bool,
        typer.Option(
            "--tls",
            help="serve HTTPS with a certificate made beside the station file on first start",
        ),
    ] = False,
    tls_cert: Annotated[
        Path | None, typer.Option("--tls-cert", help="serve HTTPS with this certificate (PEM)")
    ] = None,
    tls_key: Annotated[
        Path | None, typer.Option("--tls-key", help="the private key of --tls-cert (PEM)")
    ] = None,
    insecure_http: Annotated[
        bool,
        typer.Option("--insecure-http", help="allow plain HTTP on a host that is not loopback"),
    ] = False,
    opcua_trust: Annotated[
        str,
        typer.Option(
            help="OPC UA client certificates: 'list' (only those hrcd credentials trust put "
            "there) or 'first-use' (an unknown one is put on the list)"
        ),
    ] = "list",
    wait_for_proof: Annotated[
        bool,
        typer.Option(
            "--wait-for-proof",
            help="answer each event only once CP-SAT has proven the rest (default: the best "
            "rest found in 30 ms, proven in the background)",
        ),
    ] = False,
) -> None:
    """Serve a live disassembly: operator page, robot/PLC API, replanning, SQLite ledger.

    The operator page is at /, the JSON API for the robot or PLC under /api (OpenAPI at
    /docs), with --opcua an OPC UA server for the PLC and robot controllers beside it; the
    rest is re-planned after every event, and every event is kept in SQLite."""
    _needs_station_extra()
    from hrcd.station.ledger import Ledger

    if (csv_out or json_out) and replay is None:
        raise UserError("--csv and --json export a station file: give it with --replay DB")
    if replay is not None:
        if not replay.exists():
            raise UserError(f"--replay: {replay}: no such station file")
        from hrcd.station.records import pack_records, print_replay, records_csv

        ledger = Ledger(replay, migrate=False)
        if csv_out is None and json_out is None:
            print_replay(console, ledger)
            return
        records = pack_records(ledger)
        from hrcd.basics.files import write_atomic

        if csv_out is not None:
            write_atomic(csv_out, records_csv(records))
        if json_out is not None:
            write_atomic(json_out, json.dumps(records, indent=2) + "\n")
        wrote = " and ".join(str(p) for p in (csv_out, json_out) if p is not None)
        console.print(f"wrote {wrote}: {len(records)} pack(s)", highlight=False)
        return
    if product is None:
        raise UserError("give a PRODUCT file (or --replay DB)")
    import uvicorn

    from hrcd.station.api import create_app
    from hrcd.station.service import Service
    from hrcd.station.tls import is_loopback, load_or_create_certificate

    if opcua_trust not in ("list", "first-use"):
        raise UserError(f"--opcua-trust: 'list' or 'first-use', not '{opcua_trust}'")
    from hrcd.station.token import load_or_create_token

    if (tls_cert is None) != (tls_key is None):
        raise UserError("--tls-cert and --tls-key go together (the certificate and its key)")
    https = tls or tls_cert is not None
    if https and insecure_http:
        raise UserError("--insecure-http is for a station without TLS")
    if not https and not is_loopback(host) and not insecure_http:
        raise UserError(
            f"--host {host} is reachable from the network: serve HTTPS (--tls, or --tls-cert "
            "and --tls-key), or say --insecure-http"
        )
    for given in (tls_cert, tls_key):
        if given is not None and not given.is_file():
            raise UserError(f"{given}: no such file")
    p = load_product(product)
    elsewhere: dict[str, int] = {}
    if p.line is not None or station_no is not None or line_plan is not None:
        p, elsewhere = _line_station(p, station_no, line_plan)
    endpoint = None
    if opcua is not None:
        if importlib.util.find_spec("asyncua") is None:
            raise UserError("--opcua needs the opcua extra: pip install -e '.[opcua]'")
        from hrcd.station.opcua_space import parse_endpoint

        endpoint = parse_endpoint(opcua)
        _check_port(endpoint.host, endpoint.port)
    suffix = f".station{station_no}.db" if station_no is not None else ".station.db"
    db_path = db or product.with_suffix(suffix)
    token_path = token_file or db_path.with_name(db_path.name + ".token")
    token = load_or_create_token(token_path)
    _check_port(host, port)
    from hrcd.basics.files import LockedError, hold_lock

    try:
        with hold_lock(db_path.with_name(db_path.name + ".lock")):
            from hrcd.station.planner import ANSWER_SECONDS

            answer_by = None if wait_for_proof else ANSWER_SECONDS
            service = Service(p, db_path, elsewhere, answer_by)
            from hrcd.station.credentials import Credentials

            credentials = Credentials(db_path)
            credentials.keep_token_file(token)
            cert, key = (tls_cert, tls_key) if tls_cert is not None else (None, None)
            if tls and cert is None:
                cert, key = load_or_create_certificate(db_path, host)
            url = f"{'https' if https else 'http'}://{host}:{port}/"
            tls_args: dict[str, Any] = {}
            if cert is not None:
                tls_args = {"ssl_certfile": str(cert), "ssl_keyfile": str(key)}
            if cert is not None:
                console.print(
                    f"HTTPS certificate: {cert} (clients pin it: robot-sim --cafile {cert})",
                    highlight=False,
                )
            console.print(
                f"hrcd station — {p.name}: {url} (operator page; API docs {url}docs)\n"
                f"token: {token_path}   station file: {db_path} (pack {service.pack}, "
                f"{service.version} events so far)",
                highlight=False,
            )
            web = create_app(service, token, credentials)
            if endpoint is None:
                uvicorn.run(web, host=host, port=port, log_level="warning", **tls_args)
                return
            import asyncio

            from hrcd.station.opcua import certificate_files, serve_opcua

            console.print(
                f"OPC UA: {endpoint.url} (Basic256Sha256 Sign & Encrypt, certificate "
                f"{certificate_files(db_path)[0]}; user name and secret of a credential)",
                highlight=False,
            )

            async def both() -> None:
                server = uvicorn.Server(
                    uvicorn.Config(web, host=host, port=port, log_level="warning", **tls_args)
                )
                first_use = opcua_trust == "first-use"
                async with serve_opcua(service, token, endpoint, db_path, credentials, first_use):
                    await server.serve()

            asyncio.run(both())
    except LockedError as exc:
        raise UserError(f"{db_path}: served by another station (process {exc.owner})") from None


def _line_station(
    p: Product, station_no: int | None, line_plan: Path | None
) -> tuple[Product, dict[str, int]]:
    """One station of a line: its product and where the line's other tasks are done."""
    from hrcd.planning.line import line_plan_from_json, line_station
    from hrcd.planning.lines import no_line_words, solve_line
    from hrcd.planning.plan import ScheduleError
    from hrcd.runs.rundir import read_json

    if p.line is None:
        raise UserError(f"{p.source}: --station and --line-plan serve a station of a line")
    if station_no is None:
        refuse_line(p, "a live station (give --station K)")
    assert station_no is not None
    if line_plan is not None:
        try:
            plan = line_plan_from_json(p, read_json(line_plan))
        except ScheduleError as exc:
            raise UserError(f"--line-plan {line_plan}: {exc}") from None
    else:
        console.print(f"planning the line of {p.source} (give --line-plan to skip) ...")
        found = solve_line(p)
        if found is None:
            raise UserError(no_line_words(p))
        plan = found
    return line_station(p, plan, station_no)


@app.command(name="robot-sim")
def robot_sim(
    url: Annotated[str, typer.Argument(help="the station, e.g. http://127.0.0.1:8000")],
    token_file: Annotated[Path, typer.Option(help="the station's token file")],
    cafile: Annotated[
        Path | None,
        typer.Option(
            help="https://: trust this certificate (the station's own, pinned) or CA bundle "
            "(default: the system's CAs)"
        ),
    ] = None,
    opcua_cert: Annotated[
        Path | None,
        typer.Option(
            help="opc.tcp://: this client's certificate (DER, its key beside it as .pem), "
            "made there if missing, for the station's trust list"
        ),
    ] = None,
    reconnect: Annotated[
        float,
        typer.Option(
            min=0.0,
            max=86_400.0,
            help="seconds to keep reconnecting to a lost station (a restart), the pack "
            "going on from its state (0: a lost station ends it)",
        ),
    ] = 0.0,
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
    truth: Annotated[
        Path | None,
        typer.Option(
            help="the cell as it really is: durations and failure rates from this product "
            "file (same tasks and team), not the station's"
        ),
    ] = None,
) -> None:
    """Work a station's plan as the simulated robots (and operators) through its API.

    Every robot of the team (and the operators with --human-sim; with --agent, only the
    agents named) follows /api/next?agent=ID with the product's durations and failure
    model: one process for the whole team, or one per robot with --agent."""
    _needs_station_extra()
    from hrcd.station.link import SimError
    from hrcd.station.sim import run_sim
    from hrcd.station.token import read_token

    real = load_product(truth) if truth is not None else None
    try:
        r = run_sim(
            url,
            read_token(token_file),
            truth=real,
            human=human_sim,
            seconds_per_step=seconds_per_step,
            seed=seed,
            fail_scale=fail_scale,
            packs=packs,
            agents=tuple(agent or ()),
            cafile=cafile,
            opcua_cert=opcua_cert,
            reconnect=reconnect,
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


@app.command()
def calibrate(
    db: Annotated[Path, typer.Argument(help="a station file (SQLite) with recorded packs")],
    product: Annotated[Path, typer.Argument(help="the product file the station ran")],
    out: Annotated[Path, typer.Option(help="write the calibrated product file here")],
    prior_units: Annotated[
        float,
        typer.Option(
            min=0.0, max=1e6, help="the file's fail_prob counts as this many observed screws"
        ),
    ] = 20.0,
) -> None:
    """Durations and failure probabilities from the recorded packs.

    Each (task, agent)'s duration becomes the median of its realized ones (takeovers and
    tool changes left out), each robot task's per-screw failure probability the mean of a
    Beta posterior with the file's value as prior, shown with its 90 % interval; the new
    product file says what changed, and how J* and E[J]* move."""
    if importlib.util.find_spec("scipy") is None:
        raise UserError("hrcd calibrate needs the station extra: pip install -e '.[station]'")
    from hrcd.station.calibrate import calibrate as run_calibration
    from hrcd.station.ledger import Ledger

    if not db.exists():
        raise UserError(f"{db}: no such station file")
    p = load_product(product)
    result = run_calibration(Ledger(db, migrate=False), p, prior_units)
    _print_calibration(p, result)
    from hrcd.basics.files import write_atomic
    from hrcd.product.yaml12 import dump_yaml

    header = [f"# calibrated by hrcd calibrate from {db.name}: {result.packs} pack(s)"]
    header += [f"# {c}" for c in result.changes] or ["# nothing changed"]
    body = result.product.to_dict(minimal=True)
    parse_product(body, str(out))  # a file that would not read back is not written
    write_atomic(out, "\n".join(header) + "\n" + dump_yaml(body))
    console.print(f"wrote {out}: {len(result.changes)} field(s) changed", highlight=False)


def _print_calibration(p: Any, result: Any) -> None:
    from rich.table import Table

    from hrcd.basics.numbers import fmt_num
    from hrcd.planning.solve import solve as solve_product

    table = Table(title=f"What {result.packs} pack(s) measured — {p.name}")
    for col in ("task", "agent", "duration", "n", "fail_prob", "90 % interval", "screws"):
        table.add_column(col)
    for e in result.estimates:
        spec = p.spec_of(p.task(e.task), p.agent(e.agent))
        was = f" (was {spec.duration})" if spec and e.duration != spec.duration else ""
        table.add_row(
            e.task,
            e.agent,
            "—" if e.duration is None else f"{e.duration}{was}",
            str(e.durations),
            "—" if e.fail_prob is None else f"{e.fail_prob:.4f}",
            "—" if e.interval is None else f"{e.interval[0]:.4f}–{e.interval[1]:.4f}",
            f"{e.failures}/{e.screws}" if e.attempts else "—",
        )
    console.print(table)
    before, after = solve_product(p, 30), solve_product(result.product, 30)
    console.print(
        f"J*: {fmt_num(before.objective)} -> {fmt_num(after.objective)} (makespan "
        f"{before.makespan} -> {after.makespan} steps)",
        highlight=False,
    )
    from hrcd.basics.limits import TooLargeError
    from hrcd.uncertain.dp import ExpectedDP
    from hrcd.uncertain.process import Model

    try:
        old = ExpectedDP(Model(p), max_states=500_000).value()
        new = ExpectedDP(Model(result.product), max_states=500_000).value()
    except TooLargeError:
        console.print("E[J]*: the exact programme is too large here (hrcd solve --expected)")
        return
    console.print(f"E[J]*: {old:.2f} -> {new:.2f}", highlight=False)
