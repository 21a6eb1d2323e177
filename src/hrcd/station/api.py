"""The station's HTTP interface (FastAPI): the operator page and the robot/PLC JSON API.

| endpoint | does |
|---|---|
| ``GET /`` | the operator page (no token: the page asks for it once) |
| ``GET /docs``, ``GET /openapi.json`` | the API's OpenAPI description |
| ``GET /api/state`` | the mid-disassembly state, ``plan`` (the rest), ``finished`` |
| ``GET /api/next?agent=ID`` | ``{"action": "start"|"wait"|"finished", "task"}`` |
| ``GET /api/product`` | the product (as a product file would hold it) |
| ``POST /api/packs`` | ``{"serial", "note"}``: the next pack once this one is finished |
| ``POST /api/events`` | one event; 200 and the new state, or 409 and why (state unchanged) |

``POST /api/packs`` before the current pack's first event labels that one instead (and 409
while a pack is under way). ``/api/next`` takes ``role=human|robot`` instead of ``agent``
where the team has one agent of that kind (the pair's agents are ``human`` and ``robot``).
Every ``/api`` request carries ``Authorization: Bearer TOKEN`` (401 otherwise; the OpenAPI
description declares it as a bearer security scheme). A body that is not an event (a
missing field, a wrong type) is 422 with one line naming the field. Every route's answer
has its schema in ``/openapi.json`` (the models below).
"""

from __future__ import annotations

import json
import secrets
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, FastAPI, HTTPException, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, ConfigDict, Field
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from hrcd.basics.version import __version__
from hrcd.station.credentials import LEGACY, Backoff, Credential, Credentials, Forbidden
from hrcd.station.errors import Unavailable
from hrcd.station.machine import Conflict
from hrcd.station.page import operator_page
from hrcd.station.service import Service
from hrcd.station.tls import is_loopback

__all__ = ["create_app"]


