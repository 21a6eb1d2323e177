"""The station, for real: uvicorn started here on 127.0.0.1, driven over HTTP with httpx,
its SQLite file surviving a kill -9."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from helpers.stations import Station, chrome, free_port, robot_sim, served
from hrcd import load_product
from hrcd.product import Product

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"


def _hrcd(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hrcd", *args], capture_output=True, text=True, timeout=timeout
    )


def _cover_removed(st: Station) -> None:
    """The first task of the paper module, done by the human in steps 0–2."""
    for event, t in (("start", 0), ("done", 2)):
        assert (
            st.post(role="human", task="remove_upper_cover", event=event, time=t).status_code == 200
        )


@pytest.fixture()
def station(tmp_path: Path) -> Iterator[Station]:
    yield from served(tmp_path)


def _expected_j(product: Product, events: list[dict[str, Any]]) -> float:
    """J as the events imply it, written out from the product (not from hrcd.station)."""
    cost, end, faulty, started = 0.0, 0, {}, {}
    for e in events:
        t = product.task(e["task"])
        units = max(1, t.screws)
        if e["event"] == "start":
            if e["task"] in faulty:
                h = t.human
                assert h is not None
                left = faulty.pop(e["task"])
                cost += h.verify_cost + h.cost * left / units
            else:
                spec = t.spec(e["role"])
                assert spec is not None
                cost += spec.cost
                started[e["task"]] = spec.cost
        elif e["event"] == "fail":
            k = e.get("screw") or 0
            cost -= started[e["task"]] * (1 - (k + 1) / units)
            faulty[e["task"]] = units - k
        end = max(end, e["time"])
    return cost + product.time_cost * end


def _drive(st: Station, fail: str, block: str) -> list[dict[str, Any]]:
    """Both roles follow /api/next with their own step clock; the robot fails on ``fail``
    at screw 0, and ``block`` is reported blocked before the robot reaches it."""
    sent: list[dict[str, Any]] = []
    jobs: dict[str, tuple[str, int, str]] = {}
    clock, blocked = 0, False
    for _ in range(200):
        state = st.state()
        if state["finished"]:
            return sent
        if not blocked:
            r = st.post(role="human", task=block, event="blocked", time=clock)
            assert r.status_code == 200, r.text
            blocked = True
        for role in ("human", "robot"):
            if role in jobs:
                continue
            nxt = st.http.get("/api/next", params={"role": role}).json()
            if nxt["action"] != "start":
                continue
            r = st.post(role=role, task=nxt["task"], event="start", time=clock)
            assert r.status_code == 200, r.text
            sent.append({"role": role, "task": nxt["task"], "event": "start", "time": clock})
            left = next(a["left"] for a in r.json()["active"] if a["role"] == role)
            if role == "robot" and nxt["task"] == fail:
                jobs[role] = (nxt["task"], clock + 1, "fail")
            else:
                jobs[role] = (nxt["task"], clock + left, "done")
        end = min(j[1] for j in jobs.values())
        clock = end
        for role in [r for r, j in jobs.items() if j[1] == end]:
            task, _, kind = jobs.pop(role)
            body: dict[str, Any] = {"role": role, "task": task, "event": kind, "time": clock}
            if kind == "fail":
                body["screw"] = 0
            r = st.post(**body)
            assert r.status_code == 200, r.text
            sent.append(body)
    raise AssertionError("the disassembly did not finish")


@pytest.mark.slow
def test_a_whole_disassembly_with_a_failure_and_a_blocked_task(station: Station) -> None:
    product = load_product(PAPER)
    first = station.state()
    assert first["plan"]["objective"] == pytest.approx(155.2) and not first["finished"]
    events = _drive(station, fail="loosen_m6_screws", block="loosen_m4_screws")
    final = station.state()
    assert final["finished"] and final["plan"] is None
    assert final["blocked"] == ["loosen_m4_screws"]
    assert final["objective_so_far"] == pytest.approx(_expected_j(product, events))
    roles = {(e["task"], e["role"]) for e in events if e["event"] == "start"}
    assert ("loosen_m6_screws", "robot") in roles and ("loosen_m6_screws", "human") in roles
    assert ("loosen_m4_screws", "robot") not in roles  # blocked: the human did it
    assert station.http.get("/api/next", params={"role": "robot"}).json()["action"] == "finished"

    # kill -9 and restart on the same file: the same state, the same (empty) plan
    station.kill()
    station.start()
    assert station.state() == final
    replay = _hrcd("station", "--replay", str(station.db))
    assert replay.returncode == 0, replay.stderr
    assert f"realized J = {final['objective_so_far']:.2f}" in replay.stdout
    assert "the first plan's J = 155.20" in replay.stdout


@pytest.mark.slow
def test_restart_mid_disassembly_keeps_state_and_plan(station: Station) -> None:
    for body in (
        {"role": "human", "task": "remove_upper_cover", "event": "start", "time": 0},
        {"role": "human", "task": "remove_upper_cover", "event": "done", "time": 2},
        {"role": "robot", "task": "loosen_m6_screws", "event": "start", "time": 2},
        {"role": "robot", "task": "loosen_m6_screws", "event": "fail", "screw": 1, "time": 4},
        {"role": "human", "task": "loosen_m6_screws", "event": "start", "time": 4},
    ):
        assert station.post(**body).status_code == 200
    assert station.post(role="human", task="loosen_m4_screws", event="blocked").status_code == 200
    before = station.state()
    assert before["active"] == [{"task": "loosen_m6_screws", "role": "human", "left": 2}]
    assert before["changes"], "blocking a task moves the plan"
    station.kill()
    station.start()
    assert station.state() == before


@pytest.mark.slow
def test_tokens_conflicts_and_bad_bodies(station: Station) -> None:
    assert (station.token_file.stat().st_mode & 0o777) == 0o600
    for path in ("/", "/docs", "/openapi.json"):
        assert httpx.get(station.url + path).status_code == 200
    page = httpx.get(station.url + "/").text
    assert "http://" not in page.replace(station.url, "") and "https://" not in page  # no CDN
    for method, path in (
        ("GET", "/api/state"),
        ("GET", "/api/next?role=human"),
        ("POST", "/api/events"),
        ("GET", "/api/product"),
    ):
        for headers in ({}, {"Authorization": "Bearer nope"}, {"Authorization": station.token}):
            r = httpx.request(method, station.url + path, headers=headers, json={})
            assert r.status_code == 401, (path, headers)
    before = station.state()
    conflicts = [
        ({"role": "human", "task": "nope", "event": "start"}, "unknown task"),
        ({"role": "human", "task": "remove_pcb", "event": "start"}, "not available"),
        ({"role": "robot", "task": "remove_upper_cover", "event": "done"}, "not doing"),
        ({"role": "robot", "task": "remove_upper_cover", "event": "fail"}, "not doing"),
        ({"role": "human", "task": "remove_upper_cover", "event": "fail"}, "only the robot"),
    ]
    for body, needle in conflicts:
        r = station.post(**body)
        assert r.status_code == 409 and needle in r.json()["detail"], (body, r.text)
        assert "\n" not in r.json()["detail"]
        assert station.state() == before  # nothing changed
    _cover_removed(station)
    again = station.post(role="human", task="remove_upper_cover", event="done", time=3)
    assert again.status_code == 409 and "done already" in again.json()["detail"]
    back = station.post(role="robot", task="loosen_m6_screws", event="start", time=1)
    assert back.status_code == 409 and "before the station's time" in back.json()["detail"]
    robot_cannot = station.post(role="robot", task="remove_pcb", event="blocked", time=2)
    assert robot_cannot.status_code == 200  # a task the robot never could: stays the human's
    for body in (
        {"role": "cat", "task": "x", "event": "start"},
        {"task": "x"},
        {"role": "human", "task": "x", "event": "start", "time": "3"},
        {"role": "human", "task": "x", "event": "start", "extra": 1},
    ):
        r = station.post(**body)
        assert r.status_code == 422 and "\n" not in r.json()["detail"], body


@pytest.mark.slow
def test_simulated_robot_and_operator_finish_the_plan(station: Station) -> None:
    out = _hrcd(
        "robot-sim",
        station.url,
        "--token-file",
        str(station.token_file),
        "--human-sim",
        "--seed",
        "3",
        "--fail-scale",
        "4",
    )
    assert out.returncode == 0, out.stderr
    final = station.state()
    assert final["finished"]
    assert f"J = {final['objective_so_far']:.2f}" in out.stdout
    failures = int(out.stdout.split(" robot failure")[0].rsplit(" ", 1)[1])
    assert failures >= 1  # p = 0.2 per screw, seed 3: the loop went through a takeover
    assert math.isfinite(final["objective_so_far"]) and final["objective_so_far"] > 155.2

    # pack after pack: the next one only once this one is finished; the file keeps them all
    more = _hrcd(
        "robot-sim",
        station.url,
        "--token-file",
        str(station.token_file),
        "--human-sim",
        "--packs",
        "3",
        "--seed",
        "5",
    )  # pack 1 is finished: it starts packs 2 and 3 and works them
    assert more.returncode == 0, more.stderr
    done3 = station.state()
    assert done3["pack"] == 3 and done3["finished"]
    fresh = station.http.post("/api/packs", json={})
    assert fresh.status_code == 200 and fresh.json()["pack"] == 4
    assert not fresh.json()["finished"] and fresh.json()["done"] == []
    early = station.http.post("/api/packs", json={})
    assert early.status_code == 409 and "pack 4 is not finished" in early.json()["detail"]
    after = station.state()
    station.kill()
    station.start()
    assert station.state() == after
    replay = _hrcd("station", "--replay", str(station.db))
    assert replay.returncode == 0, replay.stderr
    assert replay.stdout.count("realized J") == 3 and "pack 4: not finished" in replay.stdout


@pytest.mark.slow
def test_station_errors_are_one_line(tmp_path: Path, station: Station) -> None:
    busy = _hrcd("station", str(PAPER), "--db", str(tmp_path / "b.db"), "--port", str(station.port))
    assert busy.returncode == 2 and "cannot listen" in busy.stderr and busy.stderr.count("\n") == 1
    twice = _hrcd("station", str(PAPER), "--db", str(station.db), "--port", str(free_port()))
    assert twice.returncode == 2 and "served by another station" in twice.stderr, twice.stderr
    other = tmp_path / "other.yaml"
    other.write_text((ROOT / "examples" / "pack_top_cover.yaml").read_text())
    station.kill(signal.SIGTERM)  # the lock goes with the process
    wrong = _hrcd("station", str(other), "--db", str(station.db), "--port", str(free_port()))
    assert wrong.returncode == 2 and "for 'Samsung" in wrong.stderr, wrong.stderr
    station.start()
    junk = tmp_path / "junk.db"
    junk.write_text("not sqlite at all " * 100)
    bad = _hrcd("station", str(PAPER), "--db", str(junk), "--port", str(free_port()))
    assert (
        bad.returncode == 2 and "not a station file" in bad.stderr and "Traceback" not in bad.stderr
    )
    missing = _hrcd("station", "--replay", str(tmp_path / "none.db"))
    assert missing.returncode == 2 and "no such station file" in missing.stderr
    unreachable = _hrcd(
        "robot-sim", f"http://127.0.0.1:{free_port()}", "--token-file", str(station.token_file)
    )
    assert unreachable.returncode == 2 and unreachable.stderr.count("\n") == 1
    assert json.loads(station.http.get("/api/product").text)["name"].startswith("Samsung")


@pytest.mark.slow
def test_fuzzed_events_are_refused_and_change_nothing(station: Station) -> None:
    """1,000 random invalid or malformed requests: every one a 4xx with a one-line reason,
    the server keeps serving, the state is unchanged; a huge body is refused unread."""
    import random

    rng = random.Random(7)
    assert (
        station.post(role="human", task="remove_upper_cover", event="start", time=0).status_code
        == 200
    )
    before = station.state()
    tasks = [t.id for t in load_product(PAPER).tasks] + ["", "x" * 300, "../../etc", "🔧"]
    values: list[Any] = [None, True, -1, 0, 3, 10**12, 1.5, "1", [], {}, "start", "robot"]
    statuses: dict[int, int] = {}
    for _ in range(1000):
        kind = rng.random()
        if kind < 0.15:  # not JSON, or not an object
            content = rng.choice([b"{", b"[]", b"null", b"\xff\xfe", b'{"role": "human"', b"42"])
            r = station.http.post(
                "/api/events", content=content, headers={"Content-Type": "application/json"}
            )
        else:
            body: dict[str, Any] = {
                "role": rng.choice(["human", "robot", "cat", None]),
                "task": rng.choice(tasks),
                "event": rng.choice(["start", "done", "fail", "blocked", "explode"]),
            }
            for key in ("screw", "time", "extra"):
                if rng.random() < 0.4:
                    body[key] = rng.choice(values)
            # and one thing that makes it invalid for sure
            breaker = rng.randrange(9)
            if breaker >= 7:  # well formed, but it does not fit: the human is busy at step 0
                body = rng.choice(
                    [
                        {"role": "robot", "task": rng.choice(tasks[:10]), "event": "done"},
                        {"role": "human", "task": rng.choice(tasks[1:10]), "event": "start"},
                        {"role": "human", "task": rng.choice(tasks[:10]), "event": "fail"},
                        {"role": "robot", "task": "remove_pcb", "event": "start"},
                        {"role": "human", "task": "remove_upper_cover", "event": "blocked"},
                    ]
                )
            elif breaker == 0:
                body["role"] = rng.choice(["cat", "", None, 1])
            elif breaker == 1:
                body["task"] = rng.choice(["nope", "", "x" * 300, "../../etc", "🔧", 5])
            elif breaker == 2:
                body["event"] = rng.choice(["explode", "", None, ["start"]])
            elif breaker == 3:
                body["time"] = rng.choice([-1, "3", 1.5, True, 10**12])
            elif breaker == 4:
                body["screw"] = rng.choice([-1, "0", 2.5, False, 10**6])
            elif breaker == 5:
                body["extra"] = rng.choice(values)
            else:
                del body[rng.choice(["role", "task", "event"])]
            r = station.post(**body)
        assert 400 <= r.status_code < 500, (r.status_code, r.text)
        assert "\n" not in r.text
        statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
    huge = station.http.post(
        "/api/events",
        content=b'{"role": "' + b"h" * 200_000 + b'"}',
        headers={"Content-Type": "application/json"},
    )
    assert huge.status_code == 413
    assert station.state() == before
    print("fuzzed requests by status:", dict(sorted(statuses.items())))
    assert statuses.get(409, 0) > 150 and statuses.get(422, 0) > 500, statuses


@pytest.mark.slow
def test_two_robot_clients_at_once_are_serialized(station: Station) -> None:
    """Eight clients post the same start at the same moment: one is accepted, the others
    get 409, and the file holds exactly one start."""
    from concurrent.futures import ThreadPoolExecutor

    _cover_removed(station)
    body = {"role": "robot", "task": "loosen_m6_screws", "event": "start", "time": 2}
    headers = {"Authorization": f"Bearer {station.token}"}

    def one(_: int) -> int:
        return httpx.post(station.url + "/api/events", json=body, headers=headers).status_code

    with ThreadPoolExecutor(8) as pool:
        codes = sorted(pool.map(one, range(8)))
    assert codes == [200] + [409] * 7
    import sqlite3

    with sqlite3.connect(station.db) as db:
        rows = [json.loads(r[0]) for r in db.execute("SELECT event FROM events ORDER BY seq")]
    assert [r["event"] for r in rows] == ["start", "done", "start"]


@pytest.mark.slow
def test_operator_page_in_a_real_browser(station: Station, tmp_path: Path) -> None:
    """Headless Chromium loads the page with the token, the page's script reads the API and
    draws the human's next task, the Gantt bars and the figures; no request leaves the
    station (the page has no other address in it)."""
    from test_report import chromium

    dom = chromium(
        "--virtual-time-budget=5000",
        "--dump-dom",
        f"{station.url}/#token={station.token}",
        tmp=tmp_path,
    ).stdout
    # names, with the id in small print, and times in minutes and seconds
    assert "next: Remove the upper cover<small> remove_upper_cover</small> (start now)" in dom
    assert '<b id="time">0 s</b>' in dom
    assert dom.count('class="bar human"') >= 5 and 'class="bar robot"' in dom
    assert '<b id="first">155.2</b>' in dom
    wrong = chromium(
        "--virtual-time-budget=3000", "--dump-dom", f"{station.url}/#token=wrong", tmp=tmp_path
    ).stdout
    assert "wrong token" in wrong


@pytest.mark.slow
def test_an_operator_clicks_through_the_page_while_the_robot_works(
    station: Station, tmp_path: Path
) -> None:
    """Chromium (through Selenium and chromedriver) opens the operator page, clicks the
    human's start and done buttons while the simulated robot works; the robot fails
    (p = 0.99 per screw), the replanned takeover appears as the human's next task, the
    disassembly finishes, and the screenshot is not blank."""
    from selenium.common.exceptions import WebDriverException
    from selenium.webdriver.common.by import By

    robot = robot_sim(station, "--seconds-per-step", "0.2", "--fail-scale", "19.8")
    browser = chrome(tmp_path / "profile", "1200,900")
    # Every text the page gave the human's "next" line, recorded in the page itself: polling it
    # from here races the page's redraw (the page can show a takeover and have it clicked
    # between two polls).
    record_next = """
        const el = document.getElementById("human-next");
        window.shownNext = [el.textContent];
        new MutationObserver(() => window.shownNext.push(el.textContent))
            .observe(el, {childList: true, characterData: true, subtree: true});
    """
    try:
        browser.get(f"{station.url}/#token={station.token}")
        browser.execute_script(record_next)
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            state = station.state()
            if state["finished"]:
                break
            for button in ("human-done", "human-start"):
                el = browser.find_element(By.ID, button)
                try:
                    if el.is_displayed():
                        el.click()
                        time.sleep(0.3)
                        break
                except WebDriverException:
                    break  # the page redrew between looking and clicking: look again
            else:
                time.sleep(0.3)
        assert station.state()["finished"], station.state()
        for _ in range(60):  # the page refreshes every second
            if "finished" in browser.find_element(By.ID, "human-now").text:
                break
            time.sleep(0.5)
        assert "finished" in browser.find_element(By.ID, "human-now").text
        shot = tmp_path / "page.png"
        assert browser.save_screenshot(str(shot))
        seen = set(browser.execute_script("return window.shownNext"))
    finally:
        browser.quit()
        robot.wait(timeout=60)
    assert robot.returncode == 0, robot.stderr
    import sqlite3

    with sqlite3.connect(station.db) as db:
        events = [json.loads(r[0]) for r in db.execute("SELECT event FROM events ORDER BY seq")]
    failed = {e["task"] for e in events if e["event"] == "fail"}
    assert failed, "the robot never failed (p = 0.99 per screw)"
    takeovers = {e["task"] for e in events if e["event"] == "start" and e["role"] == "human"}
    assert failed <= takeovers
    assert any(task in text for task in failed for text in seen), seen  # the page showed it
    assert any("verify, then remove the" in text for text in seen), seen  # and what to do
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)
    assert pixels.shape[0] >= 600 and pixels.std() > 0.05  # not a blank page


def test_every_api_route_has_a_response_schema_and_the_bearer_scheme(station: Station) -> None:
    spec = httpx.get(station.url + "/openapi.json").json()
    assert spec["components"]["securitySchemes"]["HTTPBearer"]["scheme"] == "bearer"
    routes = {
        (path, method): op for path, ops in spec["paths"].items() for method, op in ops.items()
    }
    api = {key: op for key, op in routes.items() if key[0].startswith("/api/")}
    assert {k[0] for k in api} == {
        "/api/state",
        "/api/next",
        "/api/product",
        "/api/events",
        "/api/packs",
    }
    for (path, method), op in api.items():
        schema = op["responses"]["200"]["content"]["application/json"]["schema"]
        assert "$ref" in schema, (path, method, schema)  # a named model, not a bare object
        assert op["security"] == [{"HTTPBearer": []}], (path, method)


def test_readers_are_answered_at_once_while_a_replan_runs(tmp_path: Path) -> None:
    """A real uvicorn serving a station whose planner takes 1.5 s per event: /api/state
    and /api/next answer with the last committed state within 50 ms while the event's
    replan runs, and the event's answer then has the new state."""
    import threading

    import uvicorn

    from hrcd.station.api import create_app
    from hrcd.station.planner import Planner
    from hrcd.station.service import Service

    service = Service(load_product(PAPER), tmp_path / "s.db")
    plan = Planner.plan

    def slow(self: Planner, machine: Any, *standing_and_event: Any) -> Any:
        time.sleep(1.5)
        return plan(self, machine, *standing_and_event)

    service.planner.plan = slow.__get__(service.planner)  # type: ignore[method-assign]
    port = free_port()
    server = uvicorn.Server(
        uvicorn.Config(create_app(service, "t0k"), host="127.0.0.1", port=port, log_level="error")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        url = f"http://127.0.0.1:{port}"
        http = httpx.Client(base_url=url, headers={"Authorization": "Bearer t0k"}, timeout=30)
        deadline = time.monotonic() + 30
        while not server.started and time.monotonic() < deadline:
            time.sleep(0.05)
        before = http.get("/api/state").json()
        answer: dict[str, Any] = {}
        event = {"role": "human", "task": "remove_upper_cover", "event": "start", "time": 0}
        writer = threading.Thread(
            target=lambda: answer.update(http.post("/api/events", json=event).json())
        )
        writer.start()
        time.sleep(0.3)  # the event is in its replan now
        waits = []
        for _ in range(5):
            t0 = time.perf_counter()
            got = http.get("/api/state")
            nxt = http.get("/api/next", params={"role": "robot"})
            waits.append(time.perf_counter() - t0)
            assert got.status_code == 200 and got.json() == before  # the last committed one
            assert nxt.status_code == 200
        writer.join(timeout=30)
        assert sorted(waits)[len(waits) // 2] < 0.05 * 2, waits  # two requests in each
        assert max(waits) < 0.5, waits
        assert answer["version"] == before["version"] + 1
        assert http.get("/api/state").json() == answer
    finally:
        server.should_exit = True
        thread.join(timeout=30)
        service.close()
