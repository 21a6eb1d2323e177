"""The station's OPC UA server under a paced event stream: event → subscription latency.

    python benchmarks/opcua.py [--rate 50] [--sustain 30] [--interval 10] [--fail-scale 4]

One station of the paper module (``hrcd station --opcua``, a real process, its own SQLite
file) and a subscriber (asyncua's client over Basic256Sha256 Sign & Encrypt) with a
data-change subscription on ``Station/Version`` (publishing interval ``--interval`` ms).
The events of one simulated pack (with its failures) are replayed on pack after pack at
``--rate`` events per second for ``--sustain`` seconds, sent as OPC UA method calls in
the station's own token's session, as method calls in one session per agent (a credential
each: the operator's and the robot controller's, ``hrcd credentials add``), and as HTTP
``POST /api/events``, in the same run. Latency is from the moment an
event is sent to the moment the subscriber is notified of the version it made: p50, p99,
max; an event whose notification never came is counted as lost.
"""

from __future__ import annotations

import argparse
import json
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from asyncua import ua

from hrcd.station.opcua_client import open_client
from hrcd.station.opcua_space import NAMESPACE, node_id
from hrcd.station.sim import run_sim

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Arrivals:
    """The subscriber's notifications of Version, numbered by pack (a 0 opens a pack)."""

    def __init__(self) -> None:
        self.pack = 0
        self.at: dict[tuple[int, int], float] = {}
        self.lock = threading.Lock()

    def datachange_notification(self, node: Any, value: Any, data: Any) -> None:
        now = time.perf_counter()
        with self.lock:
            if value == 0:
                self.pack += 1
            else:
                self.at.setdefault((self.pack, int(value)), now)


def _serve(tmp: Path) -> tuple[subprocess.Popen[bytes], str, str, str]:
    port, ua_port = free_port(), free_port()
    db, tok = tmp / "s.db", tmp / "s.token"
    command = [sys.executable, "-m", "hrcd", "station", str(PAPER), "--db", str(db)]
    command += ["--port", str(port), "--token-file", str(tok)]
    command += ["--opcua", f"opc.tcp://127.0.0.1:{ua_port}", "--opcua-trust", "first-use"]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    for _ in range(300):
        try:
            if httpx.get(url + "/docs", timeout=1).status_code == 200:
                return proc, url, f"opc.tcp://127.0.0.1:{ua_port}", tok.read_text().strip()
        except httpx.HTTPError:
            time.sleep(0.1)
    raise SystemExit("the station did not start")


def _credential(db: Path, who: str) -> str:
    """A new credential for the pair's ``who``: the operator's, or the robot's agent's."""
    role = ["--operator"] if who == "human" else ["--agent", who]
    command = [sys.executable, "-m", "hrcd", "credentials", "add", f"{who}-ctl", "--db", str(db)]
    done = subprocess.run([*command, *role], capture_output=True, text=True, check=True)
    return done.stdout.strip()


def _stream(
    send: Any, new_pack: Any, script: list[dict[str, Any]], rate: float, seconds: float
) -> tuple[dict[tuple[int, int], float], int, float]:
    """Replay ``script`` pack after pack at ``rate``: each event's send time by (pack,
    version), the refused events and the wall time."""
    sent: dict[tuple[int, int], float] = {}
    refused = packs = 0
    start = time.perf_counter()
    slot = start
    while time.perf_counter() - start < seconds:
        new_pack()
        packs += 1
        for version, body in enumerate(script, 1):
            slot += 1.0 / rate
            pause = slot - time.perf_counter()
            if pause > 0:
                time.sleep(pause)
            sent[(packs, version)] = time.perf_counter()
            refused += not send(body)
    return sent, refused, time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--sustain", type=float, default=30.0)
    ap.add_argument("--interval", type=float, default=10.0, help="publishing interval, ms")
    ap.add_argument("--fail-scale", type=float, default=4.0)
    args = ap.parse_args()
    print(
        f"{'sent by':<18} {'events':>7} {'events/s':>9} {'refused':>8} {'lost':>5} "
        f"{'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        proc, url, opc, token = _serve(Path(tmp))
        try:
            run_sim(url, token, human=True, seed=1, fail_scale=args.fail_scale)
            with sqlite3.connect(Path(tmp) / "s.db") as db:
                script = [json.loads(r[0]) for r in db.execute("SELECT event FROM events")]
            http = httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"})
            sender = open_client(opc, token, user="benchmark")
            ns = sender.get_namespace_index(NAMESPACE)
            station = sender.get_node(node_id("Station", ns))

            secrets = {who: _credential(Path(tmp) / "s.db", who) for who in ("human", "robot")}
            sessions = {who: open_client(opc, secret) for who, secret in secrets.items()}

            def by_opcua(body: dict[str, Any], per_agent: bool = False) -> bool:
                who = body.get("agent") or body["role"]
                client = sessions[who] if per_agent else sender
                args_: list[Any] = [body["task"]]
                if body["event"] == "fail":
                    screw = body.get("screw")
                    args_.append(ua.Variant(-1 if screw is None else screw, ua.VariantType.Int32))
                args_.append(ua.Variant(body["time"], ua.VariantType.Int32))
                method = node_id(f"Station/Agents/{who}/{body['event'].capitalize()}", ns)
                try:
                    client.get_node(node_id(f"Station/Agents/{who}", ns)).call_method(
                        method, *args_
                    )
                    return True
                except ua.UaStatusCodeError:
                    return False

            def opcua_pack() -> None:
                station.call_method(node_id("Station/NextPack", ns), "", "")

            def per_agent(body: dict[str, Any]) -> bool:
                return by_opcua(body, per_agent=True)

            def operator_pack() -> None:  # the operator's credential may start a pack
                node = sessions["human"].get_node(node_id("Station", ns))
                node.call_method(node_id("Station/NextPack", ns), "", "")

            def by_http(body: dict[str, Any]) -> bool:
                return http.post("/api/events", json=body).status_code == 200

            def http_pack() -> None:
                assert http.post("/api/packs", json={}).status_code == 200

            for name, send, new_pack in (
                ("OPC UA method", by_opcua, opcua_pack),
                ("OPC UA per agent", per_agent, operator_pack),
                ("HTTP POST", by_http, http_pack),
            ):
                listener = open_client(opc, token, user="subscriber")
                arrivals = _Arrivals()
                sub = listener.create_subscription(args.interval, arrivals)
                version = listener.get_node(node_id("Station/Version", ns))
                sub.subscribe_data_change(version, queuesize=10_000)
                time.sleep(0.5)
                arrivals.pack = 0  # the initial value is not an event's
                arrivals.at.clear()
                sent, refused, wall = _stream(send, new_pack, script, args.rate, args.sustain)
                time.sleep(1.0)
                with arrivals.lock:
                    got = dict(arrivals.at)
                listener.disconnect()
                ms = np.array([(got[k] - t) * 1000 for k, t in sent.items() if k in got])
                lost = sum(k not in got for k in sent)
                print(
                    f"{name:<18} {len(sent):>7} {len(sent) / wall:>9.1f} {refused:>8} "
                    f"{lost:>5} {np.percentile(ms, 50):>8.1f} {np.percentile(ms, 99):>8.1f} "
                    f"{ms.max():>8.1f}",
                    flush=True,
                )
            for client in (sender, *sessions.values()):
                client.disconnect()
            http.close()
        finally:
            proc.terminate()
            proc.wait()
    print(
        f"\n(subscription publishing interval {args.interval:g} ms; {len(script)} events a "
        f"pack, failures × {args.fail_scale:g})"
    )


if __name__ == "__main__":
    main()
