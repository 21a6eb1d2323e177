"""The station with a team (an operator and two robots): a real uvicorn server, events by
agent, tool changes, zones, a failure and a blocked task, kill -9, the simulators, the
page in Chromium."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from helpers.command import hrcd
from helpers.stations import Station, chrome, robot_sim, served
from hrcd import load_product
from hrcd.product import Product

ROOT = Path(__file__).resolve().parents[1]
TEAM = ROOT / "examples" / "ms372p5s_team.yaml"


@pytest.fixture
def team_station(tmp_path: Path) -> Iterator[Station]:
    yield from served(tmp_path, TEAM)


def _expected_j(product: Product, events: list[dict[str, Any]]) -> float:
    """J of an event list by the product file's rules, written out here: each start charges
    that agent's cost (a faulty task: the human's takeover share; a robot whose mounted
    tool differs: the change's cost too), a failure on screw k keeps (k + 1)/units of the
    attempt's charge."""
    team = {a.id: a for a in product.team}
    mounted = {a.id: a.start_tool for a in product.team}
    cost, end = 0.0, 0
    faulty: dict[str, int] = {}
    attempt: dict[str, float] = {}
    for e in events:
        t = product.task(e["task"])
        agent = team[e["agent"]]
        spec = next((s for w, s in t.by if w == agent.id), t.spec(agent.kind))
        assert spec is not None
        if e["event"] == "start":
            if e["task"] in faulty:
                left = faulty.pop(e["task"])
                units = max(1, t.screws)
                cost += spec.verify_cost + spec.cost * left / units
            else:
                cost += spec.cost
                attempt[e["task"]] = spec.cost
            if agent.kind == "robot" and t.tool and t.tool != mounted[agent.id]:
                cost += agent.tool_change_cost
                mounted[agent.id] = t.tool
        elif e["event"] == "fail":
            units = max(1, t.screws)
            k = e.get("screw") or 0
            cost -= attempt[e["task"]] * (1 - (k + 1) / units)
            faulty[e["task"]] = units - k
        end = max(end, e["time"])
    return cost + product.time_cost * end


def _drive(st: Station, fail: str, block: str) -> list[dict[str, Any]]:
    """Every agent follows /api/next?agent=ID with one step clock; the first robot attempt
    on ``fail`` fails at screw 0, and ``block`` is reported blocked at the start."""
    product = load_product(TEAM)
    sent: list[dict[str, Any]] = []
    jobs: dict[str, tuple[str, int, str]] = {}
    clock = 0
    r = st.post(agent="operator", task=block, event="blocked", time=0)
    assert r.status_code == 200, r.text
    for _ in range(300):
        state = st.state()
        if state["finished"]:
            return sent
        for agent in product.team:
            if agent.id in jobs:
                continue
            nxt = st.http.get("/api/next", params={"agent": agent.id}).json()
            if nxt["action"] != "start":
                continue
            body = {"agent": agent.id, "task": nxt["task"], "event": "start", "time": clock}
            r = st.post(**body)
            assert r.status_code == 200, r.text
            sent.append(body)
            left = next(a["left"] for a in r.json()["active"] if a.get("agent") == agent.id)
            if agent.kind == "robot" and nxt["task"] == fail:
                jobs[agent.id] = (nxt["task"], clock + 1, "fail")
            else:
                jobs[agent.id] = (nxt["task"], clock + left, "done")
        assert jobs, f"nobody can start anything at step {clock}: {state}"
        clock = min(j[1] for j in jobs.values())
        for who in [a for a, j in jobs.items() if j[1] == clock]:
            task, _, kind = jobs.pop(who)
            body = {"agent": who, "task": task, "event": kind, "time": clock}
            if kind == "fail":
                body["screw"] = 0
            r = st.post(**body)
            assert r.status_code == 200, r.text
            sent.append(body)
    raise AssertionError("the disassembly did not finish")


