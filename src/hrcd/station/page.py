"""The operator page: one HTML file, no CDN, no network beyond the station itself.

It asks for the token once (or takes ``#token=...`` from the address) and keeps it in the
browser's session storage; every second it reads ``/api/state`` and ``/api/next`` for each
agent and redraws: an alert while a task waits for a human after a robot's failure or is
blocked for the robots; one panel per team member with its current and next task by name
in large type (the id in small print; a robot's mounted end-effector; for a faulty task
what to do: verify, then the screws left), elapsed time in minutes and seconds, J so far
against the plan's, the rest of the plan as a Gantt chart with one lane per agent and its
tool changes, and what the last replan changed; the pack's serial, typed or scanned. Its
buttons post the operator's events: a human's start and done, a robot's failure (it needs
a human) and a task no robot can do on this pack.
"""

from __future__ import annotations

import html
import json
from importlib import resources

from hrcd.planning.plan import names_agents
from hrcd.product import Product

__all__ = ["operator_page"]


def _asset(name: str) -> str:
    return resources.files("hrcd.station").joinpath("static", name).read_text(encoding="utf-8")


def _panel(agent_id: str, kind: str, label: str, pair: bool) -> str:
    a = html.escape(agent_id)
    title = html.escape(label)
    head = f'<section class="{kind}" id="{a}-panel"><h2>{title}</h2>'
    head += f'<div class="now" id="{a}-now">…</div><div class="next" id="{a}-next"></div>'
    if kind == "human":
        return (
            head + f'<button class="go" id="{a}-start" style="display:none">Start</button>'
            f'<button class="go" id="{a}-done" style="display:none">Done</button></section>'
        )
    screw = "screw" if pair else f"{a}-screw"  # the pair's page keeps its element ids
    blocked = "The robot cannot do this on this pack" if pair else "No robot can do this here"
    return (
        head + f'<button class="warn" id="{a}-fail" style="display:none">Needs the human</button>'
        f'<label>at screw <input id="{screw}" type="number" min="0" value="0" '
        'style="width:4em"></label>'
        f'<button id="{a}-blocked" style="display:none">{blocked}</button></section>'
    )


def operator_page(product: Product) -> str:
    name = html.escape(product.name)
    pair = not names_agents(product)
    team = [
        {"id": a.id, "kind": a.kind, "screw": "screw" if pair else f"{a.id}-screw"}
        for a in product.team
    ]
    tasks = {t.id: {"name": t.name, "screws": t.screws} for t in product.tasks}
    panels = "\n".join(
        _panel(a.id, a.kind, a.kind.capitalize() if pair else f"{a.id} ({a.kind})", pair)
        for a in product.team
    )
    lanes = "human above, robot below" if pair else "one lane per agent, tool changes grey"
    # the team as the script reads it; "</" cannot end the script element early
    data = json.dumps({"team": team, "tasks": tasks, "step": product.step_seconds})
    data = data.replace("</", "<\\/")
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>hrcd station — {name}</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>{_asset("page.css")}</style></head>
<body><header>hrcd station — {name} — pack <span id="pack">1</span>
<span id="serial"></span></header>
<main>
<div class="wide" id="alert" role="alert"></div>
{panels}
<section class="wide"><div class="figures">
<div>elapsed<b id="time">–</b></div><div>J so far<b id="so-far">–</b></div>
<div>planned J now<b id="planned">–</b></div><div>first plan's J<b id="first">–</b></div></div>
<label>serial <input id="serial-in" maxlength="100" placeholder="scan or type"></label>
<button id="label-pack" style="display:none">Set this pack's serial</button>
<button class="go" id="next-pack" style="display:none">Start the next pack</button>
<div id="error"></div></section>
<section class="wide"><h2>The rest of the plan ({lanes})</h2>
<div class="gantt" id="gantt"></div></section>
<section class="wide"><h2>What the last replan changed</h2><ul id="changes"></ul></section>
<section class="wide"><h2>Last events</h2><ul id="recent"></ul></section>
</main><script>const PAGE = {data};
{_asset("page.js")}</script></body></html>
"""
