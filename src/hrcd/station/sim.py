"""``hrcd robot-sim``: the simulated robots of the team (and, with ``human=True``, its
operators; with ``agents``, only those) that work a station's plan through its HTTP API
or its OPC UA server (the URL says which), so the whole loop runs on one machine.

Each simulated agent asks ``/api/next?agent=ID``; on ``start`` it posts the start and works
the task for its duration in steps (a faulty task: the takeover's; a tool change first: its
steps too). A robot's attempt fails on each unit with its ``fail_prob`` (× ``fail_scale``),
drawn from ``seed``: then it posts ``fail`` with the screw after the steps it worked, else
``done``. The simulator keeps its own
step clock and sends it as every event's ``time`` (never behind the station's), so runs are
reproducible; ``seconds_per_step`` only paces it in real time. With ``truth`` (a product
file of the same tasks and team) the simulated cell works at that file's durations and
fails at its rates while the station plans with its own: packs to calibrate the station's
file from (``hrcd calibrate``). Simulators of different
agents in separate processes (``agents``) share the station: where one's event has moved
the station's clock past another's, the other's next event is sent at the station's step.
"""

from __future__ import annotations

import contextlib
import ssl
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from hrcd.product import Product, parse_product, scale_failures
from hrcd.station.link import BehindError, Link, LostError, RefusedError, SimError, refused

__all__ = [
    "BehindError",
    "Link",
    "RefusedError",
    "SimError",
    "SimResult",
    "connect",
    "refused",
    "run_sim",
]

MAX_RACES = 100
"""Starts in a row another simulator's event may overtake before the simulator gives up."""


@dataclass(frozen=True)
class SimResult:
    events: int
    failures: int
    objective: float
    time: int


@dataclass
class _Job:
    task: str
    end: int
    event: str
    screw: int | None


class _Http:
    def __init__(
        self, url: str, token: str, latencies: list[float] | None, cafile: Path | None = None
    ) -> None:
        verify: ssl.SSLContext | bool = True
        if cafile is not None:
            try:
                verify = ssl.create_default_context(cafile=str(cafile))
            except (OSError, ssl.SSLError) as exc:
                raise SimError(f"--cafile {cafile}: not a certificate ({exc})") from None
        self.http = httpx.Client(
            base_url=url.rstrip("/"),
            headers={"Authorization": f"Bearer {token}"},
            timeout=60,
            verify=verify,
        )
        self.latencies = latencies

    def product(self) -> dict[str, Any]:
        return dict(self._check(self.http.get("/api/product")))

    def state(self) -> dict[str, Any]:
        return dict(self._check(self.http.get("/api/state")))

    def next(self, agent: str) -> dict[str, Any]:
        return dict(self._check(self.http.get("/api/next", params={"agent": agent})))

    def event(self, body: dict[str, Any]) -> dict[str, Any]:
        t0 = time.perf_counter()
        r = self.http.post("/api/events", json=body)
        if self.latencies is not None:
            self.latencies.append(time.perf_counter() - t0)
        return dict(self._check(r))

    def new_pack(self) -> None:
        self._check(self.http.post("/api/packs", json={}))

    def close(self) -> None:
        self.http.close()

    @staticmethod
    def _check(r: httpx.Response) -> Any:
        if r.status_code != 200:
            try:
                detail = r.json().get("detail", r.text)
            except ValueError:
                detail = r.text
            message = f"{r.request.method} {r.request.url.path}: {r.status_code} {detail}"
            if r.status_code == 503:
                raise LostError(message)
            raise refused(message) if r.status_code == 409 else SimError(message)
        return r.json()


def _post_at(link: Link, body: dict[str, Any], clock: int) -> tuple[dict[str, Any], int]:
    """Post an event at step ``clock``, or, where simulators of other agents of the same
    station have moved its clock on, at the station's step (the new state and the step)."""
    for _ in range(100):
        try:
            return link.event(body | {"time": clock}), clock
        except BehindError as exc:
            clock = exc.station_time
    raise SimError(f"event: the station's clock keeps moving past step {clock}")


