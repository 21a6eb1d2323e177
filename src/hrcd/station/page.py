"""The operator page: one HTML file, no CDN, no network beyond the station itself.

It asks for the token once (or takes ``#token=...`` from the address) and keeps it in the
browser's session storage; every second it reads ``/api/state`` and ``/api/next`` and
redraws: the human's and the robot's current and next task in large type, elapsed time,
J so far against the plan's, the rest of the plan as a Gantt chart, and what the last
replan changed. Its buttons post the operator's events.
"""

from __future__ import annotations

import html
from importlib import resources

__all__ = ["operator_page"]


def _asset(name: str) -> str:
    return resources.files("hrcd.station").joinpath("static", name).read_text(encoding="utf-8")


def operator_page(product_name: str) -> str:
    name = html.escape(product_name)
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>hrcd station — {name}</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>{_asset("page.css")}</style></head>
<body><header>hrcd station — {name} — pack <span id="pack">1</span></header>
<main>
<section class="human"><h2>Human</h2><div class="now" id="human-now">…</div>
<div class="next" id="human-next"></div>
<button class="go" id="human-start" style="display:none">Start</button>
<button class="go" id="human-done" style="display:none">Done</button></section>
<section class="robot"><h2>Robot</h2><div class="now" id="robot-now">…</div>
<div class="next" id="robot-next"></div>
<button class="warn" id="robot-fail" style="display:none">Needs the human</button>
<label>at screw <input id="screw" type="number" min="0" value="0" style="width:4em"></label>
<button id="robot-blocked" style="display:none">The robot cannot do this on this pack</button>
</section>
<section class="wide"><div class="figures">
<div>elapsed (steps)<b id="time">–</b></div><div>J so far<b id="so-far">–</b></div>
<div>planned J now<b id="planned">–</b></div><div>first plan's J<b id="first">–</b></div></div>
<button class="go" id="next-pack" style="display:none">Start the next pack</button>
<div id="error"></div></section>
<section class="wide"><h2>The rest of the plan (human above, robot below)</h2>
<div class="gantt" id="gantt"></div></section>
<section class="wide"><h2>What the last replan changed</h2><ul id="changes"></ul></section>
</main><script>{_asset("page.js")}</script></body></html>
"""
