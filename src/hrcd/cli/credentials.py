"""The commands that keep a station file's credentials and its OPC UA trust list:
``credentials add|list|revoke|trust|untrust``."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from hrcd.cli.app import UserError, app, console, err_console

credentials_app = typer.Typer(
    help="Credentials of a station file: who may post which agent's events (HTTP).",
    no_args_is_help=True,
)
app.add_typer(credentials_app, name="credentials")
StationFile = Annotated[Path, typer.Option("--db", help="the station file (hrcd station --db)")]


def _credentials(db: Path) -> Any:
    from hrcd.station.credentials import Credentials
    from hrcd.station.ledger import Ledger

    if not db.is_file():
        raise UserError(f"--db {db}: no such station file (start the station once first)")
    Ledger(db).close()  # a file of an older format is migrated, one not a station refused
    return Credentials(db)


@credentials_app.command("add")
def credentials_add(
    name: Annotated[str, typer.Argument(help="the credential's name (who holds it)")],
    db: StationFile,
    agent: Annotated[
        str | None, typer.Option(help="may post this agent's events only (a controller)")
    ] = None,
    operator: Annotated[
        bool, typer.Option("--operator", help="the humans' events and the packs")
    ] = False,
    viewer: Annotated[bool, typer.Option("--viewer", help="read only")] = False,
    admin: Annotated[bool, typer.Option("--admin", help="everything")] = False,
    secret_file: Annotated[
        Path | None, typer.Option(help="write the secret here (0600) instead of printing it")
    ] = None,
) -> None:
    """Make a credential; its secret is shown once (only its hash is kept)."""
    from hrcd.station.credentials import CredentialError, Role
    from hrcd.station.ledger import Ledger

    given: tuple[tuple[Role, bool], ...] = (
        ("agent", agent is not None),
        ("operator", operator),
        ("viewer", viewer),
        ("admin", admin),
    )
    roles = [r for r, on in given if on]
    if len(roles) != 1:
        raise UserError("give one role: --agent ID, --operator, --viewer or --admin")
    if secret_file is not None and secret_file.exists():
        raise UserError(f"--secret-file {secret_file}: exists (a secret is never overwritten)")
    store = _credentials(db)
    if agent is not None:
        ledger = Ledger(db)
        stored = ledger.product()
        ledger.close()
        if stored is None or agent not in {a.id for a in stored.team}:
            team = ", ".join(a.id for a in stored.team) if stored else "none"
            raise UserError(f"--agent {agent}: not an agent of the station's team ({team})")
    try:
        secret = store.add(name, roles[0], agent)
    except CredentialError as exc:
        raise UserError(str(exc)) from None
    if secret_file is None:
        console.print(secret, highlight=False)
        err_console.print(f"credential '{name}' ({roles[0]}): the secret above is shown once")
        return
    fd = os.open(secret_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(secret + "\n")
    err_console.print(f"credential '{name}' ({roles[0]}): its secret is in {secret_file}")


@credentials_app.command("list")
def credentials_list(db: StationFile) -> None:
    """The credentials: name, role, agent, made, revoked (never a secret)."""
    from rich.table import Table

    table = Table(title=f"Credentials of {db}")
    for col in ("name", "role", "agent", "made", "revoked"):
        table.add_column(col)
    for name, role, agent, made, revoked in _credentials(db).listed():
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(made))
        gone = "—" if revoked is None else time.strftime("%Y-%m-%d %H:%M", time.localtime(revoked))
        table.add_row(name, role, agent or "—", when, gone)
    console.print(table)
    trusted = Table(title="Trusted OPC UA client certificates")
    trusted.add_column("SHA-256", overflow="fold")
    for col in ("subject", "added", "how"):
        trusted.add_column(col)
    for fingerprint, subject, added, how in _credentials(db).trusted():
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(added))
        trusted.add_row(fingerprint, subject, when, how)
    console.print(trusted)


@credentials_app.command("trust")
def credentials_trust(
    certificate: Annotated[Path, typer.Argument(help="a client's certificate (DER or PEM)")],
    db: StationFile,
) -> None:
    """Put an OPC UA client's certificate on the station's trust list."""
    from cryptography import x509
    from cryptography.hazmat.primitives.serialization import Encoding

    try:
        data = certificate.read_bytes()
    except OSError as exc:
        raise UserError(f"{certificate}: cannot read it ({exc.strerror})") from None
    try:
        cert = (
            x509.load_pem_x509_certificate(data)
            if data.lstrip().startswith(b"-----BEGIN")
            else x509.load_der_x509_certificate(data)
        )
    except ValueError:
        raise UserError(f"{certificate}: not a certificate (DER or PEM)") from None
    subject = cert.subject.rfc4514_string()
    fingerprint = _credentials(db).trust(cert.public_bytes(Encoding.DER), subject)
    typer.echo(f"trusted {subject} (SHA-256 {fingerprint})")


@credentials_app.command("untrust")
def credentials_untrust(
    fingerprint: Annotated[str, typer.Argument(help="its SHA-256 (hrcd credentials list)")],
    db: StationFile,
) -> None:
    """Take a client certificate off the trust list: its next session is refused."""
    from hrcd.station.credentials import CredentialError

    try:
        _credentials(db).untrust(fingerprint)
    except CredentialError as exc:
        raise UserError(str(exc)) from None
    console.print(f"untrusted {fingerprint}")


@credentials_app.command("revoke")
def credentials_revoke(
    name: Annotated[str, typer.Argument(help="the credential to revoke")], db: StationFile
) -> None:
    """Revoke a credential: its next request is refused (401)."""
    from hrcd.station.credentials import CredentialError

    try:
        _credentials(db).revoke(name)
    except CredentialError as exc:
        raise UserError(str(exc)) from None
    console.print(f"revoked '{name}'")
