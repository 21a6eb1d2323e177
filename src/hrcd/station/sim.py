"""``hrcd robot-sim``: a simulated robot (and, with ``human=True``, operator) that works a
station's plan through its HTTP API, so the whole loop runs on one machine.

Each simulated role asks ``/api/next``; on ``start`` it posts the start and works the task
for its duration in steps (a faulty task: the takeover's). The robot's attempt fails on each
unit with the product's ``fail_prob`` (× ``fail_scale``), drawn from ``seed``: then it posts
``fail`` with the screw after the steps it worked, else ``done``. The simulator keeps its own
step clock and sends it as every event's ``time`` (never behind the station's), so runs are
reproducible; ``seconds_per_step`` only paces it in real time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np

from hrcd.product import Product, Role, parse_product, scale_failures

__all__ = ["SimError", "SimResult", "run_sim"]


class SimError(RuntimeError):
    """The station refused something the simulator did, or cannot be reached (one line)."""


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


class _Client:
    def __init__(self, url: str, token: str, latencies: list[float] | None) -> None:
        self.http = httpx.Client(
            base_url=url.rstrip("/"), headers={"Authorization": f"Bearer {token}"}, timeout=60
        )
        self.latencies = latencies

    def get(self, path: str, **params: str) -> Any:
        return self._check(self.http.get(path, params=params))

    def post(self, body: dict[str, Any]) -> Any:
        return self.post_to("/api/events", body)

    def post_to(self, path: str, body: dict[str, Any]) -> Any:
        t0 = time.perf_counter()
        r = self.http.post(path, json=body)
        if self.latencies is not None:
            self.latencies.append(time.perf_counter() - t0)
        return self._check(r)

    @staticmethod
    def _check(r: httpx.Response) -> Any:
        if r.status_code != 200:
            try:
                detail = r.json().get("detail", r.text)
            except ValueError:
                detail = r.text
            raise SimError(f"{r.request.method} {r.request.url.path}: {r.status_code} {detail}")
        return r.json()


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
) -> SimResult:
    """Work the station at ``url`` to the end of its pack, and of ``packs`` - 1 more after it
    (each started with ``POST /api/packs``); ``latencies`` receives each event's round trip
    in seconds (for the benchmark). The result is the last pack's, with all the events."""
    client = _Client(url, token, latencies)
    try:
        product = scale_failures(parse_product(client.get("/api/product")), fail_scale)
        events = failures = 0
        for i in range(packs):
            if i:
                client.post_to("/api/packs", {})
            r = _loop(client, product, human, seconds_per_step, seed + i, max_steps)
            events, failures = events + r.events, failures + r.failures
        return SimResult(events, failures, r.objective, r.time)
    except httpx.HTTPError as exc:
        raise SimError(f"{url}: {exc}") from None
    finally:
        client.http.close()


def _loop(
    client: _Client,
    product: Product,
    human: bool,
    seconds_per_step: float,
    seed: int,
    max_steps: int,
) -> SimResult:
    rng = np.random.default_rng(seed)
    roles: tuple[Role, ...] = ("human", "robot") if human else ("robot",)
    jobs: dict[Role, _Job] = {}
    state = client.get("/api/state")
    clock = int(state["time"])
    events = failures = 0
    while not state["finished"]:
        busy = {a["role"] for a in state["active"]}
        for role in roles:
            if role in jobs or role in busy:
                continue
            nxt = client.get("/api/next", role=role)
            if nxt["action"] != "start":
                continue
            state = client.post(
                {"role": role, "task": nxt["task"], "event": "start", "time": clock}
            )
            events += 1
            left = next(a["left"] for a in state["active"] if a["role"] == role)
            jobs[role] = _plan_job(product, role, nxt["task"], clock, left, rng)
        if not jobs:
            if human:
                raise SimError(f"at step {clock} nobody can start anything (the plan is stuck)")
            time.sleep(max(seconds_per_step, 0.2))  # the operator's turn: wait for them
            state = client.get("/api/state")
            clock = max(clock, int(state["time"]))
            continue
        end = min(j.end for j in jobs.values())
        if seconds_per_step > 0:
            time.sleep((end - clock) * seconds_per_step)
        state = client.get("/api/state")
        clock = max(end, int(state["time"]))
        for role in [r for r, j in jobs.items() if j.end == end]:
            job = jobs.pop(role)
            body: dict[str, Any] = {
                "role": role,
                "task": job.task,
                "event": job.event,
                "time": clock,
            }
            if job.screw is not None:
                body["screw"] = job.screw
            state = client.post(body)
            events += 1
            failures += job.event == "fail"
        if clock > max_steps:
            raise SimError(f"not finished after {max_steps} steps")
    return SimResult(events, failures, float(state["objective_so_far"]), int(state["time"]))


def _plan_job(
    product: Product, role: Role, task: str, now: int, left: int, rng: np.random.Generator
) -> _Job:
    """When the job the role just started ends, and how (the robot's failure draw)."""
    t = product.task(task)
    if role == "robot" and t.robot is not None and t.robot.fail_prob > 0:
        for unit in range(t.units):
            if rng.random() < t.robot.fail_prob:
                worked = max(1, -(-(unit + 1) * t.robot.duration // t.units))
                return _Job(task, now + worked, "fail", unit if t.screws else None)
    return _Job(task, now + left, "done", None)
