"""Who may do what at the station: named credentials with roles, kept in the station file
as salted scrypt hashes (never the secret itself).

- ``admin``: everything (the station's token file is the admin credential ``token-file``);
- ``operator``: the humans' events, the next pack and its serial and note, and reading;
- ``agent`` (with an agent id): that agent's events only, and reading;
- ``viewer``: reading only.

A credential's secret is ``NAME~RANDOM`` (a bearer token: letters, digits, ``_.-~``); a
token without ``~`` is the token file's. Checking one takes an scrypt (tens of
milliseconds, on purpose), so a token once verified is remembered by its SHA-256 for as
long as its credential is unchanged; a revoked credential fails at its next request.
Failed checks from one client on the network are slowed (:class:`Backoff`): after
:data:`FREE_FAILURES` of them, each further one locks that client out for twice as long
as the last (up to :data:`MAX_LOCKOUT_S`), except for tokens already verified; a client on
the station's own machine (loopback) is not slowed.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from hrcd.product.schema import ID_PATTERN
from hrcd.station.errors import StationError

__all__ = [
    "FREE_FAILURES",
    "LEGACY",
    "MAX_LOCKOUT_S",
    "Backoff",
    "Credential",
    "CredentialError",
    "Credentials",
    "Forbidden",
    "Role",
]

Role = Literal["admin", "operator", "agent", "viewer"]
LEGACY = "token-file"
"""The name of the admin credential that the station's token file holds."""
SEPARATOR = "~"
FREE_FAILURES = 5
MAX_LOCKOUT_S = 300.0
_SCRYPT = {"n": 2**14, "r": 8, "p": 1, "dklen": 32}

_SCHEMA = """
CREATE TABLE IF NOT EXISTS credentials (
    name TEXT PRIMARY KEY, role TEXT NOT NULL, agent TEXT, salt BLOB NOT NULL,
    hash BLOB NOT NULL, created REAL NOT NULL, revoked REAL
);
CREATE TABLE IF NOT EXISTS trusted (
    fingerprint TEXT PRIMARY KEY, subject TEXT NOT NULL, der BLOB NOT NULL, added REAL NOT NULL,
    how TEXT NOT NULL
)
"""


class CredentialError(StationError):
    """A credential cannot be made or revoked as asked (one line)."""


class Forbidden(ValueError):  # noqa: N818 (the HTTP status's name)
    """The credential may not do what it asked (HTTP 403); nothing changed."""


@dataclass(frozen=True)
class Credential:
    name: str
    role: Role
    agent: str | None = None

    def refuses_event(self, agent: str, kind: str) -> str | None:
        """Why this credential may not post an event of ``agent`` (a ``kind``), or None."""
        if self.role == "admin" or (self.role == "operator" and kind == "human"):
            return None
        if self.role == "agent" and agent == self.agent:
            return None
        if self.role == "viewer":
            return f"credential '{self.name}' is read only (viewer)"
        if self.role == "operator":
            return f"credential '{self.name}' (operator) posts the humans' events, not {agent}'s"
        return f"credential '{self.name}' posts the events of {self.agent} only, not {agent}'s"

    def refuses_packs(self) -> str | None:
        if self.role in ("admin", "operator"):
            return None
        return f"credential '{self.name}' ({self.role}) may not start or label packs"


def _hash(secret: str, salt: bytes) -> bytes:
    return hashlib.scrypt(secret.encode(), salt=salt, **_SCRYPT)