class EventBody(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    role: Literal["human", "robot"] | None = Field(
        None, description="the agent's kind (enough where the team has one of it)"
    )
    agent: str | None = Field(None, max_length=200, description="the team member's id")
    task: str = Field(max_length=200)
    event: Literal["start", "done", "fail", "blocked"]
    screw: int | None = Field(None, ge=0, le=1000)
    time: int | None = Field(None, ge=0, le=10**7)


class PackBody(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    serial: str | None = Field(
        None,
        min_length=1,
        max_length=100,
        pattern=r"^[^\x00-\x1f\x7f]+$",
        description="the pack's serial, as scanned or typed",
    )
    note: str | None = Field(None, max_length=1000, description="the operator's note")


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ScheduledOut(_Out):
    task: str
    role: Literal["human", "robot"]
    agent: str | None = Field(None, description="the team member (a team product's plan)")
    start: int
    end: int


class ToolChangeOut(_Out):
    agent: str
    tool: str
    start: int
    end: int


class PlanOut(_Out):
    """A plan as the plan JSON holds it: J, its parts and the schedule."""

    product: str
    objective: float
    total_cost: float
    makespan: int
    optimal: bool
    bound: float | None = None
    schedule: list[ScheduledOut]
    tool_changes: list[ToolChangeOut] | None = None


class ActiveOut(_Out):
    task: str
    role: Literal["human", "robot"]
    agent: str | None = Field(None, description="the team member doing it (a team product)")
    left: int = Field(description="steps left of the running task")


class FaultyOut(_Out):
    task: str
    screws_left: int


class RecentOut(_Out):
    agent: str = Field(description="the team member (the pair's: human or robot)")
    task: str
    event: Literal["start", "done", "fail", "blocked"]
    time: int
    sender: str | None = Field(description="the credential that sent it")


class StateOut(_Out):
    """The mid-disassembly state, the plan of the rest and what the last event changed."""

    time: int = Field(description="steps since the start of the pack")
    cost: float = Field(description="cost charged so far")
    done: list[str]
    active: list[ActiveOut]
    faulty: list[FaultyOut] = Field(description="tasks a robot failed on, for a human")
    tools: dict[str, str] | None = Field(
        None, description="the end-effector each robot has mounted (a team product)"
    )
    plan: PlanOut | None = Field(description="the whole pack's plan from now (None: finished)")
    finished: bool
    planner: Literal["policy", "cp-sat", "done"]
    expected_objective: float | None = Field(
        description="E[J] under the exact expected-cost policy (None: planned by CP-SAT)"
    )
    blocked: list[str] = Field(description="tasks the robot cannot do on this pack")
    objective_so_far: float
    first_plan_objective: float = Field(description="J of the pack's first plan")
    changes: list[str] = Field(description="what the last replan changed, in words")
    version: int = Field(description="events accepted on this pack")
    pack: int
    serial: str | None = Field(None, description="the pack's serial (None: not given)")
    note: str | None = None
    recent: list[RecentOut] = Field(
        default_factory=list, description="the pack's last events, newest first"
    )


class NextOut(_Out):
    action: Literal["start", "wait", "finished"]
    task: str | None = Field(description="the task to start, or the one waited for")
    doing: str | None = Field(None, description="the task the agent is still doing")


class ProductOut(BaseModel):
    """The product as a product file holds it (docs/products.md)."""

    model_config = ConfigDict(extra="allow")

    name: str
    time_cost: float
    step_seconds: float
    tasks: list[dict[str, Any]]


MAX_BODY_BYTES = 64 * 1024
"""An event is a few hundred bytes; anything much larger is refused before it is parsed."""


class _BodyLimit:
    """Pure ASGI middleware: 413 for a request body over ``MAX_BODY_BYTES`` (declared or
    streamed), so a huge body is never read into memory."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers", ())).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > MAX_BODY_BYTES):
            await _too_large(send)
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > MAX_BODY_BYTES:
                raise _BodyTooLargeError
            return message

        try:
            await self.app(scope, limited, send)
        except _BodyTooLargeError:
            await _too_large(send)


class _BodyTooLargeError(Exception):
    pass


async def _too_large(send: Send) -> None:
    body = json.dumps({"detail": f"body larger than {MAX_BODY_BYTES} bytes"}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [(b"content-type", b"application/json")],
        }
    )
    await send({"type": "http.response.body", "body": body})


BEARER = HTTPBearer(auto_error=False, description="the station's token (its token file)")
"""At module level: FastAPI reads the routes' annotations in the module's namespace."""


@dataclass(frozen=True)
class _Auth:
    token: str
    credentials: Credentials | None
    backoff: Backoff


def _authorized(
    request: Request,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)],
) -> Credential:
    """The credential a request carries (401 without one; 429 while its client is locked
    out after failed attempts, unless the token was verified before)."""
    auth: _Auth = request.app.state.auth
    given = bearer.credentials.strip() if bearer is not None else ""
    client = request.client.host if request.client is not None else "?"
    if auth.credentials is None:
        match = secrets.compare_digest(given.encode(), auth.token.encode())
        found = Credential(LEGACY, "admin") if match else None
    else:
        # a process on the station's own machine is not slowed: it could read the station
        # file anyway; clients on the network are
        wait = 0.0 if is_loopback(client) else auth.backoff.locked_for(client)
        if wait > 0 and not auth.credentials.known(given):
            raise HTTPException(
                429,
                f"too many failed authentications from {client}: wait {wait:.0f} s",
                headers={"Retry-After": str(max(1, round(wait)))},
            )
        found = auth.credentials.verify(given) if given else None
    if found is None:
        if not is_loopback(client):
            auth.backoff.failed(client)
        raise HTTPException(
            401,
            "missing, wrong or revoked token (Authorization: Bearer TOKEN)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return found


Sender = Annotated[Credential, Depends(_authorized)]

_REFUSALS: tuple[tuple[type[Exception], int], ...] = ((Conflict, 409), (Forbidden, 403))
_REFUSALS += ((Unavailable, 503),)


def _answered(change: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """A change's new state, or its refusal as the HTTP status that says why."""
    try:
        return change()
    except (Conflict, Forbidden, Unavailable) as exc:
        code = next(code for kind, code in _REFUSALS if isinstance(exc, kind))
        raise HTTPException(code, str(exc)) from None


def create_app(service: Service, token: str, credentials: Credentials | None = None) -> FastAPI:
    """The station's app: ``token`` alone (every request that carries it may do all), or
    the station file's ``credentials`` with their roles (the token among them)."""
    app = FastAPI(
        title="hrcd station",
        version=__version__,
        description="Live plan of a human-robot disassembly: state, next task, events.",
    )

    app.state.auth = _Auth(token, credentials, Backoff())

    @app.exception_handler(RequestValidationError)
    async def one_line(_: Request, exc: RequestValidationError) -> JSONResponse:
        err = exc.errors()[0]
        where = ".".join(str(x) for x in err.get("loc", ()) if x != "body") or "body"
        return JSONResponse({"detail": f"{where}: {err.get('msg', 'invalid')}"}, status_code=422)

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def page() -> str:
        return operator_page(service.product)

    api = APIRouter(prefix="/api", dependencies=[Depends(_authorized)])
    conflict: dict[int | str, dict[str, Any]] = {
        409: {"description": "the event or request does not fit the state"}
    }
    forbidden: dict[int | str, dict[str, Any]] = {
        403: {"description": "the credential may not do this (its role, its agent)"}
    }
    # unset fields stay out of the answers (a plan without a bound, a wait without "doing")
    shape: dict[str, Any] = {"response_model_exclude_unset": True}

    @api.get("/state", response_model=StateOut, **shape)
    def state() -> dict[str, Any]:
        """The last committed state: it answers at once, also while a replan runs."""
        return service.state()

    @api.get("/product", response_model=ProductOut, **shape)
    def product() -> dict[str, Any]:
        return service.product.to_dict()

    @api.get("/next", response_model=NextOut, responses=conflict, **shape)
    def next_task(
        role: Annotated[Literal["human", "robot"] | None, Query()] = None,
        agent: Annotated[str | None, Query(max_length=200)] = None,
    ) -> dict[str, Any]:
        """What an agent should do now: start a task, wait, or nothing (finished)."""
        try:
            return service.next(role, agent)
        except Conflict as exc:
            raise HTTPException(409, str(exc)) from None

    @api.post("/events", response_model=StateOut, responses=conflict | forbidden, **shape)
    def events(body: EventBody, sender: Sender) -> dict[str, Any]:
        """One event; the new state once it is re-planned and committed."""
        return _answered(lambda: service.post(body.model_dump(), sender))

    @api.post("/packs", response_model=StateOut, responses=conflict | forbidden, **shape)
    def next_pack(sender: Sender, body: PackBody | None = None) -> dict[str, Any]:
        """Start the next pack of the same product with its serial (409 before this one is
        finished); before the current pack's first event, label that one."""
        labels = body or PackBody()
        return _answered(lambda: service.next_pack(labels.serial, labels.note, sender))

    app.include_router(api)
    app.add_middleware(_BodyLimit)
    return app
