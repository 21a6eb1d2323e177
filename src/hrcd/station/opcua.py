"""The station's OPC UA server (asyncua), beside its HTTP one: the same service, so the same
state machine, ledger and replanning, whichever interface brings an event.

The address space, in the namespace ``urn:hrcd:station`` (string node ids, the same on
every start of the station, so a PLC program's node ids stay valid):

``Objects/Station`` — the station's variables (:data:`STATION`) and ``NextPack(Serial,
Note)``; ``Objects/Station/Agents/<id>`` — one object per team member (the pair's are
``human`` and ``robot``) with its variables (:data:`AGENT`) and the methods ``Start(Task,
Time)``, ``Done(Task, Time)``, ``Fail(Task, Screw, Time)`` and ``Blocked(Task, Time)``.
``Time`` -1 means the station's clock; ``Screw`` -1 a task without screws; an empty
``Serial`` or ``Note`` means none. A method answers the pack's new ``Version``; an event
the state refuses is ``BadInvalidState`` (an argument out of range ``BadInvalidArgument``)
with the reason in the agent's (or the station's) ``LastError``, and nothing changes; that
object's next accepted call empties it.

An agent's ``JobState`` uses the job-order states of ISA-95 job control (OPC 10031-4) for
its current job — the task it is doing, else its next planned one: ``Running`` while it
works a task, ``AllowedToStart`` when its next task may start now, ``NotAllowedToStart``
while that task waits (for predecessors, a zone, another agent) or it has nothing planned
yet, ``Ended`` once the pack is finished. ``LastJobState`` is its last job's end: ``Ended``
(done) or ``Aborted`` (a failure, or blocked). Only these names are used, not the companion
specification's object types.

Security: one endpoint, Basic256Sha256 with Sign & Encrypt, with a certificate the station
makes on its first start and keeps beside its file (``DB.opcua.der``, key ``DB.opcua.pem``;
made again when it expires, after a year). Sessions authenticate with a user-name token:
a credential's name and secret (the station's token: any user name); anonymous sessions
are refused, and each method call is checked against the caller's role. A client's
certificate must be on the station's trust list (or is put there in first-use mode).
Every variable is read-only to clients.
"""

from __future__ import annotations

import asyncio
import contextvars
import json
import logging
import secrets
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from asyncua import Server, ua
from asyncua.common.node import Node
from asyncua.crypto.cert_gen import setup_self_signed_certificate
from asyncua.crypto.permission_rules import User, UserRole
from cryptography.x509.oid import ExtendedKeyUsageOID

from hrcd.station.credentials import LEGACY, Credential, Credentials, Forbidden
from hrcd.station.errors import Unavailable
from hrcd.station.machine import Conflict
from hrcd.station.opcua_space import (
    AGENT,
    APPLICATION_URI,
    MAX_TEXT,
    MAX_TIME,
    NAMESPACE,
    SERIAL,
    STATION,
    OpcuaEndpoint,
    certificate_files,
    node_id,
    parse_endpoint,
    snapshot,
)
from hrcd.station.service import Service

__all__ = [
    "AGENT",
    "NAMESPACE",
    "STATION",
    "OpcuaEndpoint",
    "certificate_files",
    "node_id",
    "parse_endpoint",
    "serve_opcua",
    "snapshot",
]

# ---------------------------------------------------------------------------- server
_S, _I = ua.VariantType.String, ua.VariantType.Int32

_CALLER: contextvars.ContextVar[str | None] = contextvars.ContextVar("hrcd_caller", default=None)
"""The credential of the session whose method call is being handled."""


def _know_the_caller() -> None:
    """asyncua hands a method's callback its arguments, not the session that called it;
    its session's ``call`` runs the callbacks in the same task, so wrapping it to set the
    session's user name in a context variable lets the station check the caller's role."""
    from asyncua.server.internal_session import InternalSession

    if getattr(InternalSession.call, "_hrcd", False):
        return
    original = InternalSession.call

    async def call(self: Any, params: Any) -> Any:
        user = getattr(self, "user", None)
        token = _CALLER.set(getattr(user, "name", None))
        try:
            return await original(self, params)
        finally:
            _CALLER.reset(token)

    call._hrcd = True  # type: ignore[attr-defined]
    InternalSession.call = call


class _Users:
    """The user-name token's password must be the station's token (any user name), or,
    with the station file's credentials, the secret of the credential the user name names
    (the token file's: any user name); each method call is then checked against that
    credential's role."""

    def __init__(self, token: str, credentials: Credentials | None = None) -> None:
        self.token, self.credentials = token, credentials

    def get_user(
        self,
        iserver: Any,
        username: str | None = None,
        password: str | None = None,
        certificate: Any = None,
    ) -> User | None:
        if not username or not isinstance(password, str):
            return None
        if self.credentials is not None:
            found = self.credentials.verify(password)
            if found is None or (found.name != LEGACY and found.name != username):
                return None
            return User(role=UserRole.User, name=found.name)
        if not secrets.compare_digest(password.encode(), self.token.encode()):
            return None
        return User(role=UserRole.User, name=LEGACY)


