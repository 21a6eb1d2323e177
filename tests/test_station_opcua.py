"""hrcd station --opcua: the OPC UA server beside the HTTP one, tested with asyncua's own
client against a real server on 127.0.0.1 (a station process of its own)."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from asyncua import Client, ua

from helpers.stations import ROOT, Station, robot_sim, served
from hrcd.station.ledger import Ledger
from hrcd.station.link import SimError
from hrcd.station.opcua_client import open_client
from hrcd.station.opcua_space import AGENT, NAMESPACE, STATION, node_id
from hrcd.station.sim import run_sim

TEAM = ROOT / "examples" / "ms372p5s_team.yaml"
AGENTS = ("human", "robot")  # the pair's, in its order

pytestmark = pytest.mark.xdist_group("station")


@pytest.fixture
def station(tmp_path: Path) -> Iterator[Station]:
    yield from served(tmp_path, opcua=True)


@pytest.fixture(scope="module")
def untouched(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Station]:
    """A station whose pack no test starts (refused calls, sessions, labels only)."""
    yield from served(tmp_path_factory.mktemp("opcua"), opcua=True)


class Seen:
    """A subscription's data changes, by node path (in the order they came)."""

    def __init__(self) -> None:
        self.values: dict[str, list[Any]] = {}
        self.lock = threading.Lock()

    def datachange_notification(self, node: Any, value: Any, data: Any) -> None:
        path = str(node.nodeid.Identifier).removeprefix("Station/")
        with self.lock:
            self.values.setdefault(path, []).append(value)


def subscribe(client: Any, ns: int, paths: list[str]) -> Seen:
    seen = Seen()
    sub = client.create_subscription(5, seen)
    nodes = [client.get_node(node_id("Station/" + p, ns)) for p in paths]
    sub.subscribe_data_change(nodes, queuesize=10_000)
    return seen


def address_space(client: Any, ns: int) -> dict[str, Any]:
    """Every node under Station with its value (methods and objects: their browse name)."""
    out: dict[str, Any] = {}

    def walk(node: Any) -> None:
        for child in node.get_children():
            if child.nodeid.NamespaceIndex != ns:
                continue  # a method's InputArguments property
            key = str(child.nodeid.Identifier)
            if child.read_node_class() == ua.NodeClass.Variable:
                out[key] = child.read_value()
            else:
                out[key] = child.read_browse_name().Name
                walk(child)

    walk(client.get_node(node_id("Station", ns)))
    return out


def wait_for(check: Any, seconds: float = 5.0) -> None:
    deadline = time.monotonic() + seconds
    while not check():
        assert time.monotonic() < deadline, "not seen in time"
        time.sleep(0.01)


def test_a_whole_pack_over_opcua_with_failures_seen_by_subscriptions(station: Station) -> None:
    """robot-sim drives the pair's pack over OPC UA (robot failures, the operator's
    takeovers); a subscriber is told of every version and of each job the agents were
    given; HTTP shows the same state; the ledger holds every event."""
    client = station.ua()
    ns = client.get_namespace_index(NAMESPACE)
    paths = ["Version", "Finished"]
    paths += [
        f"Agents/{a}/{v}"
        for a in ("human", "robot")
        for v in ("NextTask", "JobState", "LastJobState")
    ]
    seen = subscribe(client, ns, paths)
    r = run_sim(station.opcua_url or "", station.token, human=True, fail_scale=6.0, seed=3)
    assert r.failures >= 1
    wait_for(lambda: True in seen.values.get("Finished", []))
    http = station.state()
    assert http["finished"] and http["version"] == r.events
    assert json.loads(client.get_node(node_id("Station/State", ns)).read_value()) == http
    # every version, in order, one notification each (the initial value first)
    assert seen.values["Version"] == list(range(r.events + 1))
    records = list(Ledger(station.db, migrate=False).records(1))
    assert len(records) == r.events
    assert sum(rec.event.event == "fail" for rec in records) == r.failures
    for who in ("human", "robot"):
        started = {
            rec.event.task for rec in records if rec.event.who == who and rec.event.event == "start"
        }
        told = set(seen.values[f"Agents/{who}/NextTask"])
        assert started <= told, (who, started - told)
        states = seen.values[f"Agents/{who}/JobState"]
        assert "Running" in states and states[-1] == "Ended"
    assert "Aborted" in seen.values["Agents/robot/LastJobState"]  # its failures
    assert seen.values["Agents/human/LastJobState"][-1] == "Ended"


