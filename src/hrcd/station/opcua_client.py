"""A client of the station's OPC UA server, as a controller would be one: a secure channel
(Basic256Sha256, Sign & Encrypt) with a certificate of its own, a user-name token of a
credential's name and secret. ``robot-sim opc.tcp://...`` drives the station with it.

The client's certificate is made for the connection and thrown away, or kept in a file
given (for the station's trust list); the session authenticates by its credential. The
station's certificate is taken from its endpoint (a plant's client would pin the station's
``DB.opcua.der`` instead).
"""

from __future__ import annotations

import asyncio
import json
import logging
import tempfile
from pathlib import Path
from typing import Any

from asyncua import ua
from asyncua.crypto.cert_gen import setup_self_signed_certificate
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256
from asyncua.sync import Client, ThreadLoop
from cryptography.x509.oid import ExtendedKeyUsageOID

from hrcd.station.link import LostError, SimError, refused
from hrcd.station.opcua_space import NAMESPACE, node_id, parse_endpoint

__all__ = ["OpcuaLink", "open_client"]

CLIENT_URI = "urn:hrcd:client"
REFUSALS = {
    ua.StatusCodes.BadInvalidState,
    ua.StatusCodes.BadInvalidArgument,
    ua.StatusCodes.BadTypeMismatch,
    ua.StatusCodes.BadArgumentsMissing,
    ua.StatusCodes.BadUserAccessDenied,
}
"""The status codes of an event the station refused (the rest: the session is lost)."""


def open_client(
    url: str,
    token: str,
    user: str | None = None,
    timeout: float = 10,
    certificate: Path | None = None,
    auto_reconnect: bool = False,
) -> Client:
    """A connected sync client of the station at ``url`` (:class:`SimError` if it cannot
    connect or is refused). ``certificate``: the client's own certificate (DER; its key
    beside it, ``.pem``), made there if it does not exist and kept, so that the station
    can trust it; without one, a certificate made for the connection. ``user``: the
    session's user name, by default the credential's name in the token (``NAME~...``), or
    ``hrcd`` for the station's own token. ``auto_reconnect``: asyncua's supervisor connects
    again after the station is lost (a restart) and makes the client's subscriptions anew
    in the new session."""
    if user is None:
        user = token.split("~", 1)[0] if "~" in token else "hrcd"
    endpoint = parse_endpoint(url)
    logging.getLogger("asyncua").setLevel(logging.ERROR)  # its notes on our own certificates
    # The client's event loop runs in a daemon thread of our own, stopped by close(): a
    # client left behind by a station killed mid-handshake cannot keep the process alive,
    # and no call waits longer than its request timeout and a margin.
    loop = ThreadLoop(timeout + 5)
    loop.daemon = True
    loop.start()
    client = Client(url, timeout=timeout, tloop=loop)
    client.close_tloop = True  # disconnect() stops it
    client.application_uri = CLIENT_URI
    client.set_user(user)
    client.set_password(token)
    try:
        with tempfile.TemporaryDirectory(prefix="hrcd-opcua-") as tmp:
            cert, key = Path(tmp) / "client.der", Path(tmp) / "client.pem"
            if certificate is not None:
                cert, key = certificate, certificate.with_suffix(".pem")
            asyncio.run(
                setup_self_signed_certificate(
                    key,
                    cert,
                    CLIENT_URI,
                    endpoint.host,
                    [ExtendedKeyUsageOID.CLIENT_AUTH],
                    {"commonName": "hrcd client"},
                )
            )
            client.set_security(
                SecurityPolicyBasic256Sha256,
                str(cert),
                str(key),
                mode=ua.MessageSecurityMode.SignAndEncrypt,
            )
        # a station restarts in seconds: try again every second or two, not back off to 30 s
        connecting = client.aio_obj.connect(auto_reconnect=auto_reconnect, reconnect_max_delay=2.0)
        client.tloop.post(connecting)
    except BaseException as exc:
        loop.stop()
        if isinstance(exc, ua.UaError):
            why = f"the station refused the session ({type(exc).__name__})"
            raise SimError(f"{url}: {why}") from None
        if isinstance(exc, (OSError, TimeoutError)):
            why = f"cannot reach the station ({exc or type(exc).__name__})"
            raise SimError(f"{url}: {why}") from None
        raise
    return client


class OpcuaLink:
    """The simulator's link to a station over OPC UA (the HTTP link's answers, read from
    the station's variables and methods)."""

    def __init__(self, url: str, token: str, certificate: Path | None = None) -> None:
        self.url = url
        self.client = open_client(url, token, certificate=certificate)
        try:
            self.ns = self.client.get_namespace_index(NAMESPACE)
        except BaseException:
            self.close()
            raise

    def node(self, path: str) -> Any:
        return self.client.get_node(node_id("Station/" + path, self.ns))

    def product(self) -> dict[str, Any]:
        return dict(json.loads(self.node("ProductFile").read_value()))

    def state(self) -> dict[str, Any]:
        return dict(json.loads(self.node("State").read_value()))

    def next(self, agent: str) -> dict[str, Any]:
        action, task = self.client.read_values(
            [self.node(f"Agents/{agent}/NextAction"), self.node(f"Agents/{agent}/NextTask")]
        )
        return {"action": action, "task": task or None}

    def event(self, body: dict[str, Any]) -> dict[str, Any]:
        agent, task, event = body["agent"], body["task"], body["event"]
        at = ua.Variant(-1 if body.get("time") is None else int(body["time"]), ua.VariantType.Int32)
        args: list[Any] = [task]
        if event == "fail":
            screw = body.get("screw")
            args.append(ua.Variant(-1 if screw is None else int(screw), ua.VariantType.Int32))
        method = {"start": "Start", "done": "Done", "fail": "Fail", "blocked": "Blocked"}[event]
        try:
            self.node(f"Agents/{agent}").call_method(
                node_id(f"Station/Agents/{agent}/{method}", self.ns), *args, at
            )
        except ua.UaStatusCodeError as exc:
            if exc.code not in REFUSALS:  # the session or the server is gone
                raise LostError(f"{method}({task}): {type(exc).__name__}") from None
            why = self.node(f"Agents/{agent}/LastError").read_value()
            raise refused(f"{method}({task}): {type(exc).__name__}: {why}") from None
        return self.state()

    def new_pack(self) -> None:
        try:
            station = self.client.get_node(node_id("Station", self.ns))
            station.call_method(node_id("Station/NextPack", self.ns), "", "")
        except ua.UaStatusCodeError as exc:
            why = self.node("LastError").read_value()
            raise SimError(f"NextPack: {type(exc).__name__}: {why}") from None

    def close(self) -> None:
        self.client.disconnect()  # its loop is stopped even when the station is gone
