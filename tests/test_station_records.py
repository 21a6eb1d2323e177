"""Pack records: serials and notes, the station file's format and its migration, the
export of every pack, and products calibrated from the recorded packs."""

from __future__ import annotations

import csv
import io
import json
import shutil
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from helpers.command import hrcd
from helpers.stations import Station, robot_sim, served
from hrcd import load_product
from hrcd.station.ledger import LEDGER_VERSION, Ledger
from hrcd.station.records import pack_records

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"
FORMAT_1 = ROOT / "tests" / "data" / "station_format1.db"
"""A station file of format 1 (two finished packs of the paper module, three robot
failures), written by hrcd before packs had serials."""


def _sim(st: Station, *args: str) -> None:
    proc = robot_sim(st, *args)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err


@pytest.fixture
def paper_station(tmp_path: Path) -> Iterator[Station]:
    yield from served(tmp_path, PAPER)


def test_a_station_file_of_format_1_is_read_as_it_is_and_migrated_on_start(
    tmp_path: Path,
) -> None:
    old = tmp_path / "old.db"
    shutil.copy(FORMAT_1, old)
    before = old.read_bytes()
    r = hrcd("station", "--replay", str(old), "--json", str(tmp_path / "r.json"))
    assert r.returncode == 0, r.stderr
    assert old.read_bytes() == before  # an export changes nothing
    records = json.loads((tmp_path / "r.json").read_text())
    assert [(p["pack"], p["serial"], p["finished"]) for p in records] == [
        (1, None, True),
        (2, None, True),
    ]
    assert sum(p["failures"] for p in records) == 3
    ledger = Ledger(old)  # what a starting station does
    assert int(ledger.db.execute("PRAGMA user_version").fetchone()[0]) == LEDGER_VERSION
    assert pack_records(ledger) == records
    ledger.label(2, "SN-7", "scratched")
    assert ledger.labels(2) == ("SN-7", "scratched")
    ledger.close()
    newer = tmp_path / "newer.db"
    shutil.copy(FORMAT_1, newer)
    with sqlite3.connect(newer) as db:
        db.execute(f"PRAGMA user_version = {LEDGER_VERSION + 1}")
    r = hrcd("station", str(PAPER), "--db", str(newer), "--port", "1")
    assert r.returncode == 2 and "newer than this hrcd's" in r.stderr, r.stderr


@pytest.mark.slow
def test_serials_label_packs_and_the_records_export(paper_station: Station, tmp_path: Path) -> None:
    """A serial before the first event labels pack 1; a second one is refused; the next
    pack starts with its own; the CSV and JSON exports hold each pack's serial, events and
    planned against realized J, equal to the station's own figures."""
    st = paper_station
    r = st.http.post("/api/packs", json={"serial": "SN-001", "note": "dented lid"})
    assert r.status_code == 200 and r.json()["serial"] == "SN-001", r.text
    assert r.json()["pack"] == 1 and r.json()["note"] == "dented lid"
    again = st.http.post("/api/packs", json={"serial": "SN-002"})
    assert again.status_code == 409 and "has its serial already" in again.json()["detail"]
    for bad in ({"serial": "a\nb"}, {"serial": ""}, {"serial": "x" * 101}, {"serial": 5}):
        r = st.http.post("/api/packs", json=bad)
        assert r.status_code == 422 and "\n" not in r.text, (bad, r.text)
    _sim(st, "--human-sim", "--fail-scale", "6")
    one = st.state()
    assert one["finished"]
    r = st.http.post("/api/packs", json={"serial": "SN-002"})
    assert r.status_code == 200 and r.json()["pack"] == 2 and r.json()["serial"] == "SN-002"
    _sim(st, "--human-sim", "--seed", "1")
    two = st.state()
    st.kill()
    out_csv, out_json = tmp_path / "packs.csv", tmp_path / "packs.json"
    r = hrcd("station", "--replay", str(st.db), "--csv", str(out_csv), "--json", str(out_json))
    assert r.returncode == 0, r.stderr
    records = json.loads(out_json.read_text())
    assert [(p["serial"], p["note"]) for p in records] == [
        ("SN-001", "dented lid"),
        ("SN-002", None),
    ]
    assert records[0]["objective"] == pytest.approx(one["objective_so_far"])
    assert records[1]["objective"] == pytest.approx(two["objective_so_far"])
    assert records[0]["planned_objective"] == pytest.approx(155.2)
    assert records[0]["failures"] == sum(e["event"] == "fail" for e in records[0]["events"])
    rows = list(csv.DictReader(io.StringIO(out_csv.read_text())))
    assert len(rows) == sum(len(p["events"]) for p in records)
    assert {row["serial"] for row in rows} == {"SN-001", "SN-002"}
    first = rows[0]
    assert (first["agent"], first["event"], first["step"]) == ("human", "start", "0")
    r = hrcd("station", "--csv", str(out_csv))
    assert r.returncode == 2 and "--replay" in r.stderr


