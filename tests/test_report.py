"""Evidence and reports: Table 7 / Table 8 analogues, figures, hrcd compare, hrcd report.

The HTML report is checked in a real headless Chromium (Debian's ``chromium``; the Makefile
installs it where it can): the page loads, every embedded image decodes, a screenshot is
taken and is not blank.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from hrcd import generate, load_product, solve
from hrcd.planning.plan import ScheduleError, plan_from_json
from hrcd.planning.retime import manual_plan
from hrcd.report.manual import manual_vs_hrc, plan_figures
from hrcd.report.plots import _boundaries, _on_grid, gantt_chart
from hrcd.runs.convergence import markdown_table7, summarize_run, table7

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
# Records on <body> whether each <img> decoded; read back with --dump-dom.
IMAGE_PROBE = (
    "<script>window.addEventListener('load', () => document.body.setAttribute('data-images',"
    " [...document.images].map(i => i.complete && i.naturalWidth > 0 ? '1' : '0').join('')))"
    "</script>"
)


def hrcd(*args: str, threads: int | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)} if threads else None
    return subprocess.run(
        [sys.executable, "-m", "hrcd.cli", *args],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )


def rows(*plan: float, cost: float = 12.0) -> list[dict[str, float]]:
    return [
        {
            "episode": 16.0 * (i + 1),
            "env_steps": 400.0 * (i + 1),
            "wall_seconds": 2.0 * (i + 1),
            "train_return": -cost,
            "train_deviation": cost - 10.0,
            "plan_objective": j,
        }
        for i, j in enumerate(plan)
    ]


# ---------------------------------------------------------------- Table 7 analogue
def test_summary_converges_at_the_start_of_the_final_optimal_streak() -> None:
    metrics = rows(math.nan, 10.0, 11.0, 10.0, 10.0)
    metrics[4]["train_deviation"] = 4.0
    s = summarize_run("qmix", 3, metrics, 10.0, 10.0)
    assert s.converged and (s.episodes, s.env_steps, s.seconds) == (64.0, 1600.0, 8.0)
    assert s.stability == pytest.approx(4.0)  # only the window after convergence counts
    assert s.late_deviation == pytest.approx(3.0)  # rows 64 and 80: after 0.75 × 80 episodes
    assert s.final_gap == 0.0 and s.episodes_run == 80
    never = summarize_run("dqn", 0, rows(math.nan, 11.0), 10.0, None)
    assert not never.converged and math.isnan(never.episodes) and math.isinf(never.final_gap)
    assert math.isnan(never.stability) and never.late_deviation == pytest.approx(2.0)


def test_table7_medians_iqr_and_success_rate() -> None:
    runs = [summarize_run("qmix", s, rows(*([11.0] * s), 10.0, 10.0), 10.0, 10.0) for s in range(4)]
    runs.append(summarize_run("qmix", 4, rows(11.0), 10.0, None))
    runs.append(summarize_run("dqn", 0, rows(12.0), 10.0, 12.0))
    qmix, dqn = table7(runs)
    assert qmix["success_rate"] == 0.8 and dqn["success_rate"] == 0.0
    assert qmix["episodes_median"] == 40.0  # converged at 16, 32, 48, 64
    assert (qmix["episodes_q1"], qmix["episodes_q3"]) == (28.0, 52.0)
    assert qmix["final_gap_median"] == qmix["final_gap_q3"] == 0.0  # nearest rank: 4th of 5
    assert dqn["final_gap_median"] == pytest.approx(0.2)
    md = markdown_table7([qmix, dqn])
    assert "| qmix | 4/5 | 40 [28–52] |" in md and "| dqn | 0/1 | — |" in md
    assert "| 2.00 [2.00–2.00] | 20.00%" in md  # dqn: late deviation over all seeds, gap
    assert "20.00%" in md  # dqn's final gap


# ---------------------------------------------------------------- Table 8 analogue
def test_manual_vs_hrc_on_the_paper_module(paper_path: Path) -> None:
    p = load_product(paper_path)
    best = solve(p)
    manual = plan_figures(p, manual_plan(p), "manual")
    hrc = plan_figures(p, best, "hrc")
    assert (manual.total_seconds, hrc.total_seconds) == (290.0, 240.0)
    assert manual.human_share == 1.0 and 0.0 < hrc.human_share < 1.0
    screws = sum(t.screws for t in p.tasks)
    assert manual.screws == screws and manual.seconds_per_screw == manual.screw_seconds / screws
    header, table = manual_vs_hrc(p, [("HRC optimum", best)])
    assert header == ["", "manual only", "HRC optimum"]
    assert table[0] == ["total time", "290 s", "240 s"] and table[3][1:] == ["195.6", "155.2"]


def test_manual_vs_hrc_on_the_top_cover(cover_path: Path) -> None:
    p = load_product(cover_path)
    hrc = plan_figures(p, solve(p), "hrc")
    manual = plan_figures(p, manual_plan(p), "manual")
    assert (manual.total_seconds, hrc.total_seconds) == (340.0, 282.5)
    assert hrc.screw_seconds < manual.screw_seconds  # the robot loosens the bolts faster


def test_manual_column_is_left_out_when_the_human_cannot_do_everything() -> None:
    p = generate(6, "layered", 1)
    assert any(t.human is None for t in p.tasks)  # this seed has a robot-only task
    header, _ = manual_vs_hrc(p, [("HRC optimum", solve(p))])
    assert header == ["", "HRC optimum"]


# ---------------------------------------------------------------- plans and figures
def test_plan_json_round_trips_and_is_checked(paper_path: Path) -> None:
    p = load_product(paper_path)
    best = solve(p)
    again = plan_from_json(p, json.loads(json.dumps(best.to_json())))
    assert again.objective == best.objective and set(again.schedule) == set(best.schedule)
    broken = best.to_json()
    broken["schedule"] = broken["schedule"][1:]
    with pytest.raises(ScheduleError, match="is not scheduled"):
        plan_from_json(p, broken)
    with pytest.raises(ScheduleError, match="not a plan JSON"):
        plan_from_json(p, {"objective": 1})


def test_gantt_chart_and_level_boundaries(tmp_path: Path, paper_path: Path) -> None:
    p = load_product(paper_path)
    best = solve(p)
    ends = _boundaries(p, best)
    assert len(ends) == p.n_levels and ends[-1][0] == best.makespan * p.step_seconds
    assert [t for t, _ in ends] == sorted(t for t, _ in ends)
    gantt_chart(p, best, tmp_path / "g.png")
    img = matplotlib.image.imread(tmp_path / "g.png")
    assert img.shape[1] >= 800 and img[..., :3].std() > 0.05


def test_curves_hold_a_stopped_run_at_its_last_value() -> None:
    grid, vals = _on_grid([rows(11.0, 10.0), rows(12.0, 11.0, 10.0, 10.0)], "plan_objective", 1)
    assert grid.tolist() == [16.0, 32.0, 48.0, 64.0]
    assert vals[0].tolist() == [11.0, 10.0, 10.0, 10.0]


# ---------------------------------------------------------------- the HTML report in Chromium
def chromium(*args: str, tmp: Path) -> subprocess.CompletedProcess[str]:
    assert CHROMIUM is not None, "the report test needs Debian's chromium (apt install chromium)"
    return subprocess.run(
        [CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={tmp / 'profile'}", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def images_loaded(page: Path, tmp: Path) -> str:
    probe = tmp / f"probe-{page.name}"
    probe.write_text(page.read_text().replace("</body>", IMAGE_PROBE + "</body>"))
    dom = chromium("--virtual-time-budget=5000", "--dump-dom", probe.as_uri(), tmp=tmp).stdout
    found = re.search(r'data-images="([01]*)"', dom)
    assert found is not None, dom[-2000:]
    return found.group(1)


def check_in_browser(page: Path, tmp: Path, n_images: int) -> None:
    text = page.read_text()
    assert not re.search(r"""(src|href)=["']?(https?:|//)""", text)  # nothing from a network
    assert text.count('src="data:image/png;base64,') == n_images
    assert images_loaded(page, tmp) == "1" * n_images
    # the probe is not blind: a corrupted image reads as not loaded
    bad = tmp / "corrupt.html"
    bad.write_text(text.replace("base64,iVBOR", "base64,AAAA", 1))
    assert images_loaded(bad, tmp) == "0" + "1" * (n_images - 1)
    shot = tmp / "shot.png"
    r = chromium("--window-size=1280,2400", f"--screenshot={shot}", page.as_uri(), tmp=tmp)
    assert shot.exists(), r.stderr[-2000:]
    img = matplotlib.image.imread(shot)
    assert img.shape[:2] == (2400, 1280) and img[..., :3].std() > 0.05


