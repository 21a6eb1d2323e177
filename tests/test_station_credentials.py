"""Credentials with roles at the station: each controller may post only its own agent's
events, the operator the humans', a viewer nothing; every event records who sent it; the
old single-token station file keeps working as the admin credential; failed attempts from
the network are slowed. A real uvicorn, real robot-sim processes."""

from __future__ import annotations

import json
import shutil
import signal
import socket
import time
from pathlib import Path

import httpx
import pytest

from helpers.command import hrcd
from helpers.stations import Station, robot_sim

ROOT = Path(__file__).resolve().parents[1]
TEAM = ROOT / "examples" / "ms372p5s_team.yaml"
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"
FORMAT_2 = ROOT / "tests" / "data" / "station_format2.db"


def _add(st: Station, name: str, *role: str) -> str:
    path = st.tmp / f"{name}.secret"
    r = hrcd("credentials", "add", name, "--db", str(st.db), *role, "--secret-file", str(path))
    assert r.returncode == 0, r.stderr
    assert path.stat().st_mode & 0o077 == 0
    return path.read_text().strip()


def _as(st: Station, secret: str) -> httpx.Client:
    return httpx.Client(base_url=st.url, headers={"Authorization": f"Bearer {secret}"})


@pytest.mark.slow
def test_each_credential_does_only_its_own_agent_s_work(tmp_path: Path) -> None:
    st = Station(tmp_path, TEAM)
    st.start()
    try:
        arm = _add(st, "gripper-ctl", "--agent", "gripper_arm")
        nut = _add(st, "nutrunner-ctl", "--agent", "nutrunner_arm")
        op = _add(st, "terminal", "--operator")
        screen = _add(st, "screen", "--viewer")
        version = st.state()["version"]
        task = st.http.get("/api/next", params={"agent": "nutrunner_arm"}).json().get("task")
        refusals = {
            arm: {"task": task or "remove_upper_cover", "event": "start", "agent": "nutrunner_arm"},
            op: {"task": "remove_upper_cover", "event": "start", "agent": "nutrunner_arm"},
            screen: {"task": "remove_upper_cover", "event": "start", "agent": "operator"},
        }
        for secret, body in refusals.items():
            with _as(st, secret) as c:
                r = c.post("/api/events", json=body)
                assert r.status_code == 403 and "\n" not in r.json()["detail"], r.text
                assert c.get("/api/state").status_code == 200  # every credential reads
        with _as(st, screen) as c:
            assert c.post("/api/packs", json={}).status_code == 403
        assert st.state()["version"] == version  # a refusal changed nothing
        # each controller and the operator terminal with its own credential: the pack ends
        procs = []
        for agent, secret in (("gripper_arm", arm), ("nutrunner_arm", nut), ("operator", op)):
            token = tmp_path / f"{agent}.token"
            token.write_text(secret)
            procs.append(robot_sim(st, "--agent", agent, "--token-file", str(token)))
        for p in procs:
            assert p.wait(timeout=300) == 0, p.communicate()
        assert st.state()["finished"]
        out = tmp_path / "records.json"
        r = hrcd("station", "--replay", str(st.db), "--json", str(out))
        assert r.returncode == 0, r.stderr
        events = json.loads(out.read_text())[0]["events"]
        sent = {
            "gripper_arm": "gripper-ctl",
            "nutrunner_arm": "nutrunner-ctl",
            "operator": "terminal",
        }
        assert events and all(e["sender"] == sent[e["agent"]] for e in events), events[:3]
        recent = st.state()["recent"]  # the page's "Last events", newest first
        last = events[-1]
        assert len(recent) == 8 and recent[0] == {
            "agent": last["agent"],
            "task": last["task"],
            "event": last["event"],
            "time": last["step"],
            "sender": last["sender"],
        }
        assert all(e["sender"] == sent[e["agent"]] for e in recent)
        # revoked: the next request is refused
        assert hrcd("credentials", "revoke", "gripper-ctl", "--db", str(st.db)).returncode == 0
        with _as(st, arm) as c:
            assert c.get("/api/state").status_code == 401
        listed = hrcd("credentials", "list", "--db", str(st.db)).stdout
        assert "gripper-ctl" in listed and arm.split("~")[1] not in listed  # never a secret
    finally:
        st.kill(signal.SIGTERM)