def test_sessions_need_the_token_and_an_encrypted_channel(untouched: Station) -> None:
    station = untouched
    url = station.opcua_url or ""
    with pytest.raises(SimError, match="refused the session"):
        open_client(url, "not-the-token")

    async def plain() -> None:
        client = Client(url, timeout=5)  # anonymous, no security: no such endpoint
        await client.connect()

    with pytest.raises((ua.UaError, OSError, TimeoutError)):
        asyncio.run(plain())
    # anonymous over the secure channel: the session's token type is not offered
    client = open_client(url, station.token)
    try:
        tokens = {
            p.TokenType
            for e in client.connect_and_get_server_endpoints()
            for p in e.UserIdentityTokens
        }
        assert tokens == {ua.UserTokenType.UserName}
        policies = {
            e.SecurityPolicyUri.rsplit("#", 1)[-1]
            for e in client.connect_and_get_server_endpoints()
        }
        assert policies == {"Basic256Sha256"}
    finally:
        client.disconnect()
    # nothing a client can write
    client = station.ua()
    ns = client.get_namespace_index(NAMESPACE)
    with pytest.raises(ua.UaError):
        client.get_node(node_id("Station/Version", ns)).write_value(
            ua.Variant(7, ua.VariantType.Int32)
        )
    assert station.state()["version"] == 0


def _follow_one(station: Station, client: Any, ns: int, via_opcua: bool) -> bool:
    """One event of the plan (a start, else the end of the earliest job), by OPC UA or
    HTTP; False once the pack is finished."""
    state = station.state()
    if state["finished"]:
        return False
    for who in AGENTS:
        nxt = station.http.get("/api/next", params={"agent": who}).json()
        if nxt["action"] == "start":
            body = {"agent": who, "task": nxt["task"], "event": "start", "time": state["time"]}
            break
    else:
        job = min(state["active"], key=lambda a: a["left"])
        body = {"agent": job["role"], "task": job["task"], "event": "done"}
        body["time"] = state["time"] + job["left"]
    if via_opcua:
        method = body["event"].capitalize()
        agent = client.get_node(node_id(f"Station/Agents/{body['agent']}", ns))
        at = ua.Variant(body["time"], ua.VariantType.Int32)
        agent.call_method(node_id(f"Station/Agents/{body['agent']}/{method}", ns), body["task"], at)
    else:
        assert station.post(**body).status_code == 200
    return True


def test_http_and_opcua_interleaved_then_kill_9_and_restart(station: Station) -> None:
    """Events alternate between the two interfaces and each is seen by both; after
    kill -9 the restarted station serves the same address space with the same values."""
    client = station.ua()
    ns = client.get_namespace_index(NAMESPACE)
    state_node = client.get_node(node_id("Station/State", ns))
    for i in range(8):
        assert _follow_one(station, client, ns, via_opcua=i % 2 == 0)
        http = station.state()
        wait_for(lambda http=http: json.loads(state_node.read_value()) == http)
        assert client.get_node(node_id("Station/Version", ns)).read_value() == i + 1
    before = address_space(client, ns)
    names = {path.rsplit("/", 1)[-1] for path in before}
    assert {n for n, _, _ in STATION} <= names and {n for n, _, _ in AGENT} <= names
    assert {"Start", "Done", "Fail", "Blocked", "NextPack"} <= names
    certificate = (station.db.parent / "s.db.opcua.der").read_bytes()
    station.kill()
    station.start()
    client = station.ua()
    assert client.get_namespace_index(NAMESPACE) == ns
    assert address_space(client, ns) == before
    assert (station.db.parent / "s.db.opcua.der").read_bytes() == certificate
    # a refusal's reason stays in its object until that object's next accepted call
    station_why = client.get_node(node_id("Station/LastError", ns))
    with pytest.raises(ua.UaStatusCodeError):  # the pack is not finished
        client.get_node(node_id("Station", ns)).call_method(node_id("Station/NextPack", ns), "", "")
    whys = [client.get_node(node_id(f"Station/Agents/{a}/LastError", ns)) for a in AGENTS]
    for agent in AGENTS:
        with pytest.raises(ua.UaStatusCodeError):
            client.get_node(node_id(f"Station/Agents/{agent}", ns)).call_method(
                node_id(f"Station/Agents/{agent}/Done", ns),
                "no_such_task",
                ua.Variant(-1, ua.VariantType.Int32),
            )
    assert all(why.read_value() for why in whys)
    assert _follow_one(station, client, ns, via_opcua=True)  # one agent's call, accepted
    assert sorted(bool(why.read_value()) for why in whys) == [False, True]
    assert "not finished" in station_why.read_value()
    while _follow_one(station, client, ns, via_opcua=True):
        pass
    assert json.loads(client.get_node(node_id("Station/State", ns)).read_value())["finished"]


