"""Numbers as people read them in tables and messages."""

from __future__ import annotations

import math

__all__ = ["fmt_num"]


def fmt_num(x: float) -> str:
    """A cost or objective as a short number (integers without '.0')."""
    if math.isfinite(x) and abs(x - round(x)) < 1e-9:
        return str(round(x))
    return f"{x:.6g}"