def _trust_list(credentials: Credentials, first_use: bool) -> Any:
    """The session's check of a client certificate against the station's trust list."""
    from asyncua.common.utils import ServiceError
    from cryptography.hazmat.primitives.serialization import Encoding

    async def check(certificate: Any, _: Any) -> None:
        der = certificate.public_bytes(Encoding.DER)
        if credentials.is_trusted(der):
            return
        if first_use:
            credentials.trust(der, certificate.subject.rfc4514_string(), "first use")
            return
        raise ServiceError(ua.StatusCodes.BadCertificateUntrusted)

    return check


class _Space:
    """The station's nodes and the values last written to them (a write only on change,
    so a subscription hears of each change once)."""

    def __init__(self, server: Server, ns: int) -> None:
        self.server, self.ns = server, ns
        self.nodes: dict[str, Node] = {}
        self.types: dict[str, ua.VariantType] = {}
        self.values: dict[str, Any] = {}

    async def variable(
        self, parent: Node, path: str, kind: ua.VariantType, doc: str, value: Any
    ) -> None:
        name = path.rsplit("/", 1)[-1]
        node = await parent.add_variable(
            node_id("Station/" + path, self.ns),
            ua.QualifiedName(name, self.ns),
            ua.Variant(value, kind),
        )
        await node.write_attribute(
            ua.AttributeIds.Description,
            ua.DataValue(ua.Variant(ua.LocalizedText(doc), ua.VariantType.LocalizedText)),
        )
        self.nodes[path], self.types[path], self.values[path] = node, kind, value

    async def write(self, values: dict[str, Any]) -> None:
        for path, value in values.items():
            if self.values.get(path) != value:
                await self.nodes[path].write_value(ua.Variant(value, self.types[path]))
                self.values[path] = value


class _RefusedError(Exception):
    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


