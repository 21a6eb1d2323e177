"""The station's OPC UA address space as data: the namespace, the variables of the station
object and of each agent's (name, type, what it holds), the bounds on method arguments,
the endpoint's form, and every variable's value as of one commit. The server
(:mod:`hrcd.station.opcua`) builds its nodes from these, and clients (``robot-sim``,
:mod:`hrcd.station.opcua_client`) find their nodes by them without importing the server.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from asyncua import ua

from hrcd.station.errors import StationError
from hrcd.station.service import Committed, Service

__all__ = [
    "AGENT",
    "APPLICATION_URI",
    "MAX_TEXT",
    "MAX_TIME",
    "NAMESPACE",
    "SERIAL",
    "STATION",
    "OpcuaEndpoint",
    "certificate_files",
    "node_id",
    "parse_endpoint",
    "snapshot",
]

NAMESPACE = "urn:hrcd:station"
APPLICATION_URI = "urn:hrcd:station"

_S, _I, _D, _B = (
    ua.VariantType.String,
    ua.VariantType.Int32,
    ua.VariantType.Double,
    ua.VariantType.Boolean,
)

STATION: tuple[tuple[str, ua.VariantType, str], ...] = (
    ("Product", _S, "the product's name"),
    ("Pack", _I, "the pack's number in the station file"),
    ("Serial", _S, "the pack's serial ('' not given)"),
    ("Note", _S, "the operator's note on the pack"),
    ("Time", _I, "steps since the pack's start, as of its last event"),
    ("StepSeconds", _D, "seconds one step stands for"),
    ("Objective", _D, "J of the pack as planned now (the plan of the rest from what is done)"),
    ("ObjectiveSoFar", _D, "J charged so far"),
    ("Makespan", _I, "the planned makespan in steps"),
    ("Finished", _B, "the pack is taken apart"),
    ("Version", _I, "events accepted on this pack"),
    ("Planner", _S, "policy, cp-sat or done"),
    ("Changes", _S, "what the last replan changed, in words ('; ' between)"),
    ("LastError", _S, "why the last refused NextPack was refused"),
    ("State", _S, "the state as GET /api/state answers it (JSON)"),
    ("ProductFile", _S, "the product as GET /api/product answers it (JSON)"),
)
"""The station object's variables: (name, type, what it holds)."""

AGENT: tuple[tuple[str, ua.VariantType, str], ...] = (
    ("Kind", _S, "human or robot"),
    ("Tool", _S, "the end-effector mounted ('' none)"),
    ("JobState", _S, "Running, AllowedToStart, NotAllowedToStart or Ended"),
    ("CurrentTask", _S, "the task it is doing ('' none)"),
    ("CurrentLeft", _I, "planned steps left of it (-1 none)"),
    ("NextAction", _S, "start, wait or finished (as GET /api/next)"),
    ("NextTask", _S, "the task to start, or the one waited for ('' none)"),
    ("NextTaskName", _S, "that task's name"),
    ("NextTool", _S, "the end-effector that task needs ('' none)"),
    ("NextStart", _I, "its planned start step (-1 none)"),
    ("NextDuration", _I, "its planned steps (-1 none)"),
    ("LastTask", _S, "the task of its last event ('' none this pack)"),
    ("LastJobState", _S, "Ended (done) or Aborted (failed, blocked)"),
    ("LastError", _S, "why its last refused method call was refused"),
)
"""Each agent object's variables."""

MAX_TEXT = 200
MAX_TIME = 10**7
SERIAL = re.compile(r"^[^\x00-\x1f\x7f]{1,100}$")


@dataclass(frozen=True)
class OpcuaEndpoint:
    host: str
    port: int

    @property
    def url(self) -> str:
        return f"opc.tcp://{self.host}:{self.port}"


def parse_endpoint(url: str) -> OpcuaEndpoint:
    """``opc.tcp://HOST:PORT`` (:class:`StationError` for anything else)."""
    parsed = urlparse(url)
    try:
        port = parsed.port
    except ValueError:
        port = None
    if (
        parsed.scheme != "opc.tcp"
        or not parsed.hostname
        or port is None
        or parsed.path not in ("", "/")
    ):
        raise StationError(f"--opcua {url}: not an endpoint (opc.tcp://HOST:PORT expected)")
    return OpcuaEndpoint(parsed.hostname, port)


def node_id(path: str, ns: int) -> ua.NodeId:
    """The node of ``path`` (e.g. ``Station/Agents/robot/Start``) in namespace ``ns``."""
    return ua.NodeId(path, ns)


def certificate_files(db: Path) -> tuple[Path, Path]:
    """The station's certificate (DER) and private key (PEM), beside its file."""
    return db.with_name(db.name + ".opcua.der"), db.with_name(db.name + ".opcua.pem")


def snapshot(service: Service, view: Committed | None = None) -> dict[str, Any]:
    """Every variable's value (by path under ``Station``) as of one commit."""
    view = view or service.committed()
    p, m, state = service.product, view.machine, view.state
    plan = view.planned.plan
    out: dict[str, Any] = {
        "Product": p.name,
        "Pack": int(state["pack"]),
        "Serial": state.get("serial") or "",
        "Note": state.get("note") or "",
        "Time": int(state["time"]),
        "StepSeconds": float(p.step_seconds),
        "Objective": float(plan.objective if plan else state["objective_so_far"]),
        "ObjectiveSoFar": float(state["objective_so_far"]),
        "Makespan": int(plan.makespan if plan else state["time"]),
        "Finished": bool(state["finished"]),
        "Version": int(state["version"]),
        "Planner": str(state["planner"]),
        "Changes": "; ".join(state["changes"]),
        "State": json.dumps(state, sort_keys=True),
    }
    entries = {e.task: e for e in plan.schedule} if plan else {}
    left = {a.get("agent") or a["role"]: int(a["left"]) for a in state["active"]}
    for a in p.team:
        nxt = service.next(agent=a.id, view=view)
        job = m.active.get(a.id)
        task = nxt.get("task") or ""
        entry = entries.get(task)
        if job is not None:
            job_state = "Running"
        elif nxt["action"] == "finished":
            job_state = "Ended"
        else:
            job_state = "AllowedToStart" if nxt["action"] == "start" else "NotAllowedToStart"
        last = view.last.get(a.id)
        prefix = f"Agents/{a.id}/"
        values: dict[str, Any] = {
            "Kind": a.kind,
            "Tool": m.tools.get(a.id) or "",
            "JobState": job_state,
            "CurrentTask": job.task if job else "",
            "CurrentLeft": left.get(a.id, -1),
            "NextAction": nxt["action"],
            "NextTask": task,
            "NextTaskName": p.task(task).name if task else "",
            "NextTool": (p.task(task).tool or "") if task and a.kind == "robot" else "",
            "NextStart": entry.start if entry else -1,
            "NextDuration": entry.end - entry.start if entry else -1,
            "LastTask": last.task if last else "",
            "LastJobState": ""
            if last is None or last.event == "start"
            else ("Ended" if last.event == "done" else "Aborted"),
        }
        out.update({prefix + k: v for k, v in values.items()})
    return out