def connect(
    url: str,
    token: str,
    latencies: list[float] | None = None,
    cafile: Path | None = None,
    opcua_cert: Path | None = None,
) -> Link:
    """The link for ``url``: ``http://`` or ``https://`` the HTTP API (``cafile``: the
    certificate or CA to trust), ``opc.tcp://`` the OPC UA server."""
    if url.startswith("opc.tcp://"):
        try:
            from hrcd.station.opcua_client import OpcuaLink
        except ImportError:
            raise SimError("OPC UA needs the opcua extra: pip install -e '.[opcua]'") from None
        return OpcuaLink(url, token, opcua_cert)
    if not url.startswith(("http://", "https://")):
        raise SimError(f"{url}: not a station (http://HOST:PORT or opc.tcp://HOST:PORT)")
    return _Http(url, token, latencies, cafile)


def run_sim(
    url: str,
    token: str,
    *,
    human: bool = False,
    seconds_per_step: float = 0.0,
    seed: int = 0,
    fail_scale: float = 1.0,
    max_steps: int = 100_000,
    latencies: list[float] | None = None,
    packs: int = 1,
    agents: tuple[str, ...] = (),
    truth: Product | None = None,
    cafile: Path | None = None,
    opcua_cert: Path | None = None,
    reconnect: float = 0.0,
) -> SimResult:
    """Work the station at ``url`` to the end of its pack, and of ``packs`` - 1 more after it
    (each started with ``POST /api/packs``); ``latencies`` receives each event's round trip
    in seconds (for the benchmark). The result is the last pack's, with all the events.
    ``reconnect``: a lost station (a restart, a lost session, a 503) is connected to again
    for up to that many seconds, and the pack goes on from its state (the jobs under way
    resumed); 0: a lost station ends the simulation."""
    try:
        client = connect(url, token, latencies, cafile, opcua_cert)
    except SimError:
        if reconnect <= 0:
            raise
        client = _reconnect(None, url, token, latencies, cafile, opcua_cert, reconnect)
    try:
        try:
            about = client.product()
        except Exception as exc:  # not up yet (a restart): wait for it as for a lost one
            if reconnect <= 0 or not _lost(exc):
                raise
            client = _reconnect(client, url, token, latencies, cafile, opcua_cert, reconnect)
            about = client.product()
        station = parse_product(about)
        if truth is not None and (
            [t.id for t in truth.tasks] != [t.id for t in station.tasks]
            or [a.id for a in truth.team] != [a.id for a in station.team]
        ):
            raise SimError(f"--truth: {truth.source} has other tasks or agents than the station")
        product = scale_failures(truth or station, fail_scale)
        team = {a.id: a for a in product.team}
        unknown = [a for a in agents if a not in team]
        if unknown:
            raise SimError(f"--agent: no agent '{unknown[0]}' in the team ({', '.join(team)})")
        if agents:
            mine = tuple(a.id for a in product.team if a.id in agents)
        else:
            mine = tuple(a.id for a in product.team if a.kind == "robot" or human)
        events = failures = 0
        i = 0
        while i < packs:
            try:
                if i and client.state()["finished"]:
                    client.new_pack()
                planned = None if truth is None else station
                r = _loop(client, product, planned, mine, seconds_per_step, seed + i, max_steps)
            except Exception as exc:
                if reconnect <= 0 or not _lost(exc):
                    raise
                client = _reconnect(client, url, token, latencies, cafile, opcua_cert, reconnect)
                continue  # the same pack, from the station's state
            events, failures = events + r.events, failures + r.failures
            i += 1
        return SimResult(events, failures, r.objective, r.time)
    except (httpx.HTTPError, OSError, TimeoutError) as exc:  # a lost station, either link
        hint = ""
        if "CERTIFICATE_VERIFY_FAILED" in str(exc):
            hint = " (trust the station's certificate: --cafile STATION.db.https.pem)"
        raise SimError(f"{url}: {exc or type(exc).__name__}{hint}") from None
    finally:
        client.close()


def _lost(exc: BaseException) -> bool:
    """Whether ``exc`` says the station is gone or cannot write, not that it refused."""
    if isinstance(exc, RefusedError):
        return False
    if isinstance(exc, (LostError, httpx.HTTPError, OSError, TimeoutError, ConnectionError)):
        return True
    return type(exc).__module__.startswith("asyncua")  # the OPC UA session's own errors


def _reconnect(
    old: Link | None,
    url: str,
    token: str,
    latencies: list[float] | None,
    cafile: Path | None,
    opcua_cert: Path | None,
    seconds: float,
) -> Link:
    if old is not None:
        with contextlib.suppress(Exception):  # the old link's server is gone: nothing to close
            old.close()
    deadline = time.monotonic() + seconds
    while True:
        client = None
        try:
            client = connect(url, token, latencies, cafile, opcua_cert)
            client.state()
            return client
        except Exception as exc:
            if client is not None:  # connected, then lost again: its session is gone too
                with contextlib.suppress(Exception):
                    client.close()
            if not _lost(exc) and not isinstance(exc, SimError):
                raise
            if time.monotonic() > deadline:
                raise SimError(f"{url}: lost, and not back within {seconds:g} s") from None
            time.sleep(0.5)


