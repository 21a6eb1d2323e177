"""The station under load: event latency over HTTP, and the replanning time per event.

    python benchmarks/station.py [--sustain 60] [--rate 200] [--packs 20] [--fail-scale 4]
                                 [--only-replan] [--secure]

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
"""

from __future__ import annotations

import argparse
import socket
import ssl
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from hrcd import generate, load_product
from hrcd.product import Product
from hrcd.station.machine import Event, Machine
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--packs", type=int, default=20)
    ap.add_argument("--fail-scale", type=float, default=4.0)
    ap.add_argument("--sustain", type=float, default=60.0, help="seconds of the paced run")
    ap.add_argument("--rate", type=float, default=200.0, help="events per second")
    ap.add_argument("--only-replan", action="store_true", help="part 2 alone")
    ap.add_argument(
        "--secure", action="store_true", help="part 0 over HTTP and over HTTPS with credentials"
    )
    args = ap.parse_args()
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