def test_refused_calls_say_why_and_change_nothing(untouched: Station) -> None:
    station = untouched
    client = station.ua()
    ns = client.get_namespace_index(NAMESPACE)
    robot = client.get_node(node_id("Station/Agents/robot", ns))
    why = client.get_node(node_id("Station/Agents/robot/LastError", ns))
    before = station.state()
    calls: list[tuple[str, list[Any], str]] = [
        ("Done", ["remove_upper_cover", ua.Variant(0, ua.VariantType.Int32)], "BadInvalidState"),
        ("Start", ["no_such_task", ua.Variant(0, ua.VariantType.Int32)], "BadInvalidState"),
        ("Start", ["x" * 201, ua.Variant(0, ua.VariantType.Int32)], "BadInvalidArgument"),
        (
            "Start",
            ["remove_upper_cover", ua.Variant(-5, ua.VariantType.Int32)],
            "BadInvalidArgument",
        ),
        ("Start", ["remove_upper_cover", 1.5], "BadTypeMismatch"),
        (
            "Fail",
            ["remove_upper_cover", ua.Variant(0, ua.VariantType.Int32)],
            "BadArgumentsMissing",
        ),
    ]
    for method, args, code in calls:
        with pytest.raises(ua.UaStatusCodeError) as err:
            robot.call_method(node_id(f"Station/Agents/robot/{method}", ns), *args)
        assert type(err.value).__name__ == code, (method, args, err.value)
        message = why.read_value()
        assert message and "\n" not in message
    assert station.state() == before
    with pytest.raises(ua.UaStatusCodeError):  # the pack is not finished
        client.get_node(node_id("Station", ns)).call_method(node_id("Station/NextPack", ns), "", "")
    assert "not finished" in client.get_node(node_id("Station/LastError", ns)).read_value()
    # before its first event, NextPack labels the pack (as POST /api/packs does)
    station_node = client.get_node(node_id("Station", ns))
    station_node.call_method(node_id("Station/NextPack", ns), "SN-0042", "left cell")
    assert station.state()["serial"] == "SN-0042"
    assert client.get_node(node_id("Station/Serial", ns)).read_value() == "SN-0042"


@pytest.mark.slow
def test_a_team_pack_over_opcua_by_robot_sim(tmp_path: Path) -> None:
    """``hrcd robot-sim opc.tcp://...`` works a team's pack: one object per agent, tool
    changes shown as the mounted tool."""
    st = Station(tmp_path, TEAM, opcua=True)
    st.start()
    try:
        client = st.ua()
        ns = client.get_namespace_index(NAMESPACE)
        agents = client.get_node(node_id("Station/Agents", ns)).get_children()
        names = sorted(a.read_browse_name().Name for a in agents)
        assert names == sorted(["operator", "nutrunner_arm", "gripper_arm"])
        seen = subscribe(client, ns, ["Agents/nutrunner_arm/Tool", "Agents/gripper_arm/Tool"])
        sim = robot_sim(st, "--human-sim", "--seed", "1", url=st.opcua_url)
        out, err = sim.communicate(timeout=240)
        assert sim.returncode == 0, err
        assert "finished at step" in out
        state = st.state()
        assert state["finished"]
        wait_for(lambda: seen.values.get("Agents/nutrunner_arm/Tool"))
        mounted = {
            a: client.get_node(node_id(f"Station/Agents/{a}/Tool", ns)).read_value()
            for a in ("nutrunner_arm", "gripper_arm")
        }
        assert mounted == (state.get("tools") or {})
    finally:
        st.kill()


def test_a_client_left_open_does_not_keep_its_process_alive(untouched: Station) -> None:
    """A session left open (a station killed between the connect and the first read
    leaves one behind in robot-sim's reconnect loop) does not stop the process from
    exiting: the client's event loop runs in a daemon thread."""
    script = (
        "import sys; from hrcd.station.opcua_client import open_client; "
        "open_client(sys.argv[1], sys.argv[2]); print('connected', flush=True)"
    )
    url = untouched.opcua_url or ""
    done = subprocess.run(
        [sys.executable, "-c", script, url, untouched.token],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "connected"
