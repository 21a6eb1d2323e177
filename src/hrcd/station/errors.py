"""The station's one-line errors (importable without the station's extra)."""

from __future__ import annotations

__all__ = ["StationError"]


class StationError(ValueError):
    """A station file or token file that cannot be used; the message is one line."""
