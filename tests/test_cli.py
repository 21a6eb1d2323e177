"""The command line as a user types it (subprocess: exit codes, stdout, files)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import yaml

from hrcd import load_product


def hrcd(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hrcd.cli", *args], capture_output=True, text=True, check=False
    )


def test_validate_and_solve(paper_path: Path) -> None:
    r = hrcd("validate", str(paper_path))
    # the console wraps at its width, and the line names the file: where it wraps moves
    # with the length of the path
    said = " ".join(r.stdout.split())
    assert r.returncode == 0 and "valid (layered mode, 10 tasks" in said
    r = hrcd("solve", str(paper_path), "--json")
    assert r.returncode == 0
    plan = json.loads(r.stdout)
    assert plan["optimal"] is True and plan["objective"] == 155.2 and plan["makespan"] == 24
    r = hrcd("solve", str(paper_path))
    said = " ".join(r.stdout.split())
    assert r.returncode == 0 and "proven optimal" in said and "Loosen the M4" in said


def test_generate_round_trips(tmp_path: Path) -> None:
    out = tmp_path / "g.yaml"
    r = hrcd(
        "generate", "9", "--mode", "dag", "--seed", "4", "--fail-prob", "0.1", "--out", str(out)
    )
    assert r.returncode == 0, r.stderr
    p = load_product(out)
    assert len(p.tasks) == 9 and p.mode == "dag"
    assert yaml.safe_load(out.read_text())["name"] == "generated-dag-9-seed4"
    r = hrcd("generate", "3", "--mode", "ring")
    assert r.returncode == 2 and "--mode" in r.stderr


def test_render(tmp_path: Path, paper_path: Path) -> None:
    png = tmp_path / "grid.png"
    r = hrcd("render", str(paper_path), "--out", str(png))
    assert r.returncode == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = hrcd("render", str(paper_path), "--out", str(tmp_path / "grid.jpg"))
    assert r.returncode == 2 and not (tmp_path / "grid.jpg").exists()
    assert "[ 9" in hrcd("render", str(paper_path)).stdout


def test_demo_runs_the_pipeline(tmp_path: Path, paper_path: Path) -> None:
    from hrcd import load_product
    from hrcd.sheets import read_table

    r = hrcd("demo", "--no-train", "--out", str(tmp_path / "demo"))
    assert r.returncode == 0, r.stderr
    # the engineer's desk: the module as a workbook that imports back, its graph
    assert read_table(tmp_path / "demo" / "tasks.xlsx")[0] == load_product(paper_path)
    assert ">remove_pcb<" in (tmp_path / "demo" / "graph.svg").read_text()
    assert (
        "Exact optimum" in r.stdout and "manual only" in r.stdout and "Table 8 analogue" in r.stdout
    )
    assert "best episode return -159.2" in r.stdout
    # the cell of three under the robots' failures, exactly
    said = " ".join(r.stdout.split())
    assert "under the robots' failures: E[J]* = 158.43 (exact, 1,195 states)" in said
    # the shipped generalist plans the paper module zero-shot, at J*
    shown = r.stdout.split("The pretrained generalist", 1)[1]
    assert "plan J = 155.2, J* = 155.2, gap 0.00%" in shown
    # and the team generalist, which never saw the team example, plans it at its J*
    assert (
        "the pretrained team generalist, zero-shot (best of 64 rollouts): plan J = 153.2, "
        "J* = 153.2, gap 0.00%" in said
    )


def test_bad_option_exits_2(paper_path: Path) -> None:
    r = hrcd("solve", str(paper_path), "--time-limit", "-1")
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_train_then_plan(tmp_path: Path, paper_path: Path) -> None:
    run = tmp_path / "run"
    r = hrcd(
        "train",
        str(paper_path),
        "--algo",
        "iql",
        "--seed",
        "1",
        "--episodes",
        "24",
        "--out",
        str(run),
    )
    assert r.returncode == 0, r.stderr
    assert "J* = 155.2" in r.stdout and (run / "checkpoint.pt").exists()
    said = " ".join(r.stdout.split())  # what the run chose, and from what
    assert "iql: J* = 155.2; step limit 72 = 2.5 × the optimal makespan 24 + the grid's 12" in said
    assert "budget 24 episodes; ε 1 → 0.05 over 2,000 episodes" in said
    r = hrcd("plan", str(run), "--json")
    if (run / "plan.json").exists():
        assert r.returncode == 0 and json.loads(r.stdout) == json.loads(
            (run / "plan.json").read_text()
        )
    else:
        assert r.returncode == 2 and "does not finish" in r.stderr
    r = hrcd("plan", str(tmp_path / "nothing"))
    assert r.returncode == 2 and "no checkpoint.pt" in r.stderr
    r = hrcd("train", str(paper_path), "--algo", "ppo")
    assert r.returncode == 2 and "--algo" in r.stderr


def test_resume_after_sigkill(tmp_path: Path, paper_path: Path) -> None:
    """Kill training with SIGKILL after a checkpoint; resume; the CSV stays continuous."""
    import signal
    import time

    run = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "hrcd.cli",
        "train",
        str(paper_path),
        "--algo",
        "qmix",
        "--episodes",
        "64",
        "--checkpoint-interval",
        "16",
        "--out",
        str(run),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (run / "checkpoint.pt").exists():
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (run / "checkpoint.pt").exists()
    import torch

    saved = torch.load(run / "checkpoint.pt", weights_only=True)["counters"]["episode"]
    r = hrcd("train", "--resume", str(run))
    assert r.returncode == 0, r.stderr
    episodes = [int(row["episode"]) for row in csv.DictReader((run / "metrics.csv").open())]
    step = episodes[0]
    assert episodes == list(range(step, episodes[-1] + 1, step))  # continuous: no gaps, repeats
    assert episodes[-1] == 64 or (run / "plan.json").exists()
    assert saved >= 16


def test_every_command_has_a_one_line_summary() -> None:
    """``hrcd --help`` lists each command by its docstring's first paragraph: one line."""
    from hrcd.cli import app

    for command in app.registered_commands:
        doc = command.callback.__doc__ if command.callback is not None else None
        assert doc, command.name
        summary = doc.strip().split("\n\n")[0]
        assert "\n" not in summary and len(summary) <= 88, (command.callback, summary)


def test_every_command_s_help_keeps_each_paragraph_on_one_line() -> None:
    """The help printer keeps a paragraph's single line breaks: each command's help is its
    docstring reflowed, so no sentence breaks where the source wraps it."""
    from hrcd.cli import app

    for command in app.registered_commands:
        assert command.help, command.name
        for paragraph in command.help.split("\n\n"):
            assert "\n" not in paragraph and paragraph == paragraph.strip(), command.name