@pytest.mark.slow
def test_a_team_disassembly_with_a_failure_a_blocked_task_and_a_restart(
    team_station: Station,
) -> None:
    """The operator and the two arms work the plan through the API; the nutrunner arm fails
    on the M6 screws and the cells are blocked for every robot. The realized J is the
    events' J by the file's rules; the failed task is finished by the operator, the blocked
    one by no robot; kill -9 and a restart give the same state."""
    st = team_station
    product = load_product(TEAM)
    first = st.state()
    assert first["plan"]["objective"] == pytest.approx(153.2)
    assert first["tools"] == {"nutrunner_arm": "nutrunner", "gripper_arm": "gripper"}
    events = _drive(st, fail="loosen_m6_screws", block="remove_battery_cells")
    final = st.state()
    assert final["finished"] and final["blocked"] == ["remove_battery_cells"]
    assert final["objective_so_far"] == pytest.approx(_expected_j(product, events))
    starts = {(e["task"], e["agent"]) for e in events if e["event"] == "start"}
    assert ("loosen_m6_screws", "nutrunner_arm") in starts
    assert ("loosen_m6_screws", "operator") in starts  # the takeover
    assert {who for task, who in starts if task == "remove_battery_cells"} == {"operator"}
    assert {who for _, who in starts} == {"operator", "nutrunner_arm", "gripper_arm"}
    st.kill()
    st.start()
    assert st.state() == final
    replay = hrcd("station", "--replay", str(st.db))
    assert replay.returncode == 0, replay.stderr
    said = " ".join(replay.stdout.split())
    assert f"realized J = {final['objective_so_far']:.2f}" in said and "agent" in said


def test_team_events_name_their_agent(team_station: Station) -> None:
    """An agent by id, a role only where it is one agent; unknown agents, a robot's role
    among two robots, a zone taken and a faulty task for a robot are refused (409), and the
    state is unchanged; a tool change is charged with the robot's start."""
    st = team_station
    before = st.state()
    refused = [
        ({"role": "robot", "task": "remove_upper_cover", "event": "start"}, "2 robots"),
        ({"agent": "arm_z", "task": "remove_upper_cover", "event": "start"}, "no agent 'arm_z'"),
        (
            {"agent": "operator", "role": "robot", "task": "remove_upper_cover", "event": "start"},
            "'operator' is a human, not a robot",
        ),
        ({"agent": "operator", "task": "remove_upper_cover", "event": "fail"}, "only a robot"),
    ]
    for body, needle in refused:
        r = st.post(**body)
        assert r.status_code == 409 and needle in r.json()["detail"], (body, r.text)
    r = st.http.get("/api/next", params={"role": "robot"})
    assert r.status_code == 409 and "name the 'agent'" in r.json()["detail"]
    assert st.http.get("/api/next", params={"role": "human"}).json()["action"] in ("start", "wait")
    assert st.state() == before
    # the nutrunner arm (nutrunner mounted) takes the cover off: a change to its gripper
    r = st.post(agent="nutrunner_arm", task="remove_upper_cover", event="start", time=0)
    assert r.status_code == 200, r.text
    state = r.json()
    team = load_product(TEAM)
    arm = team.agent("nutrunner_arm")
    spec = team.task("remove_upper_cover").robot
    assert spec is not None
    assert state["cost"] == pytest.approx(spec.cost + arm.tool_change_cost)
    job = next(a for a in state["active"] if a["agent"] == "nutrunner_arm")
    assert job["left"] == spec.duration + arm.tool_change
    assert state["tools"]["nutrunner_arm"] == "gripper"
    # a failure keeps the change's cost and charges the attempt's share
    r = st.post(agent="nutrunner_arm", task="remove_upper_cover", event="fail", time=1)
    assert r.status_code == 200, r.text
    assert r.json()["cost"] == pytest.approx(spec.cost + arm.tool_change_cost)
    r = st.post(agent="gripper_arm", task="remove_upper_cover", event="start", time=1)
    assert r.status_code == 409 and "only a human" in r.json()["detail"]