def test_compare_then_report(tmp_path: Path) -> None:
    product = tmp_path / "p.yaml"
    assert (
        hrcd("generate", "4", "--mode", "dag", "--seed", "0", "--out", str(product)).returncode == 0
    )
    out = tmp_path / "cmp"
    r = hrcd(
        "compare", str(product), "--algos", "qmix,dqn", "--seeds", "2", "--episodes", "64",
        "--jobs", "2", "--out", str(out), "--set", "td_lambda=0.5",  # the default, said
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "| qmix | " in r.stdout and "| dqn | " in r.stdout
    with (out / "table7.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [row["algo"] for row in table] == ["qmix", "dqn"] and table[0]["seeds"] == "2"
    meta = json.loads((out / "compare.json").read_text())
    assert meta["optimum"] == solve(load_product(product)).objective
    for algo in ("qmix", "dqn"):
        for seed in (0, 1):
            run = out / "runs" / f"{algo}-seed{seed}"
            assert json.loads((run / "result.json").read_text())["episodes"] == 64
    assert matplotlib.image.imread(out / "curves.png").shape[1] > 800
    # a run does not depend on the runs beside it: same seed, same rows as a lone run (with
    # the same torch threads as a compare worker has here, so sums add up in the same order)
    lone = hrcd(
        "train", str(product), "--algo", "dqn", "--seed", "1", "--episodes", "64",
        "--out", str(tmp_path / "lone"), threads=max(1, (os.cpu_count() or 1) // 2),
    )  # fmt: skip
    assert lone.returncode == 0, lone.stderr

    def strip(path: Path) -> list[dict[str, str]]:
        with path.open() as f:
            return [
                {k: v for k, v in row.items() if k != "wall_seconds"} for row in csv.DictReader(f)
            ]

    assert strip(tmp_path / "lone" / "metrics.csv") == strip(out / "runs/dqn-seed1/metrics.csv")

    r = hrcd("report", str(out))
    assert r.returncode == 0, r.stderr
    page = out / "report.html"
    text = page.read_text()
    for heading in ("Exact optimum", "Table 7 analogue", "Fig. 9 analogue", "Table 8 analogue"):
        assert heading in text
    assert "parallel jobs; td_lambda=0.5" in text  # the settings the runs shared
    # the precedence graph, optimum Gantt, curves, and for each algorithm whose runs have a
    # plan (a run's best evaluated policy's) its Gantt chart and its rollout's frames
    planned = sum(
        any((out / "runs" / f"{algo}-seed{seed}" / "plan.json").exists() for seed in (0, 1))
        for algo in ("qmix", "dqn")
    )
    check_in_browser(page, tmp_path, n_images=3 + 2 * planned)


def test_run_report_shows_the_learned_plan(tmp_path: Path) -> None:
    from hrcd.learn.training import run_training

    product = generate(3, "layered", 0)
    path = tmp_path / "p.yaml"
    path.write_text(json.dumps(product.to_dict()))
    # ε falls fast so that this short run ends with a finished (not yet optimal) greedy plan
    result = run_training(product, path, tmp_path / "run", episodes=384, epsilon_anneal_episodes=96)
    assert result.plan is not None
    r = hrcd("report", str(tmp_path / "run"), "--out", str(tmp_path / "run.html"))
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "run.html").read_text()
    assert f"gap to J* {result.gap:.2%}" in text and "Learned plan (qmix, seed 0)" in text
    assert "manual only" in text and "Training configuration" in text
    assert "The learned policy in the grid world" in text  # the frame strip of the rollout
    # the precedence graph, two Gantt charts (optimum, learned), the rollout's frames, the
    # learning curve
    assert "Precedence graph" in text
    check_in_browser(tmp_path / "run.html", tmp_path, n_images=5)


def test_compare_and_report_reject_bad_input(tmp_path: Path, paper_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ntasks: []\n")
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    shutil.copyfile(paper_path, damaged / "product.yaml")
    (damaged / "result.json").write_text('{"algo": "qmix", "se')
    for args in (
        ("compare", str(bad)),
        ("compare", str(paper_path), "--algos", "qmix,ppo"),
        ("compare", str(paper_path), "--algos", "qmix,qmix"),
        ("report", str(tmp_path / "missing")),
        ("report", str(tmp_path)),
        ("report", str(damaged)),
    ):
        r = hrcd(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "report.html").exists() and not list(tmp_path.glob("runs"))
    assert not list(damaged.glob("*.html"))


def test_report_page_needs_no_browser_features_beyond_html(tmp_path: Path) -> None:
    """Sanity of the page itself: one document, no script, the style inline."""
    out = tmp_path / "cmp"
    out.mkdir()
    product = generate(3, "dag", 2)
    (out / "product.yaml").write_text(json.dumps(product.to_dict()))
    (out / "compare.json").write_text(
        json.dumps(
            {
                "product": "p.yaml",
                "algos": ["qmix"],
                "seeds": 1,
                "budget": {"episodes": 16, "seconds": None, "jobs": 1},
                "optimum": solve(product).objective,
                "final_objective": [{"algo": "qmix", "seed": 0, "objective": None}],
            }
        )
    )
    (out / "runs" / "qmix-seed0").mkdir(parents=True)
    r = hrcd("report", str(out))
    assert r.returncode == 0, r.stderr
    text = (out / "report.html").read_text()
    assert text.startswith("<!DOCTYPE html>") and "<script" not in text and "<style>" in text
    # the report reads the comparison and writes nothing else into it
    assert sorted(f.name for f in out.iterdir()) == [
        "compare.json",
        "product.yaml",
        "report.html",
        "runs",
    ]
    from hrcd.runs import read_comparison

    (row,) = read_comparison(out).table
    assert np.isnan(float(row["episodes_median"])) and row["success_rate"] == 0.0
    assert "0/1" in text
