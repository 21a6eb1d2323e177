"""The station under load: event latency over HTTP, and the replanning time per event.

    python benchmarks/station.py [--sustain 60] [--rate 200] [--packs 20] [--fail-scale 4]
                                 [--only-replan] [--secure]
    python benchmarks/station.py --opcua [--rate 50] [--sustain 30] [--interval 10]

Part 0: one station under a paced stream of ``--rate`` events per second for ``--sustain``
seconds (the events of one simulated pack, replayed pack after pack): achieved rate and
latency.

Part 1: ``--packs`` whole disassemblies of the paper module, each on a fresh station (a real
uvicorn process, its own SQLite file; start-up not timed), worked flat out by the simulated
robot and operator (``hrcd robot-sim --human-sim``) with failures × ``--fail-scale``. Every
event's round trip is timed from the client: p50, p99, max, and events per second while a
pack runs (each event is committed to SQLite and re-planned before the answer).

Part 2: in-process, the planner's time per event over one simulated disassembly: the paper
module (the exact policy), generated 40-task and 71-task DAG products, and the two team
examples (CP-SAT from the state), with completions on the plan's time and 0–2 steps late;
CP-SAT as the station runs it (the answer by 30 ms, the proof in the background: how many
answers were unproven, the most J one gave up, and the pack's J if every proof came too
late) beside waiting for every proof.
``--only-replan`` runs this part alone.

``--secure``: part 0 twice, side by side: as above, and with the station on HTTPS (its own
certificate, pinned by the client) and one credential per agent (each event sent with its
agent's), then stops.

``--opcua``: the station's OPC UA server under a paced event stream instead (defaults:
``--rate 50 --sustain 30``): event → subscription latency. One station of the paper module
(``hrcd station --opcua``, a real process, its own SQLite file) and a subscriber
(asyncua's client over Basic256Sha256 Sign & Encrypt) with a data-change subscription on
``Station/Version`` (publishing interval ``--interval`` ms). The events of one simulated
pack (with its failures) are replayed on pack after pack at ``--rate`` events per second
for ``--sustain`` seconds, sent as OPC UA method calls in the station's own token's
session, as method calls in one session per agent (a credential each: the operator's and
the robot controller's, ``hrcd credentials add``), and as HTTP ``POST /api/events``, in
the same run. Latency is from the moment an event is sent to the moment the subscriber is
notified of the version it made: p50, p99, max; an event whose notification never came is
counted as lost.
"""

from __future__ import annotations

import argparse
import json
import socket
import sqlite3
import ssl
import statistics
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

from hrcd import generate, load_product
from hrcd.product import Product
from hrcd.station.machine import Event, Machine
from hrcd.station.opcua_client import open_client
from hrcd.station.opcua_space import NAMESPACE, node_id
from hrcd.station.planner import ANSWER_SECONDS, Planner
from hrcd.station.sim import run_sim

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serve(tmp: Path, i: int, tls: bool = False) -> tuple[subprocess.Popen[bytes], str, str]:
    port = _port()
    db, tok = tmp / f"s{i}.db", tmp / f"s{i}.token"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hrcd",
            "station",
            str(PAPER),
            "--db",
            str(db),
            "--port",
            str(port),
            "--token-file",
            str(tok),
            *(["--tls"] if tls else []),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"{'https' if tls else 'http'}://127.0.0.1:{port}"
    cert = db.with_name(db.name + ".https.pem")
    for _ in range(300):
        try:
            verify = ssl.create_default_context(cafile=str(cert)) if tls else True
            if httpx.get(url + "/docs", timeout=1, verify=verify).status_code == 200:
                return proc, url, tok.read_text().strip()
        except (httpx.HTTPError, OSError, ssl.SSLError):
            time.sleep(0.1)
    raise SystemExit("the station did not start")


def part1(packs: int, fail_scale: float) -> None:
    lat: list[float] = []
    busy = 0.0
    failures = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(packs):
            proc, url, token = _serve(Path(tmp), i)
            try:
                before = len(lat)
                t0 = time.perf_counter()
                r = run_sim(url, token, human=True, seed=i, fail_scale=fail_scale, latencies=lat)
                busy += time.perf_counter() - t0
                failures += r.failures
                assert len(lat) - before == r.events
            finally:
                proc.terminate()
                proc.wait()
    ms = np.array(lat) * 1000
    print(
        f"{packs} packs of the paper module, failures × {fail_scale:g} ({failures} robot "
        f"failures), {len(lat)} events: latency p50 {np.percentile(ms, 50):.1f} ms, p99 "
        f"{np.percentile(ms, 99):.1f} ms, max {ms.max():.1f} ms; {len(lat) / busy:.0f} "
        "requests-driven events/s while a pack runs (the simulator also polls /api/state "
        "and /api/next between events)"
    )


