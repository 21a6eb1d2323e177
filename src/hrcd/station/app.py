"""The station's HTTP interface (FastAPI): the operator page and the robot/PLC JSON API.

| endpoint | does |
|---|---|
| ``GET /`` | the operator page (no token: the page asks for it once) |
| ``GET /docs``, ``GET /openapi.json`` | the API's OpenAPI description |
| ``GET /api/state`` | the mid-disassembly state, ``plan`` (the rest), ``finished`` |
| ``GET /api/next?role=human|robot`` | ``{"action": "start"|"wait"|"finished", "task"}`` |
| ``GET /api/product`` | the product (as a product file would hold it) |
| ``POST /api/packs`` | start the next pack once this one is finished (409 before) |
| ``POST /api/events`` | one event; 200 and the new state, or 409 and why (state unchanged) |

Every ``/api`` request carries ``Authorization: Bearer TOKEN`` (401 otherwise). A body that
is not an event (a missing field, a wrong type) is 422 with one line naming the field.
"""

from __future__ import annotations

import json
import secrets
from typing import Annotated, Any, Literal

from fastapi import Depends, FastAPI, Header, HTTPException, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from hrcd.station.machine import Conflict
from hrcd.station.page import operator_page
from hrcd.station.service import Service
from hrcd.version import __version__

__all__ = ["create_app"]


class EventBody(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    role: Literal["human", "robot"]
    task: str = Field(max_length=200)
    event: Literal["start", "done", "fail", "blocked"]
    screw: int | None = Field(None, ge=0, le=1000)
    time: int | None = Field(None, ge=0, le=10**7)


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


def create_app(service: Service, token: str) -> FastAPI:
    app = FastAPI(
        title="hrcd station",
        version=__version__,
        description="Live plan of a human-robot disassembly: state, next task, events.",
    )

    def authorized(authorization: Annotated[str | None, Header()] = None) -> None:
        scheme, _, given = (authorization or "").partition(" ")
        if scheme.lower() != "bearer" or not secrets.compare_digest(given.strip(), token):
            raise HTTPException(
                401,
                "missing or wrong token (Authorization: Bearer TOKEN)",
                headers={"WWW-Authenticate": "Bearer"},
            )

    @app.exception_handler(RequestValidationError)
    async def one_line(_: Request, exc: RequestValidationError) -> JSONResponse:
        err = exc.errors()[0]
        where = ".".join(str(x) for x in err.get("loc", ()) if x != "body") or "body"
        return JSONResponse({"detail": f"{where}: {err.get('msg', 'invalid')}"}, status_code=422)

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def page() -> str:
        return operator_page(service.product.name)

    @app.get("/api/state", dependencies=[Depends(authorized)])
    def state() -> dict[str, Any]:
        return service.state()

    @app.get("/api/product", dependencies=[Depends(authorized)])
    def product() -> dict[str, Any]:
        return service.product.to_dict()

    @app.get("/api/next", dependencies=[Depends(authorized)])
    def next_task(role: Annotated[Literal["human", "robot"], Query()]) -> dict[str, Any]:
        return service.next(role)

    @app.post("/api/events", dependencies=[Depends(authorized)])
    def events(body: EventBody) -> dict[str, Any]:
        try:
            return service.post(body.model_dump())
        except Conflict as exc:
            raise HTTPException(409, str(exc)) from None

    app.add_middleware(_BodyLimit)

    @app.post("/api/packs", dependencies=[Depends(authorized)])
    def next_pack() -> dict[str, Any]:
        try:
            return service.next_pack()
        except Conflict as exc:
            raise HTTPException(409, str(exc)) from None

    return app