def _loop(
    client: Link,
    product: Product,
    station: Product | None,
    mine: tuple[str, ...],
    seconds_per_step: float,
    seed: int,
    max_steps: int,
) -> SimResult:
    rng = np.random.default_rng(seed)
    humans = any(product.agent(a).kind == "human" for a in mine)
    jobs: dict[str, _Job] = {}
    races = 0
    state = client.state()
    clock = int(state["time"])
    events = failures = 0
    for a in state["active"]:  # jobs under way when this simulator (re)connected
        who = a.get("agent") or a["role"]
        if who in mine:
            jobs[who] = _plan_job(product, who, a["task"], clock, int(a["left"]), rng)
    while not state["finished"]:
        busy = {a.get("agent") or a["role"] for a in state["active"]}
        for who in mine:
            if who in jobs or who in busy:
                continue
            nxt = client.next(who)
            if nxt["action"] != "start":
                continue
            start = {"agent": who, "task": nxt["task"], "event": "start"}
            faulty_before = {f["task"]: f["screws_left"] for f in state["faulty"]}
            try:
                state, clock = _post_at(client, start, clock)
            except RefusedError:
                # another simulator's event came between /api/next and this start and the
                # replan moved the task (or its zone): ask again, from the new state
                races += 1
                if len(mine) == len(product.team) or races > MAX_RACES:
                    raise
                state = client.state()
                continue
            races = 0
            events += 1
            left = next(a["left"] for a in state["active"] if (a.get("agent") or a["role"]) == who)
            if station is not None:  # the real cell's time, not the station's plan
                left = _true_steps(station, product, who, nxt["task"], left, faulty_before)
            jobs[who] = _plan_job(product, who, nxt["task"], clock, left, rng)
        if not jobs:
            if humans and len(mine) == len(product.team):
                raise SimError(f"at step {clock} nobody can start anything (the plan is stuck)")
            time.sleep(max(seconds_per_step, 0.2))  # another agent's turn: wait for it
            state = client.state()
            clock = max(clock, int(state["time"]))
            continue
        end = min(j.end for j in jobs.values())
        if seconds_per_step > 0:
            time.sleep((end - clock) * seconds_per_step)
        state = client.state()
        clock = max(end, int(state["time"]))
        for who in [a for a, j in jobs.items() if j.end == end]:
            job = jobs.pop(who)
            body: dict[str, Any] = {"agent": who, "task": job.task, "event": job.event}
            if job.screw is not None:
                body["screw"] = job.screw
            state, clock = _post_at(client, body, clock)
            events += 1
            failures += job.event == "fail"
        if clock > max_steps:
            raise SimError(f"not finished after {max_steps} steps")
    return SimResult(events, failures, float(state["objective_so_far"]), int(state["time"]))


def _true_steps(
    station: Product, truth: Product, who: str, task: str, left: int, faulty: dict[str, int]
) -> int:
    """A job's steps in the real cell: the station's ``left`` with the station's duration
    of it (a takeover's by the takeover rule) replaced by the real one; a tool change that
    came first stays as the station counted it."""
    from hrcd.planning.midstate import takeover

    def steps(p: Product) -> int:
        spec = p.spec_of(p.task(task), p.agent(who))
        assert spec is not None
        return takeover(p, task, faulty[task], spec).duration if task in faulty else spec.duration

    return max(1, left - steps(station) + steps(truth))


def _plan_job(
    product: Product, who: str, task: str, now: int, left: int, rng: np.random.Generator
) -> _Job:
    """When the job the agent just started ends, and how (a robot's failure draw; ``left``
    the steps the station gave the job, a tool change included)."""
    t = product.task(task)
    agent = product.agent(who)
    spec = product.spec_of(t, agent)
    if agent.kind == "robot" and spec is not None and spec.fail_prob > 0:
        change = max(0, left - spec.duration)
        for unit in range(t.units):
            if rng.random() < spec.fail_prob:
                worked = change + max(1, -(-(unit + 1) * spec.duration // t.units))
                return _Job(task, now + worked, "fail", unit if t.screws else None)
    return _Job(task, now + left, "done", None)
