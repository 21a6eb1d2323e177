"""Nothing lost under kill -9: the station is killed at random points while a driver works
its packs over HTTP, restarted on the same file, and the driver goes on. Every event that
got a success answer is in the ledger, at most one more per kill (posted, committed, its
answer lost with the process), and after every restart the state is a replay of the
ledger. ``HRCD_KILLS`` sets the number of kills (the suite: 12)."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from helpers.stations import Station
from hrcd.product import load_product
from hrcd.station.ledger import Ledger

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"
KILLS = int(os.environ.get("HRCD_KILLS", "12"))


class _Driver:
    """Works the station's plan with no failures: each idle agent starts what /api/next
    says, the running task that ends first is reported done at its end; every answered
    event is recorded. A lost station is waited for."""

    def __init__(self, st: Station) -> None:
        # its own client: the station's is closed and made again at each restart
        self.http = httpx.Client(base_url=st.url, headers={"Authorization": f"Bearer {st.token}"})
        self.answered: list[tuple[int, str, str, str, int]] = []  # pack, agent, task, event, time
        self.stop = threading.Event()
        self.turn = threading.Lock()  # held for each step: the test holds it to compare
        self.error: BaseException | None = None
        self.packs_done = 0

    def run(self) -> None:
        try:
            while not self.stop.is_set():
                try:
                    with self.turn:
                        self._step()
                except (httpx.HTTPError, OSError):
                    time.sleep(0.05)  # the station is down: wait for its restart
        except BaseException as exc:  # surfaced by the test
            self.error = exc

    def _post(self, pack: int, body: dict[str, Any]) -> None:
        r = self.http.post("/api/events", json=body, timeout=10)
        if r.status_code == 200:
            self.answered.append((pack, body["agent"], body["task"], body["event"], body["time"]))
        elif r.status_code != 409:  # 409: the event was committed before a kill; go on
            raise AssertionError(r.text)

    def _step(self) -> None:
        state = self.http.get("/api/state", timeout=10).json()
        pack, clock = int(state["pack"]), int(state["time"])
        if state["finished"]:
            self.packs_done += 1
            self.http.post("/api/packs", json={}, timeout=10)
            return
        busy = {a.get("agent") or a["role"] for a in state["active"]}
        for who in ("human", "robot"):
            if who in busy:
                continue
            nxt = self.http.get("/api/next", params={"agent": who}, timeout=10).json()
            if nxt["action"] == "start":
                self._post(
                    pack, {"agent": who, "task": nxt["task"], "event": "start", "time": clock}
                )
                return
        if state["active"]:
            first = min(state["active"], key=lambda a: a["left"])
            who = first.get("agent") or first["role"]
            body = {
                "agent": who,
                "task": first["task"],
                "event": "done",
                "time": clock + first["left"],
            }
            self._post(pack, body)


def _ledger_events(db: Path) -> list[tuple[int, str, str, str, int]]:
    ledger = Ledger(db, migrate=False)
    try:
        return [
            (pack, rec.event.who, rec.event.task, rec.event.event, rec.event.time)
            for pack in ledger.packs()
            for rec in ledger.records(pack)
        ]
    finally:
        ledger.close()


def _replayed_state(db: Path) -> dict[str, Any]:
    ledger = Ledger(db, migrate=False)
    try:
        product = ledger.product()
        assert product is not None
        machine, _, _ = ledger.restore(product, ledger.current_pack())
        return machine.state().to_json()
    finally:
        ledger.close()


@pytest.mark.slow
def test_kill_9_at_random_points_loses_no_answered_event(tmp_path: Path) -> None:
    rng = random.Random(0)
    st = Station(tmp_path, PAPER)
    st.start()
    driver = _Driver(st)
    worker = threading.Thread(target=driver.run, daemon=True)
    worker.start()
    product = load_product(PAPER)
    try:
        for _ in range(KILLS):
            time.sleep(rng.uniform(0.0, 0.4))  # a random point: between or inside requests
            st.kill(signal.SIGKILL)
            st.start()
            with driver.turn:  # no event between reading the state and the ledger
                state = st.state()
                replayed = _replayed_state(st.db)
            assert {k: state[k] for k in replayed} == replayed  # the state is the ledger's
            assert driver.error is None, driver.error
    finally:
        driver.stop.set()
        worker.join(timeout=30)
        st.kill(signal.SIGTERM)
    stored = _ledger_events(st.db)
    answered = driver.answered
    assert answered, "the driver posted nothing"
    missing = [e for e in answered if e not in stored]
    assert not missing, missing[:3]  # every answered event is on disk
    assert len(stored) - len(set(answered)) <= KILLS  # at most one unanswered per kill
    assert driver.packs_done >= 1 or len(stored) >= len(product.tasks)
    print(  # the figures of the run (pytest -s shows them)
        f"{KILLS} kills: {len(answered)} events answered, {len(stored)} in the ledger, "
        f"{driver.packs_done} pack(s) finished"
    )


def test_a_full_station_file_refuses_with_503_and_changes_nothing(tmp_path: Path) -> None:
    """SQLite's own limit on the file's pages stands in for a full disk: the write fails
    inside the station's transaction, the answer is 503 with one line, the state and the
    file stay as they were, and the same event is taken once the file has room."""
    import uvicorn

    from helpers.stations import free_port
    from hrcd.station.api import create_app
    from hrcd.station.service import Service

    service = Service(load_product(PAPER), tmp_path / "s.db")
    port = free_port()
    server = uvicorn.Server(
        uvicorn.Config(create_app(service, "t0k"), host="127.0.0.1", port=port, log_level="error")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    http = httpx.Client(
        base_url=f"http://127.0.0.1:{port}", headers={"Authorization": "Bearer t0k"}, timeout=30
    )
    try:
        deadline = time.monotonic() + 30
        while not server.started and time.monotonic() < deadline:
            time.sleep(0.05)
        db = service.ledger.db
        db.execute(f"PRAGMA max_page_count = {db.execute('PRAGMA page_count').fetchone()[0]}")
        refused = None
        for _ in range(40):  # the file fills within a few events
            state = http.get("/api/state").json()
            if state["finished"]:
                break
            busy = {a["role"] for a in state["active"]}
            body: dict[str, Any] | None = None
            for who in ("human", "robot"):
                nxt = http.get("/api/next", params={"agent": who}).json()
                if who not in busy and nxt["action"] == "start":
                    body = {"agent": who, "task": nxt["task"], "event": "start"}
                    body["time"] = state["time"]
                    break
            if body is None:
                first = min(state["active"], key=lambda a: a["left"])
                body = {"agent": first["role"], "task": first["task"], "event": "done"}
                body["time"] = state["time"] + first["left"]
            stored = len(_ledger_events(tmp_path / "s.db"))
            r = http.post("/api/events", json=body)
            if r.status_code == 503:
                refused = body
                assert "cannot be written" in r.json()["detail"] and "\n" not in r.text
                assert http.get("/api/state").json() == state  # nothing changed
                assert len(_ledger_events(tmp_path / "s.db")) == stored
                break
            assert r.status_code == 200, r.text
        assert refused is not None, "the file never filled"
        db.execute("PRAGMA max_page_count = 1073741823")  # room again
        assert http.post("/api/events", json=refused).status_code == 200
    finally:
        http.close()
        server.should_exit = True
        thread.join(timeout=30)
        service.close()


@pytest.mark.slow
@pytest.mark.parametrize("interface", ["http", "opcua"])
def test_robot_sim_reconnects_after_kill_9_and_finishes_the_pack(
    tmp_path: Path, interface: str
) -> None:
    """The station is killed three times while robot-sim works a pack (over HTTP, or as
    a controller over OPC UA); robot-sim reconnects to each restart and finishes the
    pack, its J that of the station's ledger."""
    from helpers.stations import robot_sim

    st = Station(tmp_path, PAPER, opcua=interface == "opcua")
    st.start()
    url = st.opcua_url if interface == "opcua" else st.url
    assert url is not None
    sim = robot_sim(st, "--human-sim", "--seconds-per-step", "0.1", "--reconnect", "60", url=url)
    try:
        for _ in range(3):
            time.sleep(0.8)
            st.kill(signal.SIGKILL)
            st.start()
        try:
            rc = sim.wait(timeout=180)
        except subprocess.TimeoutExpired:
            sim.send_signal(signal.SIGABRT)  # its threads' stacks, by faulthandler
            rc = None
        assert rc == 0, sim.communicate()
        assert st.state()["finished"]
        replayed = _replayed_state(st.db)
        state = st.state()
        assert {k: state[k] for k in replayed} == replayed
    finally:
        if sim.poll() is None:
            sim.kill()
        st.kill(signal.SIGTERM)