def sustained(seconds: float, rate: float, fail_scale: float, secure: bool = False) -> None:
    """One station, events posted at ``rate`` per second for ``seconds``: the events of one
    simulated pack (with its failures) replayed on pack after pack (``POST /api/packs``
    between them), as a PLC would stream them. ``secure``: over HTTPS, each event with its
    agent's credential (the packs with the operator's)."""
    import json
    import sqlite3

    with tempfile.TemporaryDirectory() as tmp:
        proc, url, token = _serve(Path(tmp), 0, tls=secure)
        db_path = Path(tmp) / "s0.db"
        cafile = db_path.with_name(db_path.name + ".https.pem") if secure else None
        verify: ssl.SSLContext | bool = True
        if cafile is not None:
            verify = ssl.create_default_context(cafile=str(cafile))
        try:
            run_sim(url, token, human=True, seed=1, fail_scale=fail_scale, cafile=cafile)
            with sqlite3.connect(db_path) as db:
                script = [json.loads(r[0]) for r in db.execute("SELECT event FROM events")]
            secrets = {"human": token, "robot": token}
            if secure:
                for who, role in (("human", "--operator"), ("robot", "--agent")):
                    flags = [role, "robot"] if role == "--agent" else [role]
                    out = subprocess.run(
                        [
                            sys.executable,
                            "-m",
                            "hrcd",
                            "credentials",
                            "add",
                            f"{who}-ctl",
                            "--db",
                            str(db_path),
                            *flags,
                        ],
                        capture_output=True,
                        text=True,
                        check=True,
                    )
                    secrets[who] = out.stdout.strip()
            clients = {
                who: httpx.Client(
                    base_url=url, headers={"Authorization": f"Bearer {secret}"}, verify=verify
                )
                for who, secret in secrets.items()
            }
            http = clients["human"]
            lat: list[float] = []
            errors = packs = 0
            start = time.perf_counter()
            slot = start
            while time.perf_counter() - start < seconds:
                assert http.post("/api/packs", json={}).status_code == 200
                packs += 1
                for body in script:
                    slot += 1.0 / rate
                    pause = slot - time.perf_counter()
                    if pause > 0:
                        time.sleep(pause)
                    t0 = time.perf_counter()
                    r = clients[body["role"]].post("/api/events", json=body)
                    lat.append(time.perf_counter() - t0)
                    errors += r.status_code != 200
            wall = time.perf_counter() - start
        finally:
            proc.terminate()
            proc.wait()
    ms = np.array(lat) * 1000
    how = "HTTPS, per-agent credentials" if secure else "HTTP, the token"
    print(
        f"sustained ({how}): {len(lat):,} events in {wall:.1f} s ({len(lat) / wall:.0f} events/s, "
        f"target {rate:g}) over {packs} packs of {len(script)} events; {errors} refused; "
        f"latency p50 {np.percentile(ms, 50):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms, "
        f"max {ms.max():.1f} ms"
    )


def _replan_times(
    product: Product, seed: int, late: int, answer_by: float | None, proof: bool = True
) -> tuple[list[float], int, list[float], float]:
    """Plan after every event of one disassembly that follows the plans (no failures),
    each completion 0 to ``late`` steps after the plan's time (seeded): the planner's time
    per event, how many events kept the standing plan (no solve), and for each answer of
    an unproven rest (``answer_by``) the J it gives up (%) against an exact solve from the
    same state; and the pack's realized J. The disassembly goes on with the exact plan, as
    the station's background proof puts it in place (in the exact solve's time, the other
    mode's column), or without ``proof`` with the answer (every proof too late)."""
    machine, planner = Machine(product), Planner()
    times: list[float] = []
    given_up: list[float] = []
    kept = 0
    plan = planner.plan(machine).plan
    rng = np.random.default_rng(seed)

    def replan(ev: Event) -> None:
        nonlocal plan, kept
        t0 = time.perf_counter()
        planned = planner.plan(machine, plan, ev, answer_by)
        times.append(time.perf_counter() - t0)
        kept += planned.kept
        plan = planned.plan
        if plan is not None and not plan.optimal:
            exact = machine.replan()
            assert exact is not None and exact.optimal
            given_up.append(100 * (plan.objective - exact.objective) / exact.objective)
            if proof:
                plan = exact

    while not machine.finished:
        assert plan is not None
        started = False
        for agent in product.team:
            nxt = machine.next_for(agent.kind, agent.id, plan)
            if nxt["action"] == "start":
                who = machine.event_agent(agent.id)
                ev = Event(agent.kind, nxt["task"], "start", machine.time, agent=who)
                machine.apply(ev)
                replan(ev)
                started = True
        if started:
            continue
        job = min(machine.active.values(), key=lambda j: (j.start + j.duration, rng.random()))
        end = max(machine.time, job.start + job.duration) + int(rng.integers(0, late + 1))
        ev = Event(job.role, job.task, "done", end, agent=job.agent)
        machine.apply(ev)
        replan(ev)
    return times, kept, given_up, machine.objective_so_far()