class Credentials:
    """The credentials of one station file, on a connection of their own (the station's
    ledger writes events on its own; ``hrcd credentials`` may add one while it runs)."""

    def __init__(self, path: Path) -> None:
        try:
            self.db = sqlite3.connect(
                path, check_same_thread=False, isolation_level=None, timeout=10
            )
            for statement in _SCHEMA.split(";"):
                self.db.execute(statement)
        except sqlite3.DatabaseError as exc:
            raise CredentialError(f"{path}: not a station file ({exc})") from None
        self._lock = threading.RLock()
        self._verified: dict[bytes, tuple[bytes, Credential]] = {}

    def close(self) -> None:
        self.db.close()

    @staticmethod
    def create_table(db: sqlite3.Connection) -> None:
        for statement in _SCHEMA.split(";"):
            db.execute(statement)

    # ------------------------------------------------ OPC UA client certificates
    def trust(self, der: bytes, subject: str, how: str = "added") -> str:
        """Put a client certificate (DER) on the OPC UA trust list; its SHA-256 fingerprint."""
        fingerprint = hashlib.sha256(der).hexdigest()
        with self._lock:
            self.db.execute(
                "INSERT OR REPLACE INTO trusted (fingerprint, subject, der, added, how) "
                "VALUES (?, ?, ?, ?, ?)",
                (fingerprint, subject, der, time.time(), how),
            )
        return fingerprint

    def untrust(self, fingerprint: str) -> None:
        with self._lock:
            gone = self.db.execute(
                "DELETE FROM trusted WHERE fingerprint = ?", (fingerprint.lower(),)
            ).rowcount
        if not gone:
            raise CredentialError(f"no trusted certificate {fingerprint[:64]}")

    def is_trusted(self, der: bytes) -> bool:
        with self._lock:
            row = self.db.execute(
                "SELECT 1 FROM trusted WHERE fingerprint = ?", (hashlib.sha256(der).hexdigest(),)
            ).fetchone()
        return row is not None

    def trusted(self) -> list[tuple[str, str, float, str]]:
        """(fingerprint, subject, added, how) of every trusted client certificate."""
        with self._lock:
            rows = self.db.execute(
                "SELECT fingerprint, subject, added, how FROM trusted ORDER BY added"
            ).fetchall()
        return [(str(r[0]), str(r[1]), float(r[2]), str(r[3])) for r in rows]

    def add(self, name: str, role: Role, agent: str | None = None) -> str:
        """A new credential; returns its secret (shown once: only its hash is kept)."""
        if name == LEGACY or not re.fullmatch(ID_PATTERN, name):
            raise CredentialError(
                f"credential name '{name[:40]}': letters, digits, '_', '.', '-' (not '{LEGACY}')"
            )
        if (role == "agent") != (agent is not None):
            raise CredentialError("an agent credential names its agent; other roles none")
        if self._row(name) is not None:
            raise CredentialError(f"credential '{name}' exists (revoke it first)")
        secret = f"{name}{SEPARATOR}{secrets.token_urlsafe(24)}"
        self._store(name, role, agent, secret)
        return secret

    def _store(self, name: str, role: Role, agent: str | None, secret: str) -> None:
        salt = secrets.token_bytes(16)
        with self._lock:
            self.db.execute("BEGIN IMMEDIATE")
            try:
                self.db.execute("DELETE FROM credentials WHERE name = ?", (name,))
                self.db.execute(
                    "INSERT INTO credentials (name, role, agent, salt, hash, created) "
                    "VALUES (?, ?, ?, ?, ?, ?)",
                    (name, role, agent, salt, _hash(secret, salt), time.time()),
                )
                self.db.execute("COMMIT")
            except BaseException:
                self.db.execute("ROLLBACK")
                raise

    def keep_token_file(self, token: str) -> None:
        """The token file's token as the admin credential ``token-file`` (stored once, and
        again if the file was replaced)."""
        if self.verify(token) is None:
            self._store(LEGACY, "admin", None, token)

    def revoke(self, name: str) -> None:
        row = self._row(name)
        if row is None or row[4] is not None:
            raise CredentialError(f"no credential '{name[:40]}' to revoke")
        with self._lock:
            self.db.execute(
                "UPDATE credentials SET revoked = ? WHERE name = ?", (time.time(), name)
            )

    def listed(self) -> list[tuple[str, str, str | None, float, float | None]]:
        """(name, role, agent, created, revoked) of every credential, by name."""
        with self._lock:
            rows = self.db.execute(
                "SELECT name, role, agent, created, revoked FROM credentials ORDER BY name"
            ).fetchall()
        return [(str(r[0]), str(r[1]), r[2], float(r[3]), r[4]) for r in rows]

    def _row(self, name: str) -> tuple[str, str | None, bytes, bytes, float | None] | None:
        with self._lock:
            row = self.db.execute(
                "SELECT role, agent, salt, hash, revoked FROM credentials WHERE name = ?", (name,)
            ).fetchone()
        return None if row is None else (str(row[0]), row[1], bytes(row[2]), bytes(row[3]), row[4])

    def verify(self, token: str, cached_only: bool = False) -> Credential | None:
        """The credential ``token`` is the secret of (None: none, or a revoked one). With
        ``cached_only``, only a token verified before is accepted (no scrypt)."""
        name = token.split(SEPARATOR, 1)[0] if SEPARATOR in token else LEGACY
        row = self._row(name)
        if row is None or row[4] is not None:
            return None
        role, agent, salt, stored, _ = row
        key = hashlib.sha256(token.encode()).digest()
        seen = self._verified.get(key)
        if seen is not None and seen[0] == stored:
            return seen[1]
        if cached_only or not hmac.compare_digest(_hash(token, salt), stored):
            return None
        credential = Credential(name, role, agent)  # type: ignore[arg-type]
        self._verified[key] = (stored, credential)
        return credential

    def by_name(self, name: str) -> Credential | None:
        """The credential of that name, unless revoked (an OPC UA session's, checked at
        each call)."""
        row = self._row(name)
        if row is None or row[4] is not None:
            return None
        return Credential(name, row[0], row[1])  # type: ignore[arg-type]

    def known(self, token: str) -> bool:
        """Whether ``token`` was verified before (its credential unchanged)."""
        return self.verify(token, cached_only=True) is not None


FORGET_AFTER_S = 900.0
"""A client's failures are forgotten this long after its last one."""


class Backoff:
    """Failed authentications per client: after :data:`FREE_FAILURES`, a lockout that
    doubles with each further failure (1 s, 2 s, 4 s ... at most :data:`MAX_LOCKOUT_S`),
    forgotten :data:`FORGET_AFTER_S` after the last one (a success does not reset it: a
    client that shares an address with an authenticated one is still slowed)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._failures: dict[str, tuple[int, float, float]] = {}

    def locked_for(self, client: str) -> float:
        """Seconds ``client`` is still locked out (0: not)."""
        with self._lock:
            _, until, _ = self._failures.get(client, (0, 0.0, 0.0))
        return max(0.0, until - time.monotonic())

    def failed(self, client: str) -> None:
        now = time.monotonic()
        with self._lock:
            count, _, last = self._failures.get(client, (0, 0.0, now))
            count = 1 if now - last > FORGET_AFTER_S else count + 1
            wait = 0.0 if count < FREE_FAILURES else 2.0 ** (count - FREE_FAILURES)
            self._failures[client] = (count, now + min(MAX_LOCKOUT_S, wait), now)