def test_a_controller_s_subscription_resumes_after_kill_9(tmp_path: Path) -> None:
    """A controller subscribed to the station's Version with asyncua's reconnecting client
    (``open_client(..., auto_reconnect=True)``): the station is killed and restarted, and
    the next event's version reaches the subscription made anew in the new session."""
    from hrcd.station.opcua_client import open_client
    from hrcd.station.opcua_space import NAMESPACE, node_id

    st = Station(tmp_path, PAPER, opcua=True)
    st.start()
    assert st.opcua_url is not None
    seen: list[int] = []

    class Handler:
        def datachange_notification(self, node: Any, value: Any, data: Any) -> None:
            seen.append(int(value))

    def wait_for(version: int) -> None:
        deadline = time.monotonic() + 60
        while version not in seen:
            assert time.monotonic() < deadline, (version, seen)
            time.sleep(0.05)

    client = open_client(st.opcua_url, st.token, timeout=4, auto_reconnect=True)
    try:
        ns = client.get_namespace_index(NAMESPACE)
        sub = client.create_subscription(10, Handler())
        sub.subscribe_data_change(client.get_node(node_id("Station/Version", ns)))
        nxt = st.http.get("/api/next", params={"role": "human"}).json()
        assert st.post(role="human", task=nxt["task"], event="start").status_code == 200
        wait_for(1)
        st.kill(signal.SIGKILL)
        st.start()
        nxt = st.http.get("/api/next", params={"role": "robot"}).json()
        if nxt["action"] == "start":
            r = st.post(role="robot", task=nxt["task"], event="start")
        else:
            r = st.post(role="human", task=st.state()["active"][0]["task"], event="done")
        assert r.status_code == 200, r.text
        wait_for(2)
    finally:
        client.disconnect()
        st.kill(signal.SIGTERM)
