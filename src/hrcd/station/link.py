"""How ``hrcd robot-sim`` talks to a station, whichever interface: the link's protocol and
the errors a station's refusals become (the HTTP link is in :mod:`hrcd.station.sim`, the
OPC UA one in :mod:`hrcd.station.opcua_client`)."""

from __future__ import annotations

import re
from typing import Any, Protocol

__all__ = ["BEHIND", "BehindError", "Link", "LostError", "RefusedError", "SimError", "refused"]


class SimError(RuntimeError):
    """The station refused something the simulator did, or cannot be reached (one line)."""


class LostError(SimError):
    """The station cannot be reached, or its session is gone (a restart): reconnect."""


class RefusedError(SimError):
    """The station refused an event as not fitting its state (HTTP 409, OPC UA
    BadInvalidState)."""


class BehindError(RefusedError):
    """Another simulator's event moved the station's clock past this one's."""

    def __init__(self, message: str, station_time: int) -> None:
        super().__init__(message)
        self.station_time = station_time


BEHIND = re.compile(r"time \d+ is before the station's time (\d+)")


class Link(Protocol):
    """How the simulator talks to a station: its HTTP API or its OPC UA server."""

    def product(self) -> dict[str, Any]: ...
    def state(self) -> dict[str, Any]: ...
    def next(self, agent: str) -> dict[str, Any]: ...
    def event(self, body: dict[str, Any]) -> dict[str, Any]:
        """Post one event and answer the new state (:class:`SimError` when it is refused,
        :class:`BehindError` when the station's clock is past its time)."""
        ...

    def new_pack(self) -> None: ...
    def close(self) -> None: ...


def refused(message: str) -> RefusedError:
    """The error for a refused event's message (a :class:`BehindError` where it says the
    station's clock has moved on)."""
    behind = BEHIND.search(message)
    return BehindError(message, int(behind.group(1))) if behind else RefusedError(message)
