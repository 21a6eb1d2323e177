"""The published line-balancing data sets, solved by ``hrcd solve``'s line solver: Scholl's
SALBP-1 set (269 instances: fewest stations at a cycle time) and SALBP-2 set (302
instances: shortest cycle for a number of stations), and the AND-precedence disassembly
cases of McGovern and Gupta.

    python benchmarks/line.py [--set salbp1|salbp2|disassembly|all] [--time-limit 60]
        [--jobs 2] [--graphs Arcus1,Scholl] [--method search|cpsat] [--out rows.csv]

The instances ship in benchmarks/data/salbp (sources and licence there). Per instance:
what was found (stations or cycle), whether it is proven, the seconds, and the published
optimum (or range). A line below the published optimum, a bound above it, or a "proven"
value that is not it is an error and ends the run with status 1; a line above it (the time
ran out first) is a miss and counted. The summary prints
the counts beside SALOME-1's published results (3600 s: 257 of 269 proven). ``--method
cpsat`` runs the CP-SAT line model instead of the one-worker search (the side-by-side).
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from hrcd.experiments.parallel import run_parallel, threads_per_job
from hrcd.planning.linemodel import solve_line_model
from hrcd.planning.lines import solve_line
from hrcd.planning.model import SolverError
from hrcd.product import parse_product
from hrcd.product.alb import read_alb

DATA = Path(__file__).resolve().parent / "data" / "salbp"
NO_LINE = 10**9
"""What a run that found no line in its time reports as found (a miss)."""
DISASSEMBLY = (("P8-40.alb", 40, 4), ("P10-40.alb", 40, 5), ("P25-18.alb", 18, 9))
"""McGovern and Gupta's cases: file, cycle time, the published fewest stations."""


@dataclass(frozen=True)
class Job:
    kind: str  # salbp1 | salbp2 | disassembly
    graph: str
    value: int  # the cycle time (SALBP-1) or the stations (SALBP-2)
    low: int
    high: int  # the published optimum, or its range where it is open
    time_limit: float
    method: str
    workers: int = 1
    """CP-SAT's workers: the cores over the instances run at once."""


def _product(job: Job) -> Any:
    folder = DATA / ("disassembly" if job.kind == "disassembly" else "graphs")
    name = job.graph if job.graph.endswith(".alb") else f"{job.graph}.alb"
    _, doc, _ = read_alb(folder / name, job.value if job.kind == "salbp2" else None)
    if job.kind != "salbp2":
        doc["line"]["cycle_time"] = job.value
    return parse_product(doc, f"{job.graph} {job.value}")


def run(job: Job) -> dict[str, Any]:
    p = _product(job)
    t0 = time.perf_counter()
    try:
        if job.method == "cpsat":
            plan = solve_line_model(p, job.time_limit, job.workers, 0)
        else:
            plan = solve_line(p, job.time_limit, workers=job.workers)
    except SolverError:  # no line at all in the time given: counted, not an error
        plan = None
    seconds = time.perf_counter() - t0
    if plan is None:
        found, bound, proven = NO_LINE, 0, False
    else:
        found = len(plan.stations) if job.kind != "salbp2" else plan.cycle_time
        bound, proven = round(plan.bound), plan.optimal  # J: the stations, or the cycle
    return {
        "set": job.kind,
        "graph": job.graph,
        "given": job.value,
        "found": found,
        "bound": bound,
        "proven": proven,
        "seconds": round(seconds, 3),
        "published": f"{job.low}" if job.low == job.high else f"[{job.low},{job.high}]",
        "low": job.low,
        "high": job.high,
    }


def jobs(which: str, time_limit: float, graphs: set[str] | None, method: str) -> list[Job]:
    out: list[Job] = []
    if which in ("salbp1", "all"):
        for r in csv.DictReader((DATA / "salbp1.csv").open()):
            if graphs is None or r["graph"] in graphs:
                out.append(
                    Job(
                        "salbp1",
                        r["graph"],
                        int(r["cycle_time"]),
                        int(r["m_low"]),
                        int(r["m_high"]),
                        time_limit,
                        method,
                    )
                )
    if which in ("salbp2", "all"):
        for r in csv.DictReader((DATA / "salbp2.csv").open()):
            if graphs is None or r["graph"] in graphs:
                out.append(
                    Job(
                        "salbp2",
                        r["graph"],
                        int(r["stations"]),
                        int(r["c_low"]),
                        int(r["c_high"]),
                        time_limit,
                        method,
                    )
                )
    if which in ("disassembly", "all"):
        for name, cycle, stations in DISASSEMBLY:
            out.append(Job("disassembly", name, cycle, stations, stations, time_limit, method))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--set", default="all", choices=("salbp1", "salbp2", "disassembly", "all"))
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--graphs", default=None, help="comma-separated graph names (default: all)")
    ap.add_argument("--method", default="search", choices=("search", "cpsat"))
    ap.add_argument("--out", type=Path, default=None, help="write every row as CSV here")
    args = ap.parse_args()
    graphs = set(args.graphs.split(",")) if args.graphs else None
    todo = [
        replace(job, workers=threads_per_job(args.jobs))
        for job in jobs(args.set, args.time_limit, graphs, args.method)
    ]
    wrong: list[dict[str, Any]] = []

    def done(_: Job, row: dict[str, Any]) -> None:
        # a miss (the published optimum not reached in time) is counted; a wrong proof,
        # a bound above the optimum or a line below it is an error
        bad = (
            row["found"] < row["low"]
            or row["bound"] > row["high"]
            or (row["proven"] and row["low"] == row["high"] and row["found"] != row["low"])
        )
        mark = "  WRONG" if bad else ("" if row["found"] <= row["high"] else "  (miss)")
        if bad:
            wrong.append(row)
        print(
            f"{row['set']:>11} {row['graph']:>10} {row['given']:>6} found {row['found']:>6} "
            f"bound {row['bound']:>6} {'proven' if row['proven'] else 'open  '} "
            f"{row['seconds']:>8.2f} s  published {row['published']}{mark}",
            flush=True,
        )

    rows = run_parallel(run, todo, args.jobs, on_done=done)
    if args.out is not None:
        with args.out.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    print()
    print(
        f"{'set':>11} {'instances':>9} {'at published':>12} {'proven':>7} {'median s':>9} "
        f"{'max s':>8}"
    )
    for kind in ("salbp1", "salbp2", "disassembly"):
        mine = [r for r in rows if r["set"] == kind]
        if not mine:
            continue
        at = sum(
            r["low"] <= r["found"] <= r["high"] and (r["low"] < r["high"] or r["found"] == r["low"])
            for r in mine
        )
        proven = sum(r["proven"] for r in mine)
        secs = [r["seconds"] for r in mine]
        print(
            f"{kind:>11} {len(mine):>9} {at:>12} {proven:>7} {statistics.median(secs):>9.2f} "
            f"{max(secs):>8.2f}"
        )
    print(
        f"(time limit {args.time_limit:g} s per instance, {args.jobs} at a time, "
        f"method {args.method})"
    )
    if wrong:
        print(f"{len(wrong)} instance(s) against the published optimum", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
