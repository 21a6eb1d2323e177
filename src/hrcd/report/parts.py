"""The pieces every report page is made of: the inline style sheet, escaped text, tables,
embedded PNG figures, cards and the page around them (no script, no external link)."""

from __future__ import annotations

import base64
import html
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from hrcd.basics.version import __version__

__all__ = ["STYLE", "card", "esc", "figure", "page", "png", "table"]


STYLE = """
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; color: #1d2330;
       max-width: 1180px; margin: 0 auto; padding: 24px 32px 64px; background: #fbfbfd; }
h1 { font-size: 26px; margin-bottom: 0; } h2 { margin-top: 38px; border-bottom: 2px solid #dde;
     padding-bottom: 4px; } h3 { margin-bottom: 6px; }
.sub { color: #5a6275; margin-top: 4px; }
.cards { display: flex; gap: 14px; flex-wrap: wrap; margin: 18px 0; }
.card { background: #fff; border: 1px solid #e1e4ec; border-radius: 8px; padding: 10px 16px;
        min-width: 150px; } .card b { display: block; font-size: 22px; }
.card span { color: #5a6275; font-size: 13px; }
table { border-collapse: collapse; margin: 8px 0 14px; background: #fff; font-size: 13.5px; }
th, td { border: 1px solid #e1e4ec; padding: 4px 9px; text-align: left; vertical-align: top; }
th { background: #f0f2f7; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
img { max-width: 100%; border: 1px solid #e1e4ec; border-radius: 6px; background: #fff; }
.ok { color: #1b7f3b; font-weight: 600; } .bad { color: #b3261e; font-weight: 600; }
footer { margin-top: 48px; color: #7a8194; font-size: 12.5px; }
"""


def esc(x: object) -> str:
    return html.escape(str(x))


def table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def figure(draw: Callable[[Path], None], alt: str) -> str:
    """Draw a PNG with ``draw(path)`` and return it as an <img> with a data: URI."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "figure.png"
        draw(path)
        return png(path, alt)


def png(path: Path, alt: str) -> str:
    """A PNG file as an <img> with a data: URI."""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<p><img alt="{esc(alt)}" src="data:image/png;base64,{data}"></p>'


def card(value: str, label: str) -> str:
    return f'<div class="card"><b>{esc(value)}</b><span>{esc(label)}</span></div>'


def page(title: str, body: str) -> str:
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{esc(title)}</title><style>{STYLE}</style></head><body>{body}"
        f"<footer>Written by hrcd {esc(__version__)} (hrcd report). Self-contained: no "
        "network, no scripts.</footer></body></html>\n"
    )