def part2() -> None:
    """The planner per event, as the station runs it (an answer by ANSWER_SECONDS, the
    proof in the background) and waiting for every proof: completions on time (the plan
    is kept where the events follow it) and 0–2 steps late (most events then replan)."""
    print(
        f"\n{'product':<31} {'tasks':>5} {'planner':>8} {'completions':>11} {'answer':>8} "
        f"{'events':>7} {'kept':>5} {'median ms':>10} {'p95 ms':>8} {'max ms':>8} "
        f"{'unproven':>9} {'J given up':>11} {'pack J':>8}"
    )
    cases = [
        ("paper module", load_product(PAPER)),
        ("generated DAG, seed 3", generate(40, "dag", 3)),
        ("generated DAG, seed 3", generate(71, "dag", 3)),
        ("module, operator + 2 robots", load_product(ROOT / "examples" / "ms372p5s_team.yaml")),
        ("pack cell, operator + 3 robots", load_product(ROOT / "examples" / "pack_cell.yaml")),
    ]
    for name, p in cases:
        method = Planner().plan(Machine(p)).method
        for late, said in ((0, "on time"), (2, "0-2 late")):
            modes: list[tuple[float | None, bool, str]] = [(None, True, "proof")]
            modes += [(ANSWER_SECONDS, True, "30 ms"), (ANSWER_SECONDS, False, "no proof")]
            for answer_by, proof, mode in modes:
                if method == "policy" and answer_by is not None:
                    continue  # the policy answers at once
                times, kept, given_up, realized = _replan_times(p, 0, late, answer_by, proof)
                ms = np.array(times) * 1000
                gap = f"{max(given_up):.2f} %" if given_up else "-"
                print(
                    f"{name:<31} {len(p.tasks):>5} {method:>8} {said:>11} {mode:>8} "
                    f"{len(ms):>7} {kept:>5} {statistics.median(ms):>10.1f} "
                    f"{np.percentile(ms, 95):>8.1f} {ms.max():>8.1f} {len(given_up):>9} "
                    f"{gap:>11} {realized:>8.1f}",
                    flush=True,
                )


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


def _serve_opcua(tmp: Path) -> tuple[subprocess.Popen[bytes], str, str, str]:
    port, ua_port = _port(), _port()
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


def opcua_part(args: argparse.Namespace) -> None:
    """``--opcua``: event → subscription latency (the module docstring)."""
    print(
        f"{'sent by':<18} {'events':>7} {'events/s':>9} {'refused':>8} {'lost':>5} "
        f"{'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        proc, url, opc, token = _serve_opcua(Path(tmp))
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


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--packs", type=int, default=20)
    ap.add_argument("--fail-scale", type=float, default=4.0)
    ap.add_argument("--sustain", type=float, default=None, help="seconds of the paced run")
    ap.add_argument("--rate", type=float, default=None, help="events per second")
    ap.add_argument("--only-replan", action="store_true", help="part 2 alone")
    ap.add_argument(
        "--secure", action="store_true", help="part 0 over HTTP and over HTTPS with credentials"
    )
    ap.add_argument("--opcua", action="store_true", help="the OPC UA latency part alone")
    ap.add_argument("--interval", type=float, default=10.0, help="--opcua: publishing, ms")
    args = ap.parse_args()
    if args.opcua:
        args.rate = 50.0 if args.rate is None else args.rate
        args.sustain = 30.0 if args.sustain is None else args.sustain
        opcua_part(args)
        return
    args.rate = 200.0 if args.rate is None else args.rate
    args.sustain = 60.0 if args.sustain is None else args.sustain
    if args.secure:
        sustained(args.sustain, args.rate, args.fail_scale)
        sustained(args.sustain, args.rate, args.fail_scale, secure=True)
        return
    if args.only_replan:
        part2()
        return
    sustained(args.sustain, args.rate, args.fail_scale)
    part1(args.packs, args.fail_scale)
    part2()


if __name__ == "__main__":
    main()