class _Station:
    """The address space over one service, refreshed after every commit."""

    def __init__(
        self, server: Server, service: Service, ns: int, credentials: Credentials | None = None
    ) -> None:
        self.server, self.service, self.ns = server, service, ns
        self.credentials = credentials
        self.space = _Space(server, ns)
        self.loop = asyncio.get_running_loop()
        self.dirty = asyncio.Event()
        self.lock = asyncio.Lock()  # one refresh at a time, each from the latest commit
        self.refresher: asyncio.Task[None] | None = None

    async def build(self) -> None:
        ns, values = self.ns, snapshot(self.service)
        station = await self.server.nodes.objects.add_object(
            node_id("Station", ns), ua.QualifiedName("Station", ns)
        )
        for name, kind, doc in STATION:
            value = (
                json.dumps(self.service.product.to_dict())
                if name == "ProductFile"
                else values.get(name, "")
            )
            await self.space.variable(station, name, kind, doc, value)
        await self._method(station, "NextPack", [("Serial", _S), ("Note", _S)], self._next_pack)
        agents = await station.add_object(
            node_id("Station/Agents", ns), ua.QualifiedName("Agents", ns)
        )
        for a in self.service.product.team:
            obj = await agents.add_object(
                node_id(f"Station/Agents/{a.id}", ns), ua.QualifiedName(a.id, ns)
            )
            for name, kind, doc in AGENT:
                path = f"Agents/{a.id}/{name}"
                await self.space.variable(obj, path, kind, doc, values.get(path, ""))
            for event, args in (
                ("Start", [("Task", _S), ("Time", _I)]),
                ("Done", [("Task", _S), ("Time", _I)]),
                ("Fail", [("Task", _S), ("Screw", _I), ("Time", _I)]),
                ("Blocked", [("Task", _S), ("Time", _I)]),
            ):
                await self._method(
                    obj, event, args, self._event_handler(a.id, event.lower()), f"Agents/{a.id}/"
                )
        self.service.listen(self._changed)
        self.refresher = asyncio.create_task(self._refresh_forever())

    def _changed(self) -> None:
        """A commit (from any thread): the refresher wakes in the loop."""
        self.loop.call_soon_threadsafe(self.dirty.set)

    async def _method(
        self,
        parent: Node,
        name: str,
        args: list[tuple[str, ua.VariantType]],
        handler: Callable[..., Any],
        prefix: str = "",
    ) -> None:
        def argument(arg: str, kind: ua.VariantType) -> ua.Argument:
            a = ua.Argument()
            a.Name, a.DataType, a.ValueRank = arg, ua.NodeId(kind.value), -1
            return a

        async def call(parent_id: ua.NodeId, *given: ua.Variant) -> Any:
            try:
                if len(given) != len(args):
                    raise _RefusedError(
                        ua.StatusCodes.BadArgumentsMissing,
                        f"{name}: {len(args)} argument(s) expected",
                    )
                for (arg, kind), v in zip(args, given, strict=True):
                    if v.VariantType != kind:
                        raise _RefusedError(
                            ua.StatusCodes.BadTypeMismatch, f"{name}: {arg} must be {kind.name}"
                        )
                version = await handler(*(v.Value for v in given))
            except _RefusedError as exc:
                await self.space.write({prefix + "LastError": str(exc)})
                return ua.StatusCode(exc.code)  # asyncua answers a raised one as unexpected
            # only this object's: another client's refusal elsewhere still says why
            await self.space.write({prefix + "LastError": ""})
            return [ua.Variant(version, _I)]

        await parent.add_method(
            node_id(f"Station/{prefix}{name}", self.ns),
            ua.QualifiedName(name, self.ns),
            call,
            [argument(a, k) for a, k in args],
            [argument("Version", _I)],
        )

    def _event_handler(self, agent: str, event: str) -> Callable[..., Any]:
        async def handle(task: str, *rest: int) -> int:
            screw = rest[0] if event == "fail" else -1
            at = rest[-1]
            if not task or len(task) > MAX_TEXT:
                raise _RefusedError(
                    ua.StatusCodes.BadInvalidArgument, f"Task: 1 to {MAX_TEXT} characters"
                )
            if not -1 <= at <= MAX_TIME:
                raise _RefusedError(
                    ua.StatusCodes.BadInvalidArgument, f"Time: -1 (now) or 0 to {MAX_TIME}"
                )
            if not -1 <= screw <= 1000:
                raise _RefusedError(
                    ua.StatusCodes.BadInvalidArgument, "Screw: -1 (none) or 0 to 1000"
                )
            body: dict[str, Any] = {"agent": agent, "task": task, "event": event}
            body |= {"time": None if at < 0 else at, "screw": None if screw < 0 else screw}
            sender = self._caller()
            return await self._write(lambda: self.service.post(body, sender))

        return handle

    async def _next_pack(self, serial: str, note: str) -> int:
        if serial and not SERIAL.match(serial):
            raise _RefusedError(
                ua.StatusCodes.BadInvalidArgument,
                "Serial: 1 to 100 characters, no control characters",
            )
        if len(note) > 1000:
            raise _RefusedError(ua.StatusCodes.BadInvalidArgument, "Note: at most 1000 characters")
        sender = self._caller()
        return await self._write(
            lambda: self.service.next_pack(serial or None, note or None, sender)
        )

    def _caller(self) -> Credential | None:
        """The calling session's credential (None: the station's own token)."""
        name = _CALLER.get()
        if self.credentials is None or name is None or name == LEGACY:
            return None
        found = self.credentials.by_name(name)
        if found is None:  # revoked while its session was open
            raise _RefusedError(ua.StatusCodes.BadUserAccessDenied, f"'{name}' is revoked")
        return found

    async def _write(self, change: Callable[[], dict[str, Any]]) -> int:
        """Run a change in a worker thread (a replan may take seconds: the server keeps
        serving), and refresh the address space before the answer, so a client reading
        right after its call sees what it did."""
        try:
            state = await self.loop.run_in_executor(None, change)
        except Conflict as exc:
            raise _RefusedError(ua.StatusCodes.BadInvalidState, str(exc)) from None
        except Unavailable as exc:
            raise _RefusedError(ua.StatusCodes.BadResourceUnavailable, str(exc)) from None
        except Forbidden as exc:
            raise _RefusedError(ua.StatusCodes.BadUserAccessDenied, str(exc)) from None
        await self._refresh()
        return int(state["version"])

    async def _refresh(self) -> None:
        async with self.lock:
            self.dirty.clear()
            await self.space.write(snapshot(self.service))

    async def _refresh_forever(self) -> None:
        while True:
            await self.dirty.wait()
            await self._refresh()


@asynccontextmanager
async def serve_opcua(
    service: Service,
    token: str,
    endpoint: OpcuaEndpoint,
    db: Path,
    credentials: Credentials | None = None,
    first_use: bool = False,
) -> AsyncIterator[None]:
    """Serve ``service`` over OPC UA at ``endpoint`` while the block runs (in the running
    loop; the certificate made beside ``db`` on the first start). With ``credentials``, a
    client's certificate must be on their trust list (``first_use``: an unknown one is put
    on it, and the session goes on)."""
    logging.getLogger("asyncua").setLevel(logging.ERROR)
    cert, key = certificate_files(db)
    await setup_self_signed_certificate(
        key,
        cert,
        APPLICATION_URI,
        endpoint.host,
        [ExtendedKeyUsageOID.SERVER_AUTH],
        {"commonName": f"hrcd station {service.product.name}"[:64]},
    )
    key.chmod(0o600)
    server = Server(user_manager=_Users(token, credentials))
    await server.init()
    server.set_endpoint(endpoint.url)
    server.set_server_name(f"hrcd station — {service.product.name}")
    await server.set_application_uri(APPLICATION_URI)
    server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt])
    server.set_identity_tokens([ua.UserNameIdentityToken])
    if credentials is not None:
        server.set_certificate_validator(_trust_list(credentials, first_use))
        _know_the_caller()
    await server.load_certificate(str(cert))
    await server.load_private_key(str(key))
    ns = await server.register_namespace(NAMESPACE)
    station = _Station(server, service, ns, credentials)
    await station.build()
    async with server:
        try:
            yield
        finally:
            if station.refresher is not None:
                station.refresher.cancel()
