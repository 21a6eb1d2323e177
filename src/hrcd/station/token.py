"""The station's bearer token: read from its file, or made and written there (mode 0600)."""

from __future__ import annotations

import os
import secrets
from pathlib import Path

from hrcd.station.errors import StationError

__all__ = ["load_or_create_token", "read_token"]


def read_token(path: Path) -> str:
    try:
        token = path.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise StationError(f"{path}: cannot read the token ({exc})") from None
    if not token or any(c.isspace() for c in token):
        raise StationError(f"{path}: not a token (one word expected)")
    return token


def load_or_create_token(path: Path) -> str:
    """The token in ``path``; a new random one written there if the file does not exist."""
    if path.exists():
        return read_token(path)
    token = secrets.token_urlsafe(24)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(token + "\n")
    except OSError as exc:
        raise StationError(f"{path}: cannot write the token ({exc.strerror})") from None
    return token