def _truth(tmp_path: Path) -> Path:
    """The module as the real cell is: the robot loosens the M6 screws in 3 steps (the file
    says 2) and fails on one in ten (0.05); the M4 screws one in fifty (0.05); the operator
    takes the cells out in 4 steps (3)."""
    doc = yaml.safe_load(PAPER.read_text())
    for t in doc["tasks"]:
        if t["id"] == "loosen_m6_screws":
            t["robot"] |= {"duration": 3, "fail_prob": 0.10}
        elif t["id"] == "loosen_m4_screws":
            t["robot"] |= {"fail_prob": 0.02}
        elif t["id"] == "remove_battery_cells":
            t["human"] |= {"duration": 4}
    path = tmp_path / "truth.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.slow
def test_calibration_recovers_the_real_cell_from_recorded_packs(
    paper_station: Station, tmp_path: Path
) -> None:
    """60 packs worked by the simulated cell at the real durations and failure rates while
    the station plans with the file's: each duration comes back exactly (median), each
    failure rate inside its 90 % interval; the written file reads back with them."""
    st = paper_station
    truth = _truth(tmp_path)
    _sim(st, "--human-sim", "--truth", str(truth), "--packs", "60", "--seed", "5")
    st.kill()
    out = tmp_path / "calibrated.yaml"
    r = hrcd("calibrate", str(st.db), str(PAPER), "--out", str(out))
    assert r.returncode == 0, r.stderr
    said = " ".join(r.stdout.split())
    assert "What 60 pack(s) measured" in said and "J*: 155.2 ->" in said and "E[J]*:" in said
    real, got = load_product(truth), load_product(out)
    for t in real.tasks:
        for role in ("human", "robot"):
            want, spec = t.spec(role), got.task(t.id).spec(role)  # type: ignore[arg-type]
            if want is not None and spec is not None:
                assert spec.duration == want.duration, (t.id, role)
    from hrcd.station.calibrate import calibrate

    result = calibrate(Ledger(st.db, migrate=False), load_product(PAPER))
    checked = 0
    for e in result.estimates:
        if e.interval is None:
            continue
        want = real.task(e.task).robot
        assert want is not None
        lo, hi = e.interval
        assert lo <= want.fail_prob <= hi, (e.task, e.fail_prob, e.interval, want.fail_prob)
        checked += 1
    assert checked == 2
    text = out.read_text()
    assert "# loosen_m6_screws.robot.duration: 2 -> 3 (median of" in text
    assert "# loosen_m6_screws.robot.fail_prob: 0.05 ->" in text


@pytest.mark.slow
def test_a_team_is_calibrated_agent_by_agent(tmp_path: Path) -> None:
    """The cell of three, its gripper arm really taking 3 steps for the cells (the file: 2)
    and its nutrunner arm 3 for the M6 screws (2): 6 packs give both back, each in that
    agent's ``by`` entry, and a task the file says never fails keeps 0."""
    team = ROOT / "examples" / "ms372p5s_team.yaml"
    doc = yaml.safe_load(team.read_text())
    for t in doc["tasks"]:
        if t["id"] == "loosen_m6_screws":
            t["robot"] |= {"duration": 3}
        elif t["id"] == "remove_battery_cells":
            t["by"]["gripper_arm"] |= {"duration": 3}
    truth = tmp_path / "truth.yaml"
    truth.write_text(yaml.safe_dump(doc, sort_keys=False))
    st = Station(tmp_path, team)
    st.start()
    try:
        _sim(st, "--human-sim", "--truth", str(truth), "--packs", "6", "--seed", "2")
    finally:
        st.kill()
    out = tmp_path / "calibrated.yaml"
    r = hrcd("calibrate", str(st.db), str(team), "--out", str(out))
    assert r.returncode == 0, r.stderr
    got = load_product(out)
    arm, gripper = got.agent("nutrunner_arm"), got.agent("gripper_arm")
    m6 = got.spec_of(got.task("loosen_m6_screws"), arm)
    cells = got.spec_of(got.task("remove_battery_cells"), gripper)
    assert m6 is not None and cells is not None
    assert (m6.duration, cells.duration) == (3, 3)
    assert cells.fail_prob == 0.0  # never fails in the file, never failed on the floor
