"""The station's one-line errors (importable without the station's extra)."""

from __future__ import annotations

__all__ = ["StationError", "Unavailable"]


class StationError(ValueError):
    """A station file or token file that cannot be used; the message is one line."""


class Unavailable(StationError):  # noqa: N818 (the HTTP status's name)
    """The station file cannot be written now (a full disk, a read-only file): the event
    or request was not recorded and nothing changed; it can be sent again (HTTP 503)."""