@pytest.mark.slow
def test_one_simulator_per_agent_finish_the_team_pack_together(team_station: Station) -> None:
    """Three robot-sim processes, one per agent (--agent), work the station at once; the
    pack finishes and its J is the station file's replayed J."""
    st = team_station
    procs = [
        robot_sim(
            st, "--agent", agent, "--seconds-per-step", "0.05", "--fail-scale", "8", "--seed", "3"
        )
        for agent in ("operator", "nutrunner_arm", "gripper_arm")
    ]
    try:  # one that stops with an error fails the test at once, with what it said
        deadline = time.monotonic() + 240
        while any(p.poll() is None for p in procs):
            failed = [p for p in procs if p.poll() not in (None, 0)]
            assert not failed, failed[0].communicate()[1]
            assert time.monotonic() < deadline, "the simulators did not finish in 240 s"
            time.sleep(0.1)
        outs = [p.communicate() for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
        assert "finished at step" in out
    final = st.state()
    assert final["finished"]
    replay = hrcd("station", "--replay", str(st.db))
    assert f"realized J = {final['objective_so_far']:.2f}" in " ".join(replay.stdout.split())
    assert (
        hrcd("robot-sim", st.url, "--token-file", str(st.token_file), "--agent", "x").returncode
        == 2
    )


@pytest.mark.slow
def test_the_operator_works_the_team_page_in_chromium(
    team_station: Station, tmp_path: Path
) -> None:
    """Chromium opens the team's page: one panel per agent and a Gantt lane per agent; the
    operator's buttons are clicked while a simulator drives both robots, to the end."""
    from selenium.common.exceptions import StaleElementReferenceException, WebDriverException
    from selenium.webdriver.common.by import By

    st = team_station
    robots = robot_sim(st, "--seconds-per-step", "0.2")
    browser = chrome(tmp_path / "profile")
    try:
        browser.get(f"{st.url}/#token={st.token}")
        for agent in ("operator", "nutrunner_arm", "gripper_arm"):
            assert browser.find_element(By.ID, f"{agent}-now") is not None
        for _ in range(40):  # the first draw: a bar in each of the three lanes
            try:
                bars = browser.find_elements(By.CLASS_NAME, "bar")
                tops = {b.value_of_css_property("top") for b in bars}
            except StaleElementReferenceException:  # the chart was drawn again meanwhile
                tops = set()
            if len(tops) >= 3:
                break
            time.sleep(0.25)
        assert len(tops) >= 3, tops
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and not st.state()["finished"]:
            for button in ("operator-done", "operator-start"):
                el = browser.find_element(By.ID, button)
                try:
                    if el.is_displayed():
                        el.click()
                        time.sleep(0.3)
                        break
                except WebDriverException:
                    break  # redrawn between looking and clicking
            else:
                time.sleep(0.3)
        final = st.state()
        assert final["finished"], final
        assert math.isfinite(final["objective_so_far"])
        assert robots.wait(timeout=60) == 0, robots.communicate()
        for _ in range(40):  # the page lists the last events and who sent them
            try:
                items = [li.text for li in browser.find_elements(By.CSS_SELECTOR, "#recent li")]
            except StaleElementReferenceException:  # the list was drawn again meanwhile
                items = []
            if len(items) == 8:
                break
            time.sleep(0.25)
        assert len(items) == 8 and all(i.endswith("sent by token-file") for i in items), items
    finally:
        browser.quit()
        robots.kill()


@pytest.mark.slow
@pytest.mark.parametrize("example", ["ms372p5s_team.yaml", "pack_cell.yaml"])
def test_events_that_follow_the_plan_keep_it_and_it_stays_optimal(example: str) -> None:
    """After a start or a completion exactly as the standing optimal plan said, the planner
    keeps that plan without a solve; it is as good as a fresh exact solve from the state
    (checked at every such event), and a completion a step late is replanned."""
    import numpy as np

    from hrcd.station.machine import Event, Machine
    from hrcd.station.planner import Planner, on_plan

    product = load_product(Path(__file__).parents[1] / "examples" / example)
    machine, planner = Machine(product), Planner()
    plan = planner.plan(machine).plan
    rng = np.random.default_rng(0)
    kept = replanned = 0
    late_checked = False
    while not machine.finished:
        assert plan is not None
        started = [
            agent
            for agent in product.team
            if machine.next_for(agent.kind, agent.id, plan)["action"] == "start"
        ]
        if started:
            agent = started[0]
            task = machine.next_for(agent.kind, agent.id, plan)["task"]
            ev = Event(agent.kind, task, "start", machine.time, agent=machine.event_agent(agent.id))
        else:
            job = min(machine.active.values(), key=lambda j: (j.start + j.duration, rng.random()))
            end = max(machine.time, job.start + job.duration)
            ev = Event(job.role, job.task, "done", end, agent=job.agent)
            if not late_checked:  # the same completion a step late: off the plan
                late = machine.copy()
                late.apply(Event(job.role, job.task, "done", end + 1, agent=job.agent))
                assert not on_plan(plan, late, Event(job.role, job.task, "done", end + 1))
                late_checked = True
        machine.apply(ev)
        planned = planner.plan(machine, plan, ev)
        if planned.kept:
            kept += 1
            exact = machine.replan()
            assert exact is not None and planned.plan is not None and not machine.finished
            # listed from now, as a replan lists it
            assert min(e.start for e in planned.plan.schedule) >= machine.time
            assert math.isclose(planned.plan.objective, exact.objective, rel_tol=1e-9)
        else:
            replanned += 1
        plan = planned.plan
    # an agent that may start its next task before the plan's time does: a replan
    assert kept >= len(product.tasks) and late_checked


def _proven(service: Any, seconds: float = 60) -> dict[str, Any]:
    """The service's state once its standing plan is proven optimal."""
    deadline = time.monotonic() + seconds
    while not service.state()["plan"]["optimal"]:
        assert time.monotonic() < deadline, "the background proof did not land"
        time.sleep(0.02)
    return dict(service.state())


def test_an_answer_before_the_proof_is_replaced_by_the_proven_plan(tmp_path: Path) -> None:
    """With an answer due before CP-SAT can prove the rest, events are answered with the
    best rest found and the station proves it in the background: whatever the order of
    events and proofs, the plan that stands once the proof is done is an exact solve's J
    from the state, and it is the plan the file gives back after a restart."""
    from hrcd.station.service import Service

    product = load_product(ROOT / "examples" / "pack_cell.yaml")
    db = tmp_path / "cell.db"
    service = Service(product, db, answer_by=0.0)
    unproven = 0
    try:
        for _ in range(6):  # every agent's planned start, then the first job done a step late
            for agent in product.team:
                nxt = service.next(agent=agent.id)
                if nxt["action"] == "start":
                    state = service.post({"agent": agent.id, "task": nxt["task"], "event": "start"})
                    unproven += not state["plan"]["optimal"]
            machine = service.committed().machine
            job = min(machine.active.values(), key=lambda j: (j.start + j.duration, j.task))
            end = job.start + job.duration + 1
            done = {"agent": job.agent or job.role, "task": job.task, "event": "done", "time": end}
            unproven += not service.post(done)["plan"]["optimal"]
        state = _proven(service)
        exact = service.committed().machine.replan()
        assert exact is not None
        assert math.isclose(state["plan"]["objective"], exact.objective, rel_tol=1e-9)
        assert unproven > 0  # the answers came before their proofs
    finally:
        service.close()
    again = Service(product, db)
    try:
        assert again.state()["plan"] == state["plan"]
    finally:
        again.close()