def test_an_old_single_token_station_file_keeps_its_token_as_admin(tmp_path: Path) -> None:
    st = Station(tmp_path, PAPER)
    shutil.copy(FORMAT_2, st.db)
    shutil.copy(FORMAT_2.with_name(FORMAT_2.name + ".token"), st.token_file)
    st.start()
    try:
        r = st.http.post("/api/packs", json={"serial": "SN-2"})  # the admin's, after pack 1
        assert r.status_code == 200, r.text
        listed = hrcd("credentials", "list", "--db", str(st.db)).stdout
        assert "token-file" in listed and "admin" in listed
    finally:
        st.kill(signal.SIGTERM)
    out = tmp_path / "records.json"
    assert hrcd("station", "--replay", str(st.db), "--json", str(out)).returncode == 0
    first = json.loads(out.read_text())[0]
    assert first["finished"] and {e["sender"] for e in first["events"]} == {None}


def _network_address() -> str | None:
    """An address of this machine that is not loopback (None: it has none)."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # no packet is sent: this picks the outgoing address
            address = str(s.getsockname()[0])
    except OSError:
        return None
    return None if address.startswith("127.") else address


@pytest.mark.slow
def test_failed_attempts_from_the_network_are_slowed(tmp_path: Path) -> None:
    address = _network_address()
    if address is None:
        pytest.fail("this machine has no address besides loopback to test the backoff on")
    st = Station(tmp_path, PAPER, extra=["--host", address, "--insecure-http"])
    st.url = st.url.replace("127.0.0.1", address)
    st.start()
    try:
        good = st.http.get("/api/state")  # verified once: never slowed afterwards
        assert good.status_code == 200
        fresh = _add(st, "late-client", "--viewer")

        def guess() -> int:
            bad = {"Authorization": "Bearer who~guess"}
            return httpx.get(st.url + "/api/state", headers=bad).status_code

        assert [guess() for _ in range(5)] == [401] * 5  # the fifth locks out for 1 s
        # each lockout waited out, the next failure doubles it: 2 s, then 4 s, a window
        # wide enough for the checks below on a busy machine
        for lockout in (1.0, 2.0):
            time.sleep(lockout + 0.1)
            assert guess() == 401
        assert guess() == 429
        with _as(st, fresh) as c:  # a token not verified yet waits out the lockout
            assert c.get("/api/state").status_code == 429
            assert st.http.get("/api/state").status_code == 200  # a verified one does not
            time.sleep(4.5)
            assert c.get("/api/state").status_code == 200
    finally:
        st.kill(signal.SIGTERM)


@pytest.mark.slow
def test_opc_ua_calls_are_checked_against_the_session_s_credential(tmp_path: Path) -> None:
    """A session opens with a credential's name and secret; each method call is checked
    against its role as over HTTP: BadUserAccessDenied with the reason, nothing changed."""
    from hrcd.station.link import RefusedError, SimError
    from hrcd.station.opcua_client import OpcuaLink, open_client

    st = Station(tmp_path, TEAM, opcua=True)
    st.start()
    try:
        assert st.opcua_url is not None
        arm = _add(st, "gripper-ctl", "--agent", "gripper_arm")
        screen = _add(st, "screen", "--viewer")
        with pytest.raises(SimError, match="refused"):  # a name that is not its secret's
            open_client(st.opcua_url, screen, user="gripper-ctl")
        version = st.state()["version"]
        task = st.http.get("/api/next", params={"agent": "nutrunner_arm"}).json()["task"]
        for secret, agent in ((screen, "operator"), (arm, "nutrunner_arm")):
            link = OpcuaLink(st.opcua_url, secret)
            try:
                body = {"agent": agent, "task": task, "event": "start"}
                with pytest.raises(RefusedError, match="BadUserAccessDenied"):
                    link.event(body)
                assert link.state()["version"] == version  # reading is every role's
            finally:
                link.close()
        assert st.state()["version"] == version
        mine = st.http.get("/api/next", params={"agent": "gripper_arm"}).json()
        if mine["action"] == "start":  # its own agent's event is taken
            link = OpcuaLink(st.opcua_url, arm)
            try:
                state = link.event({"agent": "gripper_arm", "task": mine["task"], "event": "start"})
                assert state["version"] == version + 1
            finally:
                link.close()
    finally:
        st.kill(signal.SIGTERM)


@pytest.mark.slow
def test_opc_ua_clients_need_a_trusted_certificate(tmp_path: Path) -> None:
    """A station on its trust list refuses an unknown client certificate, takes one put
    there with hrcd credentials trust, and refuses it again once untrusted."""
    from hrcd.station.link import SimError
    from hrcd.station.opcua_client import open_client

    st = Station(tmp_path, PAPER, opcua=True)
    st.trust = "list"
    st.start()
    try:
        assert st.opcua_url is not None
        mine = tmp_path / "ctl.der"
        with pytest.raises(SimError, match="refused"):
            open_client(st.opcua_url, st.token, certificate=mine)  # made, not trusted yet
        assert mine.exists() and mine.with_suffix(".pem").exists()
        r = hrcd("credentials", "trust", str(mine), "--db", str(st.db))
        assert r.returncode == 0, r.stderr
        fingerprint = r.stdout.split("SHA-256 ")[1].split(")")[0]
        open_client(st.opcua_url, st.token, certificate=mine).disconnect()
        assert fingerprint[:16] in hrcd("credentials", "list", "--db", str(st.db)).stdout
        assert hrcd("credentials", "untrust", fingerprint, "--db", str(st.db)).returncode == 0
        with pytest.raises(SimError, match="refused"):
            open_client(st.opcua_url, st.token, certificate=mine)
        with pytest.raises(SimError, match="refused"):  # a certificate made per connection
            open_client(st.opcua_url, st.token)
    finally:
        st.kill(signal.SIGTERM)


ROLES = {
    "admin": ("--admin",),
    "operator": ("--operator",),
    "viewer": ("--viewer",),
    "operator-agent": ("--agent", "operator"),
    "nutrunner": ("--agent", "nutrunner_arm"),
    "gripper": ("--agent", "gripper_arm"),
}
AGENTS = {"operator": "human", "nutrunner_arm": "robot", "gripper_arm": "robot"}


def _may_post(role: str, agent: str) -> bool:
    granted = {"admin": set(AGENTS), "operator": {"operator"}, "viewer": set()}
    granted |= {"operator-agent": {"operator"}, "nutrunner": {"nutrunner_arm"}}
    granted |= {"gripper": {"gripper_arm"}}
    return agent in granted[role]


@pytest.mark.slow
def test_the_access_matrix_over_http_and_opc_ua(tmp_path: Path) -> None:
    """Every credential role × every endpoint or method × every agent, over HTTP and OPC
    UA, against one real station: a call the role may not make is refused (403,
    BadUserAccessDenied) and changes nothing; one it may make is never refused for its
    credential (it may still not fit the state: 409, BadInvalidState)."""
    from hrcd.station.link import RefusedError
    from hrcd.station.opcua_client import OpcuaLink

    st = Station(tmp_path, TEAM, opcua=True)
    st.start()
    tried = refused = 0
    try:
        assert st.opcua_url is not None
        secrets_ = {role: _add(st, role, *flags) for role, flags in ROLES.items()}
        for role, secret in secrets_.items():
            with _as(st, secret) as c:
                for path in ("/api/state", "/api/product", "/api/next?agent=operator"):
                    assert c.get(path).status_code == 200, (role, path)
                    tried += 1
                for agent in AGENTS:
                    for event in ("start", "done", "fail", "blocked"):
                        version = st.state()["version"]
                        body = {"agent": agent, "task": "no_such_task", "event": event}
                        r = c.post("/api/events", json=body)
                        tried += 1
                        if _may_post(role, agent):
                            assert r.status_code == 409, (role, agent, event, r.text)
                        else:
                            refused += 1
                            assert r.status_code == 403, (role, agent, event, r.text)
                        assert st.state()["version"] == version
                r = c.post("/api/packs", json={})
                tried += 1
                allowed = role in ("admin", "operator")
                refused += not allowed
                assert r.status_code == (409 if allowed else 403), (role, r.text)
            link = OpcuaLink(st.opcua_url, secret)
            try:
                assert link.state()["version"] == st.state()["version"]
                tried += 1
                for agent in AGENTS:
                    for event in ("start", "done", "fail", "blocked"):
                        body = {"agent": agent, "task": "no_such_task", "event": event}
                        tried += 1
                        with pytest.raises(RefusedError) as err:
                            link.event(body)
                        denied = "BadUserAccessDenied" in str(err.value)
                        assert denied != _may_post(role, agent), (role, agent, event, err.value)
                        refused += denied
                with pytest.raises(Exception) as err:
                    link.new_pack()
                tried += 1
                denied = "BadUserAccessDenied" in str(err.value)
                assert denied == (role not in ("admin", "operator")), (role, err.value)
                refused += denied
            finally:
                link.close()
        assert st.state()["version"] == 0  # nothing of all that changed the pack
    finally:
        st.kill(signal.SIGTERM)
    print(f"access matrix: {tried} calls tried, {refused} refused for the credential")
