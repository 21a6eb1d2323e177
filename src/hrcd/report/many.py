"""The report of a run on many products (``hrcd train --products``): what it trained and
was evaluated on, the zero-shot curve on its held-out products and each evaluation's row."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from hrcd.report.parts import card, esc, figure, table
from hrcd.report.plots import zero_shot_curve
from hrcd.runs import RunError
from hrcd.runs.rundir import POOL_FILE, ZERO_SHOT, ZERO_SHOT_FILE, read_metrics_csv

__all__ = ["many_products_report"]

OWN_HELD_OUT = "the range's own held-out products"


def _pct(x: float) -> str:
    if math.isnan(x):
        return "—"
    return "none (half or more do not finish)" if math.isinf(x) else f"{x:.2%}"


def many_products_report(directory: Path) -> tuple[str, str]:
    """(title, body) of the page."""
    try:
        info: dict[str, Any] = json.loads((directory / POOL_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise RunError(f"{directory / POOL_FILE}: unreadable ({exc})") from None
    if not isinstance(info, dict) or not isinstance(info.get("products"), list):
        raise RunError(f"{directory / POOL_FILE}: not a run's products file")
    rows = read_metrics_csv(directory / ZERO_SHOT_FILE, ZERO_SHOT)
    config = info.get("config") or {}
    held_out = [str(n) for n in info.get("held_out") or []]
    title = (
        f"One policy for many products — {config.get('algo', '?')}, seed {config.get('seed', '?')}"
    )
    body = f"<h1>{esc(title)}</h1>"
    body += (
        f"<p class='sub'>products: <code>{esc(info.get('spec'))}</code>; held out: "
        f"<code>{esc(info.get('held_out_spec') or OWN_HELD_OUT)}</code></p>"
    )
    if rows:
        last = rows[-1]
        body += "<div class='cards'>"
        body += card(f"{int(last['episode']):,}", "episodes trained")
        body += card(str(len(info["products"])), "products trained on")
        body += card(f"{int(last['finished'])} of {len(held_out)}", "held-out products finish")
        body += card(_pct(last["median_gap"]), "median zero-shot gap to J*")
        body += card(_pct(last["worst_gap"]), "worst finished gap")
        body += "</div>"
        body += "<h2>Zero-shot on the held-out products</h2>"
        body += (
            "<p>Every evaluation plans each held-out product (never trained on) with the greedy "
            "policy and compares its J with the product's J* (CP-SAT). The policy file written "
            "is the last one, not the best on this set.</p>"
        )
        body += figure(
            lambda path: zero_shot_curve(
                rows, len(held_out), path, "zero-shot on held-out products"
            ),
            "zero-shot curve",
        )
        body += table(
            ["episode", "finished", "median gap", "worst finished gap", "ε", "loss", "wall s"],
            [
                [
                    f"{int(r['episode']):,}",
                    f"{int(r['finished'])} of {len(held_out)}",
                    _pct(r["median_gap"]),
                    _pct(r["worst_gap"]),
                    f"{r['epsilon']:.3f}",
                    "—" if math.isnan(r["loss"]) else f"{r['loss']:.4g}",
                    f"{r['wall_seconds']:.0f}",
                ]
                for r in rows
            ],
        )
    else:
        body += "<p>No evaluation yet (the run was cut before its first one).</p>"
    body += "<h2>Products</h2>"
    body += table(
        ["trained on (in the order they entered the pool)"], [[n] for n in info["products"]]
    )
    body += table(["held out"], [[n] for n in held_out])
    if config:
        body += "<h2>Settings</h2>"
        body += table(["setting", "value"], [[k, json.dumps(v)] for k, v in sorted(config.items())])
    return title, body
